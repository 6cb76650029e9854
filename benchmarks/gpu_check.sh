#!/usr/bin/env bash
# The GPU checks in one prepared run, for the first session that is lent a CUDA machine
# (docs/benchmarks.md "GPU" says how to run it and where its numbers go):
#
#   1. learning: benchmarks/learning.py trains the synthetic recipe for 2 epochs in 32-true,
#      bf16-mixed and 16-mixed from one seed and prints the curves and the validation side
#      by side (goal: each within 10 % of fp32's heatmap loss and 2 points of its F1);
#   2. throughput: benchmarks/model.py at 608x1088 (DLA-34 without DCN, the visdrone recipe),
#      streaming inference and a training step.
#
# Usage (repository root; results under $OUT, default ./gpu-check):
#   bash benchmarks/gpu_check.sh
#   ACCELERATOR=cpu SCHEDULE=tiny SKIP_MODEL=1 bash benchmarks/gpu_check.sh   # a CPU smoke run
#
# Packages the machine lacks (the lent machines have torch, lightning, timm, torchmetrics and
# opencv, not omegaconf or pycocotools) are installed from wheels in ./.whl when that folder
# exists; stcmot itself runs from the checkout (PYTHONPATH), nothing is built.
set -uo pipefail  # not -e: a step that fails or times out must not cost the next one
cd "$(dirname "$0")/.."
OUT=${OUT:-gpu-check}
status=0
trap 'rm -rf "$OUT/runs"' EXIT  # checkpoints are too large to bring back: tables and JSON
ACCELERATOR=${ACCELERATOR:-gpu}
SCHEDULE=${SCHEDULE:-main}
PY=${PYTHON:-python3}
mkdir -p "$OUT"
export HF_HUB_OFFLINE=1 PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"

if [ -d .whl ] && compgen -G ".whl/*.whl" >/dev/null; then
  "$PY" -m pip install --quiet --no-index --no-deps .whl/*.whl
fi
"$PY" - <<'EOF' | tee "$OUT/device.txt"
import torch
print("torch", torch.__version__, "cuda", torch.version.cuda)
if torch.cuda.is_available():
    print("GPU", torch.cuda.get_device_name(0), "bf16", torch.cuda.is_bf16_supported())
EOF

precisions=32-true,bf16-mixed
[ "$ACCELERATOR" = cpu ] || precisions=$precisions,16-mixed
# 1. does every precision learn like fp32?
# (learning.json is written after each precision, so a timeout keeps the finished ones)
timeout "${LEARNING_TIMEOUT:-420}" "$PY" benchmarks/learning.py --schedule "$SCHEDULE" \
  --accelerator "$ACCELERATOR" --precisions "$precisions" --root "$OUT/runs" \
  --json "$OUT/learning.json" 2>"$OUT/learning.log" | tee "$OUT/learning.txt" \
  || { status=$?; echo "gpu_check: learning ended with status $status (see $OUT/learning.log)"; }

# 2. throughput at 608x1088
if [ -z "${SKIP_MODEL:-}" ]; then
  timeout "${MODEL_TIMEOUT:-240}" "$PY" benchmarks/model.py --device cuda --recipe visdrone \
    --sizes 608x1088 --repeats 10 --train-size 608x1088 --train-batch 4 | tee "$OUT/model.txt" \
    || { status=$?; echo "gpu_check: throughput ended with status $status"; }
fi
echo "gpu_check: done (status $status); results in $OUT"
exit "$status"
