"""Frame files on disk: numbered image lists and image sizes read from the file header.

Sizes come from the JPEG / PNG header (a few hundred bytes), so listing a data set does not
decode images; opencv is imported only for other formats.
"""

from __future__ import annotations

import os
import re
import struct
from pathlib import Path

import numpy as np

from stcmot.errors import DataError

__all__ = ["IMAGE_EXTENSIONS", "list_frames", "read_image_size"]

IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png", ".bmp")

# JPEG start-of-frame markers (baseline, progressive, lossless, ...); they carry the size.
# C4 (DHT), C8 (JPG) and CC (DAC) share the range but are not frames.
_SOF_MARKERS = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def list_frames(
    folder: str | Path,
    *,
    sequence: str,
    prefix: str = "",
    extensions: tuple[str, ...] = IMAGE_EXTENSIONS,
) -> tuple[Path, ...]:
    """The images of one sequence, ``frame_paths[f - 1]`` for frame f.

    Files named ``<prefix><digits><extension>`` (extension case-insensitive) are frames,
    numbered by their digits; other files are ignored.

    Raises:
        DataError: the folder is missing or holds no frames, a frame number appears twice, the
            numbering starts at 0, or a frame between 1 and the last one is missing (the
            message names the sequence and the first missing frame number).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise DataError(f"sequence {sequence}: image folder not found", file=folder)
    exts = "|".join(re.escape(e.lstrip(".")) for e in extensions)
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
        shown = "/".join(extensions)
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
    if num[-1] != len(num):
        missing = np.setdiff1d(np.arange(1, num[-1] + 1), num)
        raise DataError(
            f"sequence {sequence}: frame {missing[0]} is missing "
            f"({len(missing)} of frames 1..{num[-1]} missing)",
            file=folder,
        )
    return tuple(folder / n for n in names_sorted)


def read_image_size(path: str | Path) -> tuple[int, int]:
    """``(width, height)`` of an image in pixels, from the JPEG or PNG header when possible.

    Raises:
        DataError: the file cannot be read or is not an image.
    """
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            size = _header_size(fh)
    except OSError as exc:
        raise DataError(f"cannot read image: {exc.strerror or exc}", file=path) from exc
    if size is not None:
        return size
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
