"""N training steps of a recipe in each precision on one device: pairs/s, peak memory, and
whether the heatmap loss falls as it does in fp32.

Usage::

    python benchmarks/gpu_train.py                  # visdrone (DLA-34 with DCN), 608x1088, GPU
    python benchmarks/gpu_train.py --accelerator cpu --recipe synthetic --size 64x96 \\
        --override "model.backbone={name: tiny}" --steps 6 --batch 2   # the plumbing on a CPU

Each precision is a real ``stcmot fit`` (``stcmot.train.fit``: the recipe's network, loss,
optimiser and data loading, Lightning's precision plugin) of ``--steps`` optimiser steps from
one seed on a synthetic data set written at the input size (``stcmot synth``; the recipe's
own data is not needed), without validation. A callback times every step (the device
synchronised); pairs/s is the per-device batch over the median step time after
``--warmup`` steps. Peak memory is ``torch.cuda.max_memory_allocated`` over the fit. The
heatmap loss ``train/hm`` is logged every step: "falls" compares the mean of the last 10
steps with the first 10, and "as fp32" asks for the same fall within 10 % of fp32's
(last/first ratio at most 1.1x fp32's).

Writes ``--json`` after each precision.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import conditions, median, metric_rows, parse_size, table, verdict, write_json  # noqa: E402


def _timer():
    import lightning as L
    import torch

    class StepTimer(L.Callback):
        def __init__(self) -> None:
            self.seconds: list[float] = []
            self._start = 0.0

        def _sync(self, trainer) -> None:
            if trainer.strategy.root_device.type == "cuda":
                torch.cuda.synchronize(trainer.strategy.root_device)

        def on_train_batch_start(self, trainer, *args) -> None:
            self._sync(trainer)
            self._start = time.perf_counter()

        def on_train_batch_end(self, trainer, *args) -> None:
            self._sync(trainer)
            self.seconds.append(time.perf_counter() - self._start)

    return StepTimer()


def run_precision(args, precision: str, data: Path, root: Path) -> dict:
    import torch

    from stcmot.config import TRAINING_PLUGINS, load_recipe
    from stcmot.train import fit

    h, w = args.size
    overrides = [
        f"data.train={data}",
        "data.val=null",
        "data.test=null",
        f"data.input_size=[{h},{w}]",
        f"data.batch_size={args.batch}",
        "data.num_workers=2",
        f"trainer.max_steps={args.steps}",
        "trainer.max_epochs=-1",
        f"trainer.precision={precision}",
        f"trainer.accelerator={args.accelerator}",
        "trainer.devices=1",
        "trainer.log_every_n_steps=1",
        "callbacks.progress_bar=none",
        f"run.root={root}",
        f"seed={args.seed}",
        *args.override,
    ]
    cfg = load_recipe(args.recipe, overrides, plugins=TRAINING_PLUGINS)
    gpu = args.accelerator != "cpu" and torch.cuda.is_available()
    if gpu:
        torch.cuda.empty_cache()
        torch.cuda.reset_peak_memory_stats()
    timer = _timer()
    run = fit(cfg, name=f"{precision}", callbacks=[timer])
    hm = [float(r["train/hm"]) for r in metric_rows(run) if r.get("train/hm")]
    steps = timer.seconds[args.warmup :] or timer.seconds
    first, last = (sum(v) / len(v) if v else float("nan") for v in (hm[:10], hm[-10:]))
    return {
        "precision": precision,
        "steps": len(timer.seconds),
        "ms_per_step": 1000 * median(steps),
        "pairs_per_s": args.batch / median(steps),
        "peak_memory_gib": torch.cuda.max_memory_allocated() / 2**30 if gpu else None,
        "hm_first10": first,
        "hm_last10": last,
        "hm_ratio": last / first,
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--recipe", default="visdrone")
    p.add_argument("--precisions", default="32-true,bf16-mixed,16-mixed")
    p.add_argument("--steps", type=int, default=50)
    p.add_argument("--warmup", type=int, default=5, help="steps not timed (5)")
    p.add_argument("--size", type=parse_size, default=(608, 1088), help="HxW (608x1088)")
    p.add_argument("--batch", type=int, default=4, help="per-device batch (4, the paper's)")
    p.add_argument("--accelerator", default="gpu")
    p.add_argument("--seed", type=int, default=317)
    p.add_argument("--override", action="append", default=[], help="KEY=VALUE (repeatable)")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)
    import torch

    from stcmot.synth import SynthConfig, synthesize

    device = "cuda" if args.accelerator != "cpu" and torch.cuda.is_available() else "cpu"
    doc = {"conditions": conditions(device), "recipe": args.recipe, "rows": []}
    print(doc["conditions"])
    out = args.json or Path("benchmarks/results/gpu") / f"train-{time.strftime('%Y-%m-%d')}.json"
    h, w = args.size
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "data"
        frames = max(8, args.batch * 4)
        synthesize(data, SynthConfig(sequences=2, frames=frames, size=(w, h), seed=3))
        for precision in [s.strip() for s in args.precisions.split(",") if s.strip()]:
            doc["rows"].append(run_precision(args, precision, data, Path(tmp) / "runs"))
            write_json(out, doc, allow_nan=True)
    ref = next((r for r in doc["rows"] if r["precision"] == "32-true"), None)
    for r in doc["rows"]:
        r["falls"] = r["hm_ratio"] < 1.0
        r["as_fp32"] = (
            None if ref is None else r["falls"] and r["hm_ratio"] <= 1.1 * ref["hm_ratio"]
        )
    write_json(out, doc, allow_nan=True)
    print(
        table(
            [
                "precision",
                "ms/step",
                "pairs/s",
                "peak GiB",
                "hm first 10",
                "hm last 10",
                "falls",
                "as fp32",
            ],
            [
                [
                    r["precision"],
                    r["ms_per_step"],
                    r["pairs_per_s"],
                    r["peak_memory_gib"],
                    r["hm_first10"],
                    r["hm_last10"],
                    verdict(r["falls"]),
                    verdict(r["as_fp32"]),
                ]
                for r in doc["rows"]
            ],
            title=f"{args.steps} training steps of {args.recipe} at {h}x{w}, batch {args.batch}",
        )
    )
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
