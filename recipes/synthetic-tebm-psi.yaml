# A control arm of the synthetic ablation (docs/ablation.md): TEBM's psi block on the ReID
# map without its temporal boosting (`boost: false`: no descriptor W_s, nothing read from frame
# t-1; ID-hat_t = psi(ID_t)), no TDRM; otherwise as `synthetic-tebm`. Against `tebm` it says
# whether TEBM's effect comes from the boosting or from the extra block
# (benchmarks/ablation.py --arms tebm-psi).
base: synthetic-tebm
name: synthetic-tebm-psi
model:
  heads:
    tebm: {name: tebm, variant: official, boost: false}
