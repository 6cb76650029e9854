"""The tracking loop: every frame of a sequence through the model and the tracker, and the
result files of many sequences (what :func:`stcmot.track.track`, its worker processes and
validation tracking run; :mod:`stcmot.track` re-exports these names)."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from stcmot.data.sources import Source
from stcmot.detections import Detections
from stcmot.errors import DataError, StcmotError

__all__ = [
    "SequenceResult",
    "track_source",
    "run_tracking",
    "build_tracker",
    "categories_of",
]


# -- the tracking loop -------------------------------------------------------------------------
@dataclass
class SequenceResult:
    """The tracks of one sequence, one row per box."""

    name: str
    frames: np.ndarray  # (N,)
    ids: np.ndarray
    boxes_xywh: np.ndarray  # (N, 4)
    scores: np.ndarray
    classes: np.ndarray  # category ids written to the file
    num_frames: int
    seconds: float
    embeddings: np.ndarray | None = None  # (N, D) when the model gave them
    skipped: tuple[int, ...] = ()  # bad frames stepped without detections (--bad-frames skip)
    num_detections: int = 0  # what the model (or the detection file) gave, over all frames
    best_score: float = 0.0  # the highest detection score of the sequence
    # the detections before tracking (keep_detections), as written: (K, 7) frame, left, top,
    # width, height, score, category
    detections: np.ndarray | None = None

    def as_results(self, format: str = "visdrone"):
        """The rows as the ``<seq>.txt`` file of ``format`` holds them (boxes rounded as
        written), an :class:`stcmot.eval.Results` for :func:`stcmot.eval.evaluate`."""
        from stcmot.eval.results import as_written

        return as_written(
            self.frames, self.ids, self.boxes_xywh, self.scores, self.classes, format=format
        )


def track_source(
    src: Source,
    tracker,
    net=None,
    *,
    categories: np.ndarray | None = None,
    progress: bool = True,
    keep_embeddings: bool = False,
    keep_detections: bool = False,
    on_frame=None,
) -> SequenceResult:
    """Step every frame 1..N of one sequence through the model (optional) and the tracker
    (``on_frame()`` is called after each frame: a progress display elsewhere).

    A bad frame (in ``src.skip``, or failing to read when ``src.bad_frames`` is ``skip``) is
    not given to the model; the tracker steps through it without detections (with the last
    good image, for camera motion compensation), or not at all before the first good frame.
    """
    tracker.reset()
    if net is not None:
        net.reset()
    rows: list[np.ndarray] = []
    embs: list[np.ndarray] = []
    kept: list[np.ndarray] = []  # keep_detections
    skipped: list[int] = []
    frame_iter = src.frames() if _is_generator(src.frames) else None  # videos are read in order
    bar = _progress(src, progress)
    start = time.perf_counter()
    f = 0
    last = None  # the last good image
    emb_dim = None  # the model's embedding size, for the empty detections of a bad frame
    n_dets, best = 0, 0.0
    # every frame 1..num_frames; a video until its decoder stops (its count is an estimate)
    while frame_iter is not None or f < src.num_frames:
        image = None
        if net is not None or src.frames is not None:
            if frame_iter is not None:
                image = next(frame_iter, None)
                if image is None:
                    break  # the video ended
            else:
                image = _read(src, f + 1)
        f += 1
        if image is None and (net is not None or src.frames is not None):  # a bad frame
            skipped.append(f)
            if last is not None:  # nothing to carry before the first good frame
                tracks = tracker.update(Detections.empty(emb_dim), last)
                if len(tracks):
                    a = tracks.as_array()
                    rows.append(np.column_stack([np.full(len(a), f), a]))
                    if keep_embeddings and emb_dim is not None:
                        embs.append(np.zeros((len(a), emb_dim), np.float32))
            _tick(bar, on_frame)
            continue
        last = image
        if net is not None:
            dets = net.step(image)
        else:
            dets = Detections.from_array(src.detections.get(f, np.zeros((0, 6))))
        if dets.embeddings is not None:
            emb_dim = dets.embeddings.shape[1]
        if len(dets):
            n_dets += len(dets)
            best = max(best, float(np.nanmax(dets.scores, initial=0.0)))
            if keep_detections:
                kept.append(
                    np.column_stack([np.full(len(dets), f), dets.boxes, dets.scores, dets.classes])
                )
        tracks = tracker.update(dets, image)
        if len(tracks):
            a = tracks.as_array()  # (M, 8) x1,y1,x2,y2,id,score,class,det_index
            rows.append(np.column_stack([np.full(len(a), f), a]))
            if keep_embeddings and dets.embeddings is not None:
                idx = a[:, 7].astype(np.int64)
                e = np.zeros((len(a), dets.embeddings.shape[1]), np.float32)
                e[idx >= 0] = dets.embeddings[idx[idx >= 0]]
                embs.append(e)
        _tick(bar, on_frame)
    seconds = time.perf_counter() - start
    if bar is not None:
        bar.close()
    if f == 0 and frame_iter is not None:
        raise DataError("video has no decodable frames", file=src.path)
    r = np.concatenate(rows) if rows else np.zeros((0, 9))
    xywh, cls = written_boxes(r[:, 1:5], r[:, 7], categories)
    detections = None
    if keep_detections:
        k = np.concatenate(kept) if kept else np.zeros((0, 7))
        k_xywh, k_cls = written_boxes(k[:, 1:5], k[:, 6], categories)
        detections = np.column_stack([k[:, 0], k_xywh, k[:, 5], k_cls])
    return SequenceResult(
        src.name,
        r[:, 0].astype(np.int64),
        r[:, 5].astype(np.int64),
        xywh,
        r[:, 6],
        cls,
        f,
        seconds,
        np.concatenate(embs) if embs else None,
        tuple(skipped),
        n_dets,
        best,
        detections,
    )


def written_boxes(xyxy: np.ndarray, classes: np.ndarray, categories: np.ndarray | None):
    """Boxes and classes as result files hold them: (N, 4) ``x1, y1, x2, y2`` to ``left, top,
    width, height``, and class indices to the data set's categories (when given)."""
    b = np.asarray(xyxy, dtype=np.float64).reshape(-1, 4)
    cls = np.asarray(classes).astype(np.int64)
    if categories is not None and len(cls):
        cls = categories[cls]
    return np.concatenate([b[:, :2], b[:, 2:] - b[:, :2]], axis=1), cls


