# The seventh run of issue #31's separate mask network (docs/experiments.md, "The seventh
# run"): run 5's head (the recipe of configs/pretrained-mask-unet.yaml without data.zoom,
# trained there with run_dir runs/mask-unet-r5 and exported uncalibrated by
# tode.models.save_checkpoint to runs/mask-unet-r5/export/mask-unet-r5-uncalibrated.safetensors)
# fine-tuned on its own renders (RENDERER_VERSION 7) plus two sets with seeds no earlier
# stage used: RENDERER_VERSION 8, half the transparent vessels thin-walled clear plastic,
# the first 418 frames of (stopped, then indexed by tode.synth.dataset.index_dataset)
#   tode synth --out data/photo320v8 --total-frames 1000 --size 320x240 --spp 4 --views 2 \
#       --seed 61 --sensor mix --workers 2
# and RENDERER_VERSION 9, with vessels lying on their side too (docs/synth.md):
#   tode synth --out data/photo320v9 --total-frames 700 --size 320x240 --spp 4 --views 2 \
#       --seed 71 --sensor mix --workers 2
# (the code of commits 169e0df and a6c54c1; today's renderer draws the ribs more finely,
# RENDERER_VERSION 10), then
#   tode train --config configs/pretrained-mask-unet-ft.yaml --root synthetic7=data/photo320v7 \
#       --root synthetic8=data/photo320v8 --root synthetic9=data/photo320v9
# The checkpoint is chosen by the validation mask average precision on the three sets'
# `val` splits (scenes no stage of the model trained on), its threshold by
# tode.engine.calibrate on the same frames. Result: ahead of run 5 and the bundled head on
# every set's val, behind both on the real D435 frame: not shipped (docs/experiments.md).
run_dir: runs/mask-unet-r7
seed: 11
deterministic: false
model:
  name: tode
  options: {residual: filled-smooth, mask_head: true, mask_head_inputs: unet}
  init: runs/mask-unet-r5/export/mask-unet-r5-uncalibrated.safetensors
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
    - {kind: transcg, root: synthetic8, split: fit, options: {camera: d435, mask_policy: objects}}
    - {kind: transcg, root: synthetic9, split: fit, options: {camera: d435, mask_policy: objects}}
  val:
    - {kind: transcg, root: synthetic7, split: val, options: {camera: d435, mask_policy: objects}}
    - {kind: transcg, root: synthetic8, split: val, options: {camera: d435, mask_policy: objects}}
    - {kind: transcg, root: synthetic9, split: val, options: {camera: d435, mask_policy: objects}}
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
  # a third of run 5's rate: the head starts trained
  lr: 3.0e-4
  weight_decay: 0.05
schedule:
  milestones: [7]
  gamma: 0.1
trainer:
  epochs: 10
  max_minutes: 50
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
