# The bundled pretrained model (`tode.DepthCompleter.from_pretrained()`, docs/pretrained.md):
# TODE-Trans predicting a correction to the hole-filled raw depth (residual: filled), trained
# only on `tode synth` renders at 160x120 on each image's masked RMSE, bf16 autocast on the
# CPU (the head's output stays float32). Render the data, then train:
#   tode synth --out data/pre160 --total-frames 3000 --size 160x120 --spp 16 --views 2 \
#     --workers 2 --seed 0
#   tode train --config configs/pretrained.yaml --root synthetic=data/pre160
# (resumable with --resume auto). Wall time and machine are in docs/pretrained.md.
run_dir: runs/pretrained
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
    - {kind: transcg, root: synthetic, split: test_known, options: {camera: d435}, max_frames: 96}
  size: [160, 120]
  depth_range: [0.3, 1.5]
  rgb_resize: area
  augment: true
  batch_size: 8
  workers: 1
optim:
  lr: 1.0e-3
  weight_decay: 0.05
schedule:
  milestones: [6, 7]
  gamma: 0.1
trainer:
  epochs: 8
  max_minutes: 82
  val_every_n_epochs: 2
  precision: bf16-mixed
  accelerator: cpu
  devices: 1
  log_every_n_steps: 20
  checkpoint_every_n_steps: 100
eval:
  protocol: transcg
