"""The devkit CLEAR matcher: pair search, IoU, matching rules, and parity with TrackEval's CLEAR
where the semantics agree (docs/evaluation.md)."""

from __future__ import annotations

import contextlib
import io
import itertools

import numpy as np
import pytest

from stcmot.eval.clear import box_iou, clear_mot, frame_pairs, matching_pairs, overlap_pairs


def arrays(rows):
    """rows: (frame, id, x, y, w, h) -> sorted (frame, id, box) arrays."""
    a = np.asarray(rows, np.float64).reshape(-1, 6)
    order = np.lexsort((a[:, 1], a[:, 0]))
    a = a[order]
    return a[:, 0].astype(np.int64), a[:, 1].astype(np.int64), a[:, 2:]


def clear(gt_rows, hyp_rows):
    return clear_mot(*arrays(gt_rows), *arrays(hyp_rows))


def test_frame_pairs_matches_brute_force_across_chunks():
    rng = np.random.default_rng(1)
    a = np.sort(rng.integers(1, 30, 200))
    b = np.sort(rng.integers(1, 30, 150))
    expected = {(i, j) for i in range(len(a)) for j in range(len(b)) if a[i] == b[j]}
    for chunk in (1, 7, 1000, 10**9):
        got = [
            (int(i), int(j))
            for ia, ib in frame_pairs(a, b, chunk=chunk)
            for i, j in zip(ia, ib, strict=True)
        ]
        assert len(got) == len(expected) and set(got) == expected
        assert got == sorted(got)  # ordered by a row, then b row


def _all_pairs(gf, gb, hf, hb, min_iou, inclusive):
    """matching_pairs by brute force: IoU of every same-frame pair."""
    out = []
    for ia, ib in frame_pairs(gf, hf):
        iou = box_iou(gb[ia], hb[ib])
        ok = (1.0 - iou) <= (1.0 - min_iou) if inclusive else iou > min_iou
        out += list(zip(ia[ok].tolist(), ib[ok].tolist(), iou[ok].tolist(), strict=True))
    return sorted(out)


@pytest.mark.parametrize("seed", range(40))
def test_the_x_sweep_finds_the_same_pairs_as_all_pairs(seed):
    # matching_pairs only computes the IoU of pairs whose x ranges can overlap (overlap_pairs):
    # it must find exactly the pairs of the brute force, in the same order, for any boxes
    rng = np.random.default_rng(seed)
    n, m, frames = int(rng.integers(1, 60)), int(rng.integers(1, 60)), int(rng.integers(1, 5))
    gf = np.sort(rng.integers(1, frames + 1, n))
    hf = np.sort(rng.integers(1, frames + 1, m))
    gb = np.c_[rng.uniform(-50, 200, (n, 2)), rng.uniform(-5, 80, (n, 2))]  # some w, h < 0
    hb = gb[rng.integers(0, n, m)] + rng.normal(0, 5, (m, 4))
    if seed % 3 == 0:  # ties on the sort key
        gb[:, 0], hb[:, 0] = np.round(gb[:, 0] / 10) * 10, np.round(hb[:, 0] / 10) * 10
    if seed % 5 == 0:  # one very wide box and a zero-width one
        hb[0, 2], hb[-1, 2] = 400.0, 0.0
    for min_iou, inclusive in [(0.5, True), (0.0, False), (0.0, True), (0.2, False)]:
        gi, hi, iou = matching_pairs(gf, gb, hf, hb, min_iou=min_iou, inclusive=inclusive)
        got = list(zip(gi.tolist(), hi.tolist(), iou.tolist(), strict=True))
        assert got == _all_pairs(gf, gb, hf, hb, min_iou, inclusive)


def test_overlap_pairs_falls_back_to_all_pairs_for_huge_or_non_finite_boxes():
    f = np.array([1, 1, 2])
    a = np.array([[0, 0, 10, 10], [1e13, 0, 5, 5], [3, 3, 4, 4]], float)
    b = np.array([[0, 0, 10, 10], [np.inf, 0, 5, 5], [3, 3, 4, 4]], float)
    for boxes in (a, b):
        got = {
            (int(i), int(j))
            for ia, ib in overlap_pairs(f, boxes, f, boxes)
            for i, j in zip(ia, ib, strict=True)
        }
        assert got == {(0, 0), (0, 1), (1, 0), (1, 1), (2, 2)}  # every same-frame pair
    gi, hi, _ = matching_pairs(f, a, f, a)
    assert gi.tolist() == [0, 1, 2] and hi.tolist() == [0, 1, 2]


