# Issue #31 run 12 (docs/experiments.md, "The twelfth run"): the eighth run's control
# repeated on renders with the glass pass. Run 8 fine-tuned the bundled head
# (pyramid+input, on the frozen depth network) on the renders of versions 7-9 and lost on the
# real D435 frame; run 10 found renders with the glass pass (RENDERER_VERSION 12) ahead of
# the same frames without it there. Here the same head, recipe and seed on the 1,500
# frames with the pass (data/photo320v10 and data/photo320v11: the commands are in
# configs/pretrained-mask-unet-glass.yaml and configs/pretrained-mask-unet-glass2.yaml):
#   tode train --config configs/pretrained-mask-pyramid-glass.yaml \
#       --root synthetic7=data/photo320v7 --root synthetic10=data/photo320v10 \
#       --root synthetic11=data/photo320v11
# The checkpoint is chosen by the validation mask average precision on the three sets'
# `val` splits, its threshold by tode.engine.calibrate on the same frames.
# Result (epoch 4 kept): real D435 frame AP 0.198 (run 8 0.189, the bundled head 0.258);
# on the D415 capture 15.3% of the frame marked, foil, mug and ball among it: not shipped.
run_dir: runs/mask-pyramid-r12
seed: 19
deterministic: false
model:
  name: tode
  options: {residual: filled, mask_head: true, mask_head_inputs: pyramid+input}
  init: tode-synth-160-mask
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
    - {kind: transcg, root: synthetic10, split: fit, options: {camera: d435, mask_policy: objects}}
    - {kind: transcg, root: synthetic11, split: fit, options: {camera: d435, mask_policy: objects}}
  val:
    - {kind: transcg, root: synthetic7, split: val, options: {camera: d435, mask_policy: objects}}
    - {kind: transcg, root: synthetic10, split: val, options: {camera: d435, mask_policy: objects}}
    - {kind: transcg, root: synthetic11, split: val, options: {camera: d435, mask_policy: objects}}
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
  batch_size: 8
  workers: 1
optim:
  # run 7's rate: the head starts trained
  lr: 3.0e-4
  weight_decay: 0.05
# 5 epochs of the two sets' fit frames (105 steps of 8 each), the drop at 4
schedule:
  milestones: [4]
  gamma: 0.1
trainer:
  epochs: 5
  max_minutes: 30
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
