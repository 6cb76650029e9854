# Table II, row 1: the FairMOT baseline (no temporal heads), otherwise as `visdrone`.
base: visdrone
name: visdrone-fairmot
model:
  heads:
    tebm: null
    tdrm: null
