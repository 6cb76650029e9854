"""Every precision learns like fp32: benchmarks/learning.py on a tiny problem.

bf16 autocast once trained the synthetic recipe into a network that detected nothing while
fp32 learned (issue 24: TEBM's batch-of-2 BatchNorm in bf16, docs/training.md "Mixed
precision"). This runs the real ``stcmot fit`` in fp32 and in bf16-mixed from one seed on a
tiny problem with the same failure (tiny backbone, 96 x 160 frames, 320 steps of batch 2, the
full model) and compares the heatmap losses the two reach. Before the fix this test failed
with bf16 at 1.49x fp32's loss (2.91 + 2.79 against 2.07 + 1.76); after it, about 1.01x. The
bound here is 15 %, looser than the benchmark's 10 % goal: 320 tiny steps from one seed are
noisier than the main schedule's 480 (which met it at 1.006 and 1.000).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_bf16_autocast_learns_like_fp32(tmp_path):
    out = tmp_path / "learning.json"
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.run(
        [
            sys.executable,
            str(REPO / "benchmarks" / "learning.py"),
            "--schedule",
            "tiny",
            "--precisions",
            "32-true,bf16-mixed",
            "--root",
            str(tmp_path / "runs"),
            "--json",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=900,
        cwd=REPO,
        env=env,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    runs = json.loads(out.read_text())["runs"]
    fp32, bf16 = runs["32-true"], runs["bf16-mixed"]
    assert fp32["steps"] == bf16["steps"] == 320
    # the check means something: fp32 learns here (3.98 in its first 64 steps, 2.07 in its last)
    assert fp32["final_hm"] < 0.7 * fp32["first_hm"]
    # both frames' heatmap losses over the last fifth of the steps: bf16 within 15 % of fp32
    finals = {p: (round(r["final_hm"], 2), round(r["final_pre_hm"], 2)) for p, r in runs.items()}
    assert bf16["train_hm_ratio"] < 1.15, finals
    # the printed side-by-side tables
    assert "train/hm (frame t), mean per bin of steps" in proc.stdout
    assert "| bf16-mixed |" in proc.stdout and "hm / fp32" in proc.stdout
