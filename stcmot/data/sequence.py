"""The in-memory data model every reader returns: a :class:`Sequence` with numpy arrays."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class Annotations:
    """Boxes of one sequence, one row per (frame, object), sorted by frame then track id.

    All arrays have the same length N.

    Attributes:
        frame: (N,) int32, 1-based frame numbers.
        track_id: (N,) int64, the identities as written in the file (-1 for detections).
        boxes: (N, 4) float32, ``left, top, width, height`` in image pixels.
        category: (N,) int16, the data set's own category id (VisDrone 0..11, UAVDT 1 car /
            2 truck / 3 bus, MOTChallenge class column; 1 where a format has no class column).
        score: (N,) float32, the score / consider flag column (VisDrone ``score``, MOT ``flag``
            or detection confidence, UAVDT ``score``).
        truncation: (N,) int8, VisDrone truncation (0 none, 1 partly); UAVDT out-of-view;
            -1 when the format has none.
        occlusion: (N,) float32, VisDrone occlusion level (0, 1, 2), MOT visibility (0..1),
            UAVDT occlusion (1..4); -1 when the format has none.
    """

    frame: np.ndarray
    track_id: np.ndarray
    boxes: np.ndarray
    category: np.ndarray
    score: np.ndarray
    truncation: np.ndarray
    occlusion: np.ndarray

    def __len__(self) -> int:
        return int(self.frame.shape[0])

    @classmethod
    def empty(cls) -> Annotations:
        return cls.from_arrays(
            frame=np.zeros(0), track_id=np.zeros(0), boxes=np.zeros((0, 4)), category=np.zeros(0)
        )

    @classmethod
    def from_arrays(
        cls,
        *,
        frame,
        track_id,
        boxes,
        category,
        score=None,
        truncation=None,
        occlusion=None,
        sort: bool = True,
    ) -> Annotations:
        """Build from array-likes, casting to the documented dtypes and sorting rows."""
        n = len(frame)
        ann = cls(
            frame=np.asarray(frame, dtype=np.int32).reshape(n),
            track_id=np.asarray(track_id, dtype=np.int64).reshape(n),
            boxes=np.asarray(boxes, dtype=np.float32).reshape(n, 4),
            category=np.asarray(category, dtype=np.int16).reshape(n),
            score=np.ones(n, np.float32)
            if score is None
            else np.asarray(score, np.float32).reshape(n),
            truncation=(
                np.full(n, -1, np.int8)
                if truncation is None
                else np.asarray(truncation, np.int8).reshape(n)
            ),
            occlusion=(
                np.full(n, -1, np.float32)
                if occlusion is None
                else np.asarray(occlusion, np.float32).reshape(n)
            ),
        )
        if sort and n:
            order = np.lexsort((ann.track_id, ann.frame))
            if not np.array_equal(order, np.arange(n)):
                ann = ann.take(order)
        return ann

    def take(self, index) -> Annotations:
        """Rows selected by a boolean mask or an index array (a new object)."""
        return Annotations(
            frame=self.frame[index],
            track_id=self.track_id[index],
            boxes=self.boxes[index],
            category=self.category[index],
            score=self.score[index],
            truncation=self.truncation[index],
            occlusion=self.occlusion[index],
        )

    def in_frame(self, frame: int) -> Annotations:
        """The rows of one 1-based frame (binary search on the sorted ``frame`` column)."""
        lo, hi = np.searchsorted(self.frame, [frame, frame + 1])
        return self.take(slice(int(lo), int(hi)))

    def boxes_xyxy(self) -> np.ndarray:
        """(N, 4) float32 ``x1, y1, x2, y2`` in image pixels."""
        b = self.boxes.copy()
        b[:, 2:] += b[:, :2]
        return b

    def equals(self, other: Annotations) -> bool:
        """Exact equality of every column."""
        return all(
            np.array_equal(getattr(self, k), getattr(other, k))
            for k in ("frame", "track_id", "boxes", "category", "score", "truncation", "occlusion")
        )


@dataclass(frozen=True)
class Sequence:
    """One video of a data set.

    Attributes:
        name: sequence name (``uav0000086_00000_v``, ``M0101``, ``MOT17-09``).
        format: the reader that produced it (``visdrone``, ``uavdt``, ``mot``, ...).
        num_frames: number of frames; frames are numbered 1..num_frames.
        image_size: ``(width, height)`` in pixels, or None when no image could be read.
        frame_paths: the image file of each frame, ``frame_paths[f - 1]`` for frame f; empty
            when the sequence was loaded without images (annotations only).
        annotations: the object boxes (ignored regions excluded).
        ignore: ignored regions, same columns (VisDrone category 0 and 11 rows, UAVDT
            ``_gt_ignore.txt``, MOT rows with flag 0 are *not* moved here).
        detections: public detections (MOTChallenge ``det/det.txt``) when present.
        frame_rate: frames per second when the format records it.
    """

    name: str
    format: str
    num_frames: int
    image_size: tuple[int, int] | None
    frame_paths: tuple[Path, ...]
    annotations: Annotations
    ignore: Annotations = field(default_factory=Annotations.empty)
    detections: Annotations | None = None
    frame_rate: float | None = None

    def __len__(self) -> int:
        return self.num_frames

    @property
    def has_images(self) -> bool:
        return len(self.frame_paths) > 0

    def frame_path(self, frame: int) -> Path:
        """The image of a 1-based frame number."""
        if not 1 <= frame <= len(self.frame_paths):
            raise IndexError(f"{self.name}: frame {frame} outside 1..{len(self.frame_paths)}")
        return self.frame_paths[frame - 1]

    def read_frame(self, frame: int, reduce: int = 1) -> np.ndarray:
        """The image of a 1-based frame as (H, W, 3) uint8 BGR (grey-scale and RGBA converted).

        Args:
            frame: 1-based frame number.
            reduce: decode at 1/``reduce`` of the size (1, 2, 4 or 8; OpenCV's reduced JPEG
                decode), for a caller that shrinks the image at least that much anyway.

        Raises:
            DataError: the file is missing, empty, truncated or not an image, or its size is
                not ``image_size`` (the first frame's): a sequence has one frame size.
        """
        from stcmot.data.io import read_image

        path = self.frame_path(frame)
        image = read_image(path, reduce=reduce)
        if reduce > 1 and self.image_size is not None:
            w, h = self.image_size
            if (image.shape[1], image.shape[0]) != (-(-w // reduce), -(-h // reduce)):
                image = read_image(path)  # the full-size frame names the sizes in the error
                check_frame_size(image, self.image_size, path, self.name)
            return image
        check_frame_size(image, self.image_size, path, self.name)
        return image


def check_frame_size(
    image: np.ndarray, size: tuple[int, int] | None, path: Path, sequence: str
) -> None:
    """Raise :class:`~stcmot.errors.DataError` when ``image`` is not ``size`` ``(w, h)``."""
    if size is None or (image.shape[1], image.shape[0]) == tuple(size):
        return
    from stcmot.errors import DataError

    raise DataError(
        f"sequence {sequence}: frame is {image.shape[1]}x{image.shape[0]} but the sequence's "
        f"first frame is {size[0]}x{size[1]}; every frame of a sequence must have the same size",
        file=path,
    )


def to_annotations(
    table,
    *,
    category: str | np.ndarray | int = 1,
    score: str | np.ndarray | float | None = None,
    truncation: str | np.ndarray | int | None = None,
    occlusion: str | np.ndarray | float | None = None,
    track_id: str | int = "id",
) -> Annotations:
    """Build :class:`Annotations` from a box table (``frame, id, left, top, width, height``,
    a :class:`stcmot.data.io.Table`).

    Each of the other columns is a column name, an (N,) array, a constant, or None for the
    data model's default (score 1, truncation and occlusion -1).
    """
    n = len(table)

    def column(spec):
        if spec is None:
            return None
        if isinstance(spec, str):
            return table.col(spec)
        arr = np.asarray(spec)
        return np.broadcast_to(arr, (n,)) if arr.ndim == 0 else arr

    ids = column(track_id)
    boxes = np.stack([table.col(k) for k in ("left", "top", "width", "height")], axis=1)
    return Annotations.from_arrays(
        frame=table.col("frame"),
        track_id=ids,
        boxes=boxes.reshape(n, 4),
        category=column(category),
        score=column(score),
        truncation=column(truncation),
        occlusion=column(occlusion),
    )
