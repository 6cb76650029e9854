# STCMOT on UAVDT (UAV-benchmark-M), the paper's setting: trained and evaluated as one
# "vehicle" class (car, truck and bus merged), 30 training and 20 test sequences.
# Data root: $STCMOT_DATA/UAVDT holding UAV-benchmark-M/ and GT/.
base: visdrone
name: uavdt

data:
  format: uavdt
  train: ${oc.env:STCMOT_DATA,data}/UAVDT
  val: null
  test: ${oc.env:STCMOT_DATA,data}/UAVDT
  train_sequences: [M0101, M0201, M0202, M0204, M0206, M0207, M0210, M0301, M0401, M0402,
                    M0501, M0603, M0604, M0605, M0702, M0703, M0704, M0901, M0902, M1002,
                    M1003, M1005, M1006, M1008, M1102, M1201, M1202, M1304, M1305, M1306]
  test_sequences: [M0203, M0205, M0208, M0209, M0403, M0601, M0602, M0606, M0701, M0801,
                   M0802, M1001, M1004, M1007, M1009, M1101, M1301, M1302, M1303, M1401]
  classes: [[1, 2, 3]]        # car, truck, bus -> one class
  num_classes: 1
  drop_occlusion: null

callbacks:
  checkpoint: {monitor: null}   # no validation split: keep the last checkpoint

tracker:
  per_class: false

eval:
  protocol: uavdt
