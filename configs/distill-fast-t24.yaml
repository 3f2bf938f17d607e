# A second fast student of the bundled tode-synth-160-mask (issue #34 item 4), after the
# first (configs/distill-fast.yaml, e16-d2222 from scratch) underfitted the depth: this one
# keeps the teacher's Swin encoder and fusion (embed_dim 24, depths 2-2-6-2, about 1.0 of
# its 11.5 GFLOP at 160x120), starts them from the teacher's weights (model.init_partial)
# and keeps them frozen, and trains a narrower decoder, depth head and transparency head
# (decoder channels 128-48-32-24, head 24, mask head 16: 3.82 GFLOP, 0.331x the default's,
# `torch.utils.flop_counter` at 160x120) against the teacher's depth and probability beside
# the labels, on the three tode synth sets of configs/pretrained-mask-unet-ft.yaml:
#   tode train --config configs/distill-fast-t24.yaml --root synthetic7=data/photo320v7 \
#     --root synthetic8=data/photo320v8 --root synthetic9=data/photo320v9
# (resumable with --resume auto and a larger trainer.max_minutes). Judged as the first
# student, by benchmarks/student_verdict.py on photo320v7's test_novel splits
# (docs/experiments.md, "The fast student, part three"). Result: 1.006 / 1.018 / 1.049 /
# 1.142x the teacher's masked RMSE (d435 / d415 / l515 / heuristic; the bar 1.05x), the mask
# within the bar on all four: fails on the heuristic profile, not shipped.
run_dir: runs/distill-fast-t24
seed: 17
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
    decoder_channels: [128, 48, 32, 24]
    head_channels: 24
    mask_head_channels: 16
  init: tode-synth-160-mask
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
  val:
    - {kind: transcg, root: synthetic7, split: val, options: {camera: d435, mask_policy: objects}}
  size: [160, 120]
  depth_range: [0.3, 1.5]
  rgb_resize: area
  augment: true
  batch_size: 8
  workers: 1
optim:
  lr: 1.0e-3
  weight_decay: 0.05
# 8 epochs of the 1,648 fit frames of the three sets (206 steps each), the drop at 6
schedule:
  milestones: [6]
  gamma: 0.1
trainer:
  epochs: 8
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
