# Table II on synthetic video, row 2: + TEBM only (no TDRM), otherwise as `synthetic`
# (benchmarks/ablation.py trains the four arms; docs/ablation.md).
base: synthetic
name: synthetic-tebm
model:
  heads:
    tdrm: null