def test_box_iou_conventions():
    a = np.array([[0, 0, 10, 10], [0, 0, 10, 10], [0, 0, 0, 5], [0, 0, 10, 10]], float)
    b = np.array([[5, 0, 10, 10], [10, 0, 5, 5], [0, 0, 0, 5], [0, 0, 10, 10]], float)
    np.testing.assert_allclose(box_iou(a, b), [50 / 150, 0.0, 0.0, 1.0])  # no +1, x2 = x + w


def test_iou_exactly_half_is_a_match():
    g = arrays([(1, 1, 0, 0, 10, 10)])
    h = arrays([(1, 1, 0, 0, 10, 5)])  # IoU 0.5
    assert len(matching_pairs(g[0], g[2], h[0], h[2])[0]) == 1
    h2 = arrays([(1, 1, 0, 0, 10, 4.99)])
    assert len(matching_pairs(g[0], g[2], h2[0], h2[2])[0]) == 0


def test_perfect_tracking():
    rows = [(t, i, 10 * i, 0, 8, 8) for t in range(1, 6) for i in range(1, 4)]
    c = clear(rows, rows)
    assert (c.tp, c.fn, c.fp, c.idsw, c.mt, c.pt, c.ml, c.fm) == (15, 0, 0, 0, 3, 0, 0, 0)
    assert c.sum_iou == pytest.approx(15.0)


def test_previous_frame_match_is_kept_while_valid():
    # h1 matched at t1 stays matched at t2 although h2 fits better (IoU 1 vs 0.6).
    gt = [(1, 1, 0, 0, 100, 100), (2, 1, 0, 0, 100, 100)]
    hyp = [(1, 1, 0, 0, 100, 100), (2, 1, 0, 0, 100, 60), (2, 2, 0, 0, 100, 100)]
    c = clear(gt, hyp)
    assert (c.tp, c.fp, c.idsw) == (2, 1, 0)
    assert c.sum_iou == pytest.approx(1.6)


def test_switch_counted_once_and_fragmentation():
    gt = [(t, 1, 0, 0, 10, 10) for t in range(1, 7)]
    hyp = [(1, 5, 0, 0, 10, 10), (2, 5, 0, 0, 10, 10), (4, 6, 0, 0, 10, 10), (5, 6, 0, 0, 10, 10)]
    c = clear(gt, hyp)
    # matched at 1, 2, 4, 5: one gap (FM 1); partner changes 5 -> 6 at frame 4, GT present at 3.
    assert (c.tp, c.fn, c.idsw, c.fm) == (4, 2, 1, 1)
    # Ratio 4/6 and the results end (frame 5) before L_i = 6: the devkit puts it in no class.
    assert (c.mt, c.pt, c.ml) == (0, 0, 0)


@pytest.mark.parametrize("order", list(itertools.permutations([0, 1, 2])))
def test_ties_give_stable_counts(order):
    # Two identical hypotheses on one GT, a third far away: whichever is picked, counts agree.
    hyps = [(1, 10, 0, 0, 10, 10), (1, 20, 0, 0, 10, 10), (1, 30, 50, 50, 10, 10)]
    hyps += [(2, 10, 0, 0, 10, 10), (2, 20, 0, 0, 10, 10)]
    ids = [10, 20, 30]
    remap = {ids[k]: ids[order[k]] for k in range(3)}
    hyps = [(f, remap[i], *b) for f, i, *b in hyps]
    gt = [(1, 1, 0, 0, 10, 10), (2, 1, 0, 0, 10, 10)]
    c = clear(gt, hyps)
    assert (c.tp, c.fn, c.fp, c.idsw) == (2, 0, 3, 0)


