"""Data files on disk: annotation tables (parsing, validation) and frame images (listing,
header sizes, decoding).

Tables: the fast path reads a whole file with one ``np.loadtxt`` call; only when that fails does
a per-line scan run, to name the exact line and column that is wrong. Validation is vectorized
and reports the first offending row as ``file:line: column: message``.

Images: sizes come from the JPEG / PNG header (a few hundred bytes), so listing a data set does
not decode images; opencv is imported only for other formats and for decoding.
"""

from __future__ import annotations

import difflib
import io
import os
import re
import struct
import warnings
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stcmot.errors import DataError, DataWarning

__all__ = [
    # tables
    "Table",
    "read_table",
    "check_boxes",
    "check_integer",
    "check_allowed",
    "check_unique",
    "check_frame_range",
    "check_policy",
    "warn_if_empty",
    "max_frame",
    "select_sequences",
    # frame images
    "IMAGE_SUFFIXES",
    "REDUCTIONS",
    "decode_reduction",
    "list_frames",
    "extend_frames",
    "first_frame_size",
    "check_image_file",
    "read_image",
    "read_image_size",
]

# The frame files every reader, ``stcmot track`` and ``stcmot eval`` accept (any case): the
# union of the formats they read, all decoded by the OpenCV of the wheels (``cv2.imread``;
# JPEG and PNG sizes come from the header, the others through OpenCV).
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")


# -- tables -----------------------------------------------------------------------------------
_BOM = b"\xef\xbb\xbf"
# A line holding nothing but blanks (MULTILINE); a match at the very end of the text is the
# empty "line" after the final newline, not a real line.
_BLANK_LINE = re.compile(r"^[ \t\f\v]*$", re.MULTILINE)
_BLANKS_ONLY_LINE = re.compile(r"^[ \t\f\v]+$", re.MULTILINE)
_BLANK_LINE_DEL = re.compile(r"^[ \t\f\v]*(?:\n|\Z)", re.MULTILINE)
# Trailing empty fields after the last value: ``1,2,3,`` or ``1,2,3, ,``.
_TRAILING_COMMAS = re.compile(r"(?<=[^\s,])[ \t]*(?:,[ \t]*)+$", re.MULTILINE)
_HAS_TRAILING_COMMA = re.compile(r",[ \t]*$", re.MULTILINE)
# Two values separated only by blanks, which is ambiguous in a comma-separated file.
_BLANK_BETWEEN_VALUES = re.compile(r"[^\s,][ \t\f\v]+[^\s,]")


@dataclass(frozen=True)
class Table:
    """A numeric table read from a text file, with the source line of every row.

    Attributes:
        path: the file read.
        columns: one name per column of ``values`` (``column 11`` for unnamed extra columns).
        values: (N, C) float64, one row per non-blank line.
        lines: (N,) int64, the 1-based line number of each row in ``path``.
    """

    path: Path
    columns: tuple[str, ...]
    values: np.ndarray
    lines: np.ndarray

    def __len__(self) -> int:
        return int(self.values.shape[0])

    @property
    def num_columns(self) -> int:
        return int(self.values.shape[1])

    def has(self, name: str) -> bool:
        return name in self.columns

    def col(self, name: str) -> np.ndarray:
        """(N,) float64 view of one column by name."""
        return self.values[:, self.columns.index(name)]

    def take(self, index) -> Table:
        """Rows selected by a boolean mask or index array."""
        return Table(self.path, self.columns, self.values[index], self.lines[index])

    def error(self, row: int, field: str | None, message: str) -> DataError:
        """A :class:`DataError` pointing at row ``row`` (an index into ``values``)."""
        return DataError(message, file=self.path, line=int(self.lines[row]), field=field)


def _column_names(columns: tuple[str, ...], n: int) -> tuple[str, ...]:
    return tuple(columns[:n]) + tuple(f"column {j + 1}" for j in range(len(columns), n))


