# Table II, row 2: FairMOT + TEBM (temporal embedding boosting) only.
base: uavdt
name: uavdt-tebm
model:
  heads:
    tdrm: null
