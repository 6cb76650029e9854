"""Data pipeline throughput: frame pairs per second of one worker, decode + augmentation + targets.

Usage::

    python benchmarks/data.py                            # synthetic VisDrone-size JPEGs
    python benchmarks/data.py --frame-sizes 1344x756,1920x1080,2000x1500 --items 48
    python benchmarks/data.py --data path/to/VisDrone2019-MOT-train --items 64
    python benchmarks/data.py --workers 2                # also a DataLoader with 2 workers

The data set is the library's own ``FramePairDataset`` built from a recipe as
``PairDataModule`` builds it (``visdrone`` by
default: 608x1088 input, the official augmentation, the ``adjacent`` sampler) over a VisDrone-
layout split: one written by ``stcmot synth`` at each ``--frame-sizes`` (WxH, JPEG quality 90,
VisDrone-like files of about 0.3 to 0.5 MB per 1920x1080 frame), or ``--data``.

"One worker" is one process on one core: OpenCV and torch are limited to one thread (a
DataLoader worker gets one torch thread, but OpenCV would otherwise start its own pool).

Tables:

- pairs/s of ``dataset[i]`` end to end, training (augmentation) and validation (letterbox only),
  and the split over its stages (decode, augmentation, targets, tensor layout), each stage
  timed on the same items;
- the same with frames decoded at a reduced size (``stcmot.data.io.read_image(path,
  reduce=r)``, libjpeg's DCT scaling) wherever that loses no detail: ``r`` is the largest of
  1, 2, 4, 8 that divides the frame size and keeps every original pixel at most one decoded
  pixel wide after the letterbox and the pair's drawn zoom (``decode_reduction``). The random
  draw comes first so that ``r`` can follow the drawn zoom; the targets are checked to be
  identical to the full-size decode. ``FramePairDataset`` does the same in training
  (``data.reduced_decode``, on by default).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import conditions, fmt_size, median, parse_size, table, verdict  # noqa: E402

GOAL = 20.0  # pairs/s of one worker at 608x1088


def parse_frame_sizes(text: str) -> list[tuple[int, int]]:
    """``"1920x1080,2000x1500"`` (WxH, as ``stcmot synth --size``) -> [(1920, 1080), ...]."""
    out = []
    for part in text.split(","):
        w, h = parse_size(part)  # parse_size reads AxB; here A is the width
        out.append((w, h))
    return out


# -- data ------------------------------------------------------------------------------------
def synth_split(root: Path, size: tuple[int, int], frames: int, seed: int) -> Path:
    from stcmot.synth import SynthConfig, synthesize

    out = root / f"synth_{size[0]}x{size[1]}"
    if not out.exists():
        synthesize(
            out,
            SynthConfig(
                sequences=1, frames=frames, size=size, seed=seed, difficulty=0.5, density=0.4
            ),
        )
    return out


def build_dataset(
    recipe: str, root: Path, input_size, train: bool, overrides=(), reduced_decode=False
):
    """``FramePairDataset`` of a split, built as ``PairDataModule`` builds it from the recipe
    (without importing Lightning); ``reduced_decode`` as ``data.reduced_decode``, counting the
    reduction of every frame it reads in ``ds.factors``."""
    from omegaconf import OmegaConf

    from stcmot.config import load_recipe
    from stcmot.data import SAMPLERS, load_sequences
    from stcmot.data.labels import ClassMap, label_sequences
    from stcmot.data.pairs import FramePairDataset, augment_config

    class Counting(FramePairDataset):
        factors: dict[int, int]

        def _reduction(self, ls, params) -> int:
            r = super()._reduction(ls, params)
            self.factors[r] = self.factors.get(r, 0) + 1
            return r

    h, w = input_size
    cfg = load_recipe(recipe, [f"data.input_size=[{h},{w}]", *overrides], check_trainer=False)
    data = OmegaConf.to_container(cfg.data, resolve=True)
    class_map = ClassMap.from_recipe(data["classes"], data["untrained"])
    seqs = load_sequences(root, data.get("format"), require_images=True)
    labelled, _ = label_sequences(seqs, class_map, drop_occlusion=data.get("drop_occlusion"))
    ds = Counting(
        labelled,
        num_classes=class_map.num_classes,
        input_size=(h, w),
        sampler=SAMPLERS.build(data["sampler"] if train else data["val_sampler"]),
        augment=augment_config(data["augment"], train=train),
        max_objects=data["max_objects"],
        seed=int(cfg.seed),
        reduced_decode=reduced_decode,
    )
    ds.factors = {}
    return ds


# -- stages ----------------------------------------------------------------------------------
class Stages:
    """``FramePairDataset.__getitem__`` split into its stages, same calls, same random stream."""

    def __init__(self, ds) -> None:
        self.ds = ds
        self.seconds = {"decode": 0.0, "augment": 0.0, "targets": 0.0, "tensors": 0.0}

    def _tick(self, name: str, start: float) -> float:
        now = time.perf_counter()
        self.seconds[name] += now - start
        return now

    def item(self, i: int) -> dict:
        from stcmot.data.pairs import _frame_dict
        from stcmot.data.transforms import augment_frame, sample_pair_params

        ds = self.ds
        t0 = time.perf_counter()
        rng = ds._rng(i)
        s, p, t = ds.pair_frames(i, rng)
        ls = ds.sequences[s]
        cfg = ds.augment
        first, second = sample_pair_params(cfg, ds.input_size, rng)
        r_t, r_p = ds._reduction(ls, second), ds._reduction(ls, first)
        img_t = ls.sequence.read_frame(t, reduce=r_t)  # what FramePairDataset reads
        img_p = img_t if p == t and r_p == r_t else ls.sequence.read_frame(p, reduce=r_p)
        t0 = self._tick("decode", t0)
        frames = []
        for f, image, params, r in ((p, img_p, first, r_p), (t, img_t, second, r_t)):
            boxes, cls, ids = ls.frame_objects(f)
            frames.append(
                (
                    augment_frame(
                        image, boxes / r, ls.frame_ignore(f) / r, ds.input_size, params, cfg
                    ),
                    cls,
                    ids,
                )
            )
        t0 = self._tick("augment", t0)
        (fp, cp, ip), (ft, ct, it) = frames
        tp, tt = ds._targets(fp, cp, ip), ds._targets(ft, ct, it)
        t0 = self._tick("targets", t0)
        out = {"prev": _frame_dict(fp, tp), "cur": _frame_dict(ft, tt)}
        self._tick("tensors", t0)
        return out


def same_targets(a: dict, b: dict) -> bool:
    import torch

    for frame in ("prev", "cur"):
        for k, v in a[frame].items():
            if k == "image":
                continue
            if not torch.allclose(v.float(), b[frame][k].float(), atol=1e-4):
                return False
    return True


def image_difference(a: dict, b: dict) -> float:
    """Mean absolute difference of the two items' images, in 0..255 grey levels."""
    return float(
        sum((a[f]["image"] - b[f]["image"]).abs().mean() for f in ("prev", "cur")) / 2 * 255
    )


