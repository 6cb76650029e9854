"""Live sources: a camera or a network stream tracked as its frames arrive.

``stcmot track --source 0`` (a camera index) or ``--source rtsp://...`` (``http``, ``https``,
``rtmp``, ``udp``, ``tcp``, ``srt`` too; through OpenCV's FFmpeg back end):

- a reader thread takes every frame the stream delivers and keeps only the newest one; the
  tracking loop takes it when it is ready for the next frame. Frames that arrived while the
  network was busy are *dropped to keep up* (counted and reported), so the tracks stay live
  instead of falling behind. Result rows carry the stream's own frame numbers (1 = the first
  frame received), so a dropped frame is a gap, as in the ground truth's numbering;
- the result file ``<name>.txt`` is written as the run goes, one frame's rows per write, and
  flushed after every frame: a crash or Ctrl-C keeps every frame tracked until then (the file
  ends at a frame boundary);
- the run ends when the stream does (or on Ctrl-C), and reports frames received, tracked and
  dropped.
"""

from __future__ import annotations

import os
import re
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

import numpy as np

from stcmot.errors import DataError, StcmotError

STREAM_SCHEMES = ("rtsp", "rtsps", "rtmp", "http", "https", "udp", "tcp", "srt")
OPEN_TIMEOUT_MS = 10_000  # opening a stream that does not answer fails after this
READ_TIMEOUT_MS = 10_000  # a stream that stops sending ends after this


def is_live_source(source: Any) -> bool:
    """True for a camera index (``0``, ``1``, ...) or a stream URL."""
    text = str(source).strip()
    if text.isdigit():
        return not Path(text).exists()  # a folder named "0" is a folder
    return urlparse(text).scheme.lower() in STREAM_SCHEMES


def live_name(source: Any) -> str:
    """The result file's name for a live source: ``camera0``, or the URL's last path part (its
    host when the path is empty), made safe for a file name."""
    text = str(source).strip()
    if text.isdigit():
        return f"camera{int(text)}"
    url = urlparse(text)
    stem = Path(url.path).stem or url.hostname or "stream"
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", stem).strip("._") or "stream"


@dataclass
class LiveStats:
    received: int = 0  # frames the stream delivered
    tracked: int = 0  # frames the network and tracker saw
    seconds: float = 0.0

    @property
    def dropped(self) -> int:
        return self.received - self.tracked


class LiveReader:
    """Reads a live source in a thread, keeping only the newest frame.

    :meth:`next` blocks until a frame newer than the last one taken is there and returns
    ``(frame_number, image)``, or None once the stream has ended and every frame is taken.

    Raises:
        DataError: the source cannot be opened or sends no first frame.
    """

    def __init__(self, source: Any) -> None:
        os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # FFmpeg's own lines: silenced
        import cv2

        self.source = str(source).strip()
        if self.source.isdigit():
            cap = cv2.VideoCapture(int(self.source))
        else:
            params = [
                cv2.CAP_PROP_OPEN_TIMEOUT_MSEC,
                OPEN_TIMEOUT_MS,
                cv2.CAP_PROP_READ_TIMEOUT_MSEC,
                READ_TIMEOUT_MS,
            ]
            cap = cv2.VideoCapture(self.source, cv2.CAP_FFMPEG, params)
        ok, first = cap.read() if cap.isOpened() else (False, None)
        if not ok:
            cap.release()
            what = "camera" if self.source.isdigit() else "stream"
            raise DataError(f"cannot open the {what} or read a first frame", file=self.source)
        self._cap = cap
        self._cond = threading.Condition()
        self._latest: tuple[int, np.ndarray] | None = (1, first)
        self._taken = 0
        self.received = 1
        self.ended = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, name="stcmot-live", daemon=True)
        self._thread.start()

    def _read(self) -> None:
        try:
            while not self._stop.is_set():
                ok, img = self._cap.read()
                if not ok:
                    break
                with self._cond:
                    self.received += 1
                    self._latest = (self.received, img)
                    self._cond.notify()
        finally:
            with self._cond:
                self.ended = True
                self._cond.notify()

    def next(self) -> tuple[int, np.ndarray] | None:
        with self._cond:
            while self._latest is None or self._latest[0] <= self._taken:
                if self.ended:
                    return None
                self._cond.wait(0.5)
            self._taken = self._latest[0]
            return self._latest

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=READ_TIMEOUT_MS / 1000 + 1)
        self._cap.release()


def track_live(
    source: Any,
    tracker,
    net,
    target: Path,
    *,
    categories: np.ndarray | None = None,
    fmt: str = "visdrone",
    progress: bool = True,
) -> LiveStats:
    """Track a live source into ``target`` as frames arrive (see the module docstring).

    Returns the counts; on Ctrl-C the file keeps what was tracked, the counts are reported and
    ``KeyboardInterrupt`` is raised again.
    """
    from stcmot.eval.results import format_results
    from stcmot.loop import written_boxes

    reader = LiveReader(source)
    tracker.reset()
    net.reset()
    stats = LiveStats()
    start = time.perf_counter()
    target.parent.mkdir(parents=True, exist_ok=True)
    bar = _bar(progress)
    try:
        with open(target, "w", newline="\n", encoding="utf-8") as fh:
            while (item := reader.next()) is not None:
                f, image = item
                tracks = tracker.update(net.step(image), image)
                stats.tracked += 1
                if len(tracks):
                    a = tracks.as_array()  # (M, 8) x1,y1,x2,y2,id,score,class,det_index
                    xywh, cls = written_boxes(a[:, :4], a[:, 6], categories)
                    fh.write(
                        format_results(
                            np.full(len(a), f), a[:, 4].astype(np.int64), xywh, a[:, 5], cls, fmt
                        )
                    )
                    fh.flush()
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(dropped=reader.received - stats.tracked, refresh=False)
    except KeyboardInterrupt:
        stats.received, stats.seconds = reader.received, time.perf_counter() - start
        _report(source, stats, target, interrupted=True, how=getattr(net, "describe", str)())
        raise
    finally:
        if bar is not None:
            bar.close()
        reader.close()
    stats.received, stats.seconds = reader.received, time.perf_counter() - start
    _report(source, stats, target, how=net.describe() if hasattr(net, "describe") else "")
    return stats


def _bar(enabled: bool):
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        return None
    return tqdm(desc="live", unit="frame", file=sys.stderr)


def _report(
    source, stats: LiveStats, target: Path, interrupted: bool = False, how: str = ""
) -> None:
    fps = stats.tracked / stats.seconds if stats.seconds > 0 else float("inf")
    share = 100 * stats.dropped / stats.received if stats.received else 0.0
    end = "interrupted" if interrupted else "stream ended"
    print(
        f"{live_name(source)}: {end}: {stats.received} frames received, {stats.tracked} tracked "
        f"({fps:.1f} frames/s{', ' + how if how else ''}), {stats.dropped} dropped to keep up "
        f"({share:.1f} %) -> {target}",
        file=sys.stderr,
    )


def check_live_options(*, workers: int, video: bool, resume: bool, model: Any) -> None:
    """What a live run cannot do, refused before it starts."""
    if not model:
        raise StcmotError("a live --source needs a trained model (--ckpt or --onnx)")
    if workers > 1:
        raise StcmotError("--workers: a live source is one stream; track it in one process")
    if video:
        raise StcmotError("--video: not for a live source (record the stream, then track the file)")
    if resume:
        raise StcmotError("--resume: a live stream cannot be resumed; track it again")