def read_table(
    path: str | Path, columns: Iterable[str], *, min_columns: int | None = None
) -> Table:
    """Read a comma- or whitespace-separated numeric table.

    Accepted: a UTF-8 BOM, CRLF or CR line ends, blank lines, blanks around commas, trailing
    commas after the last value. A file that contains a comma anywhere is comma-separated and
    every line must be; a file without commas is whitespace-separated. Lines mixing the two
    (``1,2 3,4``) are rejected, since ``2 3`` could be one broken field or two. Every line must
    have the same number of columns, at least ``min_columns``.

    Args:
        path: the text file.
        columns: names of the file's columns, used in error messages and by :meth:`Table.col`.
        min_columns: the fewest columns a line may have; ``len(columns)`` when None.

    Returns:
        The table; an empty file (or one with only blank lines) gives N = 0 and C =
        ``len(columns)``.

    Raises:
        DataError: unreadable file, too few columns, a ragged or empty field, a non-numeric
            value, mixed separators; with the file, 1-based line and column name.
    """
    path = Path(path)
    columns = tuple(columns)
    need = len(columns) if min_columns is None else min_columns
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise DataError(f"cannot read annotation file: {exc.strerror or exc}", file=path) from exc
    if data.startswith(_BOM):
        data = data[len(_BOM) :]
    if b"\r" in data:
        data = data.replace(b"\r\n", b"\n").replace(b"\r", b"\n")
    try:
        text = data.decode("ascii")
    except UnicodeDecodeError:
        # Numbers are ASCII; let the line scan name the first line with something else.
        return _scan(path, data.decode("utf-8", errors="replace"), columns, need)
    comma = "," in text
    # Cheap substring tests first: most real files have no blanks at all.
    blanks = any(c in text for c in " \t\f\v")

    # Line numbers of the data rows: all lines, less the blank ones (usually none).
    total_lines = text.count("\n") + (0 if text.endswith("\n") or not text else 1)
    blank_pos = []
    if "\n\n" in text or text.startswith("\n") or (blanks and _BLANKS_ONLY_LINE.search(text)):
        blank_pos = [m.start() for m in _BLANK_LINE.finditer(text) if m.start() < len(text)]
    if blank_pos:
        newlines = np.flatnonzero(np.frombuffer(data, np.uint8) == ord("\n"))
        blank_lines = np.searchsorted(newlines, np.asarray(blank_pos), side="left")  # 0-based
        lines = np.delete(np.arange(1, total_lines + 1, dtype=np.int64), blank_lines)
        text = _BLANK_LINE_DEL.sub("", text)
    else:
        lines = np.arange(1, total_lines + 1, dtype=np.int64)
    if len(lines) == 0:
        return Table(path, columns, np.zeros((0, len(columns))), np.zeros(0, np.int64))
    if comma and (
        ",\n" in text
        or text[-64:].rstrip().endswith(",")
        or (blanks and _HAS_TRAILING_COMMA.search(text))
    ):
        text = _TRAILING_COMMAS.sub("", text)
    if comma and blanks and _BLANK_BETWEEN_VALUES.search(text):
        return _scan(path, text, columns, need, lines)
    try:
        values = np.loadtxt(
            io.StringIO(text), delimiter="," if comma else None, comments=None, ndmin=2
        )
    except ValueError:
        return _scan(path, text, columns, need, lines)
    if values.shape[0] != len(lines) or values.shape[1] < need:
        return _scan(path, text, columns, need, lines)
    return Table(path, _column_names(columns, values.shape[1]), values, lines)


