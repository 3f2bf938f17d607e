# The separate mask network of issue #31: tode-synth-160's depth network, frozen (every
# weight and BatchNorm statistic as shipped), under the smooth hole fill (residual:
# filled-smooth, the same weights; docs/model.md), with a U-Net transparency head of its own
# on the colour, the raw depth and its validity (mask_head_inputs: unet, 0.94 M parameters,
# no layer shared with the depth network). Only the head trains, so training steps skip the
# depth network's forward pass (tode.engine.module: head_only); validation runs all of it.
# Data: the photographic renders, rendered at twice the training size and read at 160x120,
# with seeds no earlier stage rendered with, so that `val` holds scenes no stage of the
# model ever trained on. Runs 1-4 (docs/experiments.md; this file's history) read three
# sets of RENDERER_VERSION 4-6 (seeds 23, 31, 41), lost with the machine that held them;
# run 5 reads one set at RENDERER_VERSION 7 (the d415's stream resolution per scene), the
# frames rendered before training began of
#   tode synth --out data/photo320v7 --total-frames 2400 --size 320x240 --spp 4 --views 2 \
#       --seed 51 --sensor mix --workers 2
# and decouples the raw depth's failures from the label (data.failure_swap: false holes on
# opaque objects, see-through readings on glass); then
#   tode train --config configs/pretrained-mask-unet.yaml --root synthetic7=data/photo320v7
# (resumable with --resume auto). Run 6 is run 5 with one change, data.zoom (a nearer
# camera): worse than run 5 on the renders and the real frames (docs/experiments.md).
# The checkpoint is chosen by the validation mask average precision on the `val` split
# (never a test split); its threshold by tode.engine.calibrate on the same split.
run_dir: runs/mask-unet-r6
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
  train:
    - {kind: transcg, root: synthetic7, split: fit, options: {camera: d435, mask_policy: objects}}
  val:
    - {kind: transcg, root: synthetic7, split: val, options: {camera: d435, mask_policy: objects}}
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
  # half the frames with the depth's failures moved off the label: holes on opaque objects
  # and see-through readings on glass (tode.data.transforms.FailureSwap), so that a hole
  # alone does not say glass and a full reading does not say no glass
  failure_swap: 0.5
  # 60% of the frames cut, before the resize, to a window 1/f of their size (f up to 2):
  # the renders' grasping views show objects 2-3x smaller than close captures do
  # (tode.data.transforms.RandomZoom)
  zoom: 0.6
  batch_size: 8
  workers: 1
optim:
  lr: 1.0e-3
  weight_decay: 0.05
schedule:
  milestones: [18]
  gamma: 0.1
trainer:
  epochs: 24
  max_minutes: 68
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
