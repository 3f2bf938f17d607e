# The fast student, part five (issue #34 item 4): part four's student with its depth and
# transparency heads at half the input's size (model option head_stride: 2; the last decoder
# block keeps 80x60 at 160x120 and the heads' outputs are upsampled bilinearly), so the
# FLOPs the full-size stage cost buy width there instead: last decoder block 64 channels
# (24 before), depth head 64 (24), mask head 16; 3.78 GFLOP, 0.327x the default's
# (`torch.utils.flop_counter` at 160x120; the bar a third). Every tensor part four's student
# shares by name and shape is loaded from its uncalibrated export (model.init_partial; the
# new ones: the last block's 1x1 conv, the depth head, the mask head's last stage); the
# encoder stays as part four left it, the rest is trained against the teacher as before:
#   tode train --config configs/distill-fast-s2.yaml --root synthetic7=data/photo320v7 \
#     --root synthetic8=data/photo320v8 --root synthetic9=data/photo320v9
# (resumable with --resume auto). Judged as the students before it by
# benchmarks/student_verdict.py (docs/experiments.md, "The fast student, part five").
# Result: 1.033 / 1.032 / 1.062 / 1.159x the teacher's masked RMSE (d435 / d415 / l515 /
# heuristic; the bar 1.05x), behind part four on every camera: not shipped.
run_dir: runs/distill-fast-s2
seed: 31
deterministic: false
model:
  name: tode
  options:
    residual: filled
    mask_head: true
    mask_head_inputs: pyramid+input
    embed_dim: 24
    depths: [2, 2, 6, 2]
    num_heads: [3, 6, 12, 24]
    decoder_channels: [128, 48, 32, 64]
    head_channels: 64
    mask_head_channels: 16
    head_stride: 2
  init: runs/distill-fast-t24-e2e/export/distill-fast-t24-e2e-uncalibrated.safetensors
  init_partial: true
  train_only: [decoder, final, mask_final]
loss:
  depth_loss: rmse
  beta: 0.1
  mask_weight: 1.0
distill:
  teacher: tode-synth-160-mask
  depth_weight: 1.0
  mask_weight: 1.0
  label_weight: 0.5
data:
  train:
    - {kind: transcg, root: synthetic7, split: fit, options: {camera: d435, mask_policy: objects}}
    - {kind: transcg, root: synthetic8, split: fit, options: {camera: d435, mask_policy: objects}}
    - {kind: transcg, root: synthetic9, split: fit, options: {camera: d435, mask_policy: objects}}
    - {kind: transcg, root: synthetic7, split: fit_heuristic, options: {camera: d435, mask_policy: objects}}
    - {kind: transcg, root: synthetic8, split: fit_heuristic, options: {camera: d435, mask_policy: objects}}
    - {kind: transcg, root: synthetic9, split: fit_heuristic, options: {camera: d435, mask_policy: objects}}
  val:
    - {kind: transcg, root: synthetic7, split: val, options: {camera: d435, mask_policy: objects}}
  size: [160, 120]
  depth_range: [0.3, 1.5]
  rgb_resize: area
  augment: true
  batch_size: 8
  workers: 1
optim:
  lr: 3.0e-4
  weight_decay: 0.05
# 6 epochs of the 1,648 fit frames and the 396 heuristic ones again (256 steps each), the
# learning rate / 10 for the last two
schedule:
  milestones: [4]
  gamma: 0.1
trainer:
  epochs: 6
  max_minutes: 75
  val_every_n_epochs: 1
  monitor: val/rmse
  precision: "32"
  accelerator: cpu
  devices: 1
  log_every_n_steps: 20
  checkpoint_every_n_steps: 50
eval:
  protocol: transcg
