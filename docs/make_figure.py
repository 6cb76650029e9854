"""The README's picture, drawn by stcmot itself: the bundled demo model tracking a synthetic
UAV clip it never saw (boxes, ids and trails from ``stcmot track --video``), four frames in a
2 x 2 grid.

Usage::

    python docs/make_figure.py                         # docs/images/tracks.jpg from --ckpt demo
    python docs/make_figure.py --ckpt runs/fit/synthetic/checkpoints/last.ckpt --out fig.png

Steps: ``stcmot synth`` of one sequence (seed 77, the README's test scenes), ``stcmot track
--video`` with the model, four evenly spaced frames of the video it wrote, labelled. The file
is written to a temporary name and renamed.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def make_figure(ckpt: str, out: Path, *, frames: int = 60, seed: int = 77) -> Path:
    import cv2

    from stcmot._io import atomic_write_bytes
    from stcmot.synth import SynthConfig, synthesize
    from stcmot.track import track

    with tempfile.TemporaryDirectory(prefix="stcmot-figure-") as tmp:
        clip = Path(tmp) / "clip"
        synthesize(
            clip,
            SynthConfig(sequences=1, frames=frames, size=(512, 320), seed=seed, difficulty=0.3),
        )
        results = Path(tmp) / "results"
        track(str(clip), ckpt=ckpt, out=results, video=True, progress=False)
        (video,) = results.glob("*.mp4")
        cap = cv2.VideoCapture(str(video))
        images = []
        while True:
            ok, image = cap.read()
            if not ok:
                break
            images.append(image)
        cap.release()
    picks = np.linspace(frames // 4, len(images), 4).round().astype(int)
    tiles = []
    for f in picks:
        tile = images[f - 1].copy()
        cv2.putText(
            tile,
            f"frame {f}",
            (8, 22),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.6,
            (255, 255, 255),
            2,
            cv2.LINE_AA,
        )
        tiles.append(tile)
    gap = 4
    h, w = tiles[0].shape[:2]
    grid = np.full((2 * h + gap, 2 * w + gap, 3), 255, np.uint8)
    for i, tile in enumerate(tiles):
        y, x = (i // 2) * (h + gap), (i % 2) * (w + gap)
        grid[y : y + h, x : x + w] = tile
    suffix = out.suffix.lower() or ".png"  # .jpg keeps the README light (about 150 KB)
    params = [cv2.IMWRITE_JPEG_QUALITY, 88] if suffix in (".jpg", ".jpeg") else []
    ok, data = cv2.imencode(suffix, grid, params)
    if not ok:
        raise RuntimeError(f"{suffix} encoding failed")
    atomic_write_bytes(out, data.tobytes())
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ckpt", default="demo", help="the model (default: the bundled demo)")
    parser.add_argument(
        "--out", type=Path, default=ROOT / "docs" / "images" / "tracks.jpg", help="PNG or JPEG"
    )
    parser.add_argument("--frames", type=int, default=60, help="frames of the clip (60)")
    args = parser.parse_args(argv)
    path = make_figure(args.ckpt, args.out, frames=args.frames)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
