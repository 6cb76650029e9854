"""The tracker contract: :class:`Tracker` (``update(detections, frame=None)``, ``reset()``; what a
subclass implements and what it gets is in its docstring), the options every tracker has
(:class:`TrackerOptions`), :class:`Tracks`, and the shared machinery (input checks, per-class
pools, ids, CMC)."""

from __future__ import annotations

import dataclasses
import inspect
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from stcmot.detections import Detections
from stcmot.errors import StcmotError

__all__ = [
    "Tracker",
    "TrackerOptions",
    "Tracks",
    "TrackStore",
    "InvalidDetectionsWarning",
    "as_detections",
]


_F32_MAX = float(np.finfo(np.float32).max)


class InvalidDetectionsWarning(UserWarning):
    """Some input detections were dropped (non-finite values or non-positive width/height)."""


@dataclass(frozen=True)
class Tracks:
    """The tracks a tracker reports for one frame.

    Attributes:
        boxes: (M, 4) float32 ``x1, y1, x2, y2`` in image pixels.
        ids: (M,) int64 track ids, 1-based, unique within one tracker instance.
        scores: (M,) float32 score of the detection last matched to each track.
        classes: (M,) int64 class of the track.
        det_index: (M,) int64 row of this frame's input detections each track was matched to
            (-1 for a track reported without a detection in this frame).
    """

    boxes: np.ndarray
    ids: np.ndarray
    scores: np.ndarray
    classes: np.ndarray
    det_index: np.ndarray

    def __len__(self) -> int:
        return int(self.ids.shape[0])

    @classmethod
    def empty(cls) -> Tracks:
        return cls(
            np.zeros((0, 4), np.float32),
            np.zeros(0, np.int64),
            np.zeros(0, np.float32),
            np.zeros(0, np.int64),
            np.zeros(0, np.int64),
        )

    @classmethod
    def concat(cls, parts: list[Tracks]) -> Tracks:
        if not parts:
            return cls.empty()
        return cls(*(np.concatenate([getattr(p, f) for p in parts]) for f in cls._fields()))

    @staticmethod
    def _fields() -> tuple[str, ...]:
        return ("boxes", "ids", "scores", "classes", "det_index")

    def take(self, index) -> Tracks:
        return Tracks(*(getattr(self, f)[index] for f in self._fields()))

    def as_array(self) -> np.ndarray:
        """(M, 8) float64 ``x1, y1, x2, y2, track_id, score, class, det_index``."""
        return np.concatenate(
            [
                self.boxes.astype(np.float64),
                self.ids[:, None].astype(np.float64),
                self.scores[:, None].astype(np.float64),
                self.classes[:, None].astype(np.float64),
                self.det_index[:, None].astype(np.float64),
            ],
            axis=1,
        )


