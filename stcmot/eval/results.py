"""Tracker result files ``<seq>.txt``: reading them with file:line errors, writing them atomically.

Two formats, one row per box (docs/evaluation.md):

* ``visdrone``: ``frame,id,x,y,w,h,score,category,-1,-1``; the category is required (the
  VisDrone protocol splits by it).
* ``mot``: ``frame,id,x,y,w,h,score,-1,-1,-1`` (MOTChallenge); at least the first six columns.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stcmot._io import atomic_write
from stcmot.data.io import read_table
from stcmot.errors import DataError, StcmotError

__all__ = [
    "FORMATS",
    "Results",
    "as_written",
    "read_results",
    "write_results",
    "check_no_duplicates",
]

FORMATS = ("visdrone", "mot")
_COLUMNS = {
    "visdrone": ("frame", "id", "left", "top", "width", "height", "score", "category"),
    "mot": ("frame", "id", "left", "top", "width", "height", "score", "x", "y", "z"),
}
_MIN_COLUMNS = {"visdrone": 8, "mot": 6}
VISDRONE_CATEGORIES = range(0, 12)  # 0 ignored region ... 11 others


@dataclass(frozen=True)
class Results:
    """The boxes of one result file, in file order.

    Attributes:
        frame: (N,) int64, 1-based frame numbers.
        track_id: (N,) int64 track identities (any integers).
        boxes: (N, 4) float64 ``left, top, width, height`` in image pixels.
        score: (N,) float64 confidence (1 where the file has none); no protocol uses it.
        category: (N,) int64 VisDrone category, -1 where the format has none.
        lines: (N,) int64 1-based line of each row in ``path`` (0 for rows not from a file).
        path: the file read, or None.
    """

    frame: np.ndarray
    track_id: np.ndarray
    boxes: np.ndarray
    score: np.ndarray
    category: np.ndarray
    lines: np.ndarray
    path: Path | None = None

    def __len__(self) -> int:
        return int(self.frame.shape[0])

    @classmethod
    def empty(cls, path: Path | None = None) -> Results:
        return cls.from_arrays(np.zeros(0), np.zeros(0), np.zeros((0, 4)), path=path)

    @classmethod
    def from_arrays(
        cls, frame, track_id, boxes, score=None, category=None, lines=None, path=None
    ) -> Results:
        """Build from array-likes (cast to the documented dtypes, file order kept)."""
        n = len(frame)
        return cls(
            frame=np.asarray(frame, np.int64).reshape(n),
            track_id=np.asarray(track_id, np.int64).reshape(n),
            boxes=np.asarray(boxes, np.float64).reshape(n, 4),
            score=np.ones(n) if score is None else np.asarray(score, np.float64).reshape(n),
            category=np.full(n, -1, np.int64)
            if category is None
            else np.asarray(category, np.int64).reshape(n),
            lines=np.zeros(n, np.int64) if lines is None else np.asarray(lines, np.int64),
            path=None if path is None else Path(path),
        )

    def take(self, index) -> Results:
        """Rows selected by a boolean mask or an index array (a new object)."""
        return Results(
            self.frame[index],
            self.track_id[index],
            self.boxes[index],
            self.score[index],
            self.category[index],
            self.lines[index],
            self.path,
        )

    def where(self, row: int) -> str:
        """``file:line`` of a row, for messages."""
        if self.path is None:
            return f"row {row + 1}"
        return f"{self.path}:{int(self.lines[row])}"


def _warn(message: str) -> None:
    warnings.warn(message, UserWarning, stacklevel=3)


def read_results(
    path: str | os.PathLike,
    format: str = "visdrone",
    *,
    on_warning: Callable[[str], None] | None = None,
) -> Results:
    """Read one result file.

    Accepted as in the annotation readers: blanks after commas (STCMOT writes ``, 4,-1, -1``),
    CRLF line ends, trailing commas, blank lines, whitespace-separated files. An empty file is
    zero boxes. Rows whose frame is not a whole number >= 1 are dropped with a warning (the
    official toolkits drop them silently; docs/evaluation.md).

    Args:
        path: the ``<seq>.txt`` file.
        format: ``visdrone`` (category in column 8 required, 0..11) or ``mot`` (6+ columns).
        on_warning: called with each warning text; default :func:`warnings.warn`.

    Returns:
        The rows in file order.

    Raises:
        DataError: unreadable file, too few columns, a non-numeric, NaN or infinite value, a
            non-integral id or category, a frame or id beyond int64, a negative width or
            height, an unknown VisDrone category; with ``file:line: column:``.
    """
    if format not in FORMATS:
        raise StcmotError(f"unknown result format {format!r} (expected {', '.join(FORMATS)})")
    warn = on_warning or _warn
    path = Path(path)
    if not path.is_file():
        raise DataError("result file not found", file=path)
    table = read_table(path, _COLUMNS[format], min_columns=_MIN_COLUMNS[format])
    if len(table) == 0:
        return Results.empty(path)
    v = table.values  # (N, C) float64
    used = v[:, : _MIN_COLUMNS[format] + (1 if format == "mot" and v.shape[1] > 6 else 0)]
    finite = np.isfinite(used)
    if not finite.all():
        i, j = (int(x) for x in np.argwhere(~finite)[0])
        raise table.error(i, table.columns[j], f"not a finite number: {v[i, j]!r}")
    ids = table.col("id")
    bad = np.flatnonzero(ids != np.round(ids))
    if len(bad):
        raise table.error(int(bad[0]), "id", f"track id is not an integer: {ids[bad[0]]!r}")
    # both are stored as int64 (a frame < 1 is dropped below)
    for name, big in (("frame", table.col("frame") >= 2.0**63), ("id", np.abs(ids) >= 2.0**63)):
        if big.any():
            i = int(np.flatnonzero(big)[0])
            raise table.error(i, name, f"number too large: {table.col(name)[i]!r}")
    for name in ("width", "height"):
        col = table.col(name)
        bad = np.flatnonzero(col < 0)
        if len(bad):
            raise table.error(int(bad[0]), name, f"{name} must be >= 0, got {col[bad[0]]!r}")
    category = None
    if format == "visdrone":
        category = table.col("category")
        bad = np.flatnonzero(
            (category != np.round(category))
            | (category < VISDRONE_CATEGORIES.start)
            | (category >= VISDRONE_CATEGORIES.stop)
        )
        if len(bad):
            raise table.error(
                int(bad[0]),
                "category",
                f"unknown VisDrone category {category[bad[0]]!r} (expected 0..11; VisDrone "
                "results carry the category in column 8)",
            )
    frame = table.col("frame")
    junk = (frame != np.round(frame)) | (frame < 1)  # (N,)
    if junk.any():
        first = int(np.flatnonzero(junk)[0])
        warn(
            f"{path}:{int(table.lines[first])}: {int(junk.sum())} row(s) with a frame that is "
            f"not a whole number >= 1 (first: {frame[first]!r}) are ignored"
        )
    keep = ~junk
    score = table.col("score")[keep] if table.num_columns > 6 else None
    return Results.from_arrays(
        frame[keep],
        ids[keep],
        v[keep, 2:6],
        score=score,
        category=None if category is None else category[keep],
        lines=table.lines[keep],
        path=path,
    )


def check_no_duplicates(res: Results, *, by_category: bool = False) -> None:
    """Reject two rows with the same (frame, id) (and category when ``by_category``).

    Raises:
        DataError: naming the later line and the line it repeats.
    """
    if len(res) < 2:
        return
    keys = [res.lines, res.track_id, res.frame]
    if by_category:
        keys.insert(1, res.category)
    order = np.lexsort(keys)  # by frame, id (, category), then file order
    f, t, c = res.frame[order], res.track_id[order], res.category[order]
    dup = (f[1:] == f[:-1]) & (t[1:] == t[:-1])  # (N-1,)
    if by_category:
        dup &= c[1:] == c[:-1]
    if dup.any():
        k = np.flatnonzero(dup)
        k = int(k[np.argmin(res.lines[order][k + 1])])  # the earliest repeating line
        first, again = int(order[k]), int(order[k + 1])
        what = f"frame {f[k]}, id {t[k]}" + (f", category {c[k]}" if by_category else "")
        raise DataError(
            f"duplicate box for {what} (first on line {int(res.lines[first])}); every "
            "(frame, id) must appear once",
            file=res.path,
            line=int(res.lines[again]) or None,
            field="id",
        )


def _number_text(values: np.ndarray, decimals: int) -> np.ndarray:
    """Numbers as text with up to ``decimals`` decimals, trailing zeros removed."""
    out = np.char.mod(f"%.{decimals}f", np.asarray(values, np.float64))
    out = np.char.rstrip(np.char.rstrip(out, "0"), ".")
    return np.where((out == "-0") | (out == ""), "0", out)


def write_results(
    path: str | os.PathLike,
    frames,
    ids,
    boxes_xywh,
    scores=None,
    classes=None,
    format: str = "visdrone",
) -> None:
    """Write one ``<seq>.txt`` result file atomically (temp file, then rename).

    Args:
        path: the file to write (its folder is created).
        frames: (N,) 1-based frame numbers.
        ids: (N,) integer track ids.
        boxes_xywh: (N, 4) ``left, top, width, height`` in image pixels (written with up to
            3 decimals).
        scores: (N,) confidences (up to 4 decimals); 1 when None.
        classes: (N,) VisDrone categories; required for ``visdrone``, ignored for ``mot``.
        format: ``visdrone`` (``f,id,x,y,w,h,score,category,-1,-1``) or ``mot``
            (``f,id,x,y,w,h,score,-1,-1,-1``).

    Raises:
        StcmotError: unknown format, mismatched lengths, missing classes for ``visdrone``,
            frames < 1, non-finite or negative-size boxes.
    """
    text = format_results(frames, ids, boxes_xywh, scores, classes, format, path=path)
    with atomic_write(path, "w", newline="\n") as fh:
        fh.write(text)


def format_results(
    frames, ids, boxes_xywh, scores=None, classes=None, format: str = "visdrone", *, path=None
) -> str:
    """The text :func:`write_results` writes for these rows (one line each, ``\\n`` ended;
    empty for no rows): what a live run appends frame by frame. Arguments and errors as
    :func:`write_results` (``path`` only names the file in errors)."""
    cols = _text_columns(frames, ids, boxes_xywh, scores, classes, format, path)
    n = len(cols[0])
    if not n:
        return ""
    rows = np.stack([*cols, np.full(n, "-1"), np.full(n, "-1")], axis=1)  # (N, 10) str
    return "\n".join(",".join(r) for r in rows.tolist()) + "\n"


def as_written(
    frames, ids, boxes_xywh, scores=None, classes=None, format: str = "visdrone"
) -> Results:
    """The rows :func:`write_results` would write, as :func:`read_results` reads them back
    (boxes rounded to 3 decimals, scores to 4), without a file: scoring them in memory gives
    the numbers of the result file. Arguments and errors as :func:`write_results`."""
    frame, track_id, *box, score, category = _text_columns(
        frames, ids, boxes_xywh, scores, classes, format, None
    )
    n = len(frame)
    return Results.from_arrays(
        frame.astype(np.int64),
        track_id.astype(np.int64),
        np.stack(box, axis=1).astype(np.float64) if n else np.zeros((0, 4)),
        score=score.astype(np.float64),
        category=category.astype(np.int64) if format == "visdrone" else None,
    )


def _text_columns(frames, ids, boxes_xywh, scores, classes, format, path) -> list[np.ndarray]:
    """The first eight columns of a result file as (N,) text arrays, the rows checked."""
    if format not in FORMATS:
        raise StcmotError(f"unknown result format {format!r} (expected {', '.join(FORMATS)})")
    frames = np.asarray(frames).reshape(-1)
    n = len(frames)
    ids = np.asarray(ids).reshape(-1)
    boxes = np.asarray(boxes_xywh, np.float64).reshape(-1, 4) if n else np.zeros((0, 4))
    scores = np.ones(n) if scores is None else np.asarray(scores, np.float64).reshape(-1)
    if format == "visdrone":
        if classes is None:
            raise StcmotError("VisDrone results need classes (the category of each box)")
        classes = np.asarray(classes).reshape(-1)
    else:
        classes = np.full(n, -1)
    for name, arr in (
        ("ids", ids),
        ("boxes_xywh", boxes),
        ("scores", scores),
        ("classes", classes),
    ):
        if len(arr) != n:
            raise StcmotError(f"{name} has {len(arr)} rows, frames has {n}", file=path)
    if n:
        if (frames < 1).any() or (frames != np.round(frames)).any():
            raise StcmotError("frame numbers must be whole numbers >= 1", file=path)
        if not np.isfinite(boxes).all() or (boxes[:, 2:] < 0).any():
            raise StcmotError("boxes must be finite with width, height >= 0", file=path)
    return [
        frames.astype(np.int64).astype(str),
        ids.astype(np.int64).astype(str),
        *(_number_text(boxes[:, j], 3) for j in range(4)),
        _number_text(scores, 4),
        classes.astype(np.int64).astype(str),
    ]
