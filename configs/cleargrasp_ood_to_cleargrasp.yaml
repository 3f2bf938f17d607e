# TODE-Trans trained on ClearGrasp synthetic + Omniverse Object (OOD), validated on
# ClearGrasp real (known and novel objects together; `tode eval` reports each split).
# Paper settings as in transcg.yaml, with the authors' depth augmentation ON as in their
# config, under the authors' metric (protocol tode). Roots (--root NAME=PATH or
# TODE_<NAME>_ROOT):
#   cleargrasp_synthetic   the ClearGrasp synthetic training folder (cleargrasp-dataset-train)
#   omniverse              the Omniverse Object dataset root (its 'train' split is used)
#   cleargrasp_real_known  ClearGrasp real-test (known objects)
#   cleargrasp_real_novel  ClearGrasp real-val (novel objects)
run_dir: runs/cleargrasp_ood_to_cleargrasp
seed: 0
deterministic: false
model:
  name: tode
  options: {}
loss:
  depth_loss: l1
  beta: 0.1
data:
  train:
    - {kind: cleargrasp-synthetic, root: cleargrasp_synthetic, weight: 1.0}
    - {kind: omniverse, root: omniverse, split: train, weight: 1.0}
  val:
    - {kind: cleargrasp-real, root: cleargrasp_real_known}
    - {kind: cleargrasp-real, root: cleargrasp_real_novel}
  size: [320, 240]
  depth_range: [0.0, 10.0]
  rgb_resize: bilinear
  augment: true
  depth_augmentation: true
  batch_size: 16
  workers: 8
optim:
  lr: 1.0e-3
  weight_decay: 0.05
schedule:
  milestones: [20, 30, 35]
  gamma: 0.1
trainer:
  epochs: 40
  precision: "32"
  accelerator: auto
  devices: auto
  strategy: auto
  nodes: 1
  log_every_n_steps: 50
eval:
  protocol: tode
