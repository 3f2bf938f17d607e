# Stage 4a of the bundled model (docs/pretrained.md): tode-synth-160 (stage 3) fine-tuned
# with the transparency head (model.options.mask_head, loss.mask_weight) on renders of every
# sensor profile (tode synth --sensor mix). The head's weights start fresh, the rest from
# the bundled weights. The checkpoint is chosen on the `val` split (train scenes held out,
# never a test split). model.init is stage 3's file, the bundled weights before this
# stage (commit a629ceb):
#   mkdir -p runs/pretrained-stage3 && git show a629ceb:src/tode/pretrained/tode-synth-160.safetensors \
#       > runs/pretrained-stage3/tode-synth-160-stage3.safetensors
#   tode synth --out data/mix160 --total-frames 2000 --size 160x120 --spp 16 --views 2 \
#       --seed 0 --sensor mix --workers 2
#   tode train --config configs/pretrained-mix.yaml --root synthetic=data/mix160
# (resumable with --resume auto). Wall time and machine are in docs/pretrained.md.
# Stages 4a and 4b ran before a transparency head's target had to be the objects' masks:
# they read the renders with TransCG's reference mask rule (an isolated scene's mask is the
# whole frame), which `tode train` now refuses for a head, so the options below say
# mask_policy: objects and a rerun gives other weights than the ones stage 5
# (configs/pretrained-mix-c.yaml) started from, which are kept in git (its header says how).
run_dir: runs/pretrained-mix
seed: 4
deterministic: false
model:
  name: tode
  options: {residual: filled, mask_head: true}
  init: runs/pretrained-stage3/tode-synth-160-stage3.safetensors
loss:
  depth_loss: rmse
  beta: 0.1
  mask_weight: 0.03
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
  milestones: [2]
  gamma: 0.1
trainer:
  # two epochs of the 1,120 fit frames (280 steps at about 7 s a step on this session's
  # 2-core CPU, which has no bf16 units: float32 ran twice as fast as bf16-mixed); the
  # head learned too little at this mask_weight (validation mask IoU 0.11), so stage 4b
  # (configs/pretrained-mix-b.yaml) continues from here with a larger one
  epochs: 3
  max_steps: 280
  val_every_n_epochs: 1
  precision: "32"
  accelerator: cpu
  devices: 1
  log_every_n_steps: 20
  checkpoint_every_n_steps: 100
eval:
  protocol: transcg
