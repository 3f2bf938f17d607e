# Issue #31 run 11 (docs/experiments.md, "The eleventh run"): run 10a's head
# (configs/pretrained-mask-unet-glass.yaml, exported uncalibrated to
# runs/mask-unet-r10a/export/mask-unet-r10a-uncalibrated.safetensors) fine-tuned with the
# same recipe on its 300 frames plus 1200 new ones of RENDERER_VERSION 12 (the glass pass,
# which run 10 found ahead of its control on the real D435 frame), rendered outside the
# repository:
#   tode synth --out data/photo320v11 --total-frames 1200 --size 320x240 --spp 4 --views 2 \
#       --seed 91 --sensor mix --workers 2
#   tode train --config configs/pretrained-mask-unet-glass2.yaml --root synthetic7=data/photo320v7 \
#       --root synthetic10=data/photo320v10 --root synthetic11=data/photo320v11
# The checkpoint is chosen by the validation mask average precision on the three sets' val
# splits (scenes no stage trained on), its threshold by tode.engine.calibrate on the same.
# Result (epoch 3 kept): the best head on the renders (v7 val AP 0.715), behind run 10a on
# the real D435 frame (0.188 against 0.227; the bundled head 0.258): not shipped.
run_dir: runs/mask-unet-r11
seed: 19
deterministic: false
model:
  name: tode
  options: {residual: filled-smooth, mask_head: true, mask_head_inputs: unet}
  init: runs/mask-unet-r10a/export/mask-unet-r10a-uncalibrated.safetensors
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
  milestones: [4]
  gamma: 0.1
trainer:
  epochs: 5
  max_minutes: 40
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
