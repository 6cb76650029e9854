"""The README's main job, measured: `stcmot fit --recipe synthetic`, then tracking and scoring
on synthetic sequences made with a seed the training never saw.

Usage::

    python benchmarks/synthetic.py                      # fit (about 15 min on 2 CPU cores) + test
    python benchmarks/synthetic.py --run runs/fit/synthetic   # test an existing run only
    python benchmarks/synthetic.py -- trainer.max_epochs=2    # recipe overrides after --
    python benchmarks/synthetic.py --run R --test 77:2x60 --track tracker.track_thresh=0.3
    python benchmarks/synthetic.py --write-demo     # retrain and replace the bundled demo model

Steps (each a real `stcmot` command, printed before it runs):

1. `stcmot fit --recipe synthetic` in a fresh run folder (timed, wall clock), unless --run;
2. `stcmot synth` of each unseen test set (``--test SEED:NxF``, N sequences of F frames):
   the recipe's own `data.synth` settings (size, difficulty, density) with that seed. The
   defaults are the README's set (seed 77, 2 x 60 frames) and a steadier one with four times
   the scenes (seed 78, 8 x 30 frames): 2 scenes are a small sample of the generator's roads,
   zooms and nights, and MOTA on them moves by several points between equivalent models;
3. `stcmot track` of the test set with the run's `last.ckpt` and the recipe's tracker
   (``--track`` overrides, e.g. ``tracker.track_thresh=0.3``);
4. `stcmot eval --protocol visdrone` (Task 4b: pedestrian, car, van, truck, bus).

With ``--write-demo`` the run's ``last.ckpt`` becomes the model shipped with stcmot
(``stcmot/assets/demo.safetensors``, ``--ckpt demo``): fp16 weights (half the size; loading
casts them back to fp32), the data paths of its recipe made relative, and this table's scores
in its header (``notes``). The test sets are then tracked with that file, as a user would.

Prints one table: fit wall time, the last validation numbers logged during fit, and the unseen
test MOTA / IDF1 / precision / recall / identity switches, with the goals of the issue (at most
about 15 minutes; at least 50 % MOTA and IDF1).
"""

from __future__ import annotations

import argparse
import json
import shlex
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import conditions, last_validation  # noqa: E402


def _run(cmd: list[str]) -> None:
    print("$ " + shlex.join(cmd), flush=True)
    subprocess.run(cmd, check=True)


def _stcmot(*args: str) -> list[str]:
    return [sys.executable, "-m", "stcmot.cli", *args]


def _test_set(text: str) -> tuple[int, int, int]:
    try:
        seed, size = text.split(":")
        n, f = size.lower().split("x")
        return int(seed), int(n), int(f)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected SEED:NxF like 77:2x60, got {text!r}") from None


def _test(tmp: Path, ckpt: Path, synth: dict, test_set, track: list[str]) -> dict:
    """Write one unseen test set, track it with the checkpoint, score it; the overall metrics."""
    seed, n, frames = test_set
    test, results = tmp / f"test{seed}", tmp / f"results{seed}"
    w, h = synth.get("size", (512, 320))
    _run(
        _stcmot(
            "synth",
            "--out",
            str(test),
            "--sequences",
            str(n),
            "--frames",
            str(frames),
            "--size",
            f"{w}x{h}",
            "--seed",
            str(seed),
            "--difficulty",
            str(synth.get("difficulty", 0.5)),
            "--density",
            str(synth.get("density", 1.0)),
        )
    )
    _run(
        _stcmot(
            "track",
            "--ckpt",
            str(ckpt),
            "--source",
            str(test),
            "--out",
            str(results),
            "--no-progress",
            *track,
        )
    )
    report = tmp / f"eval{seed}.json"
    _run(
        _stcmot(
            "eval",
            "--gt",
            str(test),
            "--results",
            str(results),
            "--protocol",
            "visdrone",
            "--json",
            str(report),
        )
    )
    return json.loads(report.read_text())["overall"]


ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "stcmot" / "assets" / "demo.safetensors"


