# Stage 4b of the bundled model (docs/pretrained.md): stage 4a's weights
# (configs/pretrained-mix.yaml, 280 steps) trained on with a 17x larger mask_weight, so
# that the shared decoder learns the transparency mask too (after stage 4a the head alone
# reached a validation mask IoU of 0.11). Same renders, same fit/val splits. After stage 4a:
#   tode train --config configs/pretrained-mix-b.yaml --root synthetic=data/mix160
# (resumable with --resume auto). Wall time and machine are in docs/pretrained.md.
# Stages 4a and 4b ran before a transparency head's target had to be the objects' masks:
# they read the renders with TransCG's reference mask rule (an isolated scene's mask is the
# whole frame), which `tode train` now refuses for a head, so the options below say
# mask_policy: objects and a rerun gives other weights than the ones stage 5
# (configs/pretrained-mix-c.yaml) started from, which are kept in git (its header says how).
run_dir: runs/pretrained-mix-b
seed: 5
deterministic: false
model:
  name: tode
  options: {residual: filled, mask_head: true}
  init: runs/pretrained-mix/checkpoints/last.ckpt
loss:
  depth_loss: rmse
  beta: 0.1
  mask_weight: 0.5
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
  lr: 5.0e-4
  weight_decay: 0.05
schedule:
  milestones: [1]
  gamma: 0.1
trainer:
  # one epoch at lr 5e-4, then lr 5e-5 until the time limit (what was left of the session)
  epochs: 2
  max_minutes: 25
  val_every_n_epochs: 1
  precision: "32"
  accelerator: cpu
  devices: 1
  log_every_n_steps: 20
  checkpoint_every_n_steps: 50
eval:
  protocol: transcg
