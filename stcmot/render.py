"""Pictures of tracking results: an MP4 with boxes, ids and short trails (H.264 or VP9, which
browsers play, where the installed OpenCV can write them), a PNG strip of sample frames, and a
2-D projection of the tracked identities' embeddings (as the paper's Fig. 1)."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from stcmot._io import atomic_write_bytes


def id_colors(ids: np.ndarray) -> np.ndarray:
    """(N,) track ids -> (N, 3) uint8 BGR colours, stable per id (golden-ratio hues)."""
    import cv2

    if np.size(ids) == 0:  # a frame without tracks (OpenCV refuses an empty image)
        return np.zeros((0, 3), np.uint8)
    hue = (np.asarray(ids, np.float64) * 0.618033988749895 % 1.0 * 179).astype(np.uint8)
    hsv = np.stack([hue, np.full_like(hue, 220), np.full_like(hue, 255)], axis=-1)[
        None
    ]  # (1, N, 3)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)[0]


def draw_frame(
    image: np.ndarray,
    boxes_xywh: np.ndarray,
    ids: np.ndarray,
    trails: dict[int, list],
    trail_length: int = 20,
) -> np.ndarray:
    """A copy of ``image`` with each track's box, id and the last ``trail_length`` centres."""
    import cv2

    out = image.copy()
    colors = id_colors(ids)
    for (x, y, w, h), tid, c in zip(boxes_xywh, ids, colors, strict=True):
        color = tuple(int(v) for v in c)
        p1, p2 = (int(round(x)), int(round(y))), (int(round(x + w)), int(round(y + h)))
        cv2.rectangle(out, p1, p2, color, 1, cv2.LINE_AA)
        cv2.putText(
            out,
            str(int(tid)),
            (p1[0], max(p1[1] - 2, 8)),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.35,
            color,
            1,
            cv2.LINE_AA,
        )
        trail = trails.setdefault(int(tid), [])
        trail.append((int(round(x + w / 2)), int(round(y + h / 2))))
        del trail[:-trail_length]
        if len(trail) > 1:
            cv2.polylines(out, [np.array(trail, np.int32)], False, color, 1, cv2.LINE_AA)
    return out


# --video codecs, in the order ``auto`` tries them: (OpenCV fourcc, name said to the user).
# opencv-python-headless's FFmpeg has no H.264 encoder (its avc1 asks for a hardware one), but
# VP9 (libvpx) in MP4, which Chrome, Firefox and Edge play; MPEG-4 Part 2 is the last resort
# (players such as VLC only, but about 100x faster to write than VP9).
VIDEO_CODECS = {
    "h264": ("avc1", "H.264"),
    "vp9": ("vp09", "VP9"),
    "mp4v": ("mp4v", "MPEG-4 Part 2"),
}
_CODEC_WORKS: dict[str, bool] = {}


@contextlib.contextmanager
def _quiet_opencv():
    """OpenCV's messages off while a codec is tried (a missing H.264 encoder prints half a
    dozen error lines before the writer reports that it did not open)."""
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # FFmpeg's own, read at first use
    import cv2

    logging = cv2.utils.logging
    before = logging.getLogLevel()
    logging.setLogLevel(logging.LOG_LEVEL_SILENT)
    try:
        yield
    finally:
        logging.setLogLevel(before)


def open_video_writer(path: str | os.PathLike, fps: float, size: tuple[int, int], codec="auto"):
    """A ``cv2.VideoWriter`` on ``path`` for frames of ``size`` (W, H) and the codec's key in
    :data:`VIDEO_CODECS`.

    ``codec``: ``auto`` (the first of :data:`VIDEO_CODECS` this OpenCV can write: H.264, else
    VP9, else MPEG-4 Part 2) or one of its keys.

    Raises:
        StcmotError: a codec this OpenCV cannot write, or an unknown one.
    """
    import cv2

    from stcmot.errors import StcmotError

    if codec != "auto" and codec not in VIDEO_CODECS:
        raise StcmotError(
            f"--video-codec {codec!r}: expected auto or one of {', '.join(VIDEO_CODECS)}"
        )
    order = list(VIDEO_CODECS) if codec == "auto" else [codec]
    for key in order:
        if _CODEC_WORKS.get(key) is False:
            continue
        fourcc = cv2.VideoWriter_fourcc(*VIDEO_CODECS[key][0])
        with _quiet_opencv():
            writer = cv2.VideoWriter(str(path), cv2.CAP_FFMPEG, fourcc, fps, tuple(size))
        _CODEC_WORKS[key] = writer.isOpened()
        if writer.isOpened():
            return writer, key
        writer.release()
        Path(path).unlink(missing_ok=True)
    raise StcmotError(
        f"--video-codec {codec}: this OpenCV cannot write "
        + (VIDEO_CODECS[codec][1] if codec != "auto" else "any of " + ", ".join(VIDEO_CODECS))
        + (" (--video-codec auto picks one it can)" if codec != "auto" else ""),
        file=path,
    )


