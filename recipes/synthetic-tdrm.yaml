# Table II on synthetic video, row 3: + TDRM only (no TEBM), otherwise as `synthetic`
# (benchmarks/ablation.py trains the four arms; docs/ablation.md).
base: synthetic
name: synthetic-tdrm
model:
  heads:
    tebm: null
