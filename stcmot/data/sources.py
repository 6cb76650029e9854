"""Frame sources for tracking: video files, plain image folders, data sets and detection files.

A :class:`Source` is one sequence as ``stcmot track`` steps it; :func:`model_sources` finds
the frames for a network, :func:`detection_sources` the detections for a tracker alone.
"""

from __future__ import annotations

import os
import re
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from stcmot.data.io import IMAGE_SUFFIXES, read_image, read_table
from stcmot.data.sequence import check_frame_size
from stcmot.errors import DataError, StcmotError

__all__ = [
    "VIDEO_SUFFIXES",
    "Source",
    "detection_sources",
    "image_folder_source",
    "model_sources",
    "check_sources",
    "read_det_file",
    "video_source",
]

# Containers a video source accepts (decoded by OpenCV's FFmpeg back end).
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".m4v", ".webm", ".mpg", ".mpeg")


@dataclass
class Source:
    """One sequence to track: a name, its frame count and a way to read frame ``f`` (1-based).

    Attributes:
        name: the sequence name, used for the result file ``<name>.txt``.
        num_frames: frames 1..num_frames are stepped; for a video, the container's estimate
            (tracking reads until the decoder stops).
        frames: ``frames(f) -> (H, W, 3) uint8 BGR`` for frame f, or for videos a generator
            function whose iterator yields the frames in order; None for detection files.
        detections: frame f -> (n, 6) float64 rows ``x1, y1, x2, y2, score, class`` in image
            pixels (detection files only).
        path: the video file, image folder, data set root or detection file.
        annotations: the ground truth of a data set's sequence (``Annotations``), else None:
            ``stcmot track --video`` then colours the embedding plot by ground-truth identity.
        skip: frames known to be bad (:func:`stcmot.data.check.find_bad_frames`): not read;
            the tracker steps through them without detections.
        bad_frames: ``skip``: a frame that fails to read all the same is skipped like those;
            ``error``: its error stops tracking.
        frame_paths: the frame files (image folders and data sets), for the frame check.
        image_size: ``(width, height)`` of the first frame, when known.
    """

    name: str
    num_frames: int
    frames: Any = None
    detections: dict[int, np.ndarray] = field(default_factory=dict)
    path: Path | None = None
    annotations: Any = None
    skip: frozenset[int] = frozenset()
    bad_frames: str = "error"
    frame_paths: tuple[Path, ...] = ()
    image_size: tuple[int, int] | None = None

    @classmethod
    def from_sequence(cls, seq, path: Path, *, bad_frames: str = "error") -> Source:
        """A data set's :class:`~stcmot.data.sequence.Sequence` (its frames, ground truth and
        frame files for the check) as a source of the data set root ``path``."""
        return cls(
            seq.name,
            seq.num_frames,
            seq.read_frame,
            path=Path(path),
            annotations=seq.annotations,
            bad_frames=bad_frames,
            frame_paths=seq.frame_paths,
            image_size=seq.image_size,
        )


def _natural_key(path: Path) -> list:
    """``frame2.jpg`` before ``frame10.jpg``: digit runs compare as numbers."""
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path.name)]


def image_folder_source(folder: str | os.PathLike, *, bad_frames: str = "error") -> Source:
    """A plain folder of images as one sequence, frames in natural name order.

    Files with a suffix of :data:`~stcmot.data.io.IMAGE_SUFFIXES` (any case) are frames,
    ``frame2.jpg`` before ``frame10.jpg``; the sequence is named after the folder.

    Args:
        bad_frames: ``skip``: the size comes from the first frame that reads, and a frame that
            cannot be read is skipped when it comes (``error``: it stops tracking).

    Raises:
        DataError: no images in the folder; the first image's header is unreadable (at once,
            unless ``skip``); a frame that cannot be decoded or whose size differs from the
            first one (when it is read).
    """
    from stcmot.data.io import check_policy, first_frame_size

    folder = Path(folder)
    files = sorted(
        (p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()),
        key=_natural_key,
    )
    if not files:
        raise DataError("no images in folder", file=folder)
    # the first frame's header: a bad one fails before any work
    size = first_frame_size(files, lenient=check_policy(bad_frames))

    def frame(f: int) -> np.ndarray:
        image = read_image(files[f - 1])
        check_frame_size(image, size, files[f - 1], folder.name)
        return image

    return Source(
        folder.name,
        len(files),
        frame,
        path=folder,
        bad_frames=bad_frames,
        frame_paths=tuple(files),
        image_size=size,
    )


