"""Trackers on a trained network: one checkpoint's detections tracked by `bytetrack` (reid),
`ocsort` and `botsort`, scored side by side (docs/trackers.md, "On the network").

Usage (``PYTHONPATH=.`` from the repository root, so that this tree's ``stcmot`` is used)::

    python benchmarks/trackers_on_network.py --ckpt runs/fit/synthetic/checkpoints/last.ckpt \\
        --test-set data/synthetic/test --test-set data/synthetic/test8
    python benchmarks/trackers_on_network.py --ckpt C --test-set DIR --decode box_nms_iou=0.7

The network runs once per test set (`net.step` on every frame, the recipe's `model.decode`
with the `--decode` overrides); every tracker then tracks the same detections with the frames
(for camera motion), as `stcmot track --ckpt C --source DIR "tracker={...}"` would, and the
results are scored in memory as `stcmot eval --protocol visdrone --hota` scores the files
(`--out DIR` writes them too, `<DIR>/<set>/<tracker>/<seq>.txt`). The network does not see the
tracks, so sharing its detections changes nothing. `--cache DIR` keeps the detections on disk
(keyed by checkpoint, set and decode options) for a rerun.

Prints, per test set, one Markdown table: MOTA, IDF1, HOTA, IDSW, FP, FN and the duplicate
count "dup frames" (frames where two reported tracks overlap at IoU > --dup-iou; "dup pairs":
such track pairs summed over frames, in brackets those whose two tracks have two classes;
"dup ids": id pairs overlapping so in at least 5 frames), then the same count on the
detections themselves (score >= 0.4, the reid tracker's band), split into same-class and
cross-class pairs, by day and by night (the generator's synth.json).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import conditions, table  # noqa: E402

# (label, tracker section) -- per_class as the synthetic recipe's tracker; every other
# parameter at the tracker's default unless written. "recipe" is the checkpoint's own tracker
# section. The "0.4" rows put the score bands of OC-SORT (0.6) and BoT-SORT (0.6 / 0.7 for a
# new track) at the recipe's ByteTrack value (track_thresh 0.4, STCMOT's conf_thres): the
# official values were chosen for YOLOX scores on MOT17, and this detector scores lower.
BOT = {"name": "botsort", "per_class": True}
BOT_04 = {**BOT, "track_high_thresh": 0.4, "new_track_thresh": 0.4}
TRACKERS = [
    ("bytetrack", "recipe"),
    ("ocsort", {"name": "ocsort", "per_class": True}),
    ("ocsort byte", {"name": "ocsort", "per_class": True, "use_byte": True}),
    ("ocsort byte 0.4", {"name": "ocsort", "per_class": True, "use_byte": True, "det_thresh": 0.4}),
    ("botsort motion", {**BOT, "with_reid": False}),
    ("botsort reid cmc", {**BOT, "with_reid": True, "cmc": "sparse"}),
    ("botsort motion 0.4", {**BOT_04, "with_reid": False}),
    ("botsort reid 0.4", {**BOT_04, "with_reid": True}),
    ("botsort reid cmc 0.4", {**BOT_04, "with_reid": True, "cmc": "sparse"}),
]


class CachedNet:
    """A stand-in for the network in `stcmot.track.track_source`: gives back one sequence's
    detections, frame by frame, in order."""

    def __init__(self, frames: list) -> None:
        self.frames, self.f = frames, 0

    def reset(self) -> None:
        self.f = 0

    def step(self, image):
        self.f += 1
        return self.frames[self.f - 1]


def _save(path: Path, frames: list) -> None:
    n = np.array([len(d) for d in frames])
    np.savez(
        path,
        counts=n,
        boxes=np.concatenate([d.boxes for d in frames]),
        scores=np.concatenate([d.scores for d in frames]),
        classes=np.concatenate([d.classes for d in frames]),
        embeddings=np.concatenate([d.embeddings for d in frames]),
    )


def _load(path: Path) -> list:
    from stcmot.detections import Detections

    z = np.load(path)
    ends = np.cumsum(z["counts"])
    starts = ends - z["counts"]
    return [
        Detections(z["boxes"][a:b], z["scores"][a:b], z["classes"][a:b], z["embeddings"][a:b])
        for a, b in zip(starts, ends, strict=True)
    ]


def detect(net, sources, cache: Path | None, key: str) -> dict[str, list]:
    """Every frame's detections of every sequence, {name: [Detections per frame]}."""
    out = {}
    for src in sources:
        path = None if cache is None else cache / f"{key}-{src.name}.npz"
        if path is not None and path.is_file():
            out[src.name] = _load(path)
            continue
        net.reset()
        start = time.perf_counter()
        out[src.name] = [net.step(src.frames(f)) for f in range(1, src.num_frames + 1)]
        print(
            f"# {src.name}: {src.num_frames} frames detected in "
            f"{time.perf_counter() - start:.0f} s",
            file=sys.stderr,
            flush=True,
        )
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            _save(path, out[src.name])
    return out


