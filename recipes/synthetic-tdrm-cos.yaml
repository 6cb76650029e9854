# A repaired arm of the synthetic ablation, second round (docs/ablation.md): + TDRM official
# with one change, a cosine correlation (`correlation: cosine`: picks and ID-hat_t
# L2-normalised, times a learned temperature starting at 1, so the correlation cannot grow
# with the embeddings and saturate MAX-CSAM's spatial gate closed, as it did on every seed),
# no TEBM; otherwise as `synthetic-tdrm` (benchmarks/ablation.py --arms tdrm-cos).
base: synthetic-tdrm
name: synthetic-tdrm-cos
model:
  heads:
    tdrm: {name: tdrm, variant: official, correlation: cosine}
