"""Tracker update throughput and accuracy, ours against the peers, on one seeded detection stream.

Usage::

    python benchmarks/trackers.py                        # UAVDT M0101 M0702 M0704 M1006
    python benchmarks/trackers.py --sequences M0101 --runs 1 --scaling 10,100
    python benchmarks/trackers.py --only "bytetrack iou,trackers ByteTrack"
    python benchmarks/trackers.py --only "ocsort,trackers OC-SORT" --peer-python ../venv-peer/bin/python

The stream: noisy detections made from the real UAVDT ground truth (``--root``, default
``../shared/data/uavdt``) by ``tests/trackers/_noisy_dets.py`` (seeded: 10 % of the boxes
dropped, occlusion gaps, centre jitter, a quarter of the true boxes with a low score, about one
false positive per frame; docs/benchmarks.md section 4). Every tracker gets the
same frames; the input objects each one needs (numpy arrays, ``sv.Detections``, norfair
``Detection`` lists) are built before the clock starts, and only the update calls are timed:
one warm-up run, then ``--runs`` timed runs, the median shown. MOTA / IDF1 are scored by
``stcmot.eval.score_stream`` (the devkit CLEAR matcher at IoU 0.5 and the global identity
assignment, class-agnostic, no ignore regions) against the GT the stream was made from.

Peers run with their own defaults (what a user gets), except norfair, which needs a distance:
IoU with threshold 0.7 (IoU >= 0.3), ``initialization_delay`` 2, and reports the objects matched
in the current frame (the matched detection's box). Peers that are not installed are listed with
the command that installs them (``pip install trackers "supervision<0.31"`` and
``pip install --no-deps norfair``: supervision 0.31 dropped ``sv.ByteTrack``, and norfair's
pinned dependencies conflict with ours). ``--peer-python PYTHON`` runs the Roboflow peers that
are not importable here in that interpreter instead (an environment made with ``python -m venv
ENV && ENV/bin/pip install trackers "supervision<0.31"``, without stcmot or torch), through
``benchmarks/_peer.py``: the same streams, the same timing rule, scored here.

Then the scaling table: synthetic constant-velocity boxes at about 10, 100 and 1000 boxes per
frame (the canvas grows with the count, so that the density stays UAV-like), ms per update.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(REPO / "tests" / "trackers"))
sys.path.insert(0, str(HERE))

from _common import conditions, median, table, verdict  # noqa: E402
from _noisy_dets import _uavdt_gt, add_noise, uavdt_detections  # noqa: E402

# this file is called trackers.py: with its folder on the path, `import trackers` (Roboflow's
# package) would import it again instead
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != HERE]

from stcmot.eval import Metrics, Stream, score_stream  # noqa: E402
from stcmot.trackers import build  # noqa: E402

DEFAULT_SEQUENCES = "M0101,M0702,M0704,M1006"


@dataclass
class Entry:
    """One tracker configuration: how to build it, feed it and read what it reports."""

    label: str
    family: str  # "bytetrack", "sort", "ocsort", "botsort" or "other": a goal compares one family
    ours: bool
    version: str
    make: Callable[[], object]
    prepare: Callable[[list[np.ndarray]], list]  # per-frame inputs, built before timing
    step: Callable[[object, object], object]  # one update call, returns its raw output
    parse: Callable[[object], tuple[np.ndarray, np.ndarray]]  # raw output -> (ids, xyxy)
    # (streams, runs) -> (median seconds, outputs): a peer run in another interpreter
    remote: Callable[[list, int], tuple[float, list]] | None = None


def _ours(label: str, family: str, name: str, **params) -> Entry:
    from stcmot import __version__

    def parse(out):
        return out.ids, out.boxes

    return Entry(
        label,
        family,
        True,
        __version__,
        lambda: build(name, **params),
        lambda frames: frames,
        lambda t, d: t.update(d),
        parse,
    )


def _sv_detections(frames: list[np.ndarray]) -> list:
    import supervision as sv

    return [
        sv.Detections(
            xyxy=d[:, :4].astype(np.float32),
            confidence=d[:, 4].astype(np.float32),
            class_id=d[:, 5].astype(int),
        )
        for d in frames
    ]


def _sv_parse(out) -> tuple[np.ndarray, np.ndarray]:
    ids = np.asarray(out.tracker_id if out.tracker_id is not None else [], dtype=np.int64)
    keep = ids >= 0
    return ids[keep], np.asarray(out.xyxy, np.float64).reshape(-1, 4)[keep]


def _roboflow(label: str, family: str, cls: str) -> Entry:
    import trackers

    return Entry(
        label,
        family,
        False,
        f"trackers {importlib.metadata.version('trackers')}",
        lambda: getattr(trackers, cls)(),
        _sv_detections,
        lambda t, d: t.update(d),
        _sv_parse,
    )


def _remote_roboflow(label: str, family: str, cls: str, python: str) -> Entry:
    """A Roboflow ``trackers`` class run by ``python`` (benchmarks/_peer.py): its update
    calls timed there, its outputs scored here."""

    def remote(streams: list[list[np.ndarray]], runs: int) -> tuple[float, list]:
        with tempfile.TemporaryDirectory() as tmp:
            src, dst = Path(tmp) / "streams.npz", Path(tmp) / "out.npz"
            arrays = {}
            for i, frames in enumerate(streams):
                arrays[f"rows_{i}"] = np.concatenate([np.reshape(d, (-1, 6)) for d in frames])
                arrays[f"frame_{i}"] = np.repeat(np.arange(len(frames)), [len(d) for d in frames])
                arrays[f"n_frames_{i}"] = np.array(len(frames))
            np.savez(src, **arrays)
            cmd = [python, str(HERE / "_peer.py"), cls, str(src), str(dst), str(runs)]
            subprocess.run(cmd, check=True)
            out = np.load(dst)
            entry.version = f"trackers {out['version']}"
            outputs = []
            for i, frames in enumerate(streams):
                ids, boxes, frame = out[f"ids_{i}"], out[f"boxes_{i}"], out[f"frame_{i}"]
                outputs.append([(ids[frame == f], boxes[frame == f]) for f in range(len(frames))])
            return median(out["seconds"].tolist()), outputs

    entry = Entry(label, family, False, "trackers", None, None, None, lambda out: out, remote)
    return entry


def _supervision() -> Entry:
    import supervision as sv

    def make():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)  # deprecated in favour of trackers
            return sv.ByteTrack()

    return Entry(
        "sv.ByteTrack",
        "bytetrack",
        False,
        f"supervision {sv.__version__}",
        make,
        _sv_detections,
        lambda t, d: t.update_with_detections(d),
        _sv_parse,
    )


def _norfair() -> Entry:
    import norfair

    def prepare(frames):
        return [
            [
                norfair.Detection(points=row[:4].reshape(2, 2), scores=np.repeat(row[4], 2))
                for row in d.astype(np.float64)
            ]
            for d in frames
        ]

    def step(t, dets):
        objs = t.update(dets)
        current = {id(d) for d in dets}
        # the objects matched in this frame, with the box of the detection they matched
        return [(o.id, o.last_detection.points) for o in objs if id(o.last_detection) in current]

    def parse(out):
        if not out:
            return np.zeros(0, np.int64), np.zeros((0, 4))
        return (
            np.array([i for i, _ in out], np.int64),
            np.stack([p.reshape(4) for _, p in out]).astype(np.float64),
        )

    return Entry(
        "norfair (IoU)",
        "other",
        False,
        f"norfair {importlib.metadata.version('norfair')}",
        lambda: norfair.Tracker(
            distance_function="iou",
            distance_threshold=0.7,
            hit_counter_max=15,
            initialization_delay=2,
        ),
        prepare,
        step,
        parse,
    )


PEERS: dict[str, tuple[Callable[[], Entry], str]] = {
    "trackers ByteTrack": (
        lambda: _roboflow("trackers ByteTrack", "bytetrack", "ByteTrackTracker"),
        'pip install trackers "supervision<0.31"',
    ),
    "trackers SORT": (
        lambda: _roboflow("trackers SORT", "sort", "SORTTracker"),
        'pip install trackers "supervision<0.31"',
    ),
    "trackers OC-SORT": (
        lambda: _roboflow("trackers OC-SORT", "ocsort", "OCSORTTracker"),
        'pip install trackers "supervision<0.31"',
    ),
    "trackers BoT-SORT": (
        lambda: _roboflow("trackers BoT-SORT", "botsort", "BoTSORTTracker"),
        'pip install trackers "supervision<0.31"',
    ),
    "sv.ByteTrack": (_supervision, 'pip install "supervision<0.31"'),
    "norfair (IoU)": (_norfair, "pip install --no-deps norfair"),
}


ROBOFLOW = {  # the Roboflow peers: label -> (family, class in `trackers`)
    "trackers ByteTrack": ("bytetrack", "ByteTrackTracker"),
    "trackers SORT": ("sort", "SORTTracker"),
    "trackers OC-SORT": ("ocsort", "OCSORTTracker"),
    "trackers BoT-SORT": ("botsort", "BoTSORTTracker"),
}


def entries(only: set[str] | None, peer_python: str | None = None) -> tuple[list[Entry], list[str]]:
    """Our configurations and the importable peers (the Roboflow ones that are not importable
    run by ``peer_python`` when given); lines for the peers that are missing."""
    found = [
        _ours("bytetrack iou", "bytetrack", "bytetrack", mode="iou"),
        _ours("bytetrack iou per_class", "bytetrack", "bytetrack", mode="iou", per_class=True),
        _ours(
            "bytetrack iou low_match_lost",
            "bytetrack",
            "bytetrack",
            mode="iou",
            low_match_lost=True,
        ),
        _ours("sort", "sort", "sort"),
        _ours("ocsort", "ocsort", "ocsort"),  # official defaults (det_thresh 0.6)
        _ours("ocsort use_byte", "ocsort", "ocsort", use_byte=True),
        _ours("botsort", "botsort", "botsort"),
        # reports confirmed tracks only, as the peer BoT-SORT (minimum_consecutive_frames=2)
        _ours("botsort confirmed", "botsort", "botsort", output_unconfirmed=False),
    ]
    missing = []
    for label, (factory, install) in PEERS.items():
        if only and label not in only:
            continue
        try:
            found.append(factory())
        except ImportError as exc:
            if peer_python and label in ROBOFLOW:
                found.append(_remote_roboflow(label, *ROBOFLOW[label], peer_python))
                continue
            missing.append(f"{label}: not installed ({exc.name}); `{install}`")
        except AttributeError as exc:  # e.g. supervision >= 0.31 has no ByteTrack
            missing.append(f"{label}: not available ({exc}); `{install}`")
    if only:
        found = [e for e in found if e.label in only]
    return found, missing


# the goal lines: our configurations compared with the fastest peer of their family
GOALS = {
    "bytetrack": ("bytetrack iou", "bytetrack iou low_match_lost"),
    "ocsort": ("ocsort", "ocsort use_byte"),
    "botsort": ("botsort", "botsort confirmed"),
}


def run_once(entry: Entry, streams: list[list[np.ndarray]]) -> tuple[float, list[list]]:
    """Seconds inside the update calls over every sequence, and the raw outputs."""
    seconds, outputs = 0.0, []
    for frames in streams:
        tracker = entry.make()
        inputs = entry.prepare(frames)
        start = time.perf_counter()
        outs = [entry.step(tracker, x) for x in inputs]
        seconds += time.perf_counter() - start
        outputs.append(outs)
    return seconds, outputs


def measure(entry: Entry, streams, runs: int) -> tuple[float, list[list]]:
    if entry.remote is not None:
        return entry.remote(streams, runs)
    run_once(entry, streams[:1])  # warm-up: imports, lazy caches, branch predictors
    times, outputs = [], []
    for _ in range(runs):
        dt, outputs = run_once(entry, streams)
        times.append(dt)
    return median(times), outputs


def gt_stream(root: Path, seq: str):
    frames, ids, xyxy, _ = _uavdt_gt(str(root), seq)
    order = np.lexsort((ids, frames))
    box = xyxy[order].astype(np.float64)
    return frames[order], ids[order], np.concatenate([box[:, :2], box[:, 2:] - box[:, :2]], 1)


def score(entry: Entry, outputs: list, gts: list) -> Metrics:
    total = Metrics()
    for (gf, gi, gb), outs in zip(gts, outputs, strict=True):
        fr, hi, hb = [], [], []
        for f, out in enumerate(outs, start=1):
            ids, xyxy = entry.parse(out)
            xyxy = np.asarray(xyxy, np.float64).reshape(-1, 4)
            fr.append(np.full(len(ids), f, np.int64))
            hi.append(np.asarray(ids, np.int64))
            hb.append(np.concatenate([xyxy[:, :2], xyxy[:, 2:] - xyxy[:, :2]], 1))
        fr, hi, hb = np.concatenate(fr), np.concatenate(hi), np.concatenate(hb)
        order = np.lexsort((hi, fr))
        total = total + score_stream(
            Stream("seq", "all", gf, gi, gb, fr[order], hi[order], hb[order])
        )
    return total


def scaling_stream(n_boxes: int, n_frames: int, seed: int = 0) -> list[np.ndarray]:
    """About ``n_boxes`` per frame of constant-velocity boxes on a canvas that grows with n."""
    rng = np.random.default_rng(seed)
    side = 110.0 * np.sqrt(n_boxes)  # about 12 000 px^2 of canvas per box, as dense UAVDT frames
    xy = rng.uniform(0, side, (n_boxes, 2))
    v = rng.normal(0, 2, (n_boxes, 2))
    wh = rng.uniform(15, 50, (n_boxes, 2))
    t = np.arange(n_frames)[:, None, None]
    p = (xy + v * t) % side  # objects wrap around, so the count per frame stays n
    frames = np.repeat(np.arange(1, n_frames + 1), n_boxes)
    ids = np.tile(np.arange(n_boxes), n_frames)
    boxes = np.concatenate([p, p + wh], axis=2).reshape(-1, 4)
    classes = np.tile(np.arange(n_boxes) % 3, n_frames).astype(np.float64)
    return add_noise(frames, ids, boxes, classes, n_frames, seed, image_size=(side, side))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    default_root = REPO.parent / "shared" / "data" / "uavdt"
    parser.add_argument("--root", type=Path, default=default_root, help="folder holding GT/")
    parser.add_argument("--sequences", default=DEFAULT_SEQUENCES, help="comma-separated")
    parser.add_argument("--runs", type=int, default=3, help="timed runs (median shown)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the noise")
    parser.add_argument(
        "--scaling", default="10,100,1000", help="boxes per frame of the scaling table ('' skips)"
    )
    parser.add_argument("--scaling-frames", type=int, default=100)
    parser.add_argument("--only", default="", help="comma-separated labels to run")
    parser.add_argument(
        "--peer-python",
        default=None,
        help="interpreter that runs the Roboflow peers not importable here",
    )
    args = parser.parse_args(argv)
    only = {s.strip() for s in args.only.split(",") if s.strip()} or None

    todo, missing = entries(only, args.peer_python)
    print(conditions())
    for line in missing:
        print(f"# {line}")

    if not (args.root / "GT").is_dir():
        print(f"UAVDT ground truth not found at {args.root} (no GT/ folder): no stream table.")
    else:
        seqs = [s.strip() for s in args.sequences.split(",") if s.strip()]
        streams = [
            uavdt_detections(args.root, s, int(_uavdt_gt(str(args.root), s)[0].max()), args.seed)
            for s in seqs
        ]
        gts = [gt_stream(args.root, s) for s in seqs]
        n_frames = sum(len(s) for s in streams)
        n_boxes = sum(len(d) for s in streams for d in s)
        rows, results = [], {}
        for e in todo:
            seconds, outputs = measure(e, streams, args.runs)
            m = score(e, outputs, gts)
            results[e.label] = (e, seconds, m)
        fastest = min(s for e, s, _ in results.values())
        for e, s, m in results.values():
            rows.append(
                [
                    e.label,
                    e.version,
                    round(n_frames / s),
                    round(n_boxes / s),
                    round(s / fastest, 2),
                    m.mota,
                    m.idf1,
                    m.idsw,
                    m.fp,
                    m.fn,
                ]
            )
        print(
            table(
                [
                    "tracker",
                    "version",
                    "frames/s",
                    "boxes/s",
                    "x time of fastest",
                    "MOTA",
                    "IDF1",
                    "IDs",
                    "FP",
                    "FN",
                ],
                rows,
                f"## Update throughput and accuracy: UAVDT {' '.join(seqs)} ({n_frames} frames, "
                f"{n_boxes} boxes, {n_boxes / n_frames:.1f}/frame; seed {args.seed}; "
                f"median of {args.runs} run(s))",
            )
        )
        for family, labels in GOALS.items():
            peers = [r for r in results.values() if r[0].family == family and not r[0].ours]
            for label in labels:
                ours = results.get(label)
                if ours is None:
                    continue
                if not peers:
                    print(
                        f"\ngoal: no peer {family} installed, nothing to compare (see the # lines)"
                    )
                    break
                best = min(peers, key=lambda r: r[1])
                speed = best[1] / ours[1]
                accurate = ours[2].mota >= best[2].mota and ours[2].idf1 >= best[2].idf1
                print(
                    f"\ngoal: {label} >= 3x the update throughput of the fastest peer {family} "
                    f"({best[0].label}) with MOTA and IDF1 at least equal: {speed:.2f}x, MOTA "
                    f"{ours[2].mota:.1f} vs {best[2].mota:.1f}, IDF1 {ours[2].idf1:.1f} vs "
                    f"{best[2].idf1:.1f}: {verdict(speed >= 3 and accurate)}"
                )

    sizes = [int(s) for s in args.scaling.split(",") if s.strip()]
    if sizes:
        streams = {n: scaling_stream(n, args.scaling_frames, args.seed) for n in sizes}
        rows = []
        for e in todo:
            row = [e.label]
            for n in sizes:
                seconds, _ = measure(e, [streams[n]], args.runs)
                row.append(1000 * seconds / args.scaling_frames)
            rows.append(row)
        print(
            table(
                ["tracker", *[f"{n} boxes: ms/frame" for n in sizes]],
                rows,
                f"## Scaling: ms per update against boxes per frame ({args.scaling_frames} "
                f"synthetic frames each, median of {args.runs} run(s))",
            )
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