def post_nms(d, iou: float):
    """One frame's detections through the decode's box NMS (:func:`suppress_overlaps`)."""
    import torch

    from stcmot.detections import Detections
    from stcmot.models.decode import suppress_overlaps

    if len(d) < 2:
        return d
    boxes, scores = torch.from_numpy(d.boxes)[None], torch.from_numpy(d.scores)[None]
    kept_scores, order = suppress_overlaps(boxes, scores, iou)
    o = order[0, kept_scores[0] > 0].numpy()  # the step drops score 0 (< score_threshold)
    emb = None if d.embeddings is None else d.embeddings[o]
    return Detections(d.boxes[o], d.scores[o], d.classes[o], emb)


def pairwise_iou(a: np.ndarray) -> np.ndarray:
    """(N, 4) x1, y1, x2, y2 -> (N, N) IoU (plain, no +1 pixel), diagonal 0."""
    lt = np.maximum(a[:, None, :2], a[None, :, :2])  # (N, N, 2)
    rb = np.minimum(a[:, None, 2:], a[None, :, 2:])
    inter = np.prod(np.clip(rb - lt, 0, None), axis=2)
    area = np.prod(a[:, 2:] - a[:, :2], axis=1)
    iou = inter / np.maximum(area[:, None] + area[None, :] - inter, 1e-9)
    np.fill_diagonal(iou, 0.0)
    return iou


def track_duplicates(res, thresh: float, long: int = 5) -> dict:
    """Reported tracks of one sequence whose boxes overlap at IoU > thresh in one frame:
    frames with such a pair, the pairs summed over frames, those of two classes, and the id
    pairs that overlap so in at least ``long`` frames."""
    frames = pairs = cross = 0
    per_ids: dict[tuple[int, int], int] = {}
    xyxy = np.column_stack([res.boxes_xywh[:, :2], res.boxes_xywh[:, :2] + res.boxes_xywh[:, 2:]])
    for f in np.unique(res.frames):
        rows = np.flatnonzero(res.frames == f)
        i, j = np.nonzero(np.triu(pairwise_iou(xyxy[rows]) > thresh))
        frames += len(i) > 0
        pairs += len(i)
        cross += int((res.classes[rows[i]] != res.classes[rows[j]]).sum())
        for a, b in zip(res.ids[rows[i]], res.ids[rows[j]], strict=True):
            key = (int(min(a, b)), int(max(a, b)))
            per_ids[key] = per_ids.get(key, 0) + 1
    return {
        "frames": int(frames),
        "pairs": int(pairs),
        "cross": cross,
        "long": sum(n >= long for n in per_ids.values()),
    }


