"""HOTA (Luiten et al. 2021) by TrackEval's own metric class, on the protocol's preprocessed units.

HOTA is **not** part of the VisDrone or UAVDT toolkits: it is reported next to the official
numbers for comparison with recent papers, computed by ``trackeval.metrics.HOTA`` (an optional
dependency, ``pip install 'stcmot[eval]'``) on exactly the streams the CLEAR and identity
measures score. Units are combined by TrackEval's ``combine_sequences`` (summed counts, i.e.
detection-weighted over classes, like the other metrics).
"""

from __future__ import annotations

import contextlib
import io

import numpy as np

from stcmot.errors import StcmotError
from stcmot.eval.clear import matching_pairs
from stcmot.eval.protocols import Stream

__all__ = ["available", "trackeval_data", "hota_unit", "combine", "summary"]


def available() -> bool:
    """Whether TrackEval can be imported."""
    try:
        _metrics()
    except StcmotError:
        return False
    return True


def _metrics():
    try:
        # TrackEval prints an "Error importing BURST" line on import; keep stdout clean.
        with contextlib.redirect_stdout(io.StringIO()):
            from trackeval import metrics
    except ImportError as exc:
        raise StcmotError(
            "HOTA needs TrackEval (pip install 'stcmot[eval]', or trackeval --no-deps)"
        ) from exc
    return metrics


def trackeval_data(stream: Stream) -> dict:
    """The ``data`` dict TrackEval's ``eval_sequence`` takes, for one unit.

    Timesteps are frames 1..``stream.num_frames``; ids are renumbered 0..K-1; similarity is
    IoU (xywh, no +1), the same IoU the CLEAR matcher uses; the tracker side is the CLEAR
    hypotheses ``hyp_*`` (unique (frame, id)).
    """
    hf, hid, hbox = stream.hyp_frame, stream.hyp_id, stream.hyp_box
    gf, gid, gbox = stream.gt_frame, stream.gt_id, stream.gt_box
    g_ids, g_num = np.unique(gid, return_inverse=True)[1].reshape(-1), len(np.unique(gid))
    t_ids, t_num = np.unique(hid, return_inverse=True)[1].reshape(-1), len(np.unique(hid))
    pg, ph, piou = matching_pairs(gf, gbox, hf, hbox, min_iou=0.0, inclusive=False)
    pair_frame = gf[pg]
    n = stream.num_frames
    gt_ids, tracker_ids, sims = [], [], []
    g_bounds = np.searchsorted(gf, np.arange(1, n + 2))  # (n+1,) row ranges per frame
    h_bounds = np.searchsorted(hf, np.arange(1, n + 2))
    p_bounds = np.searchsorted(pair_frame, np.arange(1, n + 2))
    for t in range(n):
        g0, g1 = g_bounds[t], g_bounds[t + 1]
        h0, h1 = h_bounds[t], h_bounds[t + 1]
        p0, p1 = p_bounds[t], p_bounds[t + 1]
        sim = np.zeros((g1 - g0, h1 - h0))  # (n_gt, n_tracker) IoU
        sim[pg[p0:p1] - g0, ph[p0:p1] - h0] = piou[p0:p1]
        gt_ids.append(g_ids[g0:g1])
        tracker_ids.append(t_ids[h0:h1])
        sims.append(sim)
    return {
        "num_timesteps": n,
        "num_gt_ids": g_num,
        "num_tracker_ids": t_num,
        "num_gt_dets": len(gf),
        "num_tracker_dets": len(hf),
        "gt_ids": gt_ids,
        "tracker_ids": tracker_ids,
        "similarity_scores": sims,
    }


def hota_unit(stream: Stream) -> dict:
    """TrackEval's HOTA result dict (arrays over the 19 alpha thresholds) for one unit."""
    metrics = _metrics()
    return metrics.HOTA().eval_sequence(trackeval_data(stream))


def combine(results: list[dict]) -> dict | None:
    """Combine unit results by TrackEval's ``combine_sequences`` (None for no units)."""
    if not results:
        return None
    metrics = _metrics()
    return metrics.HOTA().combine_sequences({str(i): r for i, r in enumerate(results)})


def summary(result: dict | None) -> tuple[float | None, float | None, float | None]:
    """(HOTA, DetA, AssA) in percent, averaged over alpha as TrackEval reports them."""
    if result is None:
        return None, None, None
    return tuple(100.0 * float(np.mean(result[k])) for k in ("HOTA", "DetA", "AssA"))
