# Table II, row 2: FairMOT + TEBM (temporal embedding boosting) only.
base: visdrone
name: visdrone-tebm
model:
  heads:
    tdrm: null
