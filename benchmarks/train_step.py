"""Seconds per training step of a recipe under sets of overrides, side by side.

One real step is what `stcmot fit` does per batch: the network on a batch of frame pairs from
the recipe's own training data (written by `stcmot synth` when the recipe says so; one batch
shared by all variants, so `data.*` settings go in `--override`), on the CPU, the real
loss, backward and the optimizer step, under the recipe's resolved `trainer.precision`
(bf16 autocast where the machine computes bf16 natively, with `auto`) and
`model.channels_last`. The variants are timed in one process, round by round, so that
their ratios survive a noisy machine; the first variant is the reference.

    python benchmarks/train_step.py                       # the synthetic recipe as it is
    python benchmarks/train_step.py --variant "" --variant "model.head_conv=32" \\
        --variant "trainer.precision=32-true,model.channels_last=true"

Set OMP_WAIT_POLICY before starting it to compare OpenMP wait policies (the stcmot command
sets PASSIVE; this script reports the policy in force).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from contextlib import nullcontext
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from _common import conditions, median, table  # noqa: E402


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--recipe", default="synthetic", help="bundled recipe or path (synthetic)")
    p.add_argument(
        "--override",
        action="append",
        default=[],
        help="KEY=VALUE for every variant (repeatable)",
    )
    p.add_argument(
        "--variant",
        action="append",
        default=None,
        help='comma-separated KEY=VALUE overrides of one variant; "" is the recipe '
        "(repeatable; default: the recipe alone)",
    )
    p.add_argument("--rounds", type=int, default=3, help="timed rounds per variant (3)")
    p.add_argument("--steps", type=int, default=2, help="steps per round (2)")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads (default)")
    return p.parse_args(argv)


def _autocast(precision: str):
    """The CPU autocast of a Lightning precision (what its precision plugin enters)."""
    import torch

    from stcmot._hardware import is_mixed

    if not is_mixed(precision):
        return nullcontext()
    return torch.autocast("cpu", dtype=torch.bfloat16 if "bf16" in precision else torch.float16)


def main(argv=None) -> int:
    args = parse_args(argv)
    import torch
    from omegaconf import OmegaConf

    from stcmot._hardware import cpu_has_native_bf16, resolve_precision
    from stcmot.config import load_recipe
    from stcmot.data.datamodule import PairDataModule
    from stcmot.lit import STCMOTModule

    if args.threads:
        torch.set_num_threads(args.threads)
    variants = args.variant if args.variant is not None else [""]
    for text in variants:  # every variant trains on the one batch loaded below
        if any(o.strip().startswith("data.") for o in text.split(",")):
            sys.exit(f"train_step.py: --variant {text!r}: data settings go in --override")
    base = [*args.override, "data.val=null"]
    cfg = load_recipe(args.recipe, base)
    dm = PairDataModule.from_recipe(cfg)
    dm.prepare_data()
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    pairs = int(batch["cur"]["image"].shape[0])

    runs = []
    for text in variants:
        overrides = [o for o in text.split(",") if o.strip()]
        recipe = OmegaConf.to_container(load_recipe(args.recipe, [*base, *overrides]), resolve=True)
        precision = resolve_precision(recipe["trainer"])
        torch.manual_seed(0)
        module = STCMOTModule.from_recipe(recipe, dm.num_ids)
        module.setup("fit")
        module.train()
        opt = torch.optim.Adam(module.parameters(), lr=1e-4)
        runs.append((text or "(recipe)", module, opt, precision))

    def step(module, opt, precision) -> None:
        opt.zero_grad(set_to_none=True)
        with _autocast(precision):
            loss, _, _ = module._step(batch, with_id=True, training=True)
        loss.backward()
        opt.step()

    for _, module, opt, precision in runs:  # warm-up: oneDNN primitives, allocator
        step(module, opt, precision)
    times: list[list[float]] = [[] for _ in runs]
    for _ in range(args.rounds):
        for i, (_, module, opt, precision) in enumerate(runs):
            start = time.perf_counter()
            for _ in range(args.steps):
                step(module, opt, precision)
            times[i].append((time.perf_counter() - start) / args.steps)

    print(conditions(threads=torch.get_num_threads()))
    print(
        f"# native bf16 on this CPU: {cpu_has_native_bf16()}; "
        f"OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY', '(unset: spin, then sleep)')}; "
        f"{pairs} pairs per step, input {list(cfg.data.input_size)}"
    )
    ref = median(times[0])
    rows = []
    for (name, module, _, precision), t in zip(runs, times, strict=True):
        rows.append(
            [
                name,
                precision,
                "NHWC" if module.channels_last else "NCHW",
                median(t),
                min(t),
                median(t) / ref,
            ]
        )
    print(
        table(
            ["variant", "precision", "layout", "s/step (median)", "s/step (best)", "vs first"],
            rows,
            f"## Training step: {args.recipe}",
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
