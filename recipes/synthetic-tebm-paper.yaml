# A control arm of the synthetic ablation (docs/ablation.md): + TEBM in its `paper` variant
# (cosine weights from the previous frame's query, a LayerNorm descriptor: no batch
# statistics, so no train / test gap at a per-device batch of 2), no TDRM; otherwise as
# `synthetic-tebm` (benchmarks/ablation.py --arms tebm-paper).
base: synthetic-tebm
name: synthetic-tebm-paper
model:
  heads:
    tebm: {name: tebm, variant: paper}
