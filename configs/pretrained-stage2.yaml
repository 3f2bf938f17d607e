# Stage 2 of the bundled model (docs/pretrained.md): configs/pretrained.yaml's run, continued
# from its best weights (model.init) with a warm restart of the learning rate, on the same
# renders. After stage 1:
#   tode train --config configs/pretrained-stage2.yaml --root synthetic=data/pre160
# (resumable with --resume auto). Wall time and machine are in docs/pretrained.md.
run_dir: runs/pretrained-stage2
seed: 1
deterministic: false
model:
  name: tode
  options: {residual: filled}
  init: runs/pretrained/checkpoints/best.ckpt
loss:
  depth_loss: rmse
  beta: 0.1
data:
  train:
    - {kind: transcg, root: synthetic, split: train, options: {camera: d435}}
  val:
    - {kind: transcg, root: synthetic, split: test_known, options: {camera: d435}, max_frames: 96}
  size: [160, 120]
  depth_range: [0.3, 1.5]
  rgb_resize: area
  augment: true
  batch_size: 8
  workers: 1
optim:
  lr: 5.0e-4
  weight_decay: 0.05
schedule:
  milestones: [5, 7]
  gamma: 0.1
trainer:
  epochs: 8
  max_minutes: 110
  val_every_n_epochs: 2
  precision: bf16-mixed
  accelerator: cpu
  devices: 1
  log_every_n_steps: 20
  checkpoint_every_n_steps: 100
eval:
  protocol: transcg
