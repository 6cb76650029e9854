# STCMOT on VisDrone2019-MOT, the paper's setting (ICME 2024, Sec. IV-A):
# DLA-34 one-shot detector + ReID with both temporal heads (TEBM, TDRM), two frames per sample,
# Adam 7e-5, x0.1 after epoch 20 of 30, batch 16, input 608x1088, 10 classes.
# Data root: $STCMOT_DATA (default ./data) holding VisDrone2019-MOT-{train,val,test-dev}.
name: visdrone
seed: 317

model:
  backbone: {name: dla34, dcn: true}
  heads:
    det: {name: centernet}
    reid: {name: reid}
    tebm: {name: tebm, variant: official}
    tdrm: {name: tdrm, variant: official}
  num_classes: ${data.num_classes}
  reid_dim: 128
  head_conv: 256

data:
  format: visdrone
  train: ${oc.env:STCMOT_DATA,data}/VisDrone2019-MOT-train
  val: ${oc.env:STCMOT_DATA,data}/VisDrone2019-MOT-val
  test: ${oc.env:STCMOT_DATA,data}/VisDrone2019-MOT-test-dev
  classes: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]   # pedestrian ... motor (category ids)
  num_classes: 10
  untrained: ignore
  drop_occlusion: 2                          # official converter skips heavy occlusion
  input_size: [608, 1088]                    # (height, width)
  batch_size: 16                             # per device: use 4 on 4 GPUs for the paper's 16
  num_workers: 4
  max_objects: 200
  sampler: {name: adjacent, max_gap: 3}      # paper: previous frame at most 3 frames back
  val_sampler: {name: fixed, gap: 1}

optim:
  name: adam
  lr: 7.0e-5
  lr_steps: [20]
  lr_gamma: 0.1

trainer:
  max_epochs: 30
  accelerator: auto
  devices: auto
  precision: 32-true
  log_every_n_steps: 50

callbacks:
  checkpoint: {monitor: val/f1, mode: max}   # best checkpoint by validation detection F1

tracker:
  name: bytetrack
  mode: reid
  per_class: true
  track_buffer: 30
  frame_rate: 30

eval:
  protocol: visdrone
