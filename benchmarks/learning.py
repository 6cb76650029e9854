"""Does every precision learn like fp32? The same recipe trained from the same seed in each
precision the machine offers, loss curves and validation side by side.

A precision that runs is not one that trains: bf16 autocast once ran the synthetic recipe 1.6x
faster than fp32 and left a network that detected nothing (issue 24; docs/training.md, "Mixed
precision"). This script is the check that catches such a thing.

Usage::

    python benchmarks/learning.py                          # the synthetic recipe, 2 epochs each
    python benchmarks/learning.py --precisions 32-true,bf16-mixed -- data.batch_size=4
    python benchmarks/learning.py --accelerator gpu        # on a GPU: 32-true, bf16-mixed, 16-mixed
    python benchmarks/learning.py --schedule tiny --json out.json   # seconds (the test suite)

For each precision it runs ``stcmot fit --recipe R`` (a real command, in its own process) with
``trainer.precision=P``, the schedule's overrides and the same ``seed``, into
``<root>/<time>/fit/learning-<P>``, then reads the run's ``metrics.csv``. It prints:

1. the heatmap loss curve (``train/hm`` of frame t, mean per bin of steps), one column per
   precision;
2. per precision: wall time, the final training heatmap losses (mean over the last fifth of
   the logged steps, frame t and frame t-1), the validation heatmap loss and detection F1 /
   mAP50 of the last epoch, and each one's ratio or difference to fp32, with the goals: every
   precision within 10 % of fp32's final training heatmap loss (both frames) and within 2
   points of its validation F1. (After 2 epochs F1 still climbs fast: one seed's F1 moves by a
   few points between equivalent runs, so judge the F1 goal over ``--seed`` values.)

``--json`` writes the same numbers (and the curves) for scripts and the test suite. Exit status
0 whatever the verdicts (it measures; tests/test_learning.py decides).
"""

from __future__ import annotations

import argparse
import math
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from _common import conditions, metric_rows, table, verdict, write_json  # noqa: E402

FP32 = "32-true"
HM_GOAL = 1.10  # at most 10 % above fp32's heatmap loss
F1_GOAL = 0.02  # at most 2 points below fp32's validation F1
LAST = 0.2  # "final" training losses: the mean over the last fifth of the logged steps

SCHEDULES: dict[str, tuple[str, ...]] = {
    # the recipe's first 2 epochs (480 steps of the synthetic recipe), validated at the end
    "main": (
        "trainer.max_epochs=2",
        "trainer.check_val_every_n_epoch=2",
        "callbacks.progress_bar=none",
    ),
    # about half a minute per precision on 2 cores: tiny backbone, frames and data, 320 steps
    # of batch 2 (the main job's per-device batch), the full model (TEBM and TDRM official)
    "tiny": (
        "data.synth={sequences: 16, frames: 4, size: [256, 160], seed: 0, difficulty: 0.3}",
        "data.input_size=[96,160]",
        "data.batch_size=2",
        "data.max_objects=64",
        "model.backbone={name: tiny}",
        "model.head_conv=16",
        "trainer.max_epochs=10",
        "trainer.check_val_every_n_epoch=10",
        "trainer.log_every_n_steps=5",
        "eval.track_every_n_epochs=-1",
        "callbacks.progress_bar=none",
    ),
}


def offered(accelerator: str) -> list[str]:
    """The precisions worth checking on this machine: fp32 and bf16 autocast everywhere (on a
    CPU without native bf16 it is emulated and slow, but it is what ``bf16-mixed`` runs), and
    fp16 autocast on a GPU."""
    gpu = accelerator in ("gpu", "cuda")
    if accelerator == "auto":
        import torch

        gpu = torch.cuda.is_available()
    return [FP32, "bf16-mixed", *(["16-mixed"] if gpu else [])]


def _floats(rows, key: str) -> list[tuple[int, float]]:
    return [(int(r["step"]), float(r[key])) for r in rows if r.get(key) not in (None, "")]


def _mean(values) -> float:
    values = list(values)
    return sum(values) / len(values) if values else math.nan


def summarise(run: Path, wall_s: float) -> dict:
    """A fit run's curves and final numbers."""
    rows = metric_rows(run)
    hm, pre_hm = _floats(rows, "train/hm"), _floats(rows, "train/pre_hm")
    if not hm:
        raise SystemExit(f"{run}: no train/hm in its metrics.csv (did the fit log?)")
    tail = max(1, round(len(hm) * LAST))
    val = [r for r in rows if r.get("val/f1")]
    last_val = {
        k: float(v) for k, v in (val[-1] if val else {}).items() if k.startswith("val/") and v
    }
    return {
        "run": str(run),
        "wall_s": wall_s,
        "steps": hm[-1][0] + 1,
        "curve": hm,
        "first_hm": _mean(v for _, v in hm[:tail]),
        "final_hm": _mean(v for _, v in hm[-tail:]),
        "final_pre_hm": _mean(v for _, v in pre_hm[-tail:]),
        "val_hm": last_val.get("val/hm", math.nan),
        "val_f1": last_val.get("val/f1", math.nan),
        "val_map50": last_val.get("val/mAP_50", math.nan),
    }


