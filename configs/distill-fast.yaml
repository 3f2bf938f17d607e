# A fast student of the bundled tode-synth-160-mask (issue #34 item 4): the same network
# and options with the widths of benchmarks/student_size.py's e16-d2222 (0.31x the
# default's FLOPs at 160x120), trained from scratch against the default's depth and
# transparency probability (distill: docs/training.md) beside the labels, on a `tode synth`
# set at 160x120 preprocessing. The teacher's preprocessing is the config's (checked).
#   tode train --config configs/distill-fast.yaml --root synthetic=data/photo320v7
# (resumable with --resume auto). The checkpoint is chosen by the validation masked RMSE;
# the mask threshold is then calibrated on `val` (tode.engine.calibrate), and the student
# is judged against the teacher per simulated camera on test_novel (docs/experiments.md,
# "The student's size"). Result: 1.10-1.41x the teacher's masked RMSE, not shipped
# (docs/experiments.md, "The fast student, part two").
run_dir: runs/distill-fast
seed: 13
deterministic: false
model:
  name: tode
  options:
    residual: filled
    mask_head: true
    mask_head_inputs: pyramid+input
    embed_dim: 16
    depths: [2, 2, 2, 2]
    num_heads: [2, 4, 8, 16]
    decoder_channels: [64, 64, 64, 32]
    head_channels: 32
    mask_head_channels: 16
loss:
  depth_loss: rmse
  beta: 0.1
  mask_weight: 1.0
distill:
  teacher: tode-synth-160-mask
  depth_weight: 1.0
  mask_weight: 1.0
  # the labels at half the teacher's weight beside it (a starting point, not a measured
  # choice)
  label_weight: 0.5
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
# 20 epochs of the 1,025 fit frames of data/photo320v7 (2,560 steps, about 95 minutes at
# 2.2 s a step on 2 cores), the drop at 15: half the first plan's 40, so that the run fits
# two sessions of 2 cores; run in parts, each resumed with --resume auto and a larger
# trainer.max_minutes (it counts the resumed parts too): the second part ran with
# --set trainer.max_minutes=130
schedule:
  milestones: [15]
  gamma: 0.1
trainer:
  epochs: 20
  max_minutes: 70
  val_every_n_epochs: 1
  monitor: val/rmse
  precision: "32"
  accelerator: cpu
  devices: 1
  log_every_n_steps: 20
  checkpoint_every_n_steps: 50
eval:
  protocol: transcg