# -- timing ----------------------------------------------------------------------------------
def rate(fn, items, repeats: int) -> tuple[float, list[float]]:
    """Median pairs/s of ``fn(i)`` over ``items``, and the per-repeat seconds per pair."""
    per_pair = []
    for _ in range(repeats):
        start = time.perf_counter()
        for i in items:
            fn(i)
        per_pair.append((time.perf_counter() - start) / len(items))
    return 1.0 / median(per_pair), per_pair


def _worker_init(_: int) -> None:
    import cv2

    cv2.setNumThreads(1)  # one core per worker, as in the single-process rows


def loader_rate(ds, workers: int, items: int, batch: int) -> float:
    """Pairs/s through a ``DataLoader`` with ``workers`` processes, after its first batch."""
    from torch.utils.data import DataLoader, Subset

    subset = Subset(ds, [i % len(ds) for i in range(items)])
    loader = DataLoader(subset, batch_size=batch, num_workers=workers, worker_init_fn=_worker_init)
    it = iter(loader)
    next(it)  # workers started, first batch made
    start = time.perf_counter()
    n = 0
    for b in it:
        n += b["cur"]["image"].shape[0]
    return n / (time.perf_counter() - start)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", type=Path, default=None, help="a VisDrone-layout split to read")
    p.add_argument(
        "--frame-sizes",
        type=parse_frame_sizes,
        default=parse_frame_sizes("1920x1080,2000x1500"),
        help="WxH of the synthetic frames (1920x1080,2000x1500)",
    )
    p.add_argument("--frames", type=int, default=8, help="synthetic frames per size (8)")
    p.add_argument("--input-size", type=parse_size, default=(608, 1088), help="HxW (608x1088)")
    p.add_argument("--recipe", default="visdrone", help="recipe of the data pipeline (visdrone)")
    p.add_argument("--items", type=int, default=12, help="pairs per timed pass (12)")
    p.add_argument("--repeats", type=int, default=3, help="timed passes (3)")
    p.add_argument("--workers", type=int, default=0, help="also time a DataLoader (0: skip)")
    p.add_argument("--keep", type=Path, default=None, help="write the synthetic data here")
    args = p.parse_args(argv)

    import cv2
    import torch

    from stcmot.data.targets import TooManyObjectsWarning

    warnings.simplefilter("ignore", TooManyObjectsWarning)  # crowded frames: expected, not news
    cv2.setNumThreads(1)
    torch.set_num_threads(1)
    print(conditions("cpu", 1))
    print(f"# cv2 {cv2.__version__}, one thread; recipe {args.recipe}, input {args.input_size}")

    tmp = None
    if args.data is not None:
        splits = [(args.data.name, args.data)]
    else:
        root = args.keep or Path(tmp := tempfile.mkdtemp(prefix="stcmot-bench-data-"))
        splits = [
            (f"synth {w}x{h}", synth_split(root, (w, h), args.frames, seed=i))
            for i, (w, h) in enumerate(args.frame_sizes)
        ]

    rows, stage_rows, reduced_rows, goal_lines = [], [], [], []
    for label, split in splits:
        for train in (True, False):
            ds = build_dataset(args.recipe, split, args.input_size, train)
            items = [i % len(ds) for i in range(args.items)]
            from stcmot.data.io import read_image_size

            w0, h0 = read_image_size(ds.sequences[0].sequence.frame_path(1))
            kind = "train" if train else "val"
            ds[items[0]]  # warm-up (imports, first allocations)
            stages = Stages(ds)
            reduced = build_dataset(
                args.recipe, split, args.input_size, train, reduced_decode=True
            )  # the library's reduced decode (data.reduced_decode), counting its factors
            reduced[items[0]]
            reduced.factors.clear()
            # interleave the three ways, repeat after repeat, so that noise hits them alike
            base_s, stage_s, red_s = [], [], []
            for _ in range(args.repeats):
                base_s += rate(ds.__getitem__, items, 1)[1]
                stage_s += rate(stages.item, items, 1)[1]
                red_s += rate(reduced.__getitem__, items, 1)[1]
            base = 1 / median(base_s)
            red = 1 / median(red_s)
            rows.append([label, f"{w0}x{h0}", kind, base, 1000 / base])
            n = args.repeats * len(items)
            total = sum(stages.seconds.values())
            stage_rows.append(
                [label, kind]
                + [
                    1000 * stages.seconds[k] / n
                    for k in ("decode", "augment", "targets", "tensors")
                ]
                + [1000 * total / n]
            )
            # identical targets with the reduced decode?
            ok, diffs = True, []
            for i in items[: min(6, len(items))]:
                a, b = ds[i], reduced[i]  # item i: the same draws in both
                ok &= same_targets(a, b)
                diffs.append(image_difference(a, b))
            diff = median(diffs)
            used = ", ".join(f"1/{r}: {c}" for r, c in sorted(reduced.factors.items()))
            reduced_rows.append(
                [label, kind, base, red, red / base, used, "yes" if ok else "NO", diff]
            )
            if train and tuple(args.input_size) == (608, 1088):
                goal_lines.append(
                    f"- {label} train: {base:.1f} pairs/s per worker (goal >= {GOAL:.0f}): "
                    f"{verdict(base >= GOAL)}; with the reduced decode {red:.1f}: "
                    f"{verdict(red >= GOAL)}"
                )
            if args.workers and train:
                lr = loader_rate(ds, args.workers, max(args.items, 4 * args.workers * 2), 2)
                rows.append(
                    [label, f"{w0}x{h0}", f"train, DataLoader x{args.workers}", lr, 1000 / lr]
                )

    size = fmt_size(args.input_size)
    print(
        table(
            ["data", "frame WxH", "split", "pairs/s", "ms/pair"],
            rows,
            f"## FramePairDataset[i] at {size}, one worker (median of {args.repeats} passes)",
        )
    )
    print(
        table(
            ["data", "split", "decode ms", "augment ms", "targets ms", "tensors ms", "sum ms"],
            stage_rows,
            "## Stages per pair (mean over the same items)",
        )
    )
    print(
        table(
            [
                "data",
                "split",
                "pairs/s full decode",
                "pairs/s reduced",
                "speed-up",
                "frames decoded at",
                "targets identical",
                "image mean abs diff",
            ],
            reduced_rows,
            "## Reduced-size decode where lossless (read_image(path, reduce=r))",
        )
    )
    if goal_lines:
        print("\nGoal (one worker >= 20 pairs/s at 608x1088, training):")
        print("\n".join(goal_lines))
    if tmp is not None:
        import shutil

        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    main()
