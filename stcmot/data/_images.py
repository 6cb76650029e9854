"""Frame files on disk: numbered image lists, image sizes read from the file header, decoding.

Sizes come from the JPEG / PNG header (a few hundred bytes), so listing a data set does not
decode images; opencv is imported only for other formats and for decoding.
"""

from __future__ import annotations

import os
import re
import struct
from pathlib import Path

import numpy as np

from stcmot.errors import DataError

__all__ = [
    "IMAGE_EXTENSIONS",
    "REDUCTIONS",
    "decode_reduction",
    "list_frames",
    "read_image",
    "read_image_size",
]

IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png", ".bmp")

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
