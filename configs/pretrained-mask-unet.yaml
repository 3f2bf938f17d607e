# The separate mask network of issue #31: tode-synth-160's depth network, frozen (every
# weight and BatchNorm statistic as shipped), under the smooth hole fill (residual:
# filled-smooth, the same weights; docs/model.md), with a U-Net transparency head of its own
# on the colour, the raw depth and its validity (mask_head_inputs: unet, 0.94 M parameters,
# no layer shared with the depth network). Only the head trains, so training steps skip the
# depth network's forward pass (tode.engine.module: head_only); validation runs all of it.
# Data: the photographic renders, rendered at twice the training size and read at 160x120,
# with seeds no earlier stage rendered with, so that `val` holds scenes no stage of the
# model ever trained on. `synthetic`: RENDERER_VERSION 4 (opaque vessels, glass-free
# scenes, hard negatives, denoised colour through a camera model), the first 944 frames of
#   tode synth --out data/photo320 --total-frames 2400 --size 320x240 --spp 4 --views 2 \
#       --seed 23 --sensor mix --workers 2
# (stopped there); `synthetic5`: RENDERER_VERSION 5 (the d435/d415 glass states too)
#   tode synth --out data/photo320v5b --total-frames 640 --size 320x240 --spp 4 --views 2 \
#       --seed 31 --sensor mix --workers 2
# `synthetic6`: RENDERER_VERSION 6 (smudges on clear glass), the first 801 frames of
#   tode synth --out data/photo320v6 --total-frames 1200 --size 320x240 --spp 4 --views 2 \
#       --seed 41 --sensor mix --workers 2
# (stopped there; 225 fit scenes); then
#   tode train --config configs/pretrained-mask-unet.yaml --root synthetic=data/photo320 \
#       --root synthetic5=data/photo320v5b --root synthetic6=data/photo320v6
# (resumable with --resume auto). The checkpoint is chosen by the validation mask average
# precision on the three `val` splits (never a test split); its threshold by
# tode.engine.calibrate on the same splits.
run_dir: runs/pretrained-mask-unet
seed: 11
deterministic: false
model:
  name: tode
  options: {residual: filled-smooth, mask_head: true, mask_head_inputs: unet}
  init: tode-synth-160
  train_only: [mask_final]
loss:
  depth_loss: rmse
  beta: 0.1
  # BCE beside a soft Dice term: glass is a few per cent of a frame and absent from the
  # glass-free scenes
  mask_weight: 1.0
  dice_weight: 1.0
data:
  # each set drawn in proportion to its frames (528, 358 and 449 fit frames; 450 as run 4 ran)
  train:
    - {kind: transcg, root: synthetic, split: fit, weight: 528,
       options: {camera: d435, mask_policy: objects}}
    - {kind: transcg, root: synthetic5, split: fit, weight: 358,
       options: {camera: d435, mask_policy: objects}}
    - {kind: transcg, root: synthetic6, split: fit, weight: 450,
       options: {camera: d435, mask_policy: objects}}
  val:
    - {kind: transcg, root: synthetic, split: val, options: {camera: d435, mask_policy: objects}}
    - {kind: transcg, root: synthetic5, split: val, options: {camera: d435, mask_policy: objects}}
    - {kind: transcg, root: synthetic6, split: val, options: {camera: d435, mask_policy: objects}}
  size: [160, 120]
  depth_range: [0.3, 1.5]
  rgb_resize: area
  augment: true
  # strong photometric augmentation (hue, contrast, gamma, white balance, greyscale, blur,
  # noise, JPEG, cutout) for synthetic-to-real transfer
  photometric: 0.8
  # and 30% of the frames with the colour black: the depth's own cues learnt too (the
  # pilot on the colour alone was misled on the real D435 frame: docs/experiments.md)
  colour_dropout: 0.3
  # half the frames as a 16:9 stream reaches the network (stretched up-down by 4/3), and
  # the colour moved against the depth by up to 3 pixels (unregistered captures)
  aspect_squash: 0.5
  colour_shift: 3
  batch_size: 8
  workers: 1
optim:
  lr: 1.0e-3
  weight_decay: 0.05
schedule:
  milestones: [14]
  gamma: 0.1
trainer:
  epochs: 18
  max_minutes: 75
  val_every_n_epochs: 1
  # threshold-free: the threshold is calibrated on val afterwards
  monitor: val/mask_ap
  precision: "32"
  accelerator: cpu
  devices: 1
  log_every_n_steps: 20
  checkpoint_every_n_steps: 50
eval:
  protocol: transcg
