# The transparency head bundled with tode-synth-160-mask before its pyramid head
# (docs/pretrained.md, "previous head"): tode-synth-160's network, frozen (every weight and
# BatchNorm statistic as shipped, so its depth is tode-synth-160's bit for bit), with a
# conv3x3-BN-ReLU-conv1x1 head on the decoder's last features trained on the mix renders'
# objects' masks. configs/pretrained-mask-pyramid.yaml trains the bundled head the same
# way. Stages 4-5 (configs/pretrained-mix*.yaml) fine-tuned the whole network on these
# renders instead; the card says why the default does not. Checkpoint chosen by the
# validation mask IoU on `val` (never a test split).
#   tode synth --out data/mix160 --total-frames 2000 --size 160x120 --spp 16 --views 2 \
#       --seed 0 --sensor mix --workers 2
#   tode train --config configs/pretrained-mask-head.yaml --root synthetic=data/mix160
# (resumable with --resume auto). Wall time and machine are in docs/pretrained.md.
run_dir: runs/pretrained-mask-head
seed: 7
deterministic: false
model:
  name: tode
  options: {residual: filled, mask_head: true}
  init: tode-synth-160
  train_only: [mask_final]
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
  lr: 1.0e-3
  weight_decay: 0.05
schedule:
  milestones: [4]
  gamma: 0.1
trainer:
  # four epochs of the 1,120 fit frames at lr 1e-3, then lr 1e-4, until the time limit
  epochs: 6
  max_minutes: 50
  val_every_n_epochs: 1
  monitor: val/mask_iou
  precision: "32"
  accelerator: cpu
  devices: 1
  log_every_n_steps: 20
  checkpoint_every_n_steps: 50
eval:
  protocol: transcg
