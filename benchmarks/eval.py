"""Evaluation throughput: ``stcmot eval`` against TrackEval on UAVDT-size results.

Usage::

    python benchmarks/eval.py                       # 20 real UAVDT sequences, 344,712 GT boxes
    python benchmarks/eval.py --sequences M0207,M0301 --repeats 1    # a tiny run
    python benchmarks/eval.py --gt path/to/uavdt    # the folder holding GT/

Data: the real UAVDT ground truth (``$STCMOT_UAVDT_ROOT``, default ../shared/data/uavdt; the
script says so and exits 0 when it is absent). The default 20 training sequences hold 344,712
GT boxes, the size of the UAVDT test set (20 sequences, about 340k boxes). Results are the GT
perturbed with a seeded random generator: dropped boxes and dropped track segments, jittered
boxes, identity swaps and fragmentations, and false-positive tracks. Result boxes strictly
inside an ignore region are removed beforehand, so that the UAVDT protocol's only
preprocessing step (which TrackEval does not have) changes nothing and all three runs score the
same boxes.

Timed, end to end from the text files (GT and results read, matched, counted), one process:

- ``stcmot.eval.evaluate(gt, results, "uavdt")`` (what ``stcmot eval --protocol uavdt`` runs);
- ``stcmot.eval.evaluate(mot_gt, results, "mot")`` on the same data written in MOTChallenge
  layout;
- TrackEval's ``Evaluator`` with ``MotChallenge2DBox`` on that MOTChallenge layout, metrics
  CLEAR and Identity, one process (``USE_PARALLEL=False``), no output files.

Counts are compared where the semantics agree (docs/evaluation.md): TP, FN, FP, MT, PT, ML,
IDTP, IDFP, IDFN must be equal; IDSW and Frag may differ (TrackEval counts a switch across a GT
gap, S1, and does not break a track on frames where the tracker has no box at all).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import shutil
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import conditions, median, table, verdict  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
GOAL = 5.0  # stcmot at least 5x faster than TrackEval
# 20 of the 30 training sequences, 344,712 GT boxes: the 21 largest less the largest (M0702)
DEFAULT_SEQUENCES = (
    "M0603 M0704 M1201 M1304 M1102 M1006 M1306 M0703 M0604 M0901 "
    "M1003 M0605 M1002 M1005 M1305 M0401 M0402 M1202 M0210 M0201"
)
# (stcmot Metrics field, TrackEval key, must be equal)
COUNTS = (
    ("tp", "CLR_TP", True),
    ("fn", "CLR_FN", True),
    ("fp", "CLR_FP", True),
    ("mt", "MT", True),
    ("pt", "PT", True),
    ("ml", "ML", True),
    ("idtp", "IDTP", True),
    ("idfp", "IDFP", True),
    ("idfn", "IDFN", True),
    ("idsw", "IDSW", False),
    ("fm", "Frag", False),
)


# -- perturbed results -----------------------------------------------------------------------
def perturb(a, ignore, rng: np.random.Generator):
    """Tracker-like results from the GT of one sequence: (frame, id, xywh boxes) arrays."""
    f = a.frame.astype(np.int64)
    i = a.track_id.astype(np.int64)
    b = a.boxes.astype(np.float64).copy()
    ids = np.unique(i)
    # 1. missed segments: 15 % of the tracks lose 10 frames to 3/4 of their length in a row
    keep = np.ones(len(f), bool)
    for t in rng.choice(ids, max(1, len(ids) * 3 // 20), replace=False):
        rows = np.flatnonzero(i == t)
        start = f[rows[rng.integers(len(rows))]]
        span = rng.integers(10, max(11, 3 * len(rows) // 4))
        keep[rows[(f[rows] >= start) & (f[rows] < start + span)]] = False
    # 2. scattered misses: 8 % of the boxes
    keep &= rng.random(len(f)) >= 0.08
    f, i, b = f[keep], i[keep], b[keep]
    # 3. jitter: centre by N(0, 4 % of the size), size by N(0, 4 %)
    wh = b[:, 2:].copy()
    b[:, 2:] *= 1 + 0.04 * rng.standard_normal((len(b), 2))
    b[:, :2] += 0.04 * wh * rng.standard_normal((len(b), 2)) - (b[:, 2:] - wh) / 2
    b = np.round(b, 2)
    # 4. identity swaps: 5 % of the tracks trade ids with another track from a frame on
    for t in rng.choice(ids, max(1, len(ids) // 20), replace=False):
        other = rng.choice(ids)
        f0 = rng.choice(f[i == t]) if (i == t).any() else 0  # inside the track's life
        late = f >= f0
        a_rows, b_rows = late & (i == t), late & (i == other)
        i[a_rows], i[b_rows] = other, t  # a permutation per frame: ids stay unique
    # 5. fragmentation: 5 % of the tracks get a new id from a frame on
    for n, t in enumerate(rng.choice(ids, max(1, len(ids) // 20), replace=False)):
        f0 = rng.choice(f[i == t]) if (i == t).any() else 0
        i[(i == t) & (f >= f0)] = 10_000_000 + n
    # 6. false-positive tracks of 5 to 30 frames, about 3 % of the boxes
    n_fp = max(1, int(0.03 * len(f)) // 15)
    fp_f, fp_i, fp_b = [], [], []
    last = int(a.frame.max())
    for n in range(n_fp):
        length = int(rng.integers(5, 31))
        start = int(rng.integers(1, max(2, last - length)))
        frames = np.arange(start, min(last, start + length - 1) + 1)
        xy = rng.uniform([0, 0], [980, 510]) + np.cumsum(rng.normal(0, 1.5, (len(frames), 2)), 0)
        size = rng.uniform([15, 12], [60, 45])
        fp_f.append(frames)
        fp_i.append(np.full(len(frames), 20_000_000 + n))
        fp_b.append(np.column_stack([xy, np.broadcast_to(size, (len(frames), 2))]))
    f = np.concatenate([f, *fp_f])
    i = np.concatenate([i, *fp_i])
    b = np.concatenate([b, *fp_b])
    b[:, 2:] = np.maximum(b[:, 2:], 1.0)
    # 7. drop what the UAVDT protocol would drop: boxes strictly inside an ignore region
    from stcmot.eval.protocols import uavdt_ignore_keep

    keep = uavdt_ignore_keep(f, b, ignore.frame, ignore.boxes)
    order = np.lexsort((i[keep], f[keep]))
    return f[keep][order], i[keep][order], b[keep][order]


def write_data(seqs, work: Path, seed: int) -> tuple[Path, Path, int]:
    """Results (``<seq>.txt``, MOT format) and a MOTChallenge-layout copy of the GT."""
    from stcmot.eval import write_results

    results = work / "results"
    mot_gt = work / "mot" / "gt" / "UAVDT-train"
    n_pred = 0
    for k, s in enumerate(seqs):
        f, i, b = perturb(s.annotations, s.ignore, np.random.default_rng([seed, k]))
        n_pred += len(f)
        write_results(results / f"{s.name}.txt", f, i, b, format="mot")
        a = s.annotations
        folder = mot_gt / s.name
        (folder / "gt").mkdir(parents=True)
        rows = np.column_stack(
            [a.frame, a.track_id, a.boxes, np.ones((len(a.frame), 3))]
        )  # frame, id, x, y, w, h, flag 1, class 1 (pedestrian), visibility 1
        np.savetxt(folder / "gt" / "gt.txt", rows, fmt="%d,%d,%g,%g,%g,%g,%d,%d,%d")
        length = int(a.frame.max())
        (folder / "seqinfo.ini").write_text(
            f"[Sequence]\nname={s.name}\nimDir=img1\nframeRate=30\nseqLength={length}\n"
            "imWidth=1024\nimHeight=540\nimExt=.jpg\n"
        )
    return results, mot_gt, n_pred


# -- the evaluators --------------------------------------------------------------------------
def run_stcmot(gt: Path, results: Path, protocol: str, names: list[str]):
    from stcmot.eval import evaluate

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return evaluate(gt, results, protocol, sequences=names)


def run_trackeval(work: Path, results: Path, names: list[str], lengths: dict[str, int]):
    """TrackEval end to end on the MOTChallenge layout; returns the combined result dict."""
    with contextlib.redirect_stdout(io.StringIO()):
        import trackeval

    trackers = work / "mot" / "trackers" / "UAVDT-train" / "stcmot-bench" / "data"
    if not trackers.exists():
        trackers.mkdir(parents=True)
        for name in names:
            shutil.copy(results / f"{name}.txt", trackers / f"{name}.txt")
    eval_config = trackeval.Evaluator.get_default_eval_config()
    eval_config.update(
        USE_PARALLEL=False,
        PRINT_RESULTS=False,
        PRINT_CONFIG=False,
        TIME_PROGRESS=False,
        OUTPUT_SUMMARY=False,
        OUTPUT_EMPTY_CLASSES=False,
        OUTPUT_DETAILED=False,
        PLOT_CURVES=False,
        DISPLAY_LESS_PROGRESS=True,
    )
    dataset_config = trackeval.datasets.MotChallenge2DBox.get_default_dataset_config()
    dataset_config.update(
        GT_FOLDER=str(work / "mot" / "gt"),
        TRACKERS_FOLDER=str(work / "mot" / "trackers"),
        BENCHMARK="UAVDT",
        SPLIT_TO_EVAL="train",
        SEQ_INFO=dict(lengths),
        PRINT_CONFIG=False,
    )
    metrics_config = {"METRICS": ["CLEAR", "Identity"], "THRESHOLD": 0.5, "PRINT_CONFIG": False}
    with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        evaluator = trackeval.Evaluator(eval_config)
        datasets = [trackeval.datasets.MotChallenge2DBox(dataset_config)]
        metrics = [
            trackeval.metrics.CLEAR(metrics_config),
            trackeval.metrics.Identity(metrics_config),
        ]
        res, _ = evaluator.evaluate(datasets, metrics)
    out = res["MotChallenge2DBox"]["stcmot-bench"]
    flat = {}
    for seq, by_class in out.items():
        d = {}
        for family in ("CLEAR", "Identity"):
            d.update(by_class["pedestrian"][family])
        flat[seq] = d
    return flat


def profile_stcmot(gt: Path, results: Path, names: list[str]) -> dict[str, float]:
    """Seconds of each stage of ``evaluate(gt, results, "uavdt")``, by its public pieces."""
    from stcmot.data import load_sequences
    from stcmot.eval import read_results
    from stcmot.eval.clear import clear_mot, matching_pairs
    from stcmot.eval.identity import identity
    from stcmot.eval.protocols import uavdt_streams

    out = dict.fromkeys(
        ["read GT", "read results", "preprocess", "pairs + IoU", "CLEAR loop", "identity"], 0.0
    )
    t = time.perf_counter()
    seqs = load_sequences(gt, "uavdt", sequences=names, require_images=False)
    out["read GT"] = time.perf_counter() - t
    for seq in seqs:
        t = time.perf_counter()
        res = read_results(results / f"{seq.name}.txt", "mot")
        t = _lap(out, "read results", t)
        (st,) = uavdt_streams(seq, res, warn=lambda _: None)
        t = _lap(out, "preprocess", t)
        pairs = matching_pairs(st.gt_frame, st.gt_box, st.hyp_frame, st.hyp_box)
        t = _lap(out, "pairs + IoU", t)
        clear_mot(
            st.gt_frame, st.gt_id, st.gt_box, st.hyp_frame, st.hyp_id, st.hyp_box, pairs=pairs
        )
        t = _lap(out, "CLEAR loop", t)
        identity(
            st.gt_frame,
            st.gt_id,
            st.gt_box,
            *st.identity_hypotheses(),
            num_pred=st.num_pred,
            pairs=pairs,
        )
        _lap(out, "identity", t)
    return out


def _lap(out: dict, key: str, start: float) -> float:
    now = time.perf_counter()
    out[key] += now - start
    return now


def profile_trackeval(work: Path, results: Path, names, lengths) -> dict[str, float]:
    """Cumulative seconds of TrackEval's stages under cProfile (which inflates Python code)."""
    import cProfile
    import pstats

    prof = cProfile.Profile()
    prof.enable()
    run_trackeval(work, results, names, lengths)
    prof.disable()
    stats = pstats.Stats(prof).stats
    wanted = {
        "read files (_load_raw_file)": ("mot_challenge_2d_box.py", "_load_raw_file"),
        "IoU (_calculate_similarities)": ("mot_challenge_2d_box.py", "_calculate_similarities"),
        "preprocess (get_preprocessed_seq_data)": (
            "mot_challenge_2d_box.py",
            "get_preprocessed_seq_data",
        ),
        "CLEAR.eval_sequence": ("clear.py", "eval_sequence"),
        "Identity.eval_sequence": ("identity.py", "eval_sequence"),
    }
    out = {"total (profiled)": 0.0}
    for (file, _, func), (_, _, _, cum, _) in stats.items():
        if func == "evaluate" and file.endswith("eval.py") and "trackeval" in file:
            out["total (profiled)"] = max(out["total (profiled)"], cum)
        for label, (f, fn) in wanted.items():
            if file.endswith(f) and func == fn and "trackeval" in file:
                out[label] = out.get(label, 0.0) + cum
    return out


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    default_root = os.environ.get("STCMOT_UAVDT_ROOT", str(REPO.parent / "shared/data/uavdt"))
    p.add_argument("--gt", type=Path, default=Path(default_root), help="folder holding GT/")
    p.add_argument(
        "--sequences", default=",".join(DEFAULT_SEQUENCES.split()), help="comma-separated names"
    )
    p.add_argument("--repeats", type=int, default=2, help="timed runs of each evaluator (2)")
    p.add_argument("--seed", type=int, default=0, help="seed of the perturbations (0)")
    p.add_argument("--no-trackeval", action="store_true", help="time stcmot only")
    p.add_argument("--profile", action="store_true", help="time the stages of both evaluators")
    args = p.parse_args(argv)

    if not (args.gt / "GT").is_dir():
        print(
            f"UAVDT ground truth not found at {args.gt} (no GT/ folder): nothing to benchmark. "
            "Point --gt or $STCMOT_UAVDT_ROOT at the folder holding GT/."
        )
        return
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            import trackeval  # noqa: F401
    except ImportError:
        if not args.no_trackeval:
            print("TrackEval is not installed (pip install 'stcmot[eval]'); timing stcmot only.")
            args.no_trackeval = True

    from stcmot.data import load_sequences

    names = [n for n in args.sequences.split(",") if n]
    seqs = load_sequences(args.gt, "uavdt", sequences=names, require_images=False)
    n_gt = sum(len(s.annotations) for s in seqs)
    print(conditions("cpu"))
    work = Path(tempfile.mkdtemp(prefix="stcmot-bench-eval-"))
    try:
        results, mot_gt, n_pred = write_data(seqs, work, args.seed)
        lengths = {s.name: int(s.annotations.frame.max()) for s in seqs}
        print(
            f"# {len(seqs)} UAVDT sequences, {n_gt} GT boxes, {n_pred} result boxes "
            f"(seed {args.seed}), {args.repeats} timed run(s) each, the median shown"
        )
        runs = {
            "stcmot evaluate, uavdt protocol": lambda: run_stcmot(args.gt, results, "uavdt", names),
            "stcmot evaluate, mot protocol": lambda: run_stcmot(mot_gt, results, "mot", names),
        }
        if not args.no_trackeval:
            runs["TrackEval 1.3 (CLEAR + Identity)"] = lambda: run_trackeval(
                work, results, names, lengths
            )
        seconds = {k: [] for k in runs}
        out = {}
        warm = names[:1]  # first-call imports (scipy, TrackEval's modules) outside the timing
        run_stcmot(args.gt, results, "uavdt", warm)
        run_stcmot(mot_gt, results, "mot", warm)
        for _ in range(args.repeats):  # interleaved: noise hits every evaluator alike
            for k, fn in runs.items():
                start = time.perf_counter()
                out[k] = fn()
                seconds[k].append(time.perf_counter() - start)
        te_key = "TrackEval 1.3 (CLEAR + Identity)"
        te = median(seconds[te_key]) if te_key in seconds else None
        rows = []
        for k, v in seconds.items():
            s = median(v)
            rows.append([k, s, n_gt / s / 1000, None if te is None else te / s])
        print(
            table(
                ["evaluator", "seconds", "k GT boxes/s", "x faster than TrackEval"],
                rows,
                "## End to end from the text files (read, preprocess, match, count)",
            )
        )
        if te is not None:
            ours = median(seconds["stcmot evaluate, uavdt protocol"])
            print(
                f"\nGoal (stcmot eval >= {GOAL:.0f}x faster than TrackEval): "
                f"{te / ours:.1f}x: {verdict(te / ours >= GOAL)}"
            )
            compare_counts(out, te_key)
        if args.profile:
            stages = profile_stcmot(args.gt, results, names)
            total = sum(stages.values())
            rows = [[k, v, 100 * v / total] for k, v in stages.items()]
            print(table(["stcmot stage", "seconds", "%"], rows, "## Profile: stcmot (uavdt)"))
            if not args.no_trackeval:
                te_stages = profile_trackeval(work, results, names, lengths)
                total = te_stages["total (profiled)"] or 1.0
                rows = [[k, v, 100 * v / total] for k, v in te_stages.items()]
                print(table(["TrackEval stage", "seconds", "%"], rows, "## Profile: TrackEval"))
    finally:
        shutil.rmtree(work, ignore_errors=True)


