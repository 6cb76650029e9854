# The baseline of the batch-regime arm (docs/ablation.md, second round): `synthetic-fairmot`
# (no TEBM, no TDRM) at a per-device batch of 4, the same 12 epochs (the same samples in half
# the steps), so that `synthetic-tebm-b4` against it tells the module from the regime.
base: synthetic-fairmot
name: synthetic-fairmot-b4
data:
  batch_size: 4
