"""The ``motmetrics`` compatibility protocol: motmetrics' accumulator on class-agnostic data.

Expected values: TUD as in test_golden_tud.py (docs/evaluation.md: motmetrics 1.4.0 gives
the devkit numbers there); the motmetrics column of docs/evaluation.md for S1, S2, S4, S6,
where it differs from the official toolkit on purpose.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from stcmot.eval import evaluate

motmetrics = pytest.importorskip("motmetrics")
pytestmark = [
    pytest.mark.filterwarnings("ignore::DeprecationWarning"),
    pytest.mark.filterwarnings("ignore:.*tuple is deprecated"),  # motmetrics + pandas 3
]
SEQ = "uav0000001_00000_v"
CAR, BUS = 4, 9
BOX = (100, 100, 100, 100)


def both(tmp_path: Path, gt, res):
    """Score one VisDrone sequence with the official and the motmetrics protocols."""
    ann = tmp_path / "gt" / "annotations"
    ann.mkdir(parents=True)
    (ann / f"{SEQ}.txt").write_text(
        "".join(f"{f},{i},{x},{y},{w},{h},1,{c},0,0\n" for f, i, x, y, w, h, c in gt)
    )
    out = tmp_path / "res"
    out.mkdir()
    (out / f"{SEQ}.txt").write_text(
        "".join(f"{f},{i},{x},{y},{w},{h},1,{c},-1,-1\n" for f, i, x, y, w, h, c in res)
    )
    official = evaluate(tmp_path / "gt", out, "visdrone").overall
    compat = evaluate(tmp_path / "gt", out, "motmetrics").overall
    return official, compat


def test_tud_matches_devkit(tmp_path):
    data = Path(motmetrics.__file__).parent / "data"
    (tmp_path / "res").mkdir()
    for seq in ("TUD-Campus", "TUD-Stadtmitte"):
        (tmp_path / "gt" / seq / "gt").mkdir(parents=True)
        shutil.copy(data / seq / "gt.txt", tmp_path / "gt" / seq / "gt" / "gt.txt")
        shutil.copy(data / seq / "test.txt", tmp_path / "res" / f"{seq}.txt")
    r = evaluate(tmp_path / "gt", tmp_path / "res", "motmetrics")
    c = r.per_sequence["TUD-Campus"]
    assert (c.fp, c.fn, c.idsw, c.fm, c.mt, c.pt, c.ml) == (13, 150, 7, 7, 1, 6, 1)
    assert round(c.mota, 1) == 52.6 and round(c.motp, 1) == 72.3 and round(c.idf1, 1) == 55.8
    m = r.overall
    assert (m.fp, m.fn, m.idsw) == (58, 602, 14)
    assert round(m.mota, 1) == 55.5 and round(m.idf1, 1) == 62.4
    assert list(r.per_class) == ["all"]


def test_s1_gap_switch_and_no_fragmentation(tmp_path):
    gt = [(1, 1, *BOX, CAR), (3, 1, *BOX, CAR)]
    res = [(1, 10, *BOX, CAR), (3, 11, *BOX, CAR)]
    official, compat = both(tmp_path, gt, res)
    assert (official.idsw, official.fm) == (0, 1)
    assert (compat.idsw, compat.fm) == (1, 0)


def test_s2_most_recent_pairing_is_re_established(tmp_path):
    gt = [(t, 1, 0, 0, 100, 100, CAR) for t in (1, 2, 3)]
    res = [
        (1, 10, 0, 0, 100, 100, CAR),
        (2, 12, 500, 500, 50, 50, CAR),
        (3, 10, 0, 0, 100, 60, CAR),
        (3, 11, 0, 0, 100, 90.5, CAR),
    ]
    official, compat = both(tmp_path, gt, res)
    assert (official.idsw, compat.idsw) == (1, 0)


def test_s4_class_absent_counts_false_positives(tmp_path):
    gt = [(1, 1, *BOX, CAR)]
    res = [(1, 1, *BOX, CAR), (1, 2, 500, 500, 80, 80, BUS), (1, 3, 700, 700, 80, 80, BUS)]
    official, compat = both(tmp_path, gt, res)
    assert (official.fp, compat.fp) == (0, 2)


def test_s6_mt_uses_ratio_at_least_08(tmp_path):
    gt = [(t, 1, *BOX, CAR) for t in range(1, 6)]
    res = [(t, 7, *BOX, CAR) for t in range(1, 5)] + [(5, 8, 700, 700, 50, 50, CAR)]
    official, compat = both(tmp_path, gt, res)
    assert (official.mt, official.pt) == (0, 1)  # the FP at frame 5 makes F >= L_i
    assert (compat.mt, compat.pt) == (1, 0)