def compare_counts(out: dict, te_key: str) -> None:
    uavdt = out["stcmot evaluate, uavdt protocol"]
    mot = out["stcmot evaluate, mot protocol"]
    te = out[te_key]
    combined = te["COMBINED_SEQ"]
    rows, all_equal = [], True
    for field, key, must in COUNTS:
        a, b, c = getattr(uavdt.overall, field), getattr(mot.overall, field), int(combined[key])
        same = a == b == c
        if must:
            all_equal &= same
        note = "equal" if same else ("DIFFERENT" if must else "differs (S1 / Frag semantics)")
        rows.append([f"{field.upper()} / {key}", a, b, c, note])
    per_seq = [
        name
        for name, m in uavdt.per_sequence.items()
        if any(getattr(m, f) != int(te[name][k]) for f, k, _ in COUNTS)
    ]
    print(
        table(
            ["count (stcmot / TrackEval)", "stcmot uavdt", "stcmot mot", "TrackEval", ""],
            rows,
            "## Counts, all sequences",
        )
    )
    print(
        f"\nCounts where the semantics agree (TP FN FP MT PT ML IDTP IDFP IDFN): "
        f"{'identical' if all_equal else 'NOT identical'}; sequences with any difference "
        f"(IDSW / Frag included): {len(per_seq)} of {len(uavdt.per_sequence)}"
        + (f" ({', '.join(per_seq)})" if per_seq else "")
    )


if __name__ == "__main__":
    main()
