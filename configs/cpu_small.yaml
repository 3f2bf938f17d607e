# A small CPU run (the demo's and the tests' setting): TODE-Trans on a small synthetic
# TransCG-layout set at 128x96. Give the dataset with --data synthetic=PATH or
# TODE_SYNTHETIC_ROOT (e.g. the output of `tode synth`).
run_dir: runs/cpu_small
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
  size: [128, 96]
  depth_range: [0.3, 1.5]
  augment: true
  batch_size: 8
  workers: 0
optim:
  lr: 1.0e-3
  weight_decay: 0.05
schedule:
  milestones: [8, 11]
  gamma: 0.1
trainer:
  epochs: 12
  precision: "32"
  accelerator: cpu
  devices: 1
  log_every_n_steps: 5
eval:
  protocol: transcg