def as_detections(detections) -> tuple[Detections, np.ndarray]:
    """Validate one frame's input; return the usable detections and their input rows.

    Args:
        detections: a :class:`~stcmot.detections.Detections`, or an (N, 6) array ``x1, y1, x2,
            y2, score, class`` / (N, 5) without class (class 0), or an empty array or list.

    Returns:
        ``(dets, index)``: the valid detections (boxes float32, scores float32, classes int64)
        and ``index`` (K,) int64, their rows in the input.

    This is the one place the trackers' input policy lives: rows with a NaN or infinite value
    (box, score, class or embedding; also values beyond float32, which become infinite), or a
    non-positive width or height (``x2 <= x1`` or ``y2 <= y1``), are dropped with an
    :class:`InvalidDetectionsWarning`; a wrongly shaped input raises
    :class:`~stcmot.errors.StcmotError`. Boxes outside the image are kept: a tracker does not
    know the image size.
    """
    if isinstance(detections, Detections):
        dets = detections
        n = len(dets)
        with np.errstate(over="ignore", invalid="ignore"):  # too large for float32: inf, dropped
            boxes = (
                np.asarray(dets.boxes, np.float32).reshape(-1, 4)
                if n
                else np.zeros((0, 4), np.float32)
            )
            scores = np.asarray(dets.scores, np.float32).reshape(-1)
            classes = np.asarray(dets.classes).reshape(-1).astype(np.int64)
            emb = None if dets.embeddings is None else np.asarray(dets.embeddings, np.float32)
        if boxes.shape[0] != n or scores.shape[0] != n or classes.shape[0] != n:
            raise StcmotError(
                f"Detections arrays disagree: boxes {np.shape(dets.boxes)}, scores "
                f"{np.shape(dets.scores)}, classes {np.shape(dets.classes)}"
            )
        if emb is not None:
            if emb.ndim != 2 or emb.shape[0] != n:
                raise StcmotError(f"embeddings must be (N, D) with N = {n}, got {emb.shape}")
        finite = np.isfinite(boxes).all(1) & np.isfinite(scores)
        if emb is not None:
            finite &= np.isfinite(emb).all(1)
        dets = Detections(boxes, scores, classes, emb)
    else:
        arr = np.asarray(detections, dtype=np.float64)
        if arr.size == 0:
            return Detections.empty(), np.zeros(0, np.int64)
        if arr.ndim != 2 or arr.shape[1] not in (5, 6):
            raise StcmotError(
                "detections must be a Detections or an (N, 6) array x1, y1, x2, y2, score, class "
                f"(or (N, 5) without class), got shape {arr.shape}"
            )
        # finite, and within float32 (the trackers' dtype; larger values would become inf)
        finite = (np.abs(arr) <= _F32_MAX).all(1)  # NaN compares False
        safe = arr if finite.all() else np.where(finite[:, None], arr, 0.0)  # no NaN cast to int
        dets = Detections.from_array(safe)
        finite &= np.isfinite(dets.scores)  # NaN for a class that is not an integer
    b = dets.boxes
    valid = finite & (b[:, 2] > b[:, 0]) & (b[:, 3] > b[:, 1])
    index = valid.nonzero()[0].astype(np.int64, copy=False)
    if len(index) < len(valid):
        bad = np.flatnonzero(~valid)
        warnings.warn(
            f"dropped {len(bad)} of {len(valid)} detections with non-finite values or "
            f"non-positive width/height (input rows {bad[:5].tolist()}"
            f"{'...' if len(bad) > 5 else ''})",
            InvalidDetectionsWarning,
            stacklevel=3,
        )
        dets = dets.take(index)
    return dets, index


class TrackStore:
    """The live tracks of one pool as a struct of arrays: each column has one row per track."""

    def __init__(self, **columns: np.ndarray) -> None:
        self._cols = {k: np.asarray(v) for k, v in columns.items()}

    def __len__(self) -> int:
        return len(next(iter(self._cols.values())))

    def __getitem__(self, name: str) -> np.ndarray:
        return self._cols[name]

    def __setitem__(self, name: str, value: np.ndarray) -> None:
        self._cols[name] = value

    def append(self, **columns: np.ndarray) -> None:
        """Add rows; every column must be given."""
        if set(columns) != set(self._cols):
            raise KeyError(f"columns {sorted(columns)} != {sorted(self._cols)}")
        for k, v in columns.items():
            old = self._cols[k]
            v = np.asarray(v, dtype=old.dtype)
            self._cols[k] = v.copy() if len(old) == 0 else np.concatenate([old, v])

    def keep(self, index: np.ndarray) -> None:
        """Keep only the rows ``index`` (a boolean mask or row indices), in that order."""
        self._cols = {k: v[index] for k, v in self._cols.items()}


