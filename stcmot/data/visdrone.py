"""VisDrone2019-MOT reader: ``sequences/<seq>/0000001.jpg`` plus ``annotations/<seq>.txt``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from stcmot.data.io import (
    PAST_IMAGES_HINT,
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
from stcmot.data.sequence import Sequence, to_annotations
from stcmot.errors import DataError

__all__ = ["COLUMNS", "CATEGORIES", "IGNORE_CATEGORIES", "read_visdrone", "looks_like_visdrone"]

# VisDrone2018-MOT-toolkit README, one line per box.
COLUMNS = (
    "frame",
    "id",
    "left",
    "top",
    "width",
    "height",
    "score",
    "category",
    "truncation",
    "occlusion",
)
CATEGORIES = {
    0: "ignored-region",
    1: "pedestrian",
    2: "people",
    3: "bicycle",
    4: "car",
    5: "van",
    6: "truck",
    7: "tricycle",
    8: "awning-tricycle",
    9: "bus",
    10: "motor",
    11: "others",
}
# Category 0 (ignored regions) and 11 (others) are neither objects to detect nor to track; the
# toolkit masks them (docs/evaluation.md). Their rows have id 0 and may repeat (frame, 0).
IGNORE_CATEGORIES = (0, 11)


def looks_like_visdrone(root: Path) -> bool:
    """A root with ``sequences/`` and ``annotations/``, or ``annotations/*.txt`` alone."""
    ann = root / "annotations"
    if not ann.is_dir():
        return False
    return (root / "sequences").is_dir() or any(ann.glob("*.txt"))


@DATASETS.register("visdrone")
def read_visdrone(
    root: str | Path,
    *,
    sequences: list[str] | None = None,
    require_images: bool = True,
    bad_frames: str = "error",
) -> list[Sequence]:
    """VisDrone2019-MOT (``VisDrone2019-MOT-train``, ``-val``, ``-test-dev``).

    Args:
        root: the split folder holding ``sequences/`` and ``annotations/``.
        sequences: names to load (all when None).
        require_images: when False, images are not looked at: ``frame_paths`` is empty,
            ``image_size`` None and ``num_frames`` the last annotated frame.
        bad_frames: ``skip``: a hole in the frame numbering, or annotations past the last
            image, is not an error: those frames get the paths their files would have, for
            :func:`stcmot.data.check.find_bad_frames` to find missing (``error``: refused).

    Returns:
        The sequences sorted by name; category 0 and 11 rows are in ``ignore``.

    Raises:
        DataError: missing folders or files, malformed annotation lines (file:line), missing
            frames.
    """
    root = Path(root)
    ann_dir, img_dir = root / "annotations", root / "sequences"
    if not ann_dir.is_dir():
        raise DataError("VisDrone root has no annotations/ folder", file=ann_dir)
    ann_names = {
        p.stem for p in ann_dir.glob("*.txt") if p.is_file() and not p.name.startswith(".")
    }
    img_names: set[str] = set()
    if require_images:
        if not img_dir.is_dir():
            raise DataError(
                "VisDrone root has no sequences/ folder (pass require_images=False to read "
                "annotations only)",
                file=img_dir,
            )
        img_names = {p.name for p in img_dir.iterdir() if p.is_dir()}
    names = select_sequences(ann_names | img_names, sequences, root=root)
    skip = check_policy(bad_frames)
    return [_read_one(root, name, ann_names, img_names, require_images, skip) for name in names]


def _read_one(
    root: Path,
    name: str,
    ann_names: set[str],
    img_names: set[str],
    require_images: bool,
    skip: bool,
) -> Sequence:
    ann_path = root / "annotations" / f"{name}.txt"
    frames: tuple[Path, ...] = ()
    size = None
    if require_images:
        if name not in img_names:
            raise DataError(
                f"sequence {name}: annotation file has no image folder",
                file=root / "sequences" / name,
            )
        if name not in ann_names:
            raise DataError(f"sequence {name}: images without annotation file", file=ann_path)
        frames = list_frames(root / "sequences" / name, sequence=name, holes=skip)
        size = first_frame_size(frames, lenient=skip)

    table = read_table(ann_path, COLUMNS)
    warn_if_empty(table, name)
    check_boxes(table)
    check_integer(table, ("truncation",), np.int8)  # stored as int8
    check_allowed(table, "category", CATEGORIES)
    cat = table.col("category")
    is_ignore = (cat == IGNORE_CATEGORIES[0]) | (cat == IGNORE_CATEGORIES[1])  # (N,)
    check_unique(table, ~is_ignore)
    if skip and require_images:  # annotated frames past the last image: missing frames
        frames = extend_frames(frames, max(len(frames), max_frame(table)))
    num_frames = len(frames) if require_images else max_frame(table)
    check_frame_range(table, num_frames, name, hint=PAST_IMAGES_HINT if frames else "")

    def build(t):
        return to_annotations(
            t, category="category", score="score", truncation="truncation", occlusion="occlusion"
        )

    return Sequence(
        name=name,
        format="visdrone",
        num_frames=num_frames,
        image_size=size,
        frame_paths=frames,
        annotations=build(table.take(~is_ignore)),
        ignore=build(table.take(is_ignore)),
    )
