# The fast student, part six (issue #34 item 4): part four's shape with the FLOPs of the
# transparency head's input branch moved into the depth path at full size. Part five's
# reading was that the students lack capacity at full size, and every student's mask has
# been above the teacher's: so the mask head is the pyramid head without its input branch,
# 8 hidden channels (16 before), and the last decoder block gets 32 channels (24) and the
# depth head 56 (24); 3.74 GFLOP, 0.324x the default's (`torch.utils.flop_counter` at
# 160x120; the bar a third). Every tensor part four's student shares by name and shape is
# loaded from its uncalibrated export (model.init_partial); the encoder stays as part four
# left it, the rest is trained against the teacher as before:
#   tode train --config configs/distill-fast-w56.yaml --root synthetic7=data/photo320v7 \
#     --root synthetic8=data/photo320v8 --root synthetic9=data/photo320v9
# (resumable with --resume auto). Judged as the students before it by
# benchmarks/student_verdict.py (docs/experiments.md, "The fast student, part six").
# Result: 1.014 / 1.019 / 1.075 / 1.128x the teacher's masked RMSE (d435 / d415 / l515 /
# heuristic; the bar 1.05x), behind part four on every camera: not shipped.
run_dir: runs/distill-fast-w56
seed: 37
deterministic: false
model:
  name: tode
  options:
    residual: filled
    mask_head: true
    mask_head_inputs: pyramid
    embed_dim: 24
    depths: [2, 2, 6, 2]
    num_heads: [3, 6, 12, 24]
    decoder_channels: [128, 48, 32, 32]
    head_channels: 56
    mask_head_channels: 8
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
# 5 epochs of the 1,648 fit frames and the 396 heuristic ones again (256 steps each), the
# learning rate / 10 for the last one
schedule:
  milestones: [4]
  gamma: 0.1
trainer:
  epochs: 5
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
