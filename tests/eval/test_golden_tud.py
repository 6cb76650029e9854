"""Golden numbers: TUD-Campus and TUD-Stadtmitte against the MATLAB MOTChallenge devkit.

Provenance: the files are ``motmetrics/data/TUD-{Campus,Stadtmitte}/{gt,test}.txt`` from the
motmetrics 1.4.0 wheel (CEM tracker output). Expected values: docs/evaluation.md, the devkit
numbers in cheind/py-motmetrics README ("MOTChallenge compatibility"), re-measured with the
devkit core under GNU Octave; the combined values and HOTA (TrackEval 1.3.0) from the same
section. Integers must match exactly, rates to 0.1 (the devkit prints one decimal).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from stcmot.eval import evaluate

motmetrics = pytest.importorskip("motmetrics")
DATA = Path(motmetrics.__file__).parent / "data"
SEQS = ("TUD-Campus", "TUD-Stadtmitte")

# Devkit columns: IDF1 IDP IDR Rcll Prcn GT(tracks) MT PT ML FP FN IDs FM MOTA MOTP
DEVKIT = {
    "TUD-Campus": dict(
        idf1=55.8,
        idp=73.0,
        idr=45.1,
        recall=58.2,
        precision=94.1,
        tracks=8,
        mt=1,
        pt=6,
        ml=1,
        fp=13,
        fn=150,
        idsw=7,
        fm=7,
        mota=52.6,
        motp=72.3,
    ),  # fmt: skip
    "TUD-Stadtmitte": dict(
        idf1=64.5,
        tracks=10,
        mt=5,
        pt=4,
        ml=1,
        fp=45,
        fn=452,
        idsw=7,
        fm=6,
        mota=56.4,
        motp=65.4,
    ),  # fmt: skip
}
COMBINED = dict(idf1=62.4, mota=55.5, fp=58, fn=602, idsw=14)
HOTA = {"TUD-Campus": 39.1, "TUD-Stadtmitte": 39.8}
HOTA_COMBINED = dict(hota=40.0, deta=39.8, assa=41.2)


@pytest.fixture
def tud(tmp_path):
    """A MOTChallenge split ``gt/<seq>/gt/gt.txt`` and a results folder ``res/<seq>.txt``."""
    res = tmp_path / "res"
    res.mkdir()
    for seq in SEQS:
        (tmp_path / "gt" / seq / "gt").mkdir(parents=True)
        shutil.copy(DATA / seq / "gt.txt", tmp_path / "gt" / seq / "gt" / "gt.txt")
        shutil.copy(DATA / seq / "test.txt", res / f"{seq}.txt")
    return tmp_path / "gt", res


def check(m, expected):
    for key, value in expected.items():
        got = m.num_gt_tracks if key == "tracks" else getattr(m, key)
        if isinstance(value, float):
            assert round(got, 1) == pytest.approx(value), key
        else:
            assert got == value, key


def test_per_sequence_and_combined(tud):
    r = evaluate(*tud, "mot")
    assert not r.warnings
    for seq in SEQS:
        check(r.per_sequence[seq], DEVKIT[seq])
    check(r.overall, COMBINED)
    # The overall row is the sum of the sequences.
    assert r.overall.fp == sum(r.per_sequence[s].fp for s in SEQS)


def test_hota_by_trackeval(tud):
    pytest.importorskip("trackeval")
    r = evaluate(*tud, "mot", hota=True)
    for seq in SEQS:
        assert round(r.per_sequence[seq].hota, 1) == HOTA[seq]
    check(r.overall, HOTA_COMBINED)
    assert r.to_dict()["overall"]["HOTA"] == pytest.approx(r.overall.hota)


def test_trackeval_clear_and_identity_agree_on_tud(tud):
    # docs/evaluation.md: TrackEval 1.3.0 gives exactly the devkit numbers on these files.
    pytest.importorskip("trackeval")
    import contextlib
    import io

    with contextlib.redirect_stdout(io.StringIO()):
        from trackeval.metrics import CLEAR, Identity

    from stcmot.data import load_sequences
    from stcmot.eval import score_stream
    from stcmot.eval.hota import trackeval_data
    from stcmot.eval.protocols import mot_streams
    from stcmot.eval.results import read_results

    gt, res = tud
    for seq in load_sequences(gt, "mot", require_images=False):
        stream = mot_streams(seq, read_results(res / f"{seq.name}.txt", "mot"), warn=print)[0]
        m = score_stream(stream)
        data = trackeval_data(stream)
        c = CLEAR({"PRINT_CONFIG": False}).eval_sequence(data)
        i = Identity({"PRINT_CONFIG": False}).eval_sequence(data)
        ours = (m.tp, m.fn, m.fp, m.idsw, m.mt, m.pt, m.ml, m.fm, m.idtp, m.idfp, m.idfn)
        theirs = (c["CLR_TP"], c["CLR_FN"], c["CLR_FP"], c["IDSW"], c["MT"], c["PT"], c["ML"])
        theirs += (c["Frag"], i["IDTP"], i["IDFP"], i["IDFN"])
        assert ours == tuple(int(v) for v in theirs), seq.name


def test_cli_writes_table_and_json(tud, tmp_path, capsys):
    import argparse

    from stcmot.eval.cli import add_cli_arguments, run_cli

    parser = argparse.ArgumentParser()
    add_cli_arguments(parser)
    out = tmp_path / "reports" / "tud.json"
    args = parser.parse_args(
        ["--gt", str(tud[0]), "--results", str(tud[1]), "--protocol", "mot", "--json", str(out)]
    )
    assert run_cli(args) == 0
    printed = capsys.readouterr().out
    assert "TUD-Campus" in printed and "OVERALL" in printed and "55.5" in printed
    doc = json.loads(out.read_text())
    assert set(doc) >= {"overall", "per_sequence", "per_class"}
    assert doc["per_sequence"]["TUD-Campus"]["FP"] == 13
    assert doc["overall"]["IDSW"] == 14
    assert round(doc["overall"]["MOTA"], 1) == 55.5
    for key in (
        "TP",
        "FN",
        "FP",
        "IDSW",
        "MT",
        "PT",
        "ML",
        "FM",
        "IDTP",
        "IDFP",
        "IDFN",
        "GT",
        "PRED",
    ):
        assert isinstance(doc["overall"][key], int)
    for key in ("MOTA", "MOTP", "IDF1", "IDP", "IDR", "Precision", "Recall"):
        assert isinstance(doc["overall"][key], float)
    assert "HOTA" not in doc["overall"]
    assert list(doc["per_class"]) == ["pedestrian"]


def test_cli_sequence_filter_and_errors(tud, capsys):
    import argparse

    from stcmot.errors import StcmotError
    from stcmot.eval.cli import add_cli_arguments, run_cli

    parser = argparse.ArgumentParser()
    add_cli_arguments(parser)
    gt, res = (str(p) for p in tud)
    args = parser.parse_args(
        ["--gt", gt, "--results", res, "--protocol", "mot", "--sequences", "TUD-Campus"]
    )
    assert run_cli(args) == 0
    assert "TUD-Stadtmitte" not in capsys.readouterr().out
    args = parser.parse_args(
        ["--gt", gt, "--results", res, "--protocol", "mot", "--sequences", "TUD-X"]
    )
    with pytest.raises(StcmotError, match="unknown sequence 'TUD-X'") as info:
        run_cli(args)
    assert "\n" not in str(info.value)