def _portable_recipe(net) -> None:
    """The data paths of a shipped model's recipe, relative (where the README's commands put
    the synthetic data), not the folders of the machine that trained it."""
    data = net.recipe["data"]
    for split in ("train", "val", "test"):
        if isinstance(data.get(split), str):
            data[split] = f"data/synthetic/{Path(data[split]).name}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", type=Path, help="an existing fit run folder (skip training)")
    parser.add_argument("--root", type=Path, default=Path("runs"), help="run.root for the fit")
    parser.add_argument(
        "--test",
        action="append",
        type=_test_set,
        help="an unseen test set SEED:NxF (N sequences of F frames); repeatable "
        "(default: 77:2x60 and 78:8x30)",
    )
    parser.add_argument(
        "--track", action="append", default=[], help="a `stcmot track` override (repeatable)"
    )
    parser.add_argument(
        "--write-demo",
        nargs="?",
        type=Path,
        const=DEMO,
        help=f"write the run's model as the bundled demo model (default {DEMO.relative_to(ROOT)})",
    )
    parser.add_argument("overrides", nargs="*", help="recipe overrides for the fit (after --)")
    args = parser.parse_args()
    # a SIGTERM (kill, pkill) ends the running step too: subprocess.run kills its child when
    # an exception (here SystemExit) interrupts the wait, so no `stcmot fit` is left behind
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))

    import torch
    from omegaconf import OmegaConf

    import stcmot
    from stcmot.export import write_model_safetensors

    HALF = torch.float16  # the shipped file's weights (fp32 kept where fp16 cannot hold them)

    fit_s = None
    if args.run is None:
        name = f"synthetic-bench-{time.strftime('%Y%m%d-%H%M%S')}"
        start = time.perf_counter()
        _run(
            _stcmot(
                "fit",
                "--recipe",
                "synthetic",
                "--name",
                name,
                f"run.root={args.root}",
                *args.overrides,
            )
        )
        fit_s = time.perf_counter() - start
        run = args.root / "fit" / name
    else:
        run = args.run
    ckpt = run / "checkpoints" / "last.ckpt"
    recipe = stcmot.load_recipe(run / "config.yaml")
    synth = OmegaConf.to_container(recipe.data.synth) if recipe.data.synth else {}

    tests = args.test or [(77, 2, 60), (78, 8, 30)]
    with tempfile.TemporaryDirectory(prefix="stcmot-synth-test-") as tmp:
        model, net = ckpt, None
        if args.write_demo:  # the test sets are tracked with the file that will be shipped
            net = stcmot.load_model(ckpt, device="cpu")
            _portable_recipe(net)
            model = write_model_safetensors(net, Path(tmp) / "demo.safetensors", dtype=HALF)
        scores = [_test(Path(tmp), model, synth, t, args.track) for t in tests]

    val = last_validation(run)

    def pct(*values) -> str:
        return " / ".join("-" if v is None else f"{v:.1f}" for v in values) + " %"

    rows = [
        ("fit wall time", f"{fit_s / 60:.1f} min" if fit_s else "(existing run)", "<= ~15 min"),
        (
            "val precision / recall",
            pct(100 * val["val/precision"], 100 * val["val/recall"])
            if "val/precision" in val
            else "-",
            "",
        ),
        (
            "val MOTA / IDF1",
            pct(val["val/MOTA"], val.get("val/IDF1")) if "val/MOTA" in val else "-",
            "",
        ),
    ]
    for (seed, n, frames), overall in zip(tests, scores, strict=True):
        name = f"unseen test (seed {seed}, {n} x {frames})"
        rows += [
            (f"{name} MOTA / IDF1", pct(overall["MOTA"], overall["IDF1"]), ">= 50 / 50 %"),
            ("  precision / recall", pct(overall["Precision"], overall["Recall"]), ""),
            ("  ID switches / GT boxes", f"{overall['IDSW']} / {overall['GT']}", ""),
        ]
    from stcmot._hardware import cpu_has_native_bf16, resolve_precision

    print(f"\nrun: {run}")
    print(conditions())
    precision = resolve_precision(OmegaConf.to_container(recipe.trainer))
    print(
        f"# native bf16 on this CPU: {cpu_has_native_bf16()}; trainer.precision here: {precision}"
    )
    print(f"| {'measure':<44} | {'value':<18} | goal |")
    print(f"|{'-' * 46}|{'-' * 20}|------|")
    for label, value, goal in rows:
        print(f"| {label:<44} | {value:<18} | {goal} |")
    if args.write_demo:
        import subprocess as sp

        commit = sp.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT
        ).stdout.strip()
        notes = {
            "trained": f"stcmot fit --recipe synthetic ({precision})",
            "written": f"benchmarks/synthetic.py --write-demo, stcmot {stcmot.__version__}"
            + (f" at {commit}" if commit else ""),
            "date": time.strftime("%Y-%m-%d"),
            "validation": {k: round(float(v), 4) for k, v in val.items()},
            "unseen_tests": {
                f"seed {seed}, {n} x {frames}": {
                    k: overall[k] for k in ("MOTA", "IDF1", "Precision", "Recall", "IDSW", "GT")
                }
                for (seed, n, frames), overall in zip(tests, scores, strict=True)
            },
        }
        path = write_model_safetensors(net, args.write_demo, dtype=HALF, notes=notes)
        print(f"\nwrote {path} ({path.stat().st_size / 2**20:.1f} MiB): stcmot track --ckpt demo")
    return 0


if __name__ == "__main__":
    sys.exit(main())
