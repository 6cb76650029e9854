"""The synthetic cases S1-S13 of docs/evaluation.md, each with the official VisDrone toolkit outcome.

Provenance: the "official" column of docs/evaluation.md was measured by running the VisDrone
MOT toolkit (dropObjects, classEval, CLEAR_MOT_HUN, IDmeasures, evaluateBenchmark) under GNU
Octave 7.3. The set-ups below follow the table's descriptions; cases whose official outcome is
a crash (S11) test the library's documented choice instead.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from stcmot.errors import DataError
from stcmot.eval import evaluate

SEQ = "uav0000001_00000_v"
SIZE = {SEQ: (1000, 1000)}  # (W, H) of the imaginary frames, for the ignore mask
PED, CAR, VAN, BUS, PEOPLE = 1, 4, 5, 9, 2


def write_case(root: Path, gt: list[tuple], res: list[tuple] | None, raw: str | None = None):
    """A VisDrone split with one sequence; returns (gt root, results folder).

    gt rows: (frame, id, x, y, w, h, category); categories 0 and 11 get id 0 and score 0.
    res rows: (frame, id, x, y, w, h, category), written as ``f,id,x,y,w,h,1,cat,-1,-1``;
    ``raw`` replaces the result file's text.
    """
    ann = root / "gt" / "annotations"
    ann.mkdir(parents=True)
    lines = []
    for f, i, x, y, w, h, c in gt:
        score = 0 if c in (0, 11) else 1
        lines.append(f"{f},{0 if c in (0, 11) else i},{x},{y},{w},{h},{score},{c},0,0")
    (ann / f"{SEQ}.txt").write_text("\n".join(lines) + "\n")
    out = root / "res"
    out.mkdir()
    if raw is not None:
        (out / f"{SEQ}.txt").write_text(raw)
    elif res is not None:
        text = "".join(f"{f},{i},{x},{y},{w},{h},1,{c},-1,-1\n" for f, i, x, y, w, h, c in res)
        (out / f"{SEQ}.txt").write_text(text)
    return root / "gt", out


def run(tmp_path, gt, res=None, raw=None, **kwargs):
    g, r = write_case(tmp_path, gt, res, raw)
    return evaluate(g, r, "visdrone", image_sizes=SIZE, **kwargs)


BOX = (100, 100, 100, 100)


def test_s1_gt_gap_is_not_an_id_switch(tmp_path):
    # GT present in frames 1 and 3, absent in 2; the hypothesis id changes 10 -> 11.
    gt = [(1, 1, *BOX, CAR), (3, 1, *BOX, CAR)]
    res = [(1, 10, *BOX, CAR), (3, 11, *BOX, CAR)]
    m = run(tmp_path, gt, res).overall
    assert (m.idsw, m.fm, m.tp, m.fp, m.fn) == (0, 1, 2, 0, 0)


def test_s1_variant_with_a_detection_in_the_gap_frame(tmp_path):
    gt = [(1, 1, *BOX, CAR), (3, 1, *BOX, CAR), (2, 2, 600, 600, 50, 50, CAR)]
    res = [(1, 10, *BOX, CAR), (2, 12, 800, 800, 50, 50, CAR), (3, 11, *BOX, CAR)]
    m = run(tmp_path, gt, res).overall
    assert (m.idsw, m.fm, m.tp, m.fp, m.fn) == (0, 1, 2, 1, 1)


def test_s2_stale_pairing_is_not_re_established(tmp_path):
    # t1: GT-h10; t2: GT present, h10 absent, an unrelated FP; t3: h10 at IoU 0.6, h11 at 0.905.
    gt = [(t, 1, 0, 0, 100, 100, CAR) for t in (1, 2, 3)]
    res = [
        (1, 10, 0, 0, 100, 100, CAR),
        (2, 12, 500, 500, 50, 50, CAR),
        (3, 10, 0, 0, 100, 60, CAR),  # IoU 0.6
        (3, 11, 0, 0, 100, 90.5, CAR),  # IoU 0.905
    ]
    m = run(tmp_path, gt, res).overall
    assert m.idsw == 1  # h11 picked: lower 1 - IoU, no continuation from t2
    assert (m.tp, m.fp, m.fn) == (2, 2, 1)


def test_s2_variant_without_the_unrelated_detection(tmp_path):
    gt = [(t, 1, 0, 0, 100, 100, CAR) for t in (1, 2, 3)]
    res = [(1, 10, 0, 0, 100, 100, CAR), (3, 10, 0, 0, 100, 60, CAR), (3, 11, 0, 0, 100, 90.5, CAR)]
    m = run(tmp_path, gt, res).overall
    assert (m.idsw, m.tp, m.fp, m.fn, m.fm) == (1, 2, 1, 1, 1)


def test_s3_cardinality_first(tmp_path):
    # Boxes 100 wide, shifted by 30: IoU 70/130 = 0.538. hA = g2 and hB = g3 exactly, so the
    # max-IoU-sum assignment is {g2-hA, g3-hB} (2.0), the max-cardinality one 3 x 0.538.
    g = [(1, k + 1, 30 * k, 0, 100, 100, CAR) for k in range(3)]
    h = [
        (1, 11, 30, 0, 100, 100, CAR),
        (1, 12, 60, 0, 100, 100, CAR),
        (1, 13, 90, 0, 100, 100, CAR),
    ]
    m = run(tmp_path, g, h).overall
    assert (m.tp, m.fn, m.fp) == (3, 0, 0)
    assert m.motp == pytest.approx(100 * 70 / 130)
    assert round(m.motp, 2) == 53.85


def test_s4_class_absent_from_gt_is_skipped(tmp_path):
    gt = [(1, 1, *BOX, CAR)]
    res = [(1, 1, *BOX, CAR), (1, 2, 500, 500, 80, 80, BUS), (1, 3, 700, 700, 80, 80, BUS)]
    r = run(tmp_path, gt, res)
    assert r.overall.fp == 0
    assert list(r.per_class) == ["car"]


def test_s5_ignore_regions_and_the_half_inside_rule(tmp_path):
    gt = [
        (1, 0, 100, 100, 200, 200, 0),  # ignored region: mask rows/cols 100..300
        (1, 0, 600, 600, 100, 100, 11),  # "others": mask 600..700
        (1, 1, 150, 150, 50, 50, CAR),  # inside the region: dropped from GT
        (1, 2, 500, 100, 50, 50, CAR),  # outside: kept
    ]
    res = [
        (1, 1, 150, 150, 50, 50, CAR),  # on the dropped GT, inside: dropped
        (1, 2, 500, 100, 50, 50, CAR),  # TP
        (1, 3, 620, 620, 40, 40, CAR),  # inside "others": dropped
        (1, 4, 250, 150, 100, 20, CAR),  # columns 251..350, 50 of 100 in the mask: exactly 0.5
        (1, 5, 800, 100, 50, 50, CAR),  # unrelated: the one FP
    ]
    m = run(tmp_path, gt, res).overall
    assert (m.num_gt, m.tp, m.fp, m.fn) == (1, 1, 1, 0)


def test_s5_just_under_half_is_kept(tmp_path):
    gt = [(1, 0, 100, 100, 200, 200, 0), (1, 2, 500, 100, 50, 50, CAR)]
    res = [(1, 2, 500, 100, 50, 50, CAR), (1, 4, 251, 150, 100, 20, CAR)]  # 49 of 100 columns
    m = run(tmp_path, gt, res).overall
    assert m.fp == 1


@pytest.mark.parametrize(("extra_fp", "expected"), [(False, (1, 0, 0)), (True, (0, 1, 0))])
def test_s6_mt_boundary_depends_on_the_last_result_frame(tmp_path, extra_fp, expected):
    # GT for 5 frames, tracked in 4 (ratio 0.8): MT while the results end at frame 4, PT
    # when any result row (here an unrelated FP) reaches frame 5.
    gt = [(t, 1, *BOX, CAR) for t in range(1, 6)]
    res = [(t, 7, *BOX, CAR) for t in range(1, 5)]
    if extra_fp:
        res.append((5, 8, 700, 700, 50, 50, CAR))
    m = run(tmp_path, gt, res).overall
    assert (m.mt, m.pt, m.ml) == expected


def test_s6_results_ending_early_leave_a_track_unclassified(tmp_path):
    # Ratio 0.6 with the results ending before the GT's length: in no MT/PT/ML class.
    gt = [(t, 1, *BOX, CAR) for t in range(1, 6)]
    res = [(t, 7, *BOX, CAR) for t in range(1, 4)]
    m = run(tmp_path, gt, res).overall
    assert (m.mt, m.pt, m.ml, m.num_gt_tracks) == (0, 0, 0, 1)


def test_s7_class_change_makes_two_tracks(tmp_path):
    gt = [(1, 1, *BOX, CAR), (2, 1, *BOX, CAR), (3, 1, *BOX, VAN), (4, 1, *BOX, VAN)]
    res = [(1, 7, *BOX, CAR), (2, 7, *BOX, CAR), (3, 7, *BOX, VAN), (4, 7, *BOX, VAN)]
    r = run(tmp_path, gt, res)
    assert r.overall.num_gt_tracks == 2
    assert r.overall.idsw == 0
    assert r.overall.mota == 100.0
    assert set(r.per_class) == {"car", "van"}


def test_s8_id_reused_across_classes(tmp_path):
    gt = [(1, 1, *BOX, CAR), (1, 2, 400, 400, 30, 60, PED)]
    res = [(1, 5, *BOX, CAR), (1, 5, 400, 400, 30, 60, PED)]
    m = run(tmp_path, gt, res).overall
    assert (m.mota, m.idf1, m.fp, m.idsw) == (100.0, 100.0, 0, 0)


def test_s9_junk_rows_are_ignored(tmp_path):
    gt = [(1, 1, *BOX, CAR), (2, 1, *BOX, CAR)]
    res = [
        (0, 3, *BOX, CAR),  # frame 0
        (1, 1, *BOX, CAR),
        (2, 1, *BOX, CAR),
        (3, 4, 500, 500, 40, 40, CAR),  # after the last GT frame
        (1, 9, 600, 600, 20, 40, PEOPLE),  # people are not evaluated
    ]
    with pytest.warns(UserWarning):
        r = run(tmp_path, gt, res)
    assert (r.overall.fp, r.overall.fn, r.overall.mota) == (0, 0, 100.0)
    assert any("frame" in w for w in r.warnings)
    assert any("after the last GT frame" in w for w in r.warnings)


DUP_GT = [(1, 1, 0, 0, 100, 100, CAR), (2, 1, 0, 0, 100, 100, CAR)]
CORRECT = (2, 5, 0, 0, 100, 100, CAR)
FAR = (2, 5, 500, 500, 100, 100, CAR)


def test_s10_duplicate_far_row_last_official(tmp_path):
    res = [(1, 5, 0, 0, 100, 100, CAR), CORRECT, FAR]
    m = run(tmp_path, DUP_GT, res, duplicates="keep-last").overall
    assert m.mota == pytest.approx(0.0)
    assert m.idf1 == pytest.approx(80.0)


def test_s13_duplicate_far_row_first_official(tmp_path):
    res = [(1, 5, 0, 0, 100, 100, CAR), FAR, CORRECT]
    m = run(tmp_path, DUP_GT, res, duplicates="keep-last").overall
    assert m.mota == pytest.approx(100.0)
    assert m.idf1 == pytest.approx(40.0)


def test_s10_duplicates_rejected_by_default(tmp_path):
    res = [(1, 5, 0, 0, 100, 100, CAR), CORRECT, FAR]
    with pytest.raises(DataError, match=r"res/uav0000001_00000_v\.txt:3: id: duplicate.*line 2"):
        run(tmp_path, DUP_GT, res)


def test_s11_empty_file_is_zero_predictions(tmp_path):
    # Official: the toolkit crashes on a zero-byte file. The library scores it as empty.
    with pytest.warns(UserWarning, match="empty result file"):
        r = run(tmp_path, DUP_GT, raw="")
    m = r.overall
    assert (m.tp, m.fp, m.fn, m.mota, m.ml) == (0, 0, 2, 0.0, 1)


def test_s12_only_result_inside_ignore_region(tmp_path):
    gt = [(1, 0, 100, 100, 200, 200, 0), (1, 1, 600, 600, 50, 50, CAR)]
    res = [(1, 1, 150, 150, 50, 50, CAR)]
    m = run(tmp_path, gt, res).overall
    assert (m.fp, m.fn, m.ml) == (0, 1, 1)


def test_results_of_another_sequence_are_refused_not_scored(tmp_path):
    """A few rows past the last GT frame are junk the toolkits ignore (S9); results that run
    far past it (another data set's sequence of the same name) are one line, naming the file
    and the line of the last frame."""
    from stcmot.errors import DataError

    gt = [(f, 1, *BOX, CAR) for f in range(1, 21)]
    res = [(f, 1, *BOX, CAR) for f in range(1, 61)]  # 40 of 60 rows past frame 20
    with pytest.raises(DataError, match=r"40 of 60 result rows are past .* last frame 20") as e:
        run(tmp_path, gt, res)
    assert e.value.file.endswith(".txt") and e.value.line == 60
    assert "nothing was scored" in e.value.one_line() and "\n" not in e.value.one_line()
