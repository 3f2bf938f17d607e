# TODE-Trans on our synthetic data (`tode synth` output, TransCG layout), paper settings
# otherwise. Validation on the known-shape test split; evaluate the novel-shape split with
#   tode eval --checkpoint runs/synthetic/checkpoints/best.ckpt \
#     --dataset transcg:$TODE_SYNTHETIC_ROOT:test_novel --dataset-option camera=d435 --protocol transcg
# Root: --root synthetic=PATH or TODE_SYNTHETIC_ROOT.
run_dir: runs/synthetic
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
    - {kind: transcg, root: synthetic, split: train, options: {camera: d435}}
  val:
    - {kind: transcg, root: synthetic, split: test_known, options: {camera: d435}}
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