def compare(results: dict[str, dict]) -> None:
    """Add each precision's ratios / differences to fp32 and the verdicts, in place.

    The heatmap goal is taken on the final training losses of both frames (``train/hm +
    train/pre_hm``, the last fifth of the steps): many more samples than a small validation
    split, and what a precision that does not learn leaves high (1.5x fp32's on the tiny
    schedule before the fix of issue 24).
    """
    base = results.get(FP32)
    for r in results.values():
        if base is None:
            r.update(train_hm_ratio=math.nan, val_hm_ratio=math.nan, f1_delta=math.nan)
            r.update(hm_ok=None, f1_ok=None)
            continue
        r["train_hm_ratio"] = (r["final_hm"] + r["final_pre_hm"]) / (
            base["final_hm"] + base["final_pre_hm"]
        )
        r["val_hm_ratio"] = r["val_hm"] / base["val_hm"]
        r["f1_delta"] = r["val_f1"] - base["val_f1"]
        r["hm_ok"] = bool(r["train_hm_ratio"] <= HM_GOAL)
        r["f1_ok"] = None if math.isnan(r["f1_delta"]) else bool(r["f1_delta"] >= -F1_GOAL)


def curve_table(results: dict[str, dict], bins: int = 12) -> str:
    names = list(results)
    last = max(r["steps"] for r in results.values())
    width = max(1, math.ceil(last / bins))
    rows = []
    for start in range(0, last, width):
        cells = [f"{start}-{min(start + width, last) - 1}"]
        for name in names:
            cells.append(_mean(v for s, v in results[name]["curve"] if start <= s < start + width))
        rows.append(cells)
    return table(["steps", *names], rows, title="train/hm (frame t), mean per bin of steps")


def _pct(value: float) -> str:
    return "-" if math.isnan(value) else f"{100 * value:.1f}"


def summary_table(results: dict[str, dict]) -> str:
    rows = []
    for name, r in results.items():
        rows.append(
            [
                name,
                f"{r['wall_s'] / 60:.1f}",
                r["steps"],
                r["final_hm"],
                r["final_pre_hm"],
                f"{r['train_hm_ratio']:.3f}",
                r["val_hm"],
                f"{r['val_hm_ratio']:.3f}",
                _pct(r["val_f1"]),
                "-" if math.isnan(r["f1_delta"]) else f"{100 * r['f1_delta']:+.1f}",
                _pct(r["val_map50"]),
                verdict(r["hm_ok"]),
                verdict(r["f1_ok"]),
            ]
        )
    return table(
        [
            "precision",
            "fit min",
            "steps",
            "train/hm",
            "train/pre_hm",
            "train hm / fp32",
            "val/hm",
            "val hm / fp32",
            "val F1 %",
            "F1 - fp32 (pts)",
            "val mAP50 %",
            f"hm within {round(100 * (HM_GOAL - 1))} %",
            f"F1 within {round(100 * F1_GOAL)} pts",
        ],
        rows,
        title=(
            f"Final numbers (train: mean of the last {round(100 * LAST)} % of logged steps; "
            "train hm / fp32: of train/hm + train/pre_hm, the goal's; val: the last validation)"
        ),
    )


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--recipe", default="synthetic", help="recipe to train (synthetic)")
    p.add_argument("--schedule", choices=SCHEDULES, default="main", help="training length (main)")
    p.add_argument(
        "--precisions",
        type=lambda s: [v.strip() for v in s.split(",") if v.strip()],
        help="comma-separated trainer.precision values (default: what the machine offers: "
        "32-true,bf16-mixed, and 16-mixed on a GPU)",
    )
    p.add_argument(
        "--accelerator", default="cpu", help="trainer.accelerator (cpu; gpu on a CUDA machine)"
    )
    p.add_argument("--seed", type=int, help="the recipe's seed for every run (default: its own)")
    p.add_argument("--root", type=Path, default=Path("runs/learning"), help="run.root parent")
    p.add_argument("--json", type=Path, help="also write the numbers as JSON here")
    p.add_argument("overrides", nargs="*", help="recipe overrides for every fit (after --)")
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    # a SIGTERM ends the running fit too (subprocess.run kills its child on SystemExit)
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))
    precisions = args.precisions or offered(args.accelerator)
    if FP32 not in precisions:
        precisions = [FP32, *precisions]  # the reference every ratio is taken to
    root = args.root / time.strftime("%Y%m%d-%H%M%S")
    overrides = [
        *SCHEDULES[args.schedule],
        f"trainer.accelerator={args.accelerator}",
        f"run.root={root}",
        *([f"seed={args.seed}"] if args.seed is not None else []),
        *args.overrides,
    ]
    if args.schedule == "tiny":  # its own small data, not the recipe's cache
        data = root / "data"
        overrides = [f"data.train={data}/train", f"data.val={data}/val", *overrides]
    print(conditions("cuda" if args.accelerator in ("gpu", "cuda") else "cpu"), flush=True)
    results: dict[str, dict] = {}
    for precision in precisions:
        name = f"learning-{precision}"
        cmd = [
            sys.executable,
            "-m",
            "stcmot.cli",
            "fit",
            "--recipe",
            args.recipe,
            "--name",
            name,
            *overrides,
            f"trainer.precision={precision}",
        ]
        print("$ " + shlex.join(cmd), flush=True)
        start = time.perf_counter()
        subprocess.run(cmd, check=True)
        results[precision] = summarise(root / "fit" / name, time.perf_counter() - start)
        compare(results)
        if args.json:  # after every precision: a run cut short keeps what it measured
            document = {"schedule": args.schedule, "overrides": overrides, "runs": results}
            write_json(args.json, document, allow_nan=True)
    print(curve_table(results))
    print(summary_table(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
