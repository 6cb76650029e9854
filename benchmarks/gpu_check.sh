#!/usr/bin/env bash
# The GPU checks in one prepared run, for the first session that is lent a CUDA machine
# (docs/benchmarks.md "GPU" says how to run it and where its numbers go):
#
#   0. tests: the gpu-marked tests (pytest -m gpu), when pytest is installed;
#   1. learning: benchmarks/learning.py trains the synthetic recipe for 2 epochs in 32-true,
#      bf16-mixed and 16-mixed from one seed and prints the curves and the validation side
#      by side (goal: each within 10 % of fp32's heatmap loss and 2 points of its F1);
#   2. training at the paper's setting: benchmarks/gpu_train.py, 50 steps of visdrone
#      (DLA-34 with DCN, 608x1088, batch 4) in 32-true, bf16-mixed and 16-mixed: pairs/s,
#      peak memory, and the heatmap loss falling as in fp32;
#   3. tracking backends: benchmarks/backends.py on cuda, DLA-34 without DCN at 608x1088,
#      streaming frames/s of eager fp32 / bf16 / fp16, compiled, and ONNX Runtime when its
#      CUDA provider is installed (moonshot: 100 frames/s on one H100);
#   4. model throughput: benchmarks/model.py at 608x1088 (streaming, two-pass, a train step).
#
# Everything lands in $OUT (default ./gpu-check), and one JSON with all of it in
# $OUT/gpu-<date>.json: copy that to benchmarks/results/gpu/ and commit it.
#
# Usage (repository root):
#   bash benchmarks/gpu_check.sh
#   ACCELERATOR=cpu SCHEDULE=tiny QUICK=1 bash benchmarks/gpu_check.sh   # a CPU smoke run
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
step() { local name=$1; shift; "$@" || { status=$?; echo "gpu_check: $name ended with status $status"; }; }

if [ -d .whl ] && compgen -G ".whl/*.whl" >/dev/null; then
  "$PY" -m pip install --quiet --no-index --no-deps .whl/*.whl
fi
"$PY" - <<'PY' | tee "$OUT/device.txt"
import torch
print("torch", torch.__version__, "cuda", torch.version.cuda)
if torch.cuda.is_available():
    print("GPU", torch.cuda.get_device_name(0), "bf16", torch.cuda.is_bf16_supported())
PY

precisions=32-true,bf16-mixed
device=cuda
if [ "$ACCELERATOR" = cpu ]; then device=cpu; else precisions=$precisions,16-mixed; fi

# 0. the gpu-marked tests
if "$PY" -c "import pytest" 2>/dev/null; then
  step tests timeout "${TESTS_TIMEOUT:-120}" "$PY" -m pytest -q -m gpu -p no:cacheprovider \
    tests/test_runtime.py 2>&1 | tee "$OUT/tests.txt"
fi

# 1. does every precision learn like fp32? (learning.json after each precision)
step learning timeout "${LEARNING_TIMEOUT:-240}" "$PY" benchmarks/learning.py \
  --schedule "$SCHEDULE" --accelerator "$ACCELERATOR" --precisions "$precisions" \
  --root "$OUT/runs" --json "$OUT/learning.json" 2>"$OUT/learning.log" | tee "$OUT/learning.txt"

# 2. 50 steps at the paper's setting in each precision
if [ -n "${QUICK:-}" ]; then
  train=(--recipe synthetic --size 64x96 --override "model.backbone={name: tiny}"
         --override model.head_conv=16 --override data.max_objects=64 --steps 12 --batch 2)
else
  train=(--recipe visdrone --size 608x1088 --steps 50 --batch 4)
fi
step train timeout "${TRAIN_TIMEOUT:-180}" "$PY" benchmarks/gpu_train.py "${train[@]}" \
  --accelerator "$ACCELERATOR" --precisions "$precisions" --json "$OUT/train.json" \
  2>"$OUT/train.log" | tee "$OUT/train.txt"

# 3. tracking backends, streaming at 608x1088 (synthetic recipe only with QUICK)
configs=dla34; [ -n "${QUICK:-}" ] && configs=synthetic
step backends timeout "${BACKENDS_TIMEOUT:-150}" "$PY" benchmarks/backends.py --device "$device" \
  --configs "$configs" --rounds 3 --frames "${FRAMES:-30}" ${QUICK:+--frames 2 --rounds 1} \
  $([ -z "${QUICK:-}" ] && echo --compile) --json "$OUT/backends.json" \
  2>"$OUT/backends.log" | tee "$OUT/backends.txt"

# 4. model throughput at 608x1088
if [ -z "${QUICK:-}" ]; then
  step model timeout "${MODEL_TIMEOUT:-120}" "$PY" benchmarks/model.py --device cuda \
    --recipe visdrone --sizes 608x1088 --repeats 10 --train-size 608x1088 --train-batch 4 \
    | tee "$OUT/model.txt"
fi

# one JSON with everything
"$PY" - "$OUT" <<'PY'
import json, sys, time
from pathlib import Path
out = Path(sys.argv[1])
doc = {"device": (out / "device.txt").read_text() if (out / "device.txt").exists() else None}
for part in ("learning", "train", "backends"):
    f = out / f"{part}.json"
    doc[part] = json.loads(f.read_text()) if f.exists() else None
for part in ("tests", "model"):
    f = out / f"{part}.txt"
    doc[part] = f.read_text() if f.exists() else None
target = out / f"gpu-{time.strftime('%Y-%m-%d')}.json"
target.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
print(f"gpu_check: wrote {target}")
PY
echo "gpu_check: done (status $status); results in $OUT"
exit "$status"