def detection_duplicates(frames: list, thresh: float, min_score: float) -> dict:
    """Pairs of one frame's detections (score >= min_score) at IoU > thresh: same and
    cross class counts, and the centre distance of the pairs in output-map cells (stride 4)."""
    same = cross = dup_frames = 0
    dist = []
    for d in frames:
        keep = d.scores >= min_score
        b, c = d.boxes[keep].astype(np.float64), d.classes[keep]
        i, j = np.nonzero(np.triu(pairwise_iou(b) > thresh))
        dup_frames += len(i) > 0
        same += int((c[i] == c[j]).sum())
        cross += int((c[i] != c[j]).sum())
        ctr = (b[:, :2] + b[:, 2:]) / 2
        dist += list(np.abs(ctr[i] - ctr[j]).max(axis=1) / 4)
    dist = np.array(dist)
    return {
        "frames": dup_frames,
        "same": same,
        "cross": cross,
        "<=1 cell": int((dist <= 1.0).sum()),
        "<=2 cells": int((dist <= 2.0).sum()),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ckpt", required=True, type=Path, help="a trained checkpoint")
    parser.add_argument(
        "--test-set",
        action="append",
        required=True,
        type=Path,
        help="a data set folder with ground truth (VisDrone layout); repeatable",
    )
    parser.add_argument(
        "--decode",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a model.decode override, e.g. box_nms_iou=0.7 (repeatable)",
    )
    parser.add_argument(
        "--post-nms",
        type=float,
        metavar="IOU",
        help="apply the decode's class-agnostic box NMS (model.decode.box_nms_iou) to the "
        "detections after the step, e.g. to cached ones: the same as the decode option but for "
        "boxes the step clipped at the image border",
    )
    parser.add_argument(
        "--only", action="append", help="only the built-in rows with this label (repeatable)"
    )
    parser.add_argument(
        "--tracker",
        action="append",
        default=[],
        metavar="LABEL=SPEC",
        help="an extra row: a tracker section in YAML flow style, e.g. "
        "'vote={name: bytetrack, mode: reid, class_vote: true}' (repeatable)",
    )
    parser.add_argument("--dup-iou", type=float, default=0.7, help="duplicate IoU (default 0.7)")
    parser.add_argument("--out", type=Path, help="also write the result files under this folder")
    parser.add_argument("--cache", type=Path, help="keep the detections here for a rerun")
    parser.add_argument("--json", type=Path, help="write every number to this JSON file")
    args = parser.parse_args()

    from omegaconf import OmegaConf

    import stcmot
    from stcmot.data.sources import model_sources
    from stcmot.eval import evaluate
    from stcmot.eval.results import write_results
    from stcmot.track import categories_of, track_source, tracking_recipe
    from stcmot.trackers import TRACKERS as REGISTRY

    net = stcmot.load_model(args.ckpt).eval()
    overrides = [f"model.decode.{kv}" for kv in args.decode]
    cfg = OmegaConf.to_container(tracking_recipe(net, None, overrides), resolve=True)
    decode = cfg["model"].get("decode") or {}
    categories = categories_of(cfg)
    chosen = [(lab, spec) for lab, spec in TRACKERS if not args.only or lab in args.only]
    for text in args.tracker:
        label, _, spec = text.partition("=")
        chosen.append((label, OmegaConf.to_container(OmegaConf.create(spec), resolve=True)))
    print(conditions())
    print(f"# checkpoint {args.ckpt}; model.decode {decode}; --post-nms {args.post_nms}")
    report: dict = {"ckpt": str(args.ckpt), "decode": decode, "post_nms": args.post_nms}
    report["sets"] = {}
    stat = args.ckpt.stat()
    for test_set in args.test_set:
        options = {k: v for k, v in decode.items() if v is not None}  # null: off, as absent
        key = hashlib.sha1(
            json.dumps([str(args.ckpt.resolve()), stat.st_mtime, stat.st_size, options]).encode()
            + str(test_set.resolve()).encode()
        ).hexdigest()[:12]
        sources = model_sources(test_set)
        dets = detect(net, sources, args.cache, key)
        if args.post_nms is not None:
            dets = {k: [post_nms(d, args.post_nms) for d in v] for k, v in dets.items()}
        rows, numbers = [], {}
        for label, spec in chosen:
            spec = cfg["tracker"] if spec == "recipe" else spec
            tracker = REGISTRY.build(spec)
            results, dup = {}, {"frames": 0, "pairs": 0, "cross": 0, "long": 0}
            for src in sources:
                res = track_source(
                    src, tracker, CachedNet(dets[src.name]), categories=categories, progress=False
                )
                results[src.name] = res.as_results()
                for k, v in track_duplicates(res, args.dup_iou).items():
                    dup[k] += v
                if args.out is not None:
                    folder = args.out / test_set.name / label.replace(" ", "_")
                    folder.mkdir(parents=True, exist_ok=True)
                    write_results(
                        folder / f"{src.name}.txt",
                        res.frames,
                        res.ids,
                        res.boxes_xywh,
                        res.scores,
                        res.classes,
                    )
            m = evaluate(test_set, results, "visdrone", hota=True).overall.to_dict()
            numbers[label] = {
                "tracker": spec,
                **{k: m[k] for k in ("MOTA", "IDF1", "HOTA", "IDSW", "FP", "FN", "GT")},
                "duplicates": dup,
            }
            spec_text = ", ".join(f"{k}={v}" for k, v in spec.items() if k != "name")
            rows.append(
                [
                    f"`{spec['name']}` {spec_text}",
                    m["MOTA"],
                    m["IDF1"],
                    m["HOTA"],
                    m["IDSW"],
                    m["FP"],
                    m["FN"],
                    dup["frames"],
                    f"{dup['pairs']} ({dup['cross']})",
                    dup["long"],
                ]
            )
        frames = sum(len(v) for v in dets.values())
        gt = next(iter(numbers.values()))["GT"] if numbers else 0
        print(
            table(
                [
                    "tracker",
                    "MOTA %",
                    "IDF1 %",
                    "HOTA %",
                    "IDSW",
                    "FP",
                    "FN",
                    "dup frames",
                    "dup pairs (2 classes)",
                    "dup ids >= 5 frames",
                ],
                rows,
                title=f"## {test_set.name}: {len(sources)} sequences, {frames} frames, "
                f"{gt} GT boxes (VisDrone Task 4b; dup: IoU > {args.dup_iou})",
            )
        )
        dd = {
            night: detection_duplicates(
                [d for s in sources for d in dets[s.name] if _night(test_set, s.name) == night],
                args.dup_iou,
                0.4,
            )
            for night in (False, True)
        }
        print(
            table(
                ["scenes", "frames with a pair", "same class", "cross class", "<= 1 cell", "<= 2"],
                [
                    ["night" if n else "day", v["frames"], v["same"], v["cross"]]
                    + [v["<=1 cell"], v["<=2 cells"]]
                    for n, v in dd.items()
                ],
                title=f"## {test_set.name}: detection pairs at IoU > {args.dup_iou}, "
                "score >= 0.4 (centre distance in map cells)",
            )
        )
        report["sets"][str(test_set)] = {
            "trackers": numbers,
            "detections": {"night" if n else "day": v for n, v in dd.items()},
        }
    if args.json is not None:
        args.json.write_text(json.dumps(report, indent=1))
    return 0


def _night(test_set: Path, name: str) -> bool:
    """Whether the generator drew ``name`` as a night scene (synth.json; False without it)."""
    meta = test_set / "synth.json"
    if not meta.is_file():
        return False
    seqs = json.loads(meta.read_text()).get("sequences", [])
    return any(s.get("name") == name and s.get("night") for s in seqs)


if __name__ == "__main__":
    sys.exit(main())
