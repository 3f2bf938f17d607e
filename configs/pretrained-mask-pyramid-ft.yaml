# The eighth run of issue #31 (docs/experiments.md, "The eighth run"): a control. Runs 1-7
# trained a separate U-Net head (mask_head_inputs: unet) on the photographic renders, and
# each did worse on the real D435 frame than the bundled head, which reads the frozen depth
# network's pyramid (pyramid+input) and was trained on the older data/mix160. Here the
# bundled head itself is fine-tuned on run 7's three sets: the head's kind stays, the
# renders and the recipe (augmentations, Dice term, learning rate) are run 7's:
#   tode train --config configs/pretrained-mask-pyramid-ft.yaml --root synthetic7=data/photo320v7 \
#       --root synthetic8=data/photo320v8 --root synthetic9=data/photo320v9
# (the sets' commands are in configs/pretrained-mask-unet-ft.yaml). The checkpoint is chosen
# by the validation mask average precision on the three sets' `val` splits, its threshold
# by tode.engine.calibrate on the same frames. Run with --set trainer.max_minutes=35.
# Result: ahead of the bundled head on every set's val, behind it on the real D435 frame
# (IoU / AP 0.120 / 0.189 against 0.203 / 0.258): not shipped (docs/experiments.md).
run_dir: runs/mask-pyramid-r8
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
  # run 7's rate: the head starts trained
  lr: 3.0e-4
  weight_decay: 0.05
# 6 epochs of the 1,648 fit frames (206 steps each), the drop at 4
schedule:
  milestones: [4]
  gamma: 0.1
trainer:
  epochs: 6
  max_minutes: 45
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