def _scan(
    path: Path,
    text: str,
    columns: tuple[str, ...],
    need: int,
    lines: np.ndarray | None = None,
) -> Table:
    """Per-line parse, used only after the bulk parse failed: raise at the first bad line.

    ``text`` may have had its blank lines removed, in which case ``lines`` maps its k-th line
    back to the file's line number.
    """
    comma = "," in text
    rows: list[list[float]] = []
    row_lines: list[int] = []
    ncols: int | None = None
    first_line = 0
    for k, raw in enumerate(text.split("\n")):
        lineno = int(lines[k]) if lines is not None and k < len(lines) else k + 1
        stripped = raw.strip()
        if not stripped:
            continue

        def fail(message: str, field: str | None = None, lineno: int = lineno) -> DataError:
            return DataError(message, file=path, line=lineno, field=field)

        if comma:
            fields = [f.strip() for f in stripped.split(",")]
            if any(fields):
                while fields[-1] == "":
                    fields.pop()  # trailing commas after the last value
        else:
            fields = stripped.split()
        names = _column_names(columns, max(len(fields), need))
        for j, f in enumerate(fields):
            if f == "":
                raise fail("empty field", names[j])
            if comma and _BLANK_BETWEEN_VALUES.search(f):
                raise fail(
                    f"values separated by blanks ({f!r}) in a comma-separated file; "
                    "use one separator throughout",
                    names[j],
                )
            try:
                if "_" in f or not f.isascii():  # float() accepts 1_000 and non-ASCII digits
                    raise ValueError(f)
                fields[j] = float(f)  # type: ignore[call-overload]
            except ValueError:
                raise fail(f"not a number: {f!r}", names[j]) from None
        if len(fields) < need:
            raise fail(
                f"too few columns: expected at least {need} ({','.join(columns[:need])}), "
                f"got {len(fields)}",
                names[len(fields)],
            )
        if ncols is None:
            ncols, first_line = len(fields), lineno
        elif len(fields) != ncols:
            raise fail(f"{len(fields)} columns, but line {first_line} has {ncols}")
        rows.append(fields)  # type: ignore[arg-type]
        row_lines.append(lineno)
    if ncols is None:
        return Table(path, columns, np.zeros((0, len(columns))), np.zeros(0, np.int64))
    values = np.asarray(rows, dtype=np.float64).reshape(len(rows), ncols)
    return Table(path, _column_names(columns, ncols), values, np.asarray(row_lines, np.int64))


# -- vectorized validation --------------------------------------------------------------------
def _first(table: Table, bad: np.ndarray, field: str | None, message) -> None:
    """Raise for the first True row of ``bad``; ``message`` may be a function of the value."""
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        value = table.values[i, table.columns.index(field)] if field in table.columns else None
        text = message(value) if callable(message) else message
        raise table.error(i, field, text)


def _fmt(v: float) -> str:
    return str(int(v)) if float(v).is_integer() and abs(v) < 1e16 else repr(float(v))


def check_integer(table: Table, names: Iterable[str], dtype=None) -> None:
    """Columns that must hold whole numbers (frames, ids, categories), within the range of
    the integer ``dtype`` they are stored as when given (no silent wrap-around in the cast)."""
    lo, hi = (0, -1) if dtype is None else (np.iinfo(dtype).min, np.iinfo(dtype).max)
    for name in names:
        v = table.col(name)
        _first(table, v != np.round(v), name, lambda x: f"not an integer: {float(x)!r}")
        if dtype is not None:
            bad = (v < float(lo)) | (v >= float(hi) + 1)  # float(hi) + 1: 2**63 for int64
            _first(table, bad, name, lambda x: f"out of range: {_fmt(x)} (expected {lo}..{hi})")


def check_boxes(table: Table, *, frame: str = "frame", track_id: str | None = "id") -> None:
    """The checks every box table gets: finite values, integer frame >= 1 and id, w, h > 0.

    Assumes the columns ``left, top, width, height`` follow ``frame`` and ``id``.
    """
    finite = np.isfinite(table.values)
    if not finite.all():
        i, j = (int(x) for x in np.argwhere(~finite)[0])
        raise table.error(i, table.columns[j], f"not a finite number: {float(table.values[i, j])}")
    big = np.abs(table.values) > np.finfo(np.float32).max  # boxes, scores are stored as float32
    if big.any():
        i, j = (int(x) for x in np.argwhere(big)[0])
        raise table.error(
            i, table.columns[j], f"number too large: {float(table.values[i, j])!r} (beyond float32)"
        )
    check_integer(table, [frame])
    if track_id:
        check_integer(table, [track_id], np.int64)
    f = table.col(frame)
    _first(table, f < 1, frame, lambda x: f"frame numbers start at 1, got {_fmt(x)}")
    _first(table, f > np.iinfo(np.int32).max, frame, lambda x: f"frame number too large: {_fmt(x)}")
    for name in ("width", "height"):
        size = table.col(name).astype(np.float32)  # 1e-50 > 0, but 0 in float32
        _first(table, size <= 0, name, lambda x, n=name: f"{n} must be > 0, got {_fmt(x)}")


def check_allowed(table: Table, name: str, allowed: Iterable[int], what: str = "category") -> None:
    """An integer column whose values must come from ``allowed``."""
    allowed = np.asarray(sorted(set(allowed)))
    check_integer(table, [name])
    bad = ~np.isin(table.col(name), allowed)
    span = (
        f"{allowed[0]}..{allowed[-1]}"
        if len(allowed) > 2 and np.array_equal(allowed, np.arange(allowed[0], allowed[-1] + 1))
        else ", ".join(str(a) for a in allowed)
    )
    _first(table, bad, name, lambda x: f"unknown {what} {_fmt(x)} (expected {span})")


