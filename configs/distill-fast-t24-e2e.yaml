# The second fast student, part four (issue #34 item 4): configs/distill-fast-t24-ft.yaml's
# weights (exported uncalibrated), now trained whole: the encoder unfrozen, everything at a
# low learning rate (3e-5, a third of the continuation's) so that it drifts from the
# teacher's encoder only as far as the narrow decoder needs, with the heuristic frames twice
# an epoch as before:
#   tode train --config configs/distill-fast-t24-e2e.yaml --root synthetic7=data/photo320v7 \
#     --root synthetic8=data/photo320v8 --root synthetic9=data/photo320v9
# Judged as the students before it (docs/experiments.md, "The fast student, part four").
# Result: 1.004 / 1.011 / 1.039 / 1.109x the teacher's masked RMSE (d435 / d415 / l515 /
# heuristic; the bar 1.05x): fails on the heuristic profile again, not shipped.
run_dir: runs/distill-fast-t24-e2e
seed: 29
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
  init: runs/distill-fast-t24-ft/export/distill-fast-t24-ft-uncalibrated.safetensors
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
  lr: 3.0e-5
  weight_decay: 0.05
# 3 epochs of the 1,648 fit frames and the 396 heuristic ones again (256 steps each), the
# encoder trained too
schedule:
  milestones: [3]
  gamma: 0.1
trainer:
  epochs: 3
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
