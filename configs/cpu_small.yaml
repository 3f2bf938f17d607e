# A small CPU run (the demo's setting): TODE-Trans with the residual depth head on the
# hole-filled raw depth (residual: filled; see docs/model.md) and the loss on each image's
# masked RMSE (depth_loss: rmse, the metric the demo reports), on a small synthetic
# TransCG-layout set at 64x48, about 10 minutes of training on 2 cores. Give the dataset
# with --root synthetic=PATH or TODE_SYNTHETIC_ROOT (e.g. the output of `tode synth`).
run_dir: runs/cpu_small
seed: 0
deterministic: false
model:
  name: tode
  options: {residual: filled}
loss:
  depth_loss: rmse
  beta: 0.1
data:
  train:
    - {kind: transcg, root: synthetic, split: train, options: {camera: d435}}
  val:
    - {kind: transcg, root: synthetic, split: test_known, options: {camera: d435}}
  size: [64, 48]
  depth_range: [0.3, 1.5]
  augment: true
  batch_size: 8
  workers: 0
optim:
  lr: 1.0e-3
  weight_decay: 0.05
schedule:
  milestones: [42, 48]
  gamma: 0.1
trainer:
  epochs: 52
  val_every_n_epochs: 4
  precision: "32"
  accelerator: cpu
  devices: 1
  log_every_n_steps: 5
eval:
  protocol: transcg