def check_unique(
    table: Table, mask: np.ndarray | None = None, *, frame: str = "frame", track_id: str = "id"
) -> None:
    """No two rows (restricted to ``mask``) share a (frame, id) pair; names both lines."""
    idx = np.arange(len(table)) if mask is None else np.flatnonzero(mask)
    if len(idx) < 2:
        return
    f, t, ln = table.col(frame)[idx], table.col(track_id)[idx], table.lines[idx]
    order = np.lexsort((ln, t, f))  # by frame, id, then file order
    f, t, ln, idx = f[order], t[order], ln[order], idx[order]
    dup = (f[1:] == f[:-1]) & (t[1:] == t[:-1])  # (M-1,), row k+1 repeats row k
    if dup.any():
        k = np.flatnonzero(dup)
        k = int(k[np.argmin(ln[k + 1])])  # the earliest line that repeats an earlier one
        raise table.error(
            int(idx[k + 1]),
            track_id,
            f"duplicate box for frame {_fmt(f[k])}, id {_fmt(t[k])} (first on line {ln[k]})",
        )


# what check_frame_range adds when the frames are images (a row past the last image)
PAST_IMAGES_HINT = (
    "; rows for frames without images: to go on without them, data.bad_frames=skip for fit, "
    "--bad-frames skip for track"
)


def check_frame_range(
    table: Table, num_frames: int, sequence: str, *, frame: str = "frame", hint: str = ""
) -> None:
    """Every row's frame is within 1..num_frames (the images of the sequence); ``hint`` ends
    the message (:data:`PAST_IMAGES_HINT` when ``num_frames`` counts images)."""
    _first(
        table,
        table.col(frame) > num_frames,
        frame,
        lambda x: (
            f"frame {_fmt(x)} is past the end of sequence {sequence} ({num_frames} frames){hint}"
        ),
    )


def warn_if_empty(table: Table, sequence: str) -> None:
    """A :class:`~stcmot.errors.DataWarning` for a ground-truth file without a single row.

    The official toolkits read such a file as a sequence without objects, and so do the
    readers; it is more often a failed download or export than a truly empty video.
    """
    if len(table) == 0:
        warnings.warn(
            DataWarning(
                f"{table.path}: empty annotation file: sequence {sequence} is read as having "
                "no objects"
            ),
            stacklevel=3,
        )


def max_frame(*tables: Table | None, frame: str = "frame") -> int:
    """The largest frame number in the tables (0 when they are all empty)."""
    return max([int(t.col(frame).max()) for t in tables if t is not None and len(t)] or [0])


# -- reader arguments -------------------------------------------------------------------------
def select_sequences(
    available: Iterable[str], requested: Iterable[str] | None, *, root: str | Path
) -> list[str]:
    """The requested sequence names (all of ``available`` when None), sorted.

    Raises:
        DataError: a requested name is not in ``available``; lists close matches.
    """
    available = sorted(set(available))
    if requested is None:
        return available
    if isinstance(requested, str):
        requested = [requested]
    requested = list(dict.fromkeys(requested))
    known = set(available)
    for name in requested:
        if name not in known:
            close = difflib.get_close_matches(str(name), available, n=3, cutoff=0.6)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            listing = ", ".join(available[:10]) + (" ..." if len(available) > 10 else "")
            raise DataError(
                f"unknown sequence {name!r}{hint} (the data set has {len(available)}: "
                f"{listing or 'none'})",
                file=root,
                field="sequences",
            )
    return sorted(requested)


# -- frame images -----------------------------------------------------------------------------
# JPEG start-of-frame markers (baseline, progressive, lossless, ...); they carry the size.
# C4 (DHT), C8 (JPG) and CC (DAC) share the range but are not frames.
_SOF_MARKERS = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_JPEG_SOI = b"\xff\xd8"

# Scale denominators libjpeg decodes at directly (DCT scaling), as OpenCV's IMREAD_REDUCED_*.
REDUCTIONS = (1, 2, 4, 8)


