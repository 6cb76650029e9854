# A CPU-sized run on synthetic UAV video (written by `stcmot synth` on first use, no download):
# both temporal heads, a small backbone, the 5 VisDrone-evaluated classes, a short schedule.
# Trains in about 15 minutes on 2 CPU cores (docs/training.md has what it reaches).
base: visdrone
name: synthetic

model:
  backbone: {name: "timm:regnetx_002"}
  head_conv: 64

data:
  train: ${oc.env:STCMOT_DATA,data}/synthetic/train
  val: ${oc.env:STCMOT_DATA,data}/synthetic/val
  test: null
  classes: [1, 4, 5, 6, 9]        # pedestrian, car, van, truck, bus (VisDrone Task 4b classes)
  num_classes: 5
  input_size: [320, 512]
  batch_size: 4
  num_workers: 0
  max_objects: 128
  augment:
    scale: [0.75, 1.25]
  # many short sequences: more scenes (day, night, roads) for the same number of frames
  # generalise much better than a few long ones (val/hm 1.08 against 1.65 after 10 epochs)
  synth: {sequences: 40, frames: 6, size: [512, 320], seed: 0, difficulty: 0.3}

optim:
  lr: 1.0e-3
  lr_steps: [8]

trainer:
  max_epochs: 10
  accelerator: cpu
  devices: 1
  log_every_n_steps: 10
  check_val_every_n_epoch: 2   # validation (and the tracking of the val split) costs CPU time

callbacks:
  checkpoint: {monitor: val/f1, mode: max}
