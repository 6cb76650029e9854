"""What does a transient frame cost a trained network, and does frame t-1 win any of it back?

The study's transient test set (benchmarks/ablation.py: seed 81, about 20 % of the frames
degraded alone, each right after a clean frame) has a **clean twin**: the same generator
settings without the degradation, so every other frame and every annotation is identical (the
generator draws the degradation from its own random stream; tests/synth checks it). For each
trained run of the study this script detects both sets, as trained and, for an arm with
TDRM (the head that carries frame t-1 into the detections; TEBM re-weights the embeddings
only), with every frame as its own previous frame ("no temporal", as in
benchmarks/ablation_probe.py), and measures the detections' COCO AP at IoU 0.5 (over every
score threshold: no tracker setting in it) on three groups of frames:

    degraded   the frames the transient set degrades (frame t-1 of each is clean)
    after      the frame right after a degraded one (clean, but its frame t-1 is not)
    other      the rest

A degraded frame's **cost** is its AP on the transient set minus the same frames' AP on the
twin. A network that detects from frame t alone pays it in full; one that carries into frame
t what frame t-1 shows should pay less than the baseline, and pay more once frame t-1 is
taken away. So the report gives, per arm: the AP of each group on both sets and the cost;
the cost's paired difference to the baseline arm (positive: it pays less); and what frame
t-1 buys where it should matter most, ``(as trained - no temporal)`` on the degraded frames
minus the same on the twin's frames (the part of frame t-1's effect that the degradation
calls for).

Usage::

    python benchmarks/transient_gap.py --runs runs/ablation-r2 --results benchmarks/results/ablation-r2
    python benchmarks/transient_gap.py --arms fairmot,tdrm-cos --seeds 1 ...
    python benchmarks/transient_gap.py --report --results benchmarks/results/ablation-r2

One JSON per run goes to ``<results>/<schedule>/transient-gap/<arm>-seed<N>.json`` (a run whose
JSON exists is skipped); the clean twin is written beside the test sets
(``<runs>/testsets/test-transient-clean``). docs/ablation.md reads the tables.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import ablation  # noqa: E402
import ablation_probe  # noqa: E402
from _common import conditions, table  # noqa: E402

GROUPS = ("degraded", "after", "other")
SETS = ("transient", "clean")  # the transient test set and its clean twin


def clean_twin(transient: ablation.TestSet) -> ablation.TestSet:
    """The transient test set without its degradation: the same seed, sizes and options."""
    options = {**transient.options, "transient_fraction": 0.0}
    return dataclasses.replace(transient, name="transient-clean", options=options)


def frame_groups(gt: Path) -> dict[str, dict[str, list[int]]]:
    """Per sequence of the transient set ``gt``: the 0-based frame indices of each group."""
    meta = json.loads((gt / "synth.json").read_text())
    groups = {}
    for seq in meta["sequences"]:
        hit = {f - 1 for f in seq["transient_frames"]}  # synth.json counts frames from 1
        after = {f + 1 for f in hit} - hit
        frames = range(seq["frames"])
        groups[seq["name"]] = {
            "degraded": sorted(hit),
            "after": sorted(f for f in after if f < seq["frames"]),
            "other": [f for f in frames if f not in hit and f not in after],
        }
    return groups


def detect(net, target, gt: Path, categories) -> dict[str, tuple[list, list]]:
    """Stream every sequence of ``gt`` through ``target``: per sequence the per-frame
    detections and ground truth (the probe's, in :func:`stcmot.metrics` form)."""
    from stcmot.data import load_sequences

    out = {}
    for seq in load_sequences(gt):
        probe = ablation_probe.GroundTruthProbe(target, net, seq, categories)
        probe.reset()
        for frame in range(1, seq.num_frames + 1):
            probe.step(seq.read_frame(frame))
        out[seq.name] = (probe.preds, probe.targets)
    return out


def group_ap(frames: dict[str, tuple[list, list]], groups: dict) -> dict[str, float | None]:
    """AP50 (%) of each frame group over every sequence; None for a group with no frames."""
    from stcmot.metrics import mean_average_precision

    aps = {}
    for group in GROUPS:
        ap, n = mean_average_precision(), 0
        for name, (preds, targets) in frames.items():
            idx = groups[name][group]
            ap.update([preds[i] for i in idx], [targets[i] for i in idx])
            n += len(idx)
        aps[group] = 100.0 * float(ap.compute()["map_50"]) if n else None
    return aps


def measure_run(ckpt: Path, sets: dict[str, Path], log=sys.stderr) -> dict:
    """AP50 per frame group on each set, as trained and (temporal heads) with no frame t-1."""
    from omegaconf import OmegaConf

    from stcmot.models import load_model
    from stcmot.track import categories_of, tracking_recipe

    net = load_model(ckpt)
    categories = categories_of(OmegaConf.to_container(tracking_recipe(net), resolve=True))
    groups = frame_groups(sets["transient"])
    passes = ["as trained"]
    if net.tdrm is not None:  # TEBM re-weights the embeddings only: the detections read no t-1
        passes.append("no temporal")
    doc: dict = {}
    for name in passes:
        doc[name] = {}
        for which, gt in sets.items():
            start = time.perf_counter()
            with ablation_probe.intervention(net, name) as target:
                doc[name][which] = group_ap(detect(net, target, gt, categories), groups)
            aps = doc[name][which]
            print(
                f"#   {name:12s} {which:9s} AP50 "
                + " ".join(f"{g} {_num(aps[g])}" for g in GROUPS)
                + f" ({time.perf_counter() - start:.0f} s)",
                file=log,
                flush=True,
            )
    return doc


# -- the report -------------------------------------------------------------------------------
def _num(v: float | None) -> str:
    return "-" if v is None else f"{v:.1f}"


def _cost(doc: dict, group: str = "degraded", name: str = "as trained") -> float | None:
    aps = doc["passes"].get(name)
    if aps is None or aps["transient"][group] is None or aps["clean"][group] is None:
        return None
    return aps["transient"][group] - aps["clean"][group]


def _t1_effect(doc: dict, which: str, group: str = "degraded") -> float | None:
    """(as trained - no temporal) AP50 of ``group`` on set ``which``."""
    passes = doc["passes"]
    if "no temporal" not in passes or passes["as trained"][which][group] is None:
        return None
    return passes["as trained"][which][group] - passes["no temporal"][which][group]


def report(docs: list[dict], arms: list[str], baseline: str = ablation.BASELINE) -> str:
    if not docs:
        return "no measured runs yet"
    by_arm: dict[str, dict[int, dict]] = {}
    for d in docs:
        by_arm.setdefault(d["arm"], {})[d["seed"]] = d
    arms = [a for a in arms if a in by_arm]
    commits = sorted({d["commit"][:10] + ("+dirty" if d.get("dirty") else "") for d in docs})
    lines = [f"# code commit(s): {', '.join(commits)}"]
    rows = []
    for arm in arms:
        runs = list(by_arm[arm].values())
        cells = [arm, len(runs)]
        for group in GROUPS:
            for which in SETS:
                cells.append(
                    ablation.mean_sd([d["passes"]["as trained"][which][group] for d in runs])
                )
            cells.append(ablation.mean_sd([_cost(d, group) for d in runs]))
        rows.append(cells)
    headers = ["arm", "seeds"]
    for group in GROUPS:
        headers += [f"{group}: transient", f"{group}: twin", f"{group}: cost"]
    lines.append(
        table(
            headers,
            rows,
            "## AP50 by frame group, as trained: the transient set, its clean twin, and the "
            "cost (transient - twin), mean ± sd over seeds",
        )
    )
    if baseline in by_arm:
        base = by_arm[baseline]
        rows = []
        for arm in arms:
            if arm == baseline:
                continue
            runs = by_arm[arm]
            if not set(runs) & set(base):  # no seed of the baseline to pair with
                continue
            rows.append(
                [arm, len(set(runs) & set(base))]
                + [
                    ablation.paired(
                        {s: _cost(d, g) for s, d in base.items()},
                        {s: _cost(d, g) for s, d in runs.items()},
                    )
                    for g in GROUPS
                ]
            )
        if rows:
            lines.append(
                table(
                    ["arm", "seeds", *(f"Δcost {g}" for g in GROUPS)],
                    rows,
                    f"## The cost against {baseline}: paired difference (mean [95 % CI]; "
                    "positive: the arm loses less to the degradation)",
                )
            )
    rows = []
    for arm in arms:
        runs = by_arm[arm]
        if not any("no temporal" in d["passes"] for d in runs.values()):
            continue
        zero = {s: 0.0 for s in runs}
        cells = [arm, len(runs)]
        for group in GROUPS:
            on_t = {s: _t1_effect(d, "transient", group) for s, d in runs.items()}
            on_c = {s: _t1_effect(d, "clean", group) for s, d in runs.items()}
            cells.append(ablation.paired(zero, on_t))
            both = {
                s: None if on_t[s] is None or on_c[s] is None else on_t[s] - on_c[s] for s in runs
            }
            cells.append(ablation.paired(zero, both))
        rows.append(cells)
    if rows:
        headers = ["arm", "seeds"]
        for group in GROUPS:
            headers += [f"{group}: on transient", f"{group}: minus on twin"]
        lines.append(
            table(
                headers,
                rows,
                "## What frame t-1 buys: AP50 as trained minus no temporal (mean [95 % CI] over "
                "seeds), on the transient set and beyond what it buys on the twin's same frames",
            )
        )
    return "\n".join(lines)


def load_docs(folder: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted(folder.glob("*-seed*.json"))]


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog="Arms: " + ", ".join(ablation.ARMS) + ".",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--arms",
        type=ablation._names,
        default=list(ablation.ARMS),
        help="comma-separated, measured and reported (every arm of ablation.py)",
    )
    ablation.add_study_options(
        p,
        "results root: JSONs go to <results>/<schedule>/transient-gap/ "
        "(benchmarks/results/ablation)",
    )
    p.add_argument(
        "--baseline",
        choices=ablation.ARMS,
        default=ablation.BASELINE,
        help="the arm whose cost the others are paired with, seed for seed (fairmot)",
    )
    p.add_argument("--report", action="store_true", help="only print the tables of measured runs")
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    schedule = ablation.SCHEDULES[args.schedule]
    out_dir = args.results / args.schedule / "transient-gap"
    if not args.report:
        import torch

        import stcmot

        transient = next((t for t in schedule.tests if t.name == "transient"), None)
        if transient is None:
            print(
                f"transient_gap.py: schedule {args.schedule} has no transient set", file=sys.stderr
            )
            return 2
        runs = args.runs.resolve()
        base_cfg = stcmot.load_recipe(ablation.ARMS["stcmot"], list(schedule.overrides))
        paths = ablation._ensure_test_sets(
            runs / "testsets", (transient, clean_twin(transient)), ablation._synth_base(base_cfg)
        )
        sets = {"transient": paths["transient"], "clean": paths["transient-clean"]}
        code = ablation._code_commit()
        torch.set_grad_enabled(False)
        groups = frame_groups(sets["transient"])
        for arm, seed, out, ckpt in ablation_probe.trained_runs(args, runs, out_dir, "measured"):
            doc = measure_run(ckpt, sets)
            ablation.write_json(
                out,
                {
                    **ablation_probe.run_header(arm, seed, args.schedule, code),
                    "sets": {
                        "transient": transient.describe(),
                        "clean": clean_twin(transient).describe(),
                    },
                    "frames": {g: sum(len(v[g]) for v in groups.values()) for g in GROUPS},
                    "passes": doc,
                },
            )
            print(f"# {arm} seed {seed}: wrote {out}", file=sys.stderr, flush=True)
    print(conditions())
    docs = [d for d in load_docs(out_dir) if d["arm"] in args.arms]
    print(report(docs, args.arms, args.baseline))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
