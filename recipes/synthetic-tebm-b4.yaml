# The batch-regime arm of the synthetic ablation, second round (docs/ablation.md): + TEBM
# official, as `synthetic-tebm`, at a per-device batch of 4 (the paper's 16 over 4 GPUs), where
# the descriptor's BatchNorm statistics mean more than a sign. The same 12 epochs, so the same
# samples in half the steps; compare with `synthetic-fairmot-b4`, the baseline in the same
# regime (benchmarks/ablation.py --arms tebm-b4,fairmot-b4).
base: synthetic-tebm
name: synthetic-tebm-b4
data:
  batch_size: 4
