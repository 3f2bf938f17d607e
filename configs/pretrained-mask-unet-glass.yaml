# Issue #31 run 10a (docs/experiments.md, "The tenth run"; its two render sets below are
# outside the repository):
# run 9's head
# (configs/pretrained-mask-unet-dd.yaml, exported uncalibrated to
# runs/mask-unet-r9/export/mask-unet-r9-uncalibrated.safetensors) fine-tuned with run 9's
# recipe on renders whose glass is sampled (RENDERER_VERSION 12, the glass pass), the first
# 300 frames of a new seed:
#   tode synth --out data/photo320v10 --total-frames 300 --size 320x240 --spp 4 --views 2 \
#       --seed 81 --sensor mix --workers 1
#   tode train --config configs/pretrained-mask-unet-glass.yaml --root synthetic7=data/photo320v7 \
#       --root synthetic10=data/photo320v10
# Its control, configs/pretrained-mask-unet-glass-control.yaml, is the same on the same
# scenes and views rendered without the glass pass.
# Result (epoch 4 kept): on the real D435 frame AP 0.227 with both inputs and 0.128 with
# colour alone, against the control's 0.159 and 0.042; level on the renders; not shipped.
run_dir: runs/mask-unet-r10a
seed: 17
deterministic: false
model:
  name: tode
  options: {residual: filled-smooth, mask_head: true, mask_head_inputs: unet}
  init: runs/mask-unet-r9/export/mask-unet-r9-uncalibrated.safetensors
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
  val:
    - {kind: transcg, root: synthetic7, split: val, options: {camera: d435, mask_policy: objects}}
    - {kind: transcg, root: synthetic10, split: val, options: {camera: d435, mask_policy: objects}}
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
  # and 40% of the frames whose colour is kept with the raw depth all missing: the colour's
  # own cues of glass, which a head needs where the camera read the glass right
  depth_dropout: 0.4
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
  # run 9's rate: the head starts trained
  lr: 1.5e-4
  weight_decay: 0.05
schedule:
  milestones: [6]
  gamma: 0.1
trainer:
  epochs: 8
  max_minutes: 20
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
