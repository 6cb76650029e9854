# `synthetic-tdrm-cos` (TDRM with the cosine correlation, no TEBM) trained on data with
# transient degradation, as `synthetic-fairmot-tr` (docs/ablation.md, second round): a frame
# degraded for itself alone after a clean one keeps its annotations, so only what frame t-1
# carries can find its objects.
base: synthetic-tdrm-cos
name: synthetic-tdrm-cos-tr
data:
  train: ${oc.env:STCMOT_DATA,data}/synthetic-transient/train
  val: ${oc.env:STCMOT_DATA,data}/synthetic-transient/val
  synth: {transient_fraction: 0.3}
