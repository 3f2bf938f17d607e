# Stage 5 of the bundled model tode-synth-160-mask (docs/pretrained.md): stage 4b's weights
# trained on with the objects' masks as the head's target. Stages 4a and 4b read the renders
# with TransCG's reference mask rule, under which every isolated scene (one object alone:
# 42 of the 1,120 fit frames) has the whole frame as its mask; the head learned that
# "everything is transparent" there. Same renders, same fit/val splits; the checkpoint is
# chosen by the validation mask IoU on `val` (never a test split). Stage 4b's weights are
# the bundled file of commit 297afa7:
#   mkdir -p runs/pretrained-mix-b && git show 297afa7:src/tode/pretrained/tode-synth-160-mask.safetensors \
#       > runs/pretrained-mix-b/tode-synth-160-mask-4b.safetensors
#   tode train --config configs/pretrained-mix-c.yaml --root synthetic=data/mix160
# (resumable with --resume auto). Wall time and machine are in docs/pretrained.md.
run_dir: runs/pretrained-mix-c
seed: 6
deterministic: false
model:
  name: tode
  options: {residual: filled, mask_head: true}
  init: runs/pretrained-mix-b/tode-synth-160-mask-4b.safetensors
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
  lr: 3.0e-4
  weight_decay: 0.05
schedule:
  milestones: [3]
  gamma: 0.1
trainer:
  # three epochs of the 1,120 fit frames at lr 3e-4, then lr 3e-5, until the time limit
  # (what this session's 2-core CPU had left)
  epochs: 5
  max_minutes: 70
  val_every_n_epochs: 1
  monitor: val/mask_iou
  precision: "32"
  accelerator: cpu
  devices: 1
  log_every_n_steps: 20
  checkpoint_every_n_steps: 50
eval:
  protocol: transcg
