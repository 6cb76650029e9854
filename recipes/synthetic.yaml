# A small CPU-sized run on synthetic UAV video (written by `stcmot synth`, no download):
# both temporal heads, a light backbone, 10 VisDrone classes, a short schedule.
base: visdrone
name: synthetic

model:
  backbone: {name: "timm:resnet18"}
  head_conv: 64

data:
  train: ${oc.env:STCMOT_DATA,data}/synthetic/train
  val: ${oc.env:STCMOT_DATA,data}/synthetic/val
  test: null
  input_size: [192, 320]
  batch_size: 4
  num_workers: 0
  max_objects: 128
  synth: {sequences: 4, frames: 40, size: [640, 384], seed: 0}

optim:
  lr: 2.0e-4
  lr_steps: [4]

trainer:
  max_epochs: 5
  accelerator: cpu
  devices: 1
  log_every_n_steps: 5
