# A repaired arm of the synthetic ablation, second round (docs/ablation.md): + TEBM official
# with one change, a LayerNorm descriptor (`descriptor_norm: layer`: each sample normalised
# over its D channels, no batch statistics: at a per-device batch of 2 the official
# BatchNorm makes W_s a per-channel sign and passes no gradient), no TDRM; otherwise as
# `synthetic-tebm` (benchmarks/ablation.py --arms tebm-ln).
base: synthetic-tebm
name: synthetic-tebm-ln
model:
  heads:
    tebm: {name: tebm, variant: official, descriptor_norm: layer}