def check_video_codec(codec: str = "auto") -> str:
    """The :data:`VIDEO_CODECS` key that ``codec`` writes on this machine (``auto``: the first
    that works), tried on a small file.

    Raises:
        StcmotError: an unknown codec, or one this OpenCV cannot write.
    """
    import tempfile

    with tempfile.TemporaryDirectory(prefix="stcmot-codec-") as tmp:
        writer, key = open_video_writer(Path(tmp) / "probe.mp4", 30.0, (64, 64), codec)
        writer.release()
    return key


def _check_video(tmp: Path, target: Path, written: int) -> None:
    """OpenCV's writer reports no write error (a full disk leaves a file without its index):
    the finished file must open and hold the frames written, else the write failed."""
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # FFmpeg's "moov atom not found"
    import cv2

    cap = cv2.VideoCapture(str(tmp))
    count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) if cap.isOpened() else 0
    cap.release()
    if count != written:
        import errno
        import shutil

        free = shutil.disk_usage(tmp.parent).free
        if free < 1 << 20:  # the writer keeps no errno: a (nearly) full disk is the usual cause
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(target))
        raise OSError(
            errno.EIO, f"video not written completely ({count} of {written} frames)", str(target)
        )


def render_sequence(
    images: Iterable[np.ndarray],
    num_frames: int,
    frames: np.ndarray,
    ids: np.ndarray,
    boxes_xywh: np.ndarray,
    video_path: str | os.PathLike | None = None,
    strip_path: str | os.PathLike | None = None,
    *,
    fps: float = 30.0,
    strip_frames: int = 4,
    codec: str = "auto",
) -> str | None:
    """Write an MP4 of a tracked sequence and/or a PNG strip of ``strip_frames`` sample frames;
    return the video's codec name (None without a video).

    ``images`` yields the sequence's BGR frames 1..num_frames in order; ``codec`` is
    :func:`open_video_writer`'s.

    Both files are written to a temporary name and renamed when complete.
    """
    import cv2

    order = np.argsort(frames, kind="stable")
    frames, ids, boxes_xywh = frames[order], ids[order], boxes_xywh[order]
    starts = np.searchsorted(frames, np.arange(1, num_frames + 2))
    samples = set(
        np.linspace(1, num_frames, min(strip_frames, num_frames)).round().astype(int).tolist()
    )
    strip, trails, writer, tmp, used = [], {}, None, None, None
    try:
        for f, image in zip(
            range(1, num_frames + 1), images, strict=False
        ):  # a video may end early
            lo, hi = starts[f - 1], starts[f]
            img = draw_frame(image, boxes_xywh[lo:hi], ids[lo:hi], trails)
            if video_path is not None:
                if writer is None:
                    video_path = Path(video_path)
                    video_path.parent.mkdir(parents=True, exist_ok=True)
                    tmp = video_path.with_name(f".{video_path.stem}.tmp{video_path.suffix}")
                    h, w = img.shape[:2]
                    writer, key = open_video_writer(tmp, fps, (w, h), codec)
                    used = VIDEO_CODECS[key][1]
                    written = 0
                writer.write(img)
                written += 1
            if strip_path is not None and f in samples:
                cv2.putText(
                    img,
                    f"frame {f}",
                    (4, 14),
                    cv2.FONT_HERSHEY_SIMPLEX,
                    0.45,
                    (255, 255, 255),
                    1,
                    cv2.LINE_AA,
                )
                strip.append(img)
        if writer is not None:
            writer.release()
            writer = None
            _check_video(tmp, video_path, written)
            os.replace(tmp, video_path)
    finally:
        if writer is not None:
            writer.release()
        if tmp is not None and Path(tmp).exists():
            Path(tmp).unlink()
    if strip_path is not None and strip:
        height = min(s.shape[0] for s in strip)
        row = np.concatenate(
            [cv2.resize(s, (int(s.shape[1] * height / s.shape[0]), height)) for s in strip], 1
        )
        ok, data = cv2.imencode(".png", row)
        if ok:
            atomic_write_bytes(strip_path, data.tobytes())
    return used