def no_tracks_reason(res: SequenceResult, *, with_model: bool) -> str | None:
    """Why a sequence got no tracks, when it got none (else None): the detector gave nothing,
    or the tracker kept what it gave out."""
    if len(res.ids) or not res.num_frames:
        return None
    if res.num_detections == 0:
        if not with_model:
            return "0 tracks: the detection file has no rows for this sequence"
        return (
            "0 tracks because the model detected nothing above model.decode.score_threshold in "
            f"{res.num_frames} frames: a checkpoint of a short or failed fit? (a short fit "
            "detects nothing yet; see docs/troubleshooting.md, 'A fit that does not learn')"
        )
    weak = (
        f"0 tracks from {res.num_detections} detection{'s' if res.num_detections != 1 else ''} "
        f"(best score {res.best_score:.2f}): "
        "too weak for the tracker to start a track (its thresholds: tracker.*)"
    )
    if not with_model:
        return weak
    return f"{weak}; a checkpoint of a short fit scores this low (train longer)"


def _video_frames(src: Source, skipped: set[int]):
    """The images of the video file: a skipped frame shows the last good one darkened (grey
    before the first good frame)."""
    last = None
    pending = 0  # skipped frames before the first good one
    for f in range(1, src.num_frames + 1):
        if f in skipped:
            if last is None:
                pending += 1
            else:
                yield last // 2
            continue
        image = src.frames(f)
        for _ in range(pending):
            yield np.full_like(image, 128)
        pending = 0
        last = image
        yield image


def _read(src: Source, f: int) -> np.ndarray | None:
    """Frame ``f`` of ``src``, or None for a bad frame it may skip."""
    if f in src.skip:
        return None
    try:
        return src.frames(f)
    except DataError as exc:
        if src.bad_frames != "skip":
            raise
        print(f"stcmot: {exc.one_line()}: skipped (--bad-frames skip)", file=sys.stderr)
        return None


def _tick(bar, on_frame) -> None:
    if bar is not None:
        bar.update(1)
    if on_frame is not None:
        on_frame()


# the fewest tracked boxes (of two identities or more) whose nearest-neighbour accuracy is
# printed as a number
MIN_SEPARATION_BOXES = 20


def _plot_embeddings(src: Source, res: SequenceResult, path: Path) -> float | None:
    """The embedding picture of a tracked sequence: coloured by ground-truth identity (each
    tracked box's matched GT id) with the nearest-neighbour GT-identity accuracy when the
    source has ground truth, else by track id. Returns the accuracy (None without GT or with
    fewer than :data:`MIN_SEPARATION_BOXES` boxes of two identities: then the picture says so)."""
    from stcmot.render import embedding_plot, matched_gt_ids, nearest_neighbour_accuracy

    ann = src.annotations
    if ann is None or len(ann) == 0:
        embedding_plot(res.embeddings, res.ids, path)
        return None
    objects = (ann.track_id > 0) & (ann.category > 0)
    gt_ids = matched_gt_ids(
        res.frames, res.boxes_xywh, ann.frame[objects], ann.track_id[objects], ann.boxes[objects]
    )
    acc, n = nearest_neighbour_accuracy(res.embeddings, gt_ids)
    k = len(np.unique(gt_ids[gt_ids >= 0]))
    if n < MIN_SEPARATION_BOXES or k < 2:  # a share of 3 boxes says nothing: say so instead
        acc = None
        note = (
            f"too few to measure how embeddings separate identities ({n} boxes, {k} "
            f"identities; needs {MIN_SEPARATION_BOXES} boxes of 2 or more)"
        )
    else:
        note = (
            f"nearest-neighbour GT-identity accuracy {100 * acc:.1f} % ({n} boxes, {k} identities)"
        )
    embedding_plot(res.embeddings, gt_ids, path, label="ground-truth id", note=note)
    print(f"{src.name}: embeddings: {note} -> {path}", file=sys.stderr)
    return acc


