"""UAVDT (UAV-benchmark-MOTD v1.0) reader: ``UAV-benchmark-M/<seq>/img000001.jpg`` plus ``GT/``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from stcmot.data.io import (
    PAST_IMAGES_HINT,
    Table,
    check_allowed,
    check_boxes,
    check_frame_range,
    check_integer,
    check_policy,
    check_unique,
    extend_frames,
    first_frame_size,
    list_frames,
    max_frame,
    read_table,
    select_sequences,
    warn_if_empty,
)
from stcmot.data.registries import DATASETS
from stcmot.data.sequence import Annotations, Sequence, to_annotations
from stcmot.errors import DataError

__all__ = [
    "GT_COLUMNS",
    "WHOLE_COLUMNS",
    "IGNORE_COLUMNS",
    "CATEGORIES",
    "read_uavdt",
    "looks_like_uavdt",
]

# Toolkit README (docs/evaluation.md). ``_gt.txt`` is the MOT ground truth; in the real files
# score and in_view are always 1 and occlusion always -1.
GT_COLUMNS = ("frame", "id", "left", "top", "width", "height", "score", "in_view", "occlusion")
# ``_gt_whole.txt``, the DET ground truth: a superset of ``_gt.txt`` with the category.
WHOLE_COLUMNS = (
    "frame",
    "id",
    "left",
    "top",
    "width",
    "height",
    "out_of_view",
    "occlusion",
    "category",
)
# ``_gt_ignore.txt``: per-frame ignored regions ``frame,id,x,y,w,h,1,-1,-1``.
IGNORE_COLUMNS = ("frame", "id", "left", "top", "width", "height", "score", "unused_8", "unused_9")
CATEGORIES = {1: "car", 2: "truck", 3: "bus"}
IGNORE_CATEGORY = 0  # the category given to ``_gt_ignore.txt`` rows, which have none

_IMAGES = "UAV-benchmark-M"
_GT = "GT"
_FRAME_PREFIX = "img"  # img000001.jpg


def looks_like_uavdt(root: Path) -> bool:
    """A root with ``GT/<seq>_gt.txt`` files or a ``UAV-benchmark-M/`` folder."""
    return (root / _IMAGES).is_dir() or any((root / _GT).glob("*_gt.txt"))


@DATASETS.register("uavdt")
def read_uavdt(
    root: str | Path,
    *,
    sequences: list[str] | None = None,
    require_images: bool = True,
    whole: bool = True,
    bad_frames: str = "error",
) -> list[Sequence]:
    """UAVDT MOT sequences (``M0101`` ... ``M1401``).

    ``GT/<seq>_gt.txt`` gives the boxes. The category (1 car, 2 truck, 3 bus), out-of-view
    (stored as ``truncation``) and occlusion come from ``GT/<seq>_gt_whole.txt``, joined on
    (frame, id), when that file exists; otherwise every box is category 1 and the ``_gt.txt``
    columns are used. Rows of ``GT/<seq>_gt_ignore.txt`` (optional) go to ``ignore`` with
    category 0.

    Args:
        root: the folder holding ``GT/`` and ``UAV-benchmark-M/``.
        sequences: names to load (all when None).
        require_images: when False, images are not looked at: ``frame_paths`` is empty,
            ``image_size`` None and ``num_frames`` the last frame in the annotation files.
        whole: False does not read ``_gt_whole.txt`` (every box category 1, no occlusion):
            the UAVDT evaluation needs only ``_gt.txt`` and ``_gt_ignore.txt``, and the
            DET file is the largest of the three.
        bad_frames: ``skip``: holes in the frame numbering and annotations past the last
            image are missing frames, not errors (see :func:`stcmot.data.read_visdrone`).

    Returns:
        The sequences sorted by name.

    Raises:
        DataError: missing folders or files, malformed lines (file:line), missing frames.
    """
    root = Path(root)
    gt_dir, img_dir = root / _GT, root / _IMAGES
    if not gt_dir.is_dir():
        raise DataError("UAVDT root has no GT/ folder", file=gt_dir)
    gt_names = {
        p.name[: -len("_gt.txt")]
        for p in gt_dir.glob("*_gt.txt")
        if p.is_file() and not p.name.startswith(".")  # macOS ._ files, dot-files
    }
    img_names: set[str] = set()
    if require_images:
        if not img_dir.is_dir():
            raise DataError(
                f"UAVDT root has no {_IMAGES}/ folder (pass require_images=False to read "
                "annotations only)",
                file=img_dir,
            )
        img_names = {p.name for p in img_dir.iterdir() if p.is_dir()}
    names = select_sequences(gt_names | img_names, sequences, root=root)
    skip = check_policy(bad_frames)
    return [
        _read_one(root, name, gt_names, img_names, require_images, whole, skip) for name in names
    ]


def _read_one(
    root: Path,
    name: str,
    gt_names: set[str],
    img_names: set[str],
    require_images: bool,
    read_whole: bool,
    skip: bool = False,
) -> Sequence:
    gt_path = root / _GT / f"{name}_gt.txt"
    frames: tuple[Path, ...] = ()
    size = None
    if require_images:
        if name not in img_names:
            raise DataError(
                f"sequence {name}: annotation file has no image folder", file=root / _IMAGES / name
            )
        if name not in gt_names:
            raise DataError(f"sequence {name}: images without annotation file", file=gt_path)
        frames = list_frames(root / _IMAGES / name, sequence=name, prefix=_FRAME_PREFIX, holes=skip)
        size = first_frame_size(frames, lenient=skip)

    gt = read_table(gt_path, GT_COLUMNS, min_columns=6)
    warn_if_empty(gt, name)
    check_boxes(gt)
    check_unique(gt)
    if gt.has("in_view"):
        check_integer(gt, ("in_view",), np.int8)  # stored as the int8 truncation

    whole = None
    whole_path = gt_path.with_name(f"{name}_gt_whole.txt")
    if read_whole and whole_path.is_file():
        whole = read_table(whole_path, WHOLE_COLUMNS)
        check_boxes(whole)
        check_allowed(whole, "category", CATEGORIES)
        check_integer(whole, ("out_of_view",), np.int8)
        check_unique(whole)

    ignore = None
    ignore_path = gt_path.with_name(f"{name}_gt_ignore.txt")
    if ignore_path.is_file():
        ignore = read_table(ignore_path, IGNORE_COLUMNS, min_columns=6)
        check_boxes(ignore)  # ids are track-like and unique per frame, but not checked

    if skip and require_images:  # annotated frames past the last image: missing frames
        frames = extend_frames(frames, max(len(frames), max_frame(gt, whole, ignore)))
    num_frames = len(frames) if require_images else max_frame(gt, whole, ignore)
    for t in (gt, whole, ignore):
        if t is not None:
            check_frame_range(t, num_frames, name, hint=PAST_IMAGES_HINT if frames else "")

    n = len(gt)
    category = np.ones(n, np.int64)
    truncation = gt.col("in_view") if gt.has("in_view") else None
    occlusion = gt.col("occlusion") if gt.has("occlusion") else None
    if whole is not None and len(whole) and n:
        hit, row = _join(gt, whole)  # (N,) bool, (N,) int
        category[hit] = whole.col("category")[row[hit]]
        truncation = _fill(truncation, n, hit, whole.col("out_of_view")[row[hit]], -1)
        occlusion = _fill(occlusion, n, hit, whole.col("occlusion")[row[hit]], -1)
    score = gt.col("score") if gt.has("score") else None
    annotations = to_annotations(
        gt, category=category, score=score, truncation=truncation, occlusion=occlusion
    )
    ignore_ann = Annotations.empty()
    if ignore is not None:
        ignore_ann = to_annotations(
            ignore, category=IGNORE_CATEGORY, score="score" if ignore.has("score") else None
        )
    return Sequence(
        name=name,
        format="uavdt",
        num_frames=num_frames,
        image_size=size,
        frame_paths=frames,
        annotations=annotations,
        ignore=ignore_ann,
    )


def _join(left: Table, right: Table) -> tuple[np.ndarray, np.ndarray]:
    """For each row of ``left``, whether ``right`` has its (frame, id) and at which row."""
    # (frame, id) as one int64 key from the ranks of the values: no overflow for any ids
    n = len(left)
    frames = np.concatenate([left.col("frame"), right.col("frame")])  # (N + M,)
    ids = np.concatenate([left.col("id"), right.col("id")])
    _, frame = np.unique(frames, return_inverse=True)
    uniq_ids, track = np.unique(ids, return_inverse=True)
    key = frame.astype(np.int64) * len(uniq_ids) + track  # (N + M,), unique per (frame, id)
    lkey, rkey = key[:n], key[n:]
    order = np.argsort(rkey, kind="stable")
    sorted_keys = rkey[order]
    pos = np.searchsorted(sorted_keys, lkey).clip(0, len(sorted_keys) - 1)
    hit = sorted_keys[pos] == lkey
    return hit, order[pos]


def _fill(
    base: np.ndarray | None, n: int, hit: np.ndarray, values: np.ndarray, default: float
) -> np.ndarray:
    out = np.full(n, default, np.float64) if base is None else base.astype(np.float64, copy=True)
    out[hit] = values
    return out
