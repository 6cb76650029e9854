# A repaired arm of the synthetic ablation, second round (docs/ablation.md): + TEBM official
# with one change, the boosting after psi (`boost_at: output`: psi(ID_t) * (1 + W_s), where the
# official psi's InstanceNorm cannot cancel a scale W_s shares across channels), no TDRM;
# otherwise as `synthetic-tebm` (benchmarks/ablation.py --arms tebm-out).
base: synthetic-tebm
name: synthetic-tebm-out
model:
  heads:
    tebm: {name: tebm, variant: official, boost_at: output}
