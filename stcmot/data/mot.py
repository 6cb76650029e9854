"""MOTChallenge reader: ``<seq>/img1/000001.jpg``, ``gt/gt.txt``, ``det/det.txt``, ``seqinfo.ini``."""

from __future__ import annotations

import configparser
import dataclasses
from pathlib import Path

import numpy as np

from stcmot.data.io import (
    IMAGE_SUFFIXES,
    PAST_IMAGES_HINT,
    Table,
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

__all__ = [
    "GT_COLUMNS",
    "MOT15_COLUMNS",
    "DET_COLUMNS",
    "SeqInfo",
    "read_seqinfo",
    "read_mot",
    "looks_like_mot",
]

# MOT16/17/20 ``gt/gt.txt`` (TrackEval docs/MOTChallenge-format.txt; docs/evaluation.md).
GT_COLUMNS = ("frame", "id", "left", "top", "width", "height", "flag", "class", "visibility")
# MOT15 ``gt/gt.txt`` and results: a confidence then world coordinates (-1 in 2D), no class.
MOT15_COLUMNS = ("frame", "id", "left", "top", "width", "height", "conf", "x", "y", "z")
# ``det/det.txt``: ``frame,-1,x,y,w,h,score`` then optional world coordinates.
DET_COLUMNS = ("frame", "id", "left", "top", "width", "height", "score", "x", "y", "z")


@dataclasses.dataclass(frozen=True)
class SeqInfo:
    """The ``[Sequence]`` section of ``seqinfo.ini``; None where a key is absent."""

    name: str | None = None
    im_dir: str = "img1"
    frame_rate: float | None = None
    seq_length: int | None = None
    im_width: int | None = None
    im_height: int | None = None
    im_ext: str | None = None


def read_seqinfo(path: str | Path) -> SeqInfo:
    """Parse ``seqinfo.ini`` (keys case-insensitive).

    Raises:
        DataError: no ``[Sequence]`` section, or a number that is not a positive number.
    """
    path = Path(path)
    parser = configparser.ConfigParser(interpolation=None)
    try:
        parser.read_string(path.read_text(encoding="utf-8-sig"), source=str(path))
    except (OSError, configparser.Error) as exc:
        raise DataError(f"cannot parse seqinfo.ini: {exc}", file=path) from exc
    if not parser.has_section("Sequence"):
        raise DataError("seqinfo.ini has no [Sequence] section", file=path)
    sec = parser["Sequence"]

    def number(key: str, kind):
        raw = sec.get(key.lower())
        if raw is None or not raw.strip():
            return None
        try:
            value = kind(raw.strip())
        except ValueError:
            raise DataError(f"not a number: {raw.strip()!r}", file=path, field=key) from None
        if not value > 0:
            raise DataError(f"must be > 0, got {raw.strip()}", file=path, field=key)
        return value

    ext = sec.get("imext")
    ext = None if ext is None or not ext.strip() else ext.strip()
    if ext is not None and not ext.startswith("."):
        ext = "." + ext
    return SeqInfo(
        name=sec.get("name"),
        im_dir=(sec.get("imdir") or "img1").strip(),
        frame_rate=number("frameRate", float),
        seq_length=number("seqLength", int),
        im_width=number("imWidth", int),
        im_height=number("imHeight", int),
        im_ext=ext,
    )


def _is_sequence(folder: Path) -> bool:
    return (
        (folder / "gt" / "gt.txt").is_file()
        or (folder / "seqinfo.ini").is_file()
        or (folder / "img1").is_dir()
        or (folder / "det" / "det.txt").is_file()
    )


def looks_like_mot(root: Path) -> bool:
    """A root with sequence folders holding ``gt/gt.txt``, ``seqinfo.ini`` or ``img1/``."""
    return any(
        p.is_dir()
        and (
            (p / "gt" / "gt.txt").is_file()
            or (p / "seqinfo.ini").is_file()
            or (p / "img1").is_dir()
        )
        for p in root.iterdir()
    )


@DATASETS.register("mot")
def read_mot(
    root: str | Path,
    *,
    sequences: list[str] | None = None,
    require_images: bool = True,
    bad_frames: str = "error",
) -> list[Sequence]:
    """MOTChallenge-style sequences (MOT15/16/17/20 and data sets converted to that layout).

    Every sequence needs ``gt/gt.txt``. MOT16+ files (6 to 9 columns
    ``frame,id,x,y,w,h,flag,class,visibility``) map flag to ``score``, class to ``category``
    (-1 or absent: 1) and visibility to ``occlusion``. Files with 10 or more columns are
    MOT15 style ``frame,id,x,y,w,h,conf,x,y,z``: conf goes to ``score``, category is 1. Rows
    with flag 0 stay in ``annotations``. ``det/det.txt``, when present, gives ``detections``
    and ``seqinfo.ini`` the length, image size, frame rate, image folder and extension.

    Args:
        root: the split folder holding one folder per sequence (``MOT17/train``).
        sequences: names to load (all when None).
        require_images: when False, images are not looked at: ``frame_paths`` is empty,
            ``image_size`` comes from ``seqinfo.ini`` (else None) and ``num_frames`` from
            ``seqLength`` (else the last annotated frame).
        bad_frames: ``skip``: holes in the frame numbering, and frames up to ``seqLength`` or
            the last annotated frame past the last image, are missing frames, not errors (see
            :func:`stcmot.data.read_visdrone`).

    Returns:
        The sequences sorted by name.

    Raises:
        DataError: missing files, malformed lines (file:line), missing frames, a
            ``seqinfo.ini`` that disagrees with the images.
    """
    root = Path(root)
    if not root.is_dir():
        raise DataError("MOTChallenge root is not a folder", file=root)
    names = [p.name for p in root.iterdir() if p.is_dir() and _is_sequence(p)]
    if not names:
        raise DataError(
            "no MOTChallenge sequences (folders with gt/gt.txt, seqinfo.ini or img1/)", file=root
        )
    names = select_sequences(names, sequences, root=root)
    skip = check_policy(bad_frames)
    return [_read_one(root / name, require_images, skip) for name in names]


def _read_one(folder: Path, require_images: bool, skip: bool = False) -> Sequence:
    name = folder.name
    info = read_seqinfo(folder / "seqinfo.ini") if (folder / "seqinfo.ini").is_file() else SeqInfo()
    gt_path = folder / "gt" / "gt.txt"
    img_dir = folder / info.im_dir
    frames: tuple[Path, ...] = ()
    size = (info.im_width, info.im_height) if info.im_width and info.im_height else None
    if require_images:
        if not img_dir.is_dir():
            raise DataError(f"sequence {name}: annotation file has no image folder", file=img_dir)
        if not gt_path.is_file():
            raise DataError(f"sequence {name}: images without annotation file", file=gt_path)
        exts = (info.im_ext,) if info.im_ext else IMAGE_SUFFIXES
        frames = list_frames(img_dir, sequence=name, suffixes=exts, holes=skip)
        if skip and info.seq_length is not None and info.seq_length > len(frames):
            frames = extend_frames(frames, info.seq_length)  # the last frames are missing
        if info.seq_length is not None and info.seq_length != len(frames):
            raise DataError(
                f"sequence {name}: seqLength is {info.seq_length} but {img_dir} has "
                f"{len(frames)} frames",
                file=folder / "seqinfo.ini",
                field="seqLength",
            )
        image_size = first_frame_size(frames, lenient=skip)
        if image_size is not None and size is not None and size != image_size:
            raise DataError(
                f"sequence {name}: imWidth x imHeight is {size[0]}x{size[1]} but "
                f"{frames[0].name} is {image_size[0]}x{image_size[1]}",
                file=folder / "seqinfo.ini",
                field="imWidth",
            )
        size = image_size or size
    elif not gt_path.is_file():
        raise DataError(f"sequence {name}: no annotation file", file=gt_path)

    gt = read_table(gt_path, GT_COLUMNS, min_columns=6)
    warn_if_empty(gt, name)
    if gt.num_columns >= len(MOT15_COLUMNS):
        gt = dataclasses.replace(gt, columns=MOT15_COLUMNS + gt.columns[len(MOT15_COLUMNS) :])
    check_boxes(gt)
    check_unique(gt)

    det = None
    det_path = folder / "det" / "det.txt"
    if det_path.is_file():
        det = read_table(det_path, DET_COLUMNS, min_columns=6)
        check_boxes(det)  # ids are -1: no uniqueness check

    if skip and require_images:  # annotated frames past the last image: missing frames
        frames = extend_frames(frames, max(len(frames), max_frame(gt, det)))
    if require_images:
        num_frames = len(frames)
    elif info.seq_length is not None:
        num_frames = info.seq_length
    else:
        num_frames = max_frame(gt, det)
    for t in (gt, det):
        if t is not None:
            check_frame_range(t, num_frames, name, hint=PAST_IMAGES_HINT if frames else "")

    return Sequence(
        name=name,
        format="mot",
        num_frames=num_frames,
        image_size=size,
        frame_paths=frames,
        annotations=_gt_annotations(gt),
        detections=None
        if det is None
        else to_annotations(det, score="score" if det.has("score") else None),
        frame_rate=info.frame_rate,
    )


def _gt_annotations(gt: Table):
    if gt.has("conf"):  # MOT15 style
        return to_annotations(gt, score="conf")
    category = None
    if gt.has("class"):
        check_integer(gt, ("class",), np.int16)  # the category is stored as int16
        category = gt.col("class").copy()
        category[category == -1] = 1  # -1: no class given
    return to_annotations(
        gt,
        category=1 if category is None else category,
        score="flag" if gt.has("flag") else None,
        occlusion="visibility" if gt.has("visibility") else None,
    )
