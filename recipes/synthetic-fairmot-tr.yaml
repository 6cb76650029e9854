# The baseline of the transient-training arms (docs/ablation.md, second round): `synthetic-fairmot`
# trained on data with transient degradation (`data.synth.transient_fraction: 0.3`: about 20 %
# of the training frames blurred, darkened or hazed for that frame alone, after a clean one,
# their annotations unchanged), so that `synthetic-tdrm-cos-tr` against it tells whether a
# temporal head learns to use frame t-1 once the training data rewards it. Its own data
# folders: the other arms' data sets stay as they are.
base: synthetic-fairmot
name: synthetic-fairmot-tr
data:
  train: ${oc.env:STCMOT_DATA,data}/synthetic-transient/train
  val: ${oc.env:STCMOT_DATA,data}/synthetic-transient/val
  synth: {transient_fraction: 0.3}