def project_embeddings(embeddings: np.ndarray, method: str = "auto") -> tuple[np.ndarray, str]:
    """(N, D) embeddings -> (N, 2) points: t-SNE when scikit-learn is installed and asked
    (``auto`` uses it for up to 5000 points), PCA otherwise."""
    x = np.asarray(embeddings, np.float64)
    if method in ("auto", "tsne") and len(x) > 3:
        try:
            from sklearn.manifold import TSNE

            if method == "tsne" or len(x) <= 5000:
                perplexity = float(min(30, max(2, (len(x) - 1) // 3)))
                return TSNE(2, perplexity=perplexity, init="pca", random_state=0).fit_transform(
                    x
                ), "t-SNE"
        except ImportError:
            if method == "tsne":
                raise
    if len(x) < 2:  # nothing to project (a model that found nothing): no mean of nothing
        return np.zeros((len(x), 2)), "PCA"
    x = x - x.mean(0)
    _, _, vt = np.linalg.svd(x, full_matrices=False)
    return x @ vt[:2].T, "PCA"


def matched_gt_ids(
    frames: np.ndarray,
    boxes_xywh: np.ndarray,
    gt_frames: np.ndarray,
    gt_ids: np.ndarray,
    gt_boxes_xywh: np.ndarray,
    iou: float = 0.5,
) -> np.ndarray:
    """The ground-truth identity of each tracked box: per frame, the one-to-one assignment of
    largest total IoU (at least ``iou``); -1 for a box matched to no ground truth.

    Args:
        frames, boxes_xywh: (N,) and (N, 4) the tracked boxes.
        gt_frames, gt_ids, gt_boxes_xywh: (G,), (G,) and (G, 4) the ground truth.
    """
    from scipy.optimize import linear_sum_assignment

    out = np.full(len(frames), -1, np.int64)
    if len(frames) == 0 or len(gt_frames) == 0:
        return out

    def xyxy(b):
        b = np.asarray(b, np.float64)
        return np.concatenate([b[:, :2], b[:, :2] + b[:, 2:]], axis=1)

    hyp, gt = xyxy(boxes_xywh), xyxy(gt_boxes_xywh)
    order, gorder = np.argsort(frames, kind="stable"), np.argsort(gt_frames, kind="stable")
    fs = np.asarray(frames)[order]
    gfs = np.asarray(gt_frames)[gorder]
    for f in np.unique(fs):  # one small IoU matrix per frame, vectorized inside
        hi = order[np.searchsorted(fs, f) : np.searchsorted(fs, f, "right")]
        gi = gorder[np.searchsorted(gfs, f) : np.searchsorted(gfs, f, "right")]
        if len(gi) == 0:
            continue
        a, b = hyp[hi][:, None], gt[gi][None]
        inter = np.clip(
            np.minimum(a[..., 2:], b[..., 2:]) - np.maximum(a[..., :2], b[..., :2]), 0, None
        ).prod(-1)
        union = (a[..., 2:] - a[..., :2]).prod(-1) + (b[..., 2:] - b[..., :2]).prod(-1) - inter
        m = np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)
        rows, cols = linear_sum_assignment(-m)
        ok = m[rows, cols] >= iou
        out[hi[rows[ok]]] = np.asarray(gt_ids)[gi[cols[ok]]]
    return out


def nearest_neighbour_accuracy(embeddings: np.ndarray, labels: np.ndarray) -> tuple[float, int]:
    """How well the embeddings separate identities: the share of boxes whose nearest other box
    (cosine similarity) has the same label, over the boxes whose label has at least two boxes
    (labels < 0 are left out). Returns ``(accuracy in [0, 1], boxes counted)``; NaN when none."""
    x = np.asarray(embeddings, np.float64)
    y = np.asarray(labels)
    keep = y >= 0
    x, y = x[keep], y[keep]
    uniq, counts = np.unique(y, return_counts=True)
    counted = np.isin(y, uniq[counts >= 2])
    if counted.sum() == 0:
        return float("nan"), 0
    x = x / np.maximum(np.linalg.norm(x, axis=1, keepdims=True), 1e-12)
    sim = x @ x.T  # (N, N)
    np.fill_diagonal(sim, -np.inf)
    nearest = sim.argmax(axis=1)
    hits = y[nearest] == y
    return float(hits[counted].mean()), int(counted.sum())


def embedding_plot(
    embeddings: np.ndarray,
    ids: np.ndarray,
    path: str | os.PathLike,
    *,
    method: str = "auto",
    size: int = 640,
    max_ids: int = 30,
    label: str = "track id",
    note: str = "",
) -> str:
    """A PNG scatter of the embeddings of the ``max_ids`` most frequent ``ids`` (negative ids
    left out), one colour per id; ``label`` says what the ids are (``track id`` or
    ``ground-truth id``), ``note`` is written under the title (a separation measure).

    Returns the projection used (``PCA`` or ``t-SNE``).
    """
    import cv2

    ids = np.asarray(ids)
    valid = ids >= 0
    uniq, counts = np.unique(ids[valid], return_counts=True)
    keep_ids = uniq[np.argsort(-counts, kind="stable")[:max_ids]]
    keep = valid & np.isin(ids, keep_ids)
    pts, name = project_embeddings(embeddings[keep], method)
    canvas = np.full((size, size, 3), 255, np.uint8)
    if len(pts):
        lo, hi = pts.min(0), pts.max(0)
        xy = ((pts - lo) / np.maximum(hi - lo, 1e-9) * (size - 60) + 40).astype(np.int32)
        for (x, y), c in zip(xy, id_colors(ids[keep]), strict=True):
            cv2.circle(canvas, (int(x), int(y)), 3, tuple(int(v) for v in c), -1, cv2.LINE_AA)
    lines = [f"{name} of ReID embeddings, {len(keep_ids)} identities, coloured by {label}"]
    if note:
        lines.append(note)
    for i, text in enumerate(lines):
        cv2.putText(
            canvas,
            text,
            (10, 16 + 16 * i),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.4,
            (0, 0, 0),
            1,
            cv2.LINE_AA,
        )
    ok, data = cv2.imencode(".png", canvas)
    if ok:
        atomic_write_bytes(path, data.tobytes())
    return name


def training_curves(
    run: str | os.PathLike, path: str | os.PathLike | None = None, *, size=(9.0, 6.0)
) -> Path:
    """A PNG of a fit run's curves from its ``logs/version_*/metrics.csv`` (every version, so
    a resumed run is one curve): the training loss terms by step, the validation losses and
    scores by epoch. Needs matplotlib (``pip install -e ".[plot]"``).

    Returns the PNG's path (default ``<run>/curves.png``).

    Raises:
        StcmotError: no metrics.csv, or matplotlib is missing.
    """
    import csv

    from stcmot.errors import StcmotError

    run = Path(run)
    files = sorted(run.glob("logs/version_*/metrics.csv"))
    if not files:
        raise StcmotError("no logs/version_*/metrics.csv in the run folder", file=run)
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise StcmotError('training curves need matplotlib: pip install -e ".[plot]"') from None
    rows = []
    for f in files:
        with open(f, newline="") as fh:
            rows += list(csv.DictReader(fh))

    def series(key: str, by: str):
        pts = [
            (float(r[by]), float(r[key]))
            for r in rows
            if r.get(key) not in (None, "") and r.get(by) not in (None, "")
        ]
        return np.array(pts).reshape(-1, 2)

    train_keys = sorted({k for r in rows for k in r if k.startswith("train/") and r[k] != ""})
    score_keys = [
        k
        for k in ("val/f1", "val/precision", "val/recall", "val/mAP_50")
        if any(r.get(k) for r in rows)
    ]
    track_keys = [k for k in ("val/MOTA", "val/IDF1") if any(r.get(k) for r in rows)]
    loss_keys = [k for k in ("val/loss", "val/hm", "val/wh") if any(r.get(k) for r in rows)]
    fig, axes = plt.subplots(2, 2, figsize=size)
    panels = [
        (axes[0, 0], train_keys, "step", "training losses"),
        (axes[0, 1], loss_keys, "epoch", "validation losses"),
        (axes[1, 0], score_keys, "epoch", "validation detection (0..1)"),
        (axes[1, 1], track_keys, "epoch", "validation tracking (%)"),
    ]
    validated = bool(loss_keys or score_keys)
    for ax, keys, by, title in panels:
        drawn = 0
        for k in keys:
            pts = series(k, by)
            if len(pts):
                ax.plot(pts[:, 0], pts[:, 1], marker="." if by == "epoch" else None, label=k)
                drawn += 1
        ax.set_title(title)
        ax.set_xlabel(by)
        if drawn:  # where the lines leave room, half transparent over them otherwise
            ax.legend(fontsize=7, loc="best", framealpha=0.6)
            if title.startswith("validation detection"):  # scores in [0, 1]
                ax.set_ylim(-0.02, 1.02)
            if by == "epoch":  # whole epochs, a lone one in the middle
                from matplotlib.ticker import MaxNLocator

                lo, hi = ax.get_xlim()
                if hi - lo < 2:
                    mid = round((lo + hi) / 2)
                    ax.set_xlim(mid - 1, mid + 1)
                    ax.set_xticks([mid - 1, mid, mid + 1])
                else:
                    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        else:  # an empty panel says why
            why = (
                "not tracked during validation (eval.track_every_n_epochs)"
                if title.startswith("validation tracking") and validated
                else "no validation in this run (no data.val, or it ended before one)"
                if title.startswith("validation")
                else "nothing logged: fewer steps than trainer.log_every_n_steps"
            )
            ax.text(0.5, 0.5, why, ha="center", va="center", fontsize=8, color="0.4",
                    wrap=True, transform=ax.transAxes)  # fmt: skip
            ax.set_xticks([])
            ax.set_yticks([])
    fig.suptitle(f"{run.name}: training curves")
    fig.tight_layout()
    out = Path(path) if path is not None else run / "curves.png"
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    atomic_write_bytes(out, buf.getvalue())
    return out
