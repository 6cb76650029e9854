# A CPU-sized run on synthetic UAV video (written by `stcmot synth` on first use, no download):
# both temporal heads, a small backbone, the 10 VisDrone classes (evaluated on the 5 of Task 4b,
# as in the paper), 64-d embeddings, bf16 autocast and channels-last tensors where the CPU
# computes bf16 natively (fp32 elsewhere), a short schedule. On 2 CPU cores it trains in about
# 23 minutes with AVX512-BF16 (bf16, measured 2026-12-24) and 38 to 53 on an AVX2-only CPU
# (fp32); both precisions reach the same quality (README, docs/training.md "Mixed precision").
# docs/training.md has what it reaches, and what twice the epochs reach (trainer.max_epochs=24
# "optim.lr_steps=[20]"); the trial numbers in the comments below are from version 1 of the
# synthetic generator, but for the batch size.
base: visdrone
name: synthetic

model:
  backbone: {name: "timm:regnetx_002"}
  head_conv: 64
  reid_dim: 64     # the paper's 128 costs about 11 % more per step here (TEBM, ReID, TDRM)
  channels_last: auto   # NHWC with bf16 (1.25x faster steps on an AMX CPU), NCHW in fp32
  # one detection per map position, its best class: a vehicle the network finds half car,
  # half van is not reported twice (the weaker one a false positive of Task 4b)
  decode: {one_per_location: true}
  # box sizes weigh 5x the official 0.1: the objects are 2 to 6 map cells, so a size error of
  # one cell costs the IoU match while the official weight leaves it cheap (unseen 8-scene
  # test MOTA 33.9 against 31.8 %, 2-scene 52.5 against 39.8 %)
  loss: {wh_weight: 0.5}

data:
  train: ${oc.env:STCMOT_DATA,data}/synthetic/train
  val: ${oc.env:STCMOT_DATA,data}/synthetic/val
  test: null
  # all 10 classes (the base recipe's): trained on people, bicycles, tricycles and motors too,
  # the network learns not to report them as pedestrians or cars, which the Task 4b evaluation
  # would count as false positives (5 trained classes with the rest ignored: 1 FP in 3 was
  # a pedestrian reported on a 'people' object)
  input_size: [320, 512]
  # 2 pairs per step, twice the steps of batch 4 for the same samples and time: val MOTA
  # 43.1 against 40.8 %, unseen 8-scene test 45.4 against 44.2 %, 2-scene 55.6 against 51.3 %
  # (generator version 2, docs/training.md)
  batch_size: 2
  num_workers: 0
  max_objects: 128
  # heatmap peaks at least 3x3 cells: CenterNet's radius is 0 for objects of about 2 x 3 cells
  # (most pedestrians here), so a peak one cell off was a full negative (unseen 8-scene test
  # MOTA 36.8 against 33.9 %, 2-scene 54.0 against 52.5 %, val 35.5 against 33.9 %)
  min_radius: 1
  augment:
    scale: [0.75, 1.25]
  # many short sequences: more scenes (day, night, roads) for the same number of frames
  # generalise much better than a few long ones (val/hm 1.08 against 1.65 after 10 epochs;
  # 120 x 4 frames against 40 x 6: test recall 68 % against 61 %); about 10 s to write
  synth: {sequences: 120, frames: 4, size: [512, 320], seed: 0, difficulty: 0.3}

optim:
  lr: 2.0e-3          # with one warm-up epoch; 1e-3 without: val MOTA 29.6 against 33.6 %
  warmup_epochs: 1
  lr_steps: [10]

trainer:
  max_epochs: 12   # of 240 steps
  accelerator: cpu
  devices: 1
  # auto: bf16 autocast where the CPU computes bf16 natively (AMX / AVX512-BF16: 1.7x faster
  # fits, the same losses: benchmarks/learning.py), fp32 where it would be emulated (an
  # AVX2-only CPU: several times slower)
  precision: auto
  log_every_n_steps: 10
  check_val_every_n_epoch: 4   # validation (and the tracking of the val split) costs CPU time

callbacks:
  checkpoint: {monitor: val/f1, mode: max}