@dataclass(frozen=True)
class TrackerOptions:
    """The options every tracker has, declared once: a tracker's ``__init__`` takes them as
    ``**options`` and passes them to ``super().__init__``; its signature lists them (see
    :class:`Tracker`), so recipes and ``tracker.k=v`` overrides are checked against them.

    Args:
        per_class: one independent track pool per class (a detection is only associated with
            tracks of its own class); ids stay unique across classes. When False, classes are
            ignored in association and a track reports its last matched detection's class.
        cmc: camera motion compensation, ``"none"`` (default), ``"sparse"`` or ``"ecc"`` (see
            :mod:`stcmot.trackers.cmc`), a dict of :class:`~stcmot.trackers.cmc.CameraMotion`
            arguments, or an object with ``estimate(frame, boxes)`` and ``reset()``. Needs the
            frame in :meth:`Tracker.update`.
        min_box_area: report only tracks with box area > this (pixels^2); None: all. Filters
            the output only (official STCMOT/FairMOT writers use 200; MOT17 ByteTrack 100).
        max_aspect_ratio: report only tracks with width/height <= this; None: all (ByteTrack's
            MOT17 value 1.6 deletes about a quarter of UAVDT vehicles; do not use it for UAV).
        class_vote: with one pool (``per_class=False``), a track reports the class with the
            largest sum of detection scores over the detections it was matched to while
            reported, instead of its last detection's class: a vehicle the detector calls a
            car in most frames and a van in a few stays a car (a class-wise evaluation counts
            every flip as a miss and a false positive). Needs ``per_class=False``.
    """

    per_class: bool = False
    cmc: Any = "none"
    min_box_area: float | None = None
    max_aspect_ratio: float | None = None
    class_vote: bool = False

    def __post_init__(self) -> None:
        if self.class_vote and self.per_class:
            raise StcmotError(
                "class_vote needs one pool for all classes (per_class=False): with per-class "
                "pools a track only ever sees one class"
            )


def _with_options(init: Callable[..., None]) -> None:
    """Show the :class:`TrackerOptions` in the signature of an ``__init__`` that takes them as
    ``**options``: keyword-only parameters with their defaults, in place of ``**options``, so
    that ``inspect.signature(cls)`` (the registry's parameter check and did-you-mean, IDE help)
    lists every option, the tracker's own and the base ones."""
    sig = inspect.signature(init)
    params = list(sig.parameters.values())
    var = [p for p in params if p.kind is inspect.Parameter.VAR_KEYWORD]
    if not var:  # the tracker declares (or ignores) the options itself
        return
    fields = dataclasses.fields(TrackerOptions)
    clash = sorted({f.name for f in fields} & set(sig.parameters))
    if clash:
        raise TypeError(
            f"{init.__qualname__} declares the base option(s) {', '.join(clash)}: take them "
            "through **options (TrackerOptions) instead"
        )
    base = [
        inspect.Parameter(
            f.name, inspect.Parameter.KEYWORD_ONLY, default=f.default, annotation=f.type
        )
        for f in fields
    ]
    init.__signature__ = sig.replace(parameters=[p for p in params if p not in var] + base)


