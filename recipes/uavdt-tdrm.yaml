# Table II, row 3: FairMOT + TDRM (temporal detection refinement) only.
base: uavdt
name: uavdt-tdrm
model:
  heads:
    tebm: null
