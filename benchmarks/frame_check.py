"""What the frame check at setup costs: frames/s of the header and end check
(``data.check_frames: header``, the default) and of the full decode (``decode``), against
decoding every frame as training does.

Usage::

    python benchmarks/frame_check.py                      # 1000 VisDrone-size JPEG frames
    python benchmarks/frame_check.py --frames 5000 --size 1920x1080

The frames are written once into a temporary folder (one random-texture JPEG of ``--size``,
quality 90, copied ``--frames`` times, one of them cut off), then read through the page cache:
the numbers are the check's own cost, not a cold disk's (a cold disk costs what reading a few
KiB per file costs there: the header check reads about 4 KiB of each file, the decode all of
it). Each mode runs ``--repeat`` times; the table gives the median, frames/s, and the time for
VisDrone2019-MOT-train's 24,201 frames at that rate.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from stcmot.data.check import find_bad_frames
from stcmot.data.sources import Source

VISDRONE_TRAIN_FRAMES = 24_201


def _frames(folder: Path, n: int, size: tuple[int, int]) -> Source:
    w, h = size
    rng = np.random.default_rng(0)
    # a smooth random texture: about the bytes per pixel of a real aerial frame
    small = rng.integers(0, 255, (h // 8, w // 8, 3), dtype=np.uint8)
    image = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
    ok, enc = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])
    data = enc.tobytes()
    paths = []
    for f in range(1, n + 1):
        path = folder / f"{f:07d}.jpg"
        path.write_bytes(data if f != n // 2 else data[: len(data) // 2])
        paths.append(path)
    return Source("bench", n, frame_paths=tuple(paths), image_size=(w, h)), len(data)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--size", default="1344x756", help="WxH (VisDrone's smallest frames)")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    size = tuple(int(v) for v in args.size.lower().split("x"))
    folder = Path(tempfile.mkdtemp(prefix="stcmot-frame-check-"))
    try:
        src, nbytes = _frames(folder, args.frames, size)
        rows = []
        for mode in ("header", "decode"):
            times = []
            for _ in range(args.repeat):
                start = time.perf_counter()
                bad = find_bad_frames([src], decode=mode == "decode", progress=False)
                times.append(time.perf_counter() - start)
                assert [b.frame for b in bad] == [args.frames // 2], bad
            t = statistics.median(times)
            rows.append((mode, t, args.frames / t))
        print(
            f"# {args.frames} frames of {size[0]}x{size[1]} JPEG ({nbytes / 1024:.0f} KiB each), "
            f"page cache, median of {args.repeat}"
        )
        print(f"{'check':<8} {'seconds':>8} {'frames/s':>10} {'VisDrone train':>15}")
        for mode, t, fps in rows:
            print(f"{mode:<8} {t:8.2f} {fps:10.0f} {VISDRONE_TRAIN_FRAMES / fps:14.1f}s")
        print(f"# header check is {rows[1][1] / rows[0][1]:.0f}x cheaper than decoding")
    finally:
        shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    main()