def video_source(path: str | os.PathLike) -> Source:
    """A video file as one sequence, named after the file's stem.

    The first frame is decoded at once, so a broken file fails before any work; the frames are
    then read in order by ``Source.frames()`` (a generator).

    Raises:
        DataError: the file cannot be opened, has no frames or no decodable frames.
    """
    path = Path(path)
    # FFmpeg's own log lines ("moov atom not found") would come on top of our one-line error;
    # read once, when OpenCV first starts FFmpeg. OPENCV_FFMPEG_LOGLEVEL=24 shows its warnings.
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
    import cv2

    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise DataError("cannot open video (unreadable or unsupported codec)", file=path)
    count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    decodable = cap.read()[0]  # the first frame, so that a broken stream fails before any work
    cap.release()

    def frames() -> Iterator[np.ndarray]:
        cap = cv2.VideoCapture(str(path))
        try:
            while True:
                ok, img = cap.read()
                if not ok:
                    return
                yield img
        finally:
            cap.release()

    if count <= 0:
        # containers without a frame count: count by reading once
        count = sum(1 for _ in frames())
    if count == 0:
        raise DataError("video has no frames", file=path)
    if not decodable:
        raise DataError("video has no decodable frames", file=path)
    # The count is a header estimate (variable frame rate, edit lists): tracking reads until
    # the decoder stops, and the time stamps are never used (frame rate is only metadata).
    return Source(path.stem, count, frames, path=path)


def model_sources(
    source: str | os.PathLike, *, bad_frames: str = "error", progress: bool = True
) -> list[Source]:
    """Sequences from a video file, an image folder or a data set root (format detected).

    A folder that holds an image file directly is an image folder; any other folder is read
    with :func:`stcmot.load_sequences`. Every frame of a folder or data set is checked first
    (:func:`stcmot.data.check.find_bad_frames`: headers and file ends, seconds for a whole data
    set), so a bad frame stops the run before any tracking, not hours in.

    Args:
        bad_frames: ``error``: a bad frame is refused in one line; ``skip``: bad frames (and
            frames missing from the numbering or past the last image) are tracked through
            without detections and counted.
        progress: the check's progress bar on large sets.

    Raises:
        StcmotError: the source is missing, or a file that is not a video
            (:data:`VIDEO_SUFFIXES`).
        DataError: what the video, image folder or data set reader raises; a bad frame
            (``error``).
    """
    sources = _model_sources(source, bad_frames)
    return check_sources(sources, bad_frames=bad_frames, progress=progress)


def check_sources(
    sources: list[Source], *, bad_frames: str = "error", progress: bool = True, quiet: bool = False
) -> list[Source]:
    """The frame check of :func:`model_sources` over sources read from files (videos are
    not checked: their decoder stops at a broken frame); returns them with ``skip`` set
    (and, unless ``quiet``, one line on stderr saying how many)."""
    from stcmot.data.check import bad_frames_error, find_bad_frames, skipped_line

    bad = find_bad_frames([s for s in sources if s.frame_paths], progress=progress)
    if not bad:
        return sources
    if bad_frames != "skip":
        raise bad_frames_error(
            bad, field=None, hint="--bad-frames skip tracks through the bad frames"
        )
    if not quiet:
        print(f"stcmot: {skipped_line(bad)}; first: {bad[0].line()}", file=sys.stderr)
    by_seq: dict[str, set[int]] = {}
    for b in bad:
        by_seq.setdefault(b.sequence, set()).add(b.frame)
    for src in sources:
        src.skip = frozenset(by_seq.get(src.name, ()))
    return sources


def _model_sources(source: str | os.PathLike, bad_frames: str) -> list[Source]:
    path = Path(source)
    if not path.exists():
        raise StcmotError("source not found", file=path)
    if path.is_file():
        if path.suffix.lower() not in VIDEO_SUFFIXES:
            raise StcmotError(
                f"not a video file (expected one of {', '.join(VIDEO_SUFFIXES)})", file=path
            )
        return [video_source(path)]
    if any(p.suffix.lower() in IMAGE_SUFFIXES for p in path.iterdir()):
        return [image_folder_source(path, bad_frames=bad_frames)]
    from stcmot.data import load_sequences

    return [
        Source.from_sequence(seq, path, bad_frames=bad_frames)
        for seq in load_sequences(path, bad_frames=bad_frames)
    ]


# detections more than this many frames after the previous detected frame are a mistake
# (about 3 hours of 30 fps video with no detection at all)
MAX_FRAME_GAP = 300_000


