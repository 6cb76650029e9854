# Table II on synthetic video, row 1: the FairMOT baseline (no temporal heads), otherwise as `synthetic`
# (benchmarks/ablation.py trains the four arms; docs/ablation.md).
base: synthetic
name: synthetic-fairmot
model:
  heads:
    tebm: null
    tdrm: null
