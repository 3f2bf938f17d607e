# As configs/pretrained-mask-pyramid.yaml (tode-synth-160's network frozen, the same data,
# seed and schedule), with the pyramid head's input branch (mask_head_inputs:
# pyramid+input, docs/model.md): convs of its own on the colour and raw depth at full and
# half size: the bundled default's head since it beat the pyramid head on `val` (mask IoU
# 0.503 against 0.446 after calibration, docs/pretrained.md). Checkpoint chosen by the
# validation mask IoU on `val` (never a test split).
#   tode train --config configs/pretrained-mask-pyramid-input.yaml --root synthetic=data/mix160
run_dir: runs/pretrained-mask-pyramid-input
seed: 7
deterministic: false
model:
  name: tode
  options: {residual: filled, mask_head: true, mask_head_inputs: pyramid+input}
  init: tode-synth-160
  train_only: [mask_final]
loss:
  depth_loss: rmse
  beta: 0.1
  mask_weight: 1.0
data:
  train:
    - {kind: transcg, root: synthetic, split: fit, options: {camera: d435, mask_policy: objects}}
  val:
    - {kind: transcg, root: synthetic, split: val, options: {camera: d435, mask_policy: objects}}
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
  milestones: [7]
  gamma: 0.1
trainer:
  # seven epochs of the 1,120 fit frames at lr 1e-3, then lr 1e-4, until the time limit
  epochs: 10
  max_minutes: 60
  val_every_n_epochs: 1
  monitor: val/mask_iou
  precision: "32"
  accelerator: cpu
  devices: 1
  log_every_n_steps: 20
  checkpoint_every_n_steps: 50
eval:
  protocol: transcg
