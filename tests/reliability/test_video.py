"""Video input (``stcmot track --source clip.mp4``): unreadable files and videos without frames
are one error line and leave nothing; a variable frame rate changes nothing, since frames are
read in decoding order until the decoder stops and the frame rate is only metadata."""

from __future__ import annotations

import struct
from pathlib import Path

import cv2
import numpy as np
import pytest

from stcmot.data.sources import model_sources
from stcmot.errors import DataError

from ._helpers import cli, cli_subprocess, nothing_left, user_error

SIZE = (96, 64)  # width, height


def _write(path: Path, n: int, fourcc: str = "mp4v", fps: float = 10) -> Path:
    """n frames; frame i (0-based) is filled with grey level 40 * i (and its number)."""
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, SIZE)
    if not writer.isOpened():
        pytest.skip(f"this OpenCV cannot write {fourcc} videos")
    for i in range(n):
        image = np.full((SIZE[1], SIZE[0], 3), (40 * i) % 256, np.uint8)
        cv2.putText(image, str(i), (8, 40), cv2.FONT_HERSHEY_SIMPLEX, 1, (255, 255, 255), 2)
        writer.write(image)
    writer.release()
    return path


def _boxes(data: bytes, path: list[bytes], start: int = 0, end: int | None = None):
    """Offsets and sizes of the MP4 boxes along ``path`` (moov, trak, ...)."""
    end = len(data) if end is None else end
    while start < end:
        size, kind = struct.unpack(">I4s", data[start : start + 8])
        if kind == path[0]:
            here = [(start, size)]
            return (
                here if len(path) == 1 else here + _boxes(data, path[1:], start + 8, start + size)
            )
        start += size
    raise KeyError(path[0])


def _variable_frame_rate(path: Path, n: int = 8) -> list[float]:
    """An MP4 whose frames last 1, 1, 2, 0.5, 0.5, 1, 1.5, 0.5 frame periods (same total).

    OpenCV writes constant-rate MP4s: the sample-duration table (``stts``) is rewritten, which
    is what a variable-frame-rate file is. Returns the frame durations in periods.
    """
    _write(path, n)
    data = bytearray(path.read_bytes())
    chain = _boxes(bytes(data), [b"moov", b"trak", b"mdia", b"minf", b"stbl", b"stts"])
    off, size = chain[-1]
    ((count, delta),) = [struct.unpack(">II", data[off + 16 : off + 24])]
    assert count == n and size == 24, "expected one constant-duration stts entry"
    periods = [1, 1, 2, 0.5, 0.5, 1, 1.5, 0.5]
    body = b"".join(struct.pack(">II", 1, int(p * delta)) for p in periods)
    stts = struct.pack(">I4sII", 16 + len(body), b"stts", 0, n) + body
    grow = len(stts) - size
    for parent, parent_size in chain[:-1]:  # moov follows mdat: no chunk offset moves
        struct.pack_into(">I", data, parent, parent_size + grow)
    data[off : off + size] = stts
    path.write_bytes(bytes(data))
    return periods


def _track(capsys, ckpt, source, out):
    return cli(capsys, "track", "--ckpt", ckpt, "--source", source, "--out", out, "--no-progress")


@pytest.mark.parametrize("content", ["garbage", "truncated", "empty"])
def test_unreadable_video_is_one_line_even_from_ffmpeg(tmp_path, tiny_ckpt, content):
    bad = tmp_path / "clip.mp4"
    if content == "garbage":
        bad.write_bytes(b"not a video at all\n" * 100)
    elif content == "truncated":
        good = _write(tmp_path / "good.mp4", 6).read_bytes()
        bad.write_bytes(good[: len(good) // 2])  # the index (moov) is at the end: gone
    else:
        bad.write_bytes(b"")
    # a fresh process: FFmpeg's own log lines ("moov atom not found") would show on stderr
    code, _, err = cli_subprocess(
        "track", "--ckpt", tiny_ckpt, "--source", bad, "--out", tmp_path / "out", cwd=tmp_path
    )
    user_error(code, err, f"{bad}: cannot open video (unreadable or unsupported codec)")
    nothing_left(tmp_path, "out", "runs")


def test_video_with_zero_frames(tmp_path, tiny_ckpt, capsys):
    clip = _write(tmp_path / "clip.avi", 0, fourcc="MJPG")  # a valid AVI with no frame
    with pytest.raises(DataError, match="video has no frames"):
        model_sources(clip)
    code, _, err = _track(capsys, tiny_ckpt, clip, tmp_path / "out")
    user_error(code, err, f"{clip}: video has no frames")
    nothing_left(tmp_path, "out")


def test_video_whose_frames_cannot_be_decoded(tmp_path, tiny_ckpt):
    clip = _write(tmp_path / "clip.avi", 3, fourcc="MJPG")
    data = bytearray(clip.read_bytes())
    start = data.find(b"\xff\xd8")
    while start >= 0:  # blank every frame's JPEG: the header still says 3 frames
        end = data.find(b"\xff\xd9", start) + 2
        data[start:end] = bytes(end - start)
        start = data.find(b"\xff\xd8", end)
    clip.write_bytes(bytes(data))
    code, _, err = cli_subprocess(
        "track",
        "--ckpt",
        tiny_ckpt,
        "--source",
        clip,
        "--out",
        tmp_path / "out",
        "--no-progress",
        cwd=tmp_path,
    )
    user_error(code, err, f"{clip}: video has no decodable frames")
    nothing_left(tmp_path, "out", "runs")


def test_not_a_video_suffix(tmp_path, tiny_ckpt, capsys):
    clip = _write(tmp_path / "clip.mp4", 3)
    renamed = clip.rename(tmp_path / "clip.txt")
    code, _, err = _track(capsys, tiny_ckpt, renamed, tmp_path / "out")
    user_error(code, err, f"{renamed}: not a video file (expected one of .mp4")
    nothing_left(tmp_path, "out")


def test_variable_frame_rate_reads_every_frame_in_order(tmp_path):
    clip = tmp_path / "vfr.mp4"
    periods = _variable_frame_rate(clip)
    cap = cv2.VideoCapture(str(clip))
    stamps = []
    while cap.read()[0]:
        stamps.append(cap.get(cv2.CAP_PROP_POS_MSEC))
    cap.release()
    gaps = np.diff(stamps) / 100  # ms -> periods of the 10 frames/s the file was written at
    np.testing.assert_allclose(gaps, periods[:-1], atol=0.02)  # it really is variable
    (src,) = model_sources(clip)
    grey = [int(np.median(image[:, 60:])) for image in src.frames()]
    assert len(grey) == 8 and src.num_frames == 8
    assert np.all(np.abs(np.array(grey) - 40 * np.arange(8) % 256) < 12)  # decoding order


def test_variable_frame_rate_tracks_every_frame(tmp_path, tiny_ckpt, capsys):
    clip = tmp_path / "vfr.mp4"
    _variable_frame_rate(clip)
    code, _, err = _track(capsys, tiny_ckpt, clip, tmp_path / "out")
    assert code == 0, err
    assert any(e.startswith("vfr: 8 frames,") for e in err), err
    assert (tmp_path / "out" / "vfr.txt").is_file()
