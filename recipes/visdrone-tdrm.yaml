# Table II, row 3: FairMOT + TDRM (temporal detection refinement) only.
base: visdrone
name: visdrone-tdrm
model:
  heads:
    tebm: null
