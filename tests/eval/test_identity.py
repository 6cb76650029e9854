"""IDF1 by global assignment: hand cases, brute force over assignments, TrackEval parity."""

from __future__ import annotations

import contextlib
import io
import itertools

import numpy as np
import pytest

from stcmot.eval.identity import identity


def arrays(rows):
    a = np.asarray(rows, np.float64).reshape(-1, 6)
    a = a[np.lexsort((a[:, 1], a[:, 0]))]
    return a[:, 0].astype(np.int64), a[:, 1].astype(np.int64), a[:, 2:]


def ident(gt, hyp, **kw):
    return identity(*arrays(gt), *arrays(hyp), **kw)


def test_perfect_and_empty():
    rows = [(t, i, 20 * i, 0, 10, 10) for t in range(1, 4) for i in range(3)]
    r = ident(rows, rows)
    assert (r.idtp, r.idfp, r.idfn) == (9, 0, 0)
    r = ident(rows, [])
    assert (r.idtp, r.idfp, r.idfn) == (0, 0, 9)
    r = ident([], rows)
    assert (r.idtp, r.idfp, r.idfn) == (0, 9, 0)


def test_global_beats_greedy():
    # GT a overlaps track X in 3 frames and Y in 2; GT b overlaps only X in 3 frames. Greedy
    # (a-X first) gives 3 + 0; the global assignment a-Y, b-X gives 2 + 3 = 5.
    gt, hyp = [], []
    for t in range(1, 4):
        gt.append((t, 1, 0, 0, 10, 10))
        gt.append((t + 3, 2, 100, 0, 10, 10))
        hyp.append((t, 7, 0, 0, 10, 10))
        hyp.append((t + 3, 7, 100, 0, 10, 10))
    for t in (4, 5):
        gt.append((t, 1, 0, 0, 10, 10))
        hyp.append((t, 8, 0, 0, 10, 10))
    r = ident(gt, hyp)
    assert r.idtp == 5
    assert (r.idfn, r.idfp) == (len(gt) - 5, len(hyp) - 5)


def test_num_pred_override_counts_every_row():
    rows = [(1, 1, 0, 0, 10, 10)]
    r = ident(rows, rows, num_pred=3)
    assert (r.idtp, r.idfp) == (1, 2)


def brute_force_idtp(gt, hyp) -> int:
    g = arrays(gt)
    h = arrays(hyp)
    gids, hids = np.unique(g[1]).tolist(), np.unique(h[1]).tolist()
    overlap = np.zeros((len(gids), len(hids)), int)
    for (fg, ig, bg), (fh, ih, bh) in itertools.product(zip(*g, strict=True), zip(*h, strict=True)):
        if fg != fh:
            continue
        x1, y1 = max(bg[0], bh[0]), max(bg[1], bh[1])
        x2 = min(bg[0] + bg[2], bh[0] + bh[2])
        y2 = min(bg[1] + bg[3], bh[1] + bh[3])
        inter = max(0.0, x2 - x1) * max(0.0, y2 - y1)
        iou = inter / (bg[2] * bg[3] + bh[2] * bh[3] - inter)
        if iou >= 0.5:
            overlap[gids.index(ig), hids.index(ih)] += 1
    best = 0
    small, large = (overlap, False) if len(gids) <= len(hids) else (overlap.T, True)
    for perm in itertools.permutations(range(small.shape[1]), small.shape[0]):
        best = max(best, sum(small[i, j] for i, j in enumerate(perm)))
    return best


def random_case(seed, n_gt=4, n_hyp=5, n_frames=8):
    rng = np.random.default_rng(seed)
    gt, hyp = [], []
    for t in range(1, n_frames + 1):
        for k in range(n_gt):
            if rng.random() < 0.8:
                gt.append((t, k + 1, 15.0 * k, 0, 20, 20))
        used = set()
        for _ in range(rng.integers(0, n_hyp)):
            hid = int(rng.integers(1, n_hyp + 1))
            if hid in used:
                continue
            used.add(hid)
            k = int(rng.integers(0, n_gt))
            hyp.append((t, hid, 15.0 * k + rng.uniform(-4, 4), 0, 20, 20))
    return gt, hyp


@pytest.mark.parametrize("seed", range(12))
def test_equals_brute_force(seed):
    gt, hyp = random_case(seed)
    assert ident(gt, hyp).idtp == brute_force_idtp(gt, hyp)


@pytest.mark.parametrize("seed", range(6))
def test_equals_trackeval_identity(seed):
    pytest.importorskip("trackeval")
    with contextlib.redirect_stdout(io.StringIO()):
        from trackeval.metrics import Identity

    from stcmot.eval.hota import trackeval_data
    from stcmot.eval.protocols import Stream

    gt, hyp = random_case(100 + seed, n_gt=6, n_hyp=9, n_frames=30)
    ours = ident(gt, hyp)
    te = Identity({"PRINT_CONFIG": False}).eval_sequence(
        trackeval_data(Stream("s", "c", *arrays(gt), *arrays(hyp)))
    )
    assert (ours.idtp, ours.idfp, ours.idfn) == (te["IDTP"], te["IDFP"], te["IDFN"])


def test_many_ids_use_components():
    # 3000 GT tracks, each covered by two tracks (one per frame): 3000 small components.
    gt, hyp = [], []
    for k in range(3000):
        f, x = 2 * (k // 10) + 1, 30.0 * (k % 10)  # 10 objects per frame
        gt += [(f, k, x, 0, 20, 20), (f + 1, k, x, 0, 20, 20)]
        hyp += [(f, 10_000 + k, x, 0, 20, 20), (f + 1, 20_000 + k, x, 0, 20, 20)]
    r = ident(gt, hyp)
    assert r.idtp == 3000  # each GT id keeps one of its two tracks
