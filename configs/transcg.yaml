# TODE-Trans trained and validated on TransCG (the paper's TransCG setting).
# Paper settings (the authors' code differs only by bugs we do not copy: its MultiStepLR
# was never stepped and its flips left K unchanged): AdamW lr 1e-3, weight decay 0.05,
# milestones [20, 30, 35] x0.1 stepped each epoch, 40 epochs, batch 16, 320x240, colour
# augmentation and flips on; the authors' depth augmentation is off for TransCG.
#   tode train --config configs/transcg.yaml --data transcg=/data/transcg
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
  depth_range: [0.3, 1.5]
  augment: true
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
  protocol: transcg
