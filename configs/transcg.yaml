# TODE-Trans trained and validated on TransCG (the paper's TransCG setting): paper mode, the
# authors' config except for the bugs of theirs we fix (docs/training.md lists them: the
# MultiStepLR is stepped, flips flip K, K is not rescaled in place). AdamW lr 1e-3, weight
# decay 0.05 (the paper's), milestones [20, 30, 35] x0.1 each epoch, 40 epochs, batch 16,
# 320x240 with bilinear colour, depth range [0, 10] m for training and validation, masked
# L1 + 0.1 normal term, colour augmentation and flips on, the authors' depth augmentation
# OFF (their advice for TransCG), validation under their metric (protocol tode). For the
# TransCG/DFNet table, evaluate with --protocol transcg.
#   tode train --config configs/transcg.yaml --root transcg=/data/transcg
# (or export TODE_TRANSCG_ROOT=/data/transcg)
run_dir: runs/transcg
seed: 0
deterministic: false
model:
  name: tode
  options: {}
loss:
  depth_loss: l1
  beta: 0.1
data:
  train:
    - {kind: transcg, root: transcg, split: train}
  val:
    - {kind: transcg, root: transcg, split: test}
  size: [320, 240]
  depth_range: [0.0, 10.0]
  rgb_resize: bilinear
  augment: true
  depth_augmentation: false
  batch_size: 16
  workers: 8
optim:
  lr: 1.0e-3
  weight_decay: 0.05
schedule:
  milestones: [20, 30, 35]
  gamma: 0.1
trainer:
  epochs: 40
  precision: "32"
  accelerator: auto
  devices: auto
  strategy: auto
  nodes: 1
  log_every_n_steps: 50
eval:
  protocol: tode