def list_frames(
    folder: str | Path,
    *,
    sequence: str,
    prefix: str = "",
    suffixes: tuple[str, ...] = IMAGE_SUFFIXES,
    holes: bool = False,
) -> tuple[Path, ...]:
    """The images of one sequence, ``frame_paths[f - 1]`` for frame f.

    Files named ``<prefix><digits><suffix>`` (a suffix of ``suffixes``, case-insensitive) are
    frames, numbered by their digits; other files are ignored.

    Args:
        holes: a frame missing between 1 and the last one gets the path its file would have
            (named like its neighbours) instead of an error: ``data.bad_frames: skip`` then
            finds it missing and skips it (:mod:`stcmot.data.check`).

    Raises:
        DataError: the folder is missing or holds no frames, a frame number appears twice, the
            numbering starts at 0, or (unless ``holes``) a frame between 1 and the last one is
            missing (the message names the sequence and the first missing frame number).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise DataError(f"sequence {sequence}: image folder not found", file=folder)
    exts = "|".join(re.escape(e.lstrip(".")) for e in suffixes)
    pattern = re.compile(rf"{re.escape(prefix)}(\d+)\.(?:{exts})", re.IGNORECASE)
    names: list[str] = []
    numbers: list[int] = []
    with os.scandir(folder) as it:
        for entry in it:
            m = pattern.fullmatch(entry.name)
            if m and entry.is_file():
                names.append(entry.name)
                numbers.append(int(m.group(1)))
    if not numbers:
        shown = "/".join(suffixes)
        raise DataError(
            f"sequence {sequence}: no frames named {prefix}<number>{{{shown}}}", file=folder
        )
    num = np.asarray(numbers, dtype=np.int64)
    order = np.argsort(num, kind="stable")
    num = num[order]
    names_sorted = [names[i] for i in order]
    same = np.flatnonzero(num[1:] == num[:-1])
    if len(same):
        k = int(same[0])
        raise DataError(
            f"sequence {sequence}: frame {num[k]} appears twice "
            f"({names_sorted[k]}, {names_sorted[k + 1]})",
            file=folder,
        )
    if num[0] < 1:
        raise DataError(
            f"sequence {sequence}: frames are numbered from 1, found {names_sorted[0]}",
            file=folder,
        )
    paths = tuple(folder / n for n in names_sorted)
    if num[-1] != len(num):
        if holes:
            return extend_frames(paths, int(num[-1]), numbers=num)
        missing = np.setdiff1d(np.arange(1, num[-1] + 1), num)
        raise DataError(
            f"sequence {sequence}: frame {missing[0]} is missing "
            f"({len(missing)} of frames 1..{num[-1]} missing; to go on without them: "
            "data.bad_frames=skip for fit, --bad-frames skip for track)",
            file=folder,
        )
    return paths


def check_policy(bad_frames: str) -> bool:
    """True for ``skip``, False for ``error``; anything else is refused."""
    if bad_frames not in ("error", "skip"):
        raise DataError(f"expected 'error' or 'skip', got {bad_frames!r}", field="bad_frames")
    return bad_frames == "skip"


def extend_frames(
    paths: tuple[Path, ...], num_frames: int, *, numbers: np.ndarray | None = None
) -> tuple[Path, ...]:
    """Frame paths 1..``num_frames`` from the existing ``paths`` (frame numbers ``numbers``,
    default 1..len): a frame without a file gets the name its neighbours' pattern gives it
    (the last digit run of the nearest earlier file, zero-padded to the same width), a path
    that does not exist."""
    if numbers is None:
        numbers = np.arange(1, len(paths) + 1)
    if not len(paths) or (len(paths) == num_frames and numbers[-1] == num_frames):
        return tuple(paths)
    by_number = dict(zip((int(n) for n in numbers), paths, strict=True))
    out: list[Path] = []
    template = paths[0]
    for f in range(1, num_frames + 1):
        path = by_number.get(f)
        if path is None:
            path = _frame_named(template, f)
        else:
            template = path
        out.append(path)
    return tuple(out)


def _frame_named(template: Path, number: int) -> Path:
    """``template`` with its last digit run replaced by ``number`` at the same width."""
    runs = list(re.finditer(r"\d+", template.stem))
    if not runs:
        return template.with_name(f"{number}{template.suffix}")
    last = runs[-1]
    digits = str(number).zfill(len(last.group()))
    stem = template.stem[: last.start()] + digits + template.stem[last.end() :]
    return template.with_name(stem + template.suffix)


def first_frame_size(paths: Iterable[Path], *, lenient: bool = False) -> tuple[int, int] | None:
    """``(width, height)`` of a sequence from its first frame's header.

    With ``lenient`` (``data.bad_frames: skip``), from the first frame whose header reads
    (None when none does: every frame is then bad); otherwise the first frame's error raises.
    """
    paths = iter(paths)
    if not lenient:
        return read_image_size(next(paths))
    for path in paths:
        try:
            return read_image_size(path)
        except DataError:
            continue
    return None


def read_image_size(path: str | Path) -> tuple[int, int]:
    """``(width, height)`` of an image in pixels, from the JPEG or PNG header when possible.

    Raises:
        DataError: the file cannot be read or is not an image.
    """
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            size = _header_size(fh)
            fh.seek(0)
            head = fh.read(2)
    except OSError as exc:
        raise DataError(f"cannot read image: {exc.strerror or exc}", file=path) from exc
    if size is not None:
        return size
    if not head:
        raise DataError("image file is empty (0 bytes)", file=path)
    if head == _JPEG_SOI:  # a JPEG whose header ends before its size: cut off or damaged
        raise DataError("truncated or corrupt JPEG (no frame header with the size)", file=path)
    import cv2  # only for formats the header parser does not know

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise DataError("not a readable image", file=path)
    return int(img.shape[1]), int(img.shape[0])


def _header_size(fh) -> tuple[int, int] | None:
    head = fh.read(32)
    if head.startswith(_PNG_SIGNATURE) and head[12:16] == b"IHDR":
        w, h = struct.unpack(">II", head[16:24])
        return (w, h) if w > 0 and h > 0 else None
    if head.startswith(b"\xff\xd8"):
        return _jpeg_size(fh)
    return None


def _jpeg_size(fh) -> tuple[int, int] | None:
    """Walk the JPEG marker segments up to the first start-of-frame."""
    fh.seek(2)
    while True:
        byte = fh.read(1)
        while byte and byte != b"\xff":  # tolerate junk between segments
            byte = fh.read(1)
        while byte == b"\xff":  # fill bytes
            byte = fh.read(1)
        if not byte:
            return None
        marker = byte[0]
        if marker == 0xD8 or 0xD0 <= marker <= 0xD7 or marker == 0x01:
            continue  # no payload
        if marker == 0xD9 or marker == 0xDA:  # end of image / start of scan before any frame
            return None
        raw = fh.read(2)
        if len(raw) < 2:
            return None
        (length,) = struct.unpack(">H", raw)
        if marker in _SOF_MARKERS:
            payload = fh.read(5)
            if len(payload) < 5:
                return None
            _, h, w = struct.unpack(">BHH", payload)
            return (w, h) if w > 0 and h > 0 else None  # h = 0: size in a later DNL segment
        fh.seek(length - 2, os.SEEK_CUR)


def read_image(path: str | Path, *, reduce: int = 1) -> np.ndarray:
    """A frame as (H, W, 3) uint8 BGR, optionally decoded at ``1 / reduce`` of its size.

    Grey-scale and RGBA images are converted to BGR.

    Args:
        path: the image file.
        reduce: 1 (full size), 2, 4 or 8. JPEGs are then decoded directly at the smaller size
            by libjpeg's DCT scaling (``cv2.IMREAD_REDUCED_COLOR_<r>``: each output pixel is
            the average of an r x r block, and the full-size image is never made); other
            formats are decoded in full and shrunk by OpenCV. The output is
            ``ceil(W / r) x ceil(H / r)`` for JPEGs; when r divides W and H (see
            :func:`decode_reduction`) output pixel ``(x, y)`` covers original pixels
            ``[r x, r x + r) x [r y, r y + r)`` exactly, so box coordinates divide by r.

    Raises:
        DataError: the file is missing, empty or not a decodable image.
        ValueError: ``reduce`` is not one of :data:`REDUCTIONS`.
    """
    import cv2

    flags = {
        1: cv2.IMREAD_COLOR,
        2: cv2.IMREAD_REDUCED_COLOR_2,
        4: cv2.IMREAD_REDUCED_COLOR_4,
        8: cv2.IMREAD_REDUCED_COLOR_8,
    }
    if reduce not in flags:
        raise ValueError(f"reduce must be one of {REDUCTIONS}, got {reduce!r}")
    if not os.path.isfile(path):
        raise DataError("image file is missing", file=path)
    data = np.fromfile(str(path), dtype=np.uint8)
    if data.size == 0:
        raise DataError("image file is empty (0 bytes)", file=path)
    if data[:2].tobytes() == _JPEG_SOI and _jpeg_truncated(data.tobytes()):
        # OpenCV 4 decodes a cut-off JPEG with grey rows at the bottom and a libjpeg warning
        raise DataError(
            "truncated or corrupt JPEG (no end-of-image marker after the image data)", file=path
        )
    image = cv2.imdecode(data, flags[reduce])
    if image is None:
        raise DataError("cannot decode image (corrupt or not an image)", file=path)
    return image


# the end of a file that a complete JPEG / PNG shows there (metadata after it is allowed)
_TAIL_BYTES = 4096
_PNG_IEND = b"IEND\xaeB`\x82"


def check_image_file(
    path: str | Path, size: tuple[int, int] | None = None, *, decode: bool = False
) -> str | None:
    """Why a frame file is bad, or None when it looks whole; never decodes unless ``decode``.

    The fast check reads the header (the size, compared with ``size`` ``(w, h)`` when given)
    and the last few KiB: a JPEG must have its end-of-image marker, a PNG its ``IEND`` chunk
    (a cut-off copy has neither). Other formats are read through OpenCV for their size.
    With ``decode``, the whole image is also decoded (what training will do; much slower).
    """
    path = Path(path)
    if not path.is_file():
        return "image file is missing"
    try:
        with open(path, "rb") as fh:  # one open: the header's size, then the file's end
            found = _header_size(fh)
            fh.seek(0)
            head = fh.read(8)
            end = fh.seek(0, os.SEEK_END)
            fh.seek(max(0, end - _TAIL_BYTES))
            tail = fh.read()
        if found is None:  # empty, a JPEG cut in its header, another format: its own message
            found = read_image_size(path)
        if size is not None and tuple(found) != tuple(size):
            return (
                f"frame is {found[0]}x{found[1]} but the sequence's first frame is "
                f"{size[0]}x{size[1]}"
            )
        if head.startswith(_JPEG_SOI) and b"\xff\xd9" not in tail:
            # metadata longer than the tail window after the marker: look at the whole file
            if end <= _TAIL_BYTES or _jpeg_truncated(path.read_bytes()):
                return "truncated or corrupt JPEG (no end-of-image marker after the image data)"
        if head.startswith(_PNG_SIGNATURE) and _PNG_IEND not in tail:
            if end <= _TAIL_BYTES or _PNG_IEND not in path.read_bytes():
                return "truncated PNG (no IEND chunk)"
        if decode:
            read_image(path)
    except DataError as exc:
        return exc.message
    except OSError as exc:
        return f"cannot read image: {exc.strerror or exc}"
    return None


def _jpeg_truncated(data: bytes) -> bool:
    """No end-of-image marker after the last start-of-scan: the file was cut off.

    Entropy-coded data cannot hold ``FF D9`` (an ``FF`` byte there is stuffed with ``00``), so
    a complete JPEG always has one after its last scan; metadata after it is allowed.
    """
    sos = data.rfind(b"\xff\xda")
    return sos < 0 or data.find(b"\xff\xd9", sos + 2) < 0


def decode_reduction(image_size: tuple[int, int], magnification: float) -> int:
    """The largest decode reduction that loses no detail to the resampling that follows.

    Args:
        image_size: ``(width, height)`` of the image in pixels.
        magnification: how many output pixels one original pixel spans at most after the
            later resampling (letterbox ratio times augmentation zoom; below 1 when the image
            is shrunk). E.g. 1920x1080 letterboxed to 608x1088: 0.563.

    Returns:
        The largest r in :data:`REDUCTIONS` with ``r * magnification <= 1`` (a decoded pixel
        is then still no wider than an output pixel) that divides both width and height (so
        that box coordinates map exactly by ``1 / r``); 1 when none does.
    """
    w, h = (int(v) for v in image_size)
    best = 1
    for r in REDUCTIONS:
        if r * magnification <= 1.0 and w % r == 0 and h % r == 0:
            best = r
    return best
