# Table II, row 1: the FairMOT baseline (no temporal heads), otherwise as `uavdt`.
base: uavdt
name: uavdt-fairmot
model:
  heads:
    tebm: null
    tdrm: null