class Tracker:
    """Base class of every tracker: one interface, per-class pools, per-instance ids.

    **The subclass contract.** A tracker is a subclass registered with
    ``@TRACKERS.register("name")`` in one module of ``stcmot/trackers/`` (found there by
    itself) or of a package that declares an entry point. It implements:

    * ``__init__(self, <own options with defaults>, **options)``: store its own options
      (validated: raise :class:`~stcmot.errors.StcmotError` on a bad value) and call
      ``super().__init__(**options)`` with the :class:`TrackerOptions`, declared once there
      (it ends with :meth:`reset`: set first what an overridden ``reset`` reads). The
      signature then lists every option, own and base, for recipes and the CLI.
    * :meth:`_new_pool`: an empty :class:`TrackStore`, one column per piece of track state.
    * :meth:`_step` ``(pool, dets, warp) -> Tracks``: one frame for one pool. ``dets`` are
      this pool's valid detections; ``Tracks.det_index`` indexes them; new ids come from
      :meth:`_new_ids`; ``warp`` is the (2, 3) camera motion of this frame or None (apply it
      to the states with :func:`~stcmot.trackers.cmc.warp_states`).
    * optionally :meth:`_validate` (refuse detections it cannot use, e.g. no embeddings) and
      :meth:`reset` (calling ``super().reset()``) for state outside the pools.

    The base gives: :meth:`update` (input checks and the drop policy of
    :func:`as_detections`, the frame counter ``frame_id``, camera motion, the per-class pools
    with ids unique across classes, ``det_index`` mapped back to input rows, ``class_vote``,
    the output filters, tracks sorted by id), :meth:`reset` (frame 1, id 1, no tracks), per-
    instance ids (:meth:`_new_ids`; two instances never share a counter), :attr:`num_tracks`.
    Association goes through :mod:`stcmot.trackers.matching` (:func:`~.matching.assign`,
    :class:`~.matching.PairwiseIoU`), which hides the dense/sparse speed switch.

    Args:
        **options: the :class:`TrackerOptions` (``per_class``, ``cmc``, ``min_box_area``,
            ``max_aspect_ratio``, ``class_vote``).
    """

    state_layout = "xyah"  # informational: the Kalman state layout the tracker warps with CMC

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "__init__" in cls.__dict__:
            _with_options(cls.__init__)

    def __init__(self, **options: Any) -> None:
        from stcmot.trackers.cmc import make_cmc

        unknown = sorted(set(options) - {f.name for f in dataclasses.fields(TrackerOptions)})
        if unknown:
            raise TypeError(f"{type(self).__name__}() has no option {unknown[0]!r}")
        self.options = TrackerOptions(**options)
        self.per_class = bool(self.options.per_class)
        self.class_vote = bool(self.options.class_vote)
        self.cmc = make_cmc(self.options.cmc)
        self.min_box_area = self.options.min_box_area
        self.max_aspect_ratio = self.options.max_aspect_ratio
        self.reset()

    # -- public contract ----------------------------------------------------------------------
    def reset(self) -> None:
        """Forget every track; the next frame is frame 1 and the next id is 1."""
        self.frame_id = 0
        self._next_id = 1
        self._pools: dict[int, TrackStore] = {}
        # class_vote: score sums, one row per track id (row = id), one column per class value
        self._votes = np.zeros((0, 0))
        self._vote_values = np.zeros(0, np.int64)  # the class value of each column, sorted
        if self.cmc is not None:
            self.cmc.reset()

    def update(self, detections, frame: np.ndarray | None = None) -> Tracks:
        """Advance one frame.

        Args:
            detections: this frame's detections, a :class:`~stcmot.detections.Detections` or an
                (N, 6) array ``x1, y1, x2, y2, score, class`` ((N, 5): class 0; empty: no
                detections). Call it for every frame, empty ones included.
            frame: the (H, W, 3) BGR image; needed only with camera motion compensation.

        Returns:
            The reported tracks of this frame, sorted by id; ``det_index`` refers to rows of
            ``detections``.
        """
        dets, index = as_detections(detections)
        self._validate(dets)
        self.frame_id += 1
        warp = None
        if self.cmc is not None:
            if frame is None:
                raise StcmotError("camera motion compensation needs the frame: update(dets, frame)")
            warp = self.cmc.estimate(frame, dets.boxes)
        if not self.per_class:  # one pool, every detection
            pool = self._pools.get(0)
            if pool is None:
                pool = self._pools[0] = self._new_pool()
            tracks = self._step(pool, dets, warp)
            if self.class_vote and len(tracks):
                tracks = self._vote(tracks, dets)
            if len(index) and index[-1] != len(index) - 1:  # rows were dropped: input rows
                local = tracks.det_index
                mapped = np.where(local >= 0, index[np.clip(local, 0, None)], -1)
                tracks = Tracks(
                    tracks.boxes, tracks.ids, tracks.scores, tracks.classes, mapped.astype(np.int64)
                )
            return self._filter_output(tracks)
        keys = sorted(set(self._pools) | set(np.unique(dets.classes).tolist()))
        parts = []
        for key in keys:
            sel = (dets.classes == key).nonzero()[0]
            pool = self._pools.get(key)
            if pool is None:
                pool = self._pools[key] = self._new_pool()
            out = self._step(pool, dets.take(sel), warp)
            local = out.det_index
            mapped = np.where(
                local >= 0, index[sel[np.clip(local, 0, None)]] if len(sel) else -1, -1
            )
            parts.append(
                Tracks(out.boxes, out.ids, out.scores, out.classes, mapped.astype(np.int64))
            )
            if len(pool) == 0:
                del self._pools[key]
        tracks = Tracks.concat(parts)
        return self._filter_output(tracks)

    @property
    def num_tracks(self) -> int:
        """Tracks held in memory (reported, unconfirmed and lost) over all pools."""
        return sum(len(p) for p in self._pools.values())

    # -- helpers for subclasses ---------------------------------------------------------------
    def _new_ids(self, n: int) -> np.ndarray:
        ids = np.arange(self._next_id, self._next_id + n, dtype=np.int64)
        self._next_id += n
        return ids

    def _validate(self, dets: Detections) -> None:
        """Raise StcmotError when the tracker cannot use these detections."""

    def _new_pool(self) -> TrackStore:
        raise NotImplementedError

    def _step(self, pool: TrackStore, dets: Detections, warp: np.ndarray | None) -> Tracks:
        """One frame for one pool; ``Tracks.det_index`` indexes ``dets``."""
        raise NotImplementedError

    def _vote(self, tracks: Tracks, dets: Detections) -> Tracks:
        """Add this frame's matched detections to the score sums of their tracks; return the
        tracks with each one's class of largest sum (its own class where it has no votes)."""
        hit = np.flatnonzero(tracks.det_index >= 0)
        cls = dets.classes[tracks.det_index[hit]]
        values = self._vote_values
        if len(cls) and not np.isin(cls, values).all():  # a class value not seen before
            values = np.union1d(values, cls)
            grown = np.zeros((len(self._votes), len(values)))
            grown[:, np.searchsorted(values, self._vote_values)] = self._votes
            self._votes, self._vote_values = grown, values
        if len(self._votes) < self._next_id:  # ids are 1.._next_id - 1: one row each
            rows = max(self._next_id, 2 * len(self._votes))
            grown = np.zeros((rows, len(values)))
            grown[: len(self._votes)] = self._votes
            self._votes = grown
        if len(hit):  # ids are unique within a frame: no repeated (row, column)
            cols = np.searchsorted(values, cls)
            self._votes[tracks.ids[hit], cols] += dets.scores[tracks.det_index[hit]]
        if not len(values):
            return tracks
        votes = self._votes[tracks.ids]  # (M, C)
        voted = np.where(votes.max(1) > 0, values[votes.argmax(1)], tracks.classes)
        return Tracks(tracks.boxes, tracks.ids, tracks.scores, voted, tracks.det_index)

    def _filter_output(self, tracks: Tracks) -> Tracks:
        if self.min_box_area is None and self.max_aspect_ratio is None:
            ids = tracks.ids
            if len(ids) < 2 or (ids[1:] > ids[:-1]).all():  # one pool's rows: already by id
                return tracks
            return tracks.take(np.argsort(ids, kind="stable"))
        b = tracks.boxes.astype(np.float64)
        w, h = b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]
        keep = np.ones(len(tracks), bool)
        if self.min_box_area is not None:
            keep &= w * h > self.min_box_area
        if self.max_aspect_ratio is not None:
            keep &= w <= self.max_aspect_ratio * h
        return tracks.take(np.flatnonzero(keep)[np.argsort(tracks.ids[keep], kind="stable")])

    def __repr__(self) -> str:
        return f"{type(self).__name__}(frame_id={self.frame_id}, tracks={self.num_tracks})"


_with_options(Tracker.__init__)