def test_mt_pt_ml_exact_boundaries():
    # 10-frame GT tracks matched in 2, 8 and 9 frames; results reach the last frame.
    gt, hyp = [], []
    for gid, hits in ((1, 1), (2, 2), (3, 8), (4, 9)):
        for t in range(1, 11):
            gt.append((t, gid, 100 * gid, 0, 10, 10))
            if t <= hits:
                hyp.append((t, gid, 100 * gid, 0, 10, 10))
    hyp.append((10, 99, 900, 900, 5, 5))  # F = 10 >= L_i: the normal rule applies
    c = clear(gt, hyp)
    # ratios 0.1 ML, 0.2 PT, 0.8 PT (MT needs > 0.8), 0.9 MT
    assert (c.mt, c.pt, c.ml) == (1, 2, 1)


def test_empty_inputs():
    c = clear([], [(1, 1, 0, 0, 1, 1)])
    assert (c.tp, c.fp, c.fn, c.num_gt_tracks) == (0, 1, 0, 0)
    c = clear([(1, 1, 0, 0, 1, 1)], [])
    assert (c.tp, c.fp, c.fn, c.ml) == (0, 0, 1, 1)


# -- TrackEval parity ---------------------------------------------------------------------------
def trackeval_clear(gt_rows, hyp_rows):
    pytest.importorskip("trackeval")
    with contextlib.redirect_stdout(io.StringIO()):
        from trackeval.metrics import CLEAR

    from stcmot.eval.hota import trackeval_data
    from stcmot.eval.protocols import Stream

    g, h = arrays(gt_rows), arrays(hyp_rows)
    stream = Stream("s", "c", *g, *h)
    return CLEAR({"PRINT_CONFIG": False}).eval_sequence(trackeval_data(stream))


def separated_random_case(seed: int):
    """Objects far apart, every GT present in every frame, a non-empty hypothesis set in every
    frame: none of the documented divergences (S1 gaps, S3 cardinality, empty timesteps, S6
    early end) can occur, so devkit and TrackEval must agree on every count."""
    rng = np.random.default_rng(seed)
    n_obj, n_frames = 6, 40
    gt, hyp = [], []
    hyp_id = {k: 100 + k for k in range(n_obj)}
    next_id = 1000
    for t in range(1, n_frames + 1):
        for k in range(n_obj):
            x, y = 300.0 * k, 0.0
            gt.append((t, k + 1, x, y, 50, 50))
            if rng.random() < 0.15:
                continue  # missed
            if rng.random() < 0.05:
                hyp_id[k] = next_id  # identity switch
                next_id += 1
            jx, jy = rng.uniform(-12, 12, 2)
            hyp.append((t, hyp_id[k], x + jx, y + jy, 50, 50))
        hyp.append((t, 5000 + t % 3, 5000, 5000, 20, 20))  # an FP in every frame
    return gt, hyp


@pytest.mark.parametrize("seed", range(5))
def test_equal_to_trackeval_where_semantics_agree(seed):
    gt, hyp = separated_random_case(seed)
    ours = clear(gt, hyp)
    te = trackeval_clear(gt, hyp)
    assert (ours.tp, ours.fn, ours.fp) == (te["CLR_TP"], te["CLR_FN"], te["CLR_FP"])
    assert (ours.idsw, ours.fm) == (te["IDSW"], te["Frag"])
    assert (ours.mt, ours.pt, ours.ml) == (te["MT"], te["PT"], te["ML"])
    assert ours.sum_iou == pytest.approx(te["MOTP_sum"])


def test_trackeval_diverges_on_s1_and_s3_as_documented():
    # S1: TrackEval counts an ID switch across a GT gap; the devkit does not.
    gt = [(1, 1, 0, 0, 100, 100), (3, 1, 0, 0, 100, 100)]
    hyp = [(1, 10, 0, 0, 100, 100), (3, 11, 0, 0, 100, 100)]
    assert clear(gt, hyp).idsw == 0
    assert trackeval_clear(gt, hyp)["IDSW"] == 1
    # S3: TrackEval maximises the IoU sum (2 matches), the devkit the number of matches (3).
    gt = [(1, k + 1, 30 * k, 0, 100, 100) for k in range(3)]
    hyp = [(1, 11, 30, 0, 100, 100), (1, 12, 60, 0, 100, 100), (1, 13, 90, 0, 100, 100)]
    assert clear(gt, hyp).tp == 3
    assert trackeval_clear(gt, hyp)["CLR_TP"] == 2
