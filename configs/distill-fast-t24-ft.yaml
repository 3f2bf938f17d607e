# The second fast student continued (issue #34 item 4): configs/distill-fast-t24.yaml's
# weights after its 8 epochs (exported by tode.models.save_checkpoint, uncalibrated), at
# the learning rate it ended with (1e-4), with the heuristic profile's fit frames of the
# three sets seen twice an epoch (they are in `fit` too), since that profile was the one
# camera of four where the student missed the bar (1.142x the teacher's masked RMSE):
#   tode train --config configs/distill-fast-t24-ft.yaml --root synthetic7=data/photo320v7 \
#     --root synthetic8=data/photo320v8 --root synthetic9=data/photo320v9
# Judged as the student before it (docs/experiments.md, "The fast student, part three").
# Result: 1.002 / 1.006 / 1.046 / 1.115x the teacher's masked RMSE (d435 / d415 / l515 /
# heuristic; the bar 1.05x): still fails on the heuristic profile, not shipped.
run_dir: runs/distill-fast-t24-ft
seed: 23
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
  init: runs/distill-fast-t24/export/distill-fast-t24-uncalibrated.safetensors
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
  lr: 1.0e-4
  weight_decay: 0.05
# 3 epochs of the 1,648 fit frames and the 396 heuristic ones again (256 steps each)
schedule:
  milestones: [3]
  gamma: 0.1
trainer:
  epochs: 3
  max_minutes: 45
  val_every_n_epochs: 1
  monitor: val/rmse
  precision: "32"
  accelerator: cpu
  devices: 1
  log_every_n_steps: 20
  checkpoint_every_n_steps: 50
eval:
  protocol: transcg