def _is_generator(fn) -> bool:
    import inspect

    return inspect.isgeneratorfunction(fn)


def _progress(src: Source, enabled: bool):
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        return None
    return tqdm(total=src.num_frames, desc=src.name, unit="frame", leave=False, file=sys.stderr)


def build_tracker(spec: Any):
    from stcmot.trackers import TRACKERS

    return TRACKERS.build(spec)


def categories_of(recipe: dict) -> np.ndarray:
    """Class index -> the data set category written to result files (first of each group)."""
    groups = recipe["data"]["classes"]
    return np.array([g[0] if isinstance(g, list) else g for g in groups], dtype=np.int64)


def run_tracking(
    sources: list[Source],
    tracker_spec: Any,
    out_dir,
    *,
    net=None,
    categories: np.ndarray | None = None,
    fmt: str = "visdrone",
    resume: bool = False,
    progress: bool = True,
    video: bool | str = False,
    on_frame=None,
    quiet: bool = False,
    save_detections=None,
) -> list[SequenceResult]:
    """Track every source and write ``<out_dir>/<seq>.txt`` for each (atomically).

    ``out_dir`` may be a callable that makes the folder: it is called once the first sequence
    has been tracked, so a run that fails at once leaves nothing behind. With ``video``, each
    sequence also gets ``<seq>.mp4`` (boxes, ids, trails), ``<seq>_strip.png`` (sample frames)
    and, with a model, ``<seq>_embeddings.png`` (the identities' embeddings projected to 2-D);
    ``video`` may name the codec (:data:`stcmot.render.VIDEO_CODECS`; True: ``auto``).
    ``on_frame``: called after each frame; ``quiet``: no line per sequence (a worker's parent
    prints them). ``save_detections``: a folder for the model's detections before tracking,
    ``<seq>.txt`` per sequence in the VisDrone layout with id -1 (what ``--detections`` reads
    back: another tracker on the same boxes, without the model).
    """
    if video and any(src.frames is None for src in sources):
        raise StcmotError(
            "--video needs the images: track with --source (detection files have none)"
        )
    from stcmot.eval.results import write_results

    tracker = build_tracker(tracker_spec)
    done = []
    folder = None if callable(out_dir) else Path(out_dir)
    for src in sources:
        if resume and folder is not None and (folder / f"{src.name}.txt").is_file():
            print(
                f"{src.name}: done already, skipped ({folder / f'{src.name}.txt'})", file=sys.stderr
            )
            continue
        res = track_source(
            src,
            tracker,
            net,
            categories=categories,
            progress=progress,
            keep_embeddings=video,
            keep_detections=save_detections is not None,
            on_frame=on_frame,
        )
        if folder is None:
            folder = Path(out_dir())
        target = folder / f"{src.name}.txt"
        for stale in folder.glob(f".{src.name}.txt.*.tmp"):  # what a killed run left half-written
            stale.unlink(missing_ok=True)
        write_results(
            target, res.frames, res.ids, res.boxes_xywh, res.scores, res.classes, format=fmt
        )
        if save_detections is not None and res.detections is not None:
            d = res.detections
            write_results(
                Path(save_detections) / f"{src.name}.txt",
                d[:, 0].astype(np.int64),
                np.full(len(d), -1),
                d[:, 1:5],
                d[:, 5],
                d[:, 6].astype(np.int64),
                format="visdrone",
            )
        codec = None
        if video:
            from stcmot.render import render_sequence

            images = (
                src.frames() if _is_generator(src.frames) else _video_frames(src, set(res.skipped))
            )
            codec = render_sequence(
                images,
                res.num_frames,
                res.frames,
                res.ids,
                res.boxes_xywh,
                folder / f"{src.name}.mp4",
                folder / f"{src.name}_strip.png",
                codec=video if isinstance(video, str) else "auto",
            )
            if res.embeddings is not None and len(res.embeddings):
                _plot_embeddings(src, res, folder / f"{src.name}_embeddings.png")
        fps = res.num_frames / res.seconds if res.seconds > 0 else float("inf")
        if not quiet:
            how = f" ({net.describe()})" if hasattr(net, "describe") else ""
            n = len(res.skipped)
            bad = f", {n} bad frame{'s' if n != 1 else ''} skipped" if n else ""
            shown = f"; video {src.name}.mp4 ({codec})" if codec else ""
            print(
                f"{src.name}: {res.num_frames} frames{bad}, {len(np.unique(res.ids))} tracks, "
                f"{fps:.1f} frames/s{how} -> {target}{shown}",
                file=sys.stderr,
            )
            why = no_tracks_reason(res, with_model=net is not None)
            if why:
                print(f"stcmot: note: {src.name}: {why}", file=sys.stderr)
        done.append(res)
    return done