def read_det_file(path: str | os.PathLike) -> tuple[dict[int, np.ndarray], int]:
    """MOTChallenge ``det.txt`` (``frame,-1,x,y,w,h,score[,class...]``) to per-frame (n, 6) rows.

    Returns:
        ``(detections, last_frame)``: frame f -> (n, 6) float64 ``x1, y1, x2, y2, score,
        class`` (class from column 8 when present and >= 0, else 0), and the largest frame
        number (0 for an empty file).

    Raises:
        DataError: a malformed table (file:line:column), a non-finite value or a frame < 1.
    """
    path = Path(path)
    cols = ["frame", "id", "x", "y", "w", "h", "score", "class", "c9", "c10"]
    table = read_table(path, cols, min_columns=7)
    v = table.values  # (N, C)
    if len(v) == 0:
        return {}, 0
    if not np.isfinite(v[:, :7]).all():
        bad = int(np.nonzero(~np.isfinite(v[:, :7]).all(1))[0][0])
        raise DataError("non-finite value", file=path, line=int(table.lines[bad]))
    frames = v[:, 0].astype(np.int64)
    if (frames < 1).any():
        bad = int(np.nonzero(frames < 1)[0][0])
        raise DataError(
            "frame numbers start at 1", file=path, line=int(table.lines[bad]), field="frame"
        )
    # class in column 8 when present and not -1 (MOT det files write -1 there)
    cls = v[:, 7] if v.shape[1] > 7 else np.full(len(v), -1.0)
    cls = np.where(np.isfinite(cls) & (cls >= 0), cls, 0)
    rows = np.stack([v[:, 2], v[:, 3], v[:, 2] + v[:, 4], v[:, 3] + v[:, 5], v[:, 6], cls], axis=1)
    order = np.argsort(frames, kind="stable")
    frames, rows = frames[order], rows[order]
    uniq, starts = np.unique(frames, return_index=True)
    # a frame number far beyond the rest (a typo, a corrupt row) would step every empty frame
    # up to it: refused, with the row, before any work
    if len(uniq) > 1:
        gaps = np.diff(uniq)
        worst = int(np.argmax(gaps))
        if gaps[worst] > MAX_FRAME_GAP:
            jump = uniq[worst + 1]
            row = int(np.nonzero(v[:, 0].astype(np.int64) == jump)[0][0])
            raise DataError(
                f"frame {int(jump)} is {int(gaps[worst])} frames after the previous one "
                f"({int(uniq[worst])}): tracking would step every empty frame between; fix the "
                f"row (gaps of more than {MAX_FRAME_GAP} frames are refused)",
                file=path,
                line=int(table.lines[row]),
                field="frame",
            )
    ends = np.append(starts[1:], len(frames))
    return {int(f): rows[a:b] for f, a, b in zip(uniq, starts, ends, strict=True)}, int(
        frames.max()
    )


def _det_name(file: Path) -> str:
    """The sequence name of a detection file (see :func:`detection_sources`)."""
    if file.name != "det.txt":
        return file.stem
    if file.parent.name == "det":  # MOTChallenge <seq>/det/det.txt
        return file.parent.parent.name
    return file.parent.name


def detection_sources(detections: str | os.PathLike) -> list[Source]:
    """Sequences from a ``det.txt`` file, a folder of ``<seq>.txt`` files, or a MOT layout.

    Names (the result file is ``<name>.txt``): a MOTChallenge ``<seq>/det/det.txt`` is
    ``<seq>``; any other ``det.txt`` is named after its folder (``<flight>/<camera>/det.txt``
    is ``<camera>``); every other file after its stem (``A.txt`` is ``A``). Two inputs with
    one name are an error before any work. A ``seqinfo.ini`` two folders up
    (``<seq>/seqinfo.ini``) extends the frame count to its ``seqLength`` (frames without
    detections are still stepped).

    Raises:
        StcmotError: nothing found at the path, or no detection files in the folder.
        DataError: a malformed detection file (see :func:`read_det_file`).
    """
    path = Path(detections)
    if not path.exists():
        raise StcmotError("detections not found", file=path)
    if path.is_file():
        files = [(_det_name(path), path)]
    else:
        files = [(p.stem, p) for p in sorted(path.glob("*.txt")) if not p.name.startswith(".")]
        files += [(_det_name(p), p) for p in sorted(path.glob("*/det/det.txt"))]
    if not files:
        raise StcmotError("no detection files (<seq>.txt or <seq>/det/det.txt)", file=path)
    seen: dict[str, Path] = {}
    for name, file in files:
        if name in seen:
            raise StcmotError(
                f"two inputs would write the same result file {name}.txt: {seen[name]} and "
                f"{file}; rename one (the names are the file stems, <seq> for <seq>/det/det.txt)",
                file=path,
            )
        seen[name] = file
    out = []
    for name, file in files:
        dets, last = read_det_file(file)
        seqinfo = file.parent.parent / "seqinfo.ini"
        if seqinfo.is_file():
            from stcmot.data.mot import read_seqinfo

            info = read_seqinfo(seqinfo)
            last = max(last, int(info.seq_length or 0))
        out.append(Source(name, last, None, dets, path=file))
    return out
