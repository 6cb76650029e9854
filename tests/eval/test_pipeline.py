"""``evaluate`` on results in memory and on loaded GT: the numbers of the files, every protocol."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from stcmot import load_sequences
from stcmot.errors import DataError, StcmotError
from stcmot.eval import Results, evaluate, read_results, write_results
from stcmot.eval.results import as_written

SIZES = {f"seq{s}": (200, 120) for s in range(3)}  # (W, H) of the generated sequences


def visdrone_split(root: Path, seed: int = 0) -> tuple[Path, Path]:
    """Three VisDrone sequences (cars, vans, buses, people, ignored regions) and result files
    from a noisy copy of the GT (jittered, 15 % dropped, some ids swapped, some false boxes)."""
    rng = np.random.default_rng(seed)
    ann, res = root / "gt" / "annotations", root / "res"
    ann.mkdir(parents=True)
    res.mkdir()
    for s in range(3):
        rows, out = [], []
        for obj in range(6):
            cat = int(rng.choice([1, 4, 5, 9]))
            x, y = rng.uniform(0, 150), rng.uniform(0, 90)
            vx, vy = rng.normal(0, 2, 2)
            for f in range(1, 21):
                box = [x + vx * f, y + vy * f, 20.0, 14.0]
                rows.append([f, obj + 1, *np.round(box), 1, cat, 0, 0])
                if rng.random() > 0.15:
                    tid = obj + 1 if f < 12 or obj % 3 else obj + 50  # an id switch
                    out.append([f, tid, *(np.array(box) + rng.normal(0, 1.5, 4)), 0.9, cat])
        for f in range(1, 21):  # an ignored region, and a false box now and then
            rows.append([f, 0, 160, 0, 40, 40, 0, 0, 0, 0])
            if rng.random() < 0.3:
                out.append([f, 99, *rng.uniform(0, 100, 2), 15.0, 15.0, 0.5, 4])
        np.savetxt(ann / f"seq{s}.txt", np.array(rows), fmt="%g", delimiter=",")
        o = np.array(out)
        write_results(res / f"seq{s}.txt", o[:, 0], o[:, 1], o[:, 2:6], o[:, 6], o[:, 7])
    return root / "gt", res


def in_memory(folder: Path, fmt: str) -> dict[str, Results]:
    return {p.stem: read_results(p, fmt) for p in sorted(folder.glob("*.txt"))}


def same(a, b) -> None:
    assert a.to_dict() == b.to_dict()
    assert a.per_unit == b.per_unit


@pytest.mark.parametrize("protocol", ["visdrone", "motmetrics"])
def test_in_memory_results_score_as_the_files(tmp_path, protocol):
    if protocol == "motmetrics":
        pytest.importorskip("motmetrics")
    gt, res = visdrone_split(tmp_path)
    files = evaluate(gt, res, protocol, image_sizes=SIZES)
    assert files.overall.tp > 0 and files.overall.idsw > 0 and files.overall.fp > 0
    assert len(files.per_class) > (1 if protocol == "visdrone" else 0)
    same(evaluate(gt, in_memory(res, "visdrone"), protocol, image_sizes=SIZES), files)
    # and the GT already loaded
    seqs = load_sequences(gt, "visdrone", require_images=False)
    same(evaluate(seqs, in_memory(res, "visdrone"), protocol, image_sizes=SIZES), files)
    same(evaluate(seqs, res, protocol, image_sizes=SIZES), files)


def test_tracker_rows_in_memory_score_as_their_file(tmp_path):
    """``as_written`` rounds as the file does: the in-memory score is the file's score."""
    gt, res = visdrone_split(tmp_path, seed=1)
    rows = {}
    for p in sorted(res.glob("*.txt")):
        r = read_results(p, "visdrone")
        boxes = r.boxes + np.random.default_rng(2).uniform(-5e-4, 5e-4, r.boxes.shape)
        write_results(p, r.frame, r.track_id, boxes, r.score, r.category)
        rows[p.stem] = as_written(r.frame, r.track_id, boxes, r.score, r.category)
    same(
        evaluate(gt, rows, image_sizes=SIZES),
        evaluate(gt, res, image_sizes=SIZES),
    )


def test_in_memory_mot_results_match_the_devkit_files(tmp_path):
    motmetrics = pytest.importorskip("motmetrics")
    data = Path(motmetrics.__file__).parent / "data"
    res = tmp_path / "res"
    res.mkdir()
    for seq in ("TUD-Campus", "TUD-Stadtmitte"):
        (tmp_path / "gt" / seq / "gt").mkdir(parents=True)
        shutil.copy(data / seq / "gt.txt", tmp_path / "gt" / seq / "gt" / "gt.txt")
        shutil.copy(data / seq / "test.txt", res / f"{seq}.txt")
    files = evaluate(tmp_path / "gt", res, "mot")
    assert (files.overall.fp, files.overall.fn, files.overall.idsw) == (58, 602, 14)  # devkit
    same(evaluate(tmp_path / "gt", in_memory(res, "mot"), "mot"), files)
    seqs = load_sequences(tmp_path / "gt", "mot", require_images=False)
    same(evaluate(seqs, in_memory(res, "mot"), "mot"), files)


def test_in_memory_bookkeeping(tmp_path):
    gt, res = visdrone_split(tmp_path)
    rows = in_memory(res, "visdrone")
    del rows["seq1"]
    with pytest.warns(UserWarning, match="no results for sequence seq1; scored as empty"):
        r = evaluate(gt, rows, image_sizes=SIZES)
    assert r.per_sequence["seq1"].tp == 0 and r.per_sequence["seq1"].fn > 0
    with pytest.raises(DataError, match="no results for sequence seq1"):
        evaluate(gt, rows, missing="error")
    with pytest.warns(UserWarning, match="1 result file.* match no GT sequence: zzz"):
        evaluate(gt, {**in_memory(res, "visdrone"), "zzz": Results.empty()}, image_sizes=SIZES)
    seqs = load_sequences(gt, "visdrone", require_images=False)
    assert list(evaluate(seqs, rows, sequences=["seq2"], image_sizes=SIZES).per_sequence) == [
        "seq2"
    ]
    with pytest.raises(DataError, match="unknown sequence 'seq7'; did you mean seq2, seq1, seq0"):
        evaluate(seqs, rows, sequences=["seq7"])
    with pytest.raises(StcmotError, match="gt_format chooses the reader of a GT folder"):
        evaluate(seqs, rows, gt_format="visdrone")


def test_in_memory_rows_are_checked(tmp_path):
    gt, _ = visdrone_split(tmp_path)
    good = Results.from_arrays([1], [1], [[0, 0, 10, 10]], category=[4])
    for bad, message in (
        (Results.from_arrays([1], [1], [[0, 0, 10, 10]]), "VisDrone category"),
        (Results.from_arrays([0], [1], [[0, 0, 10, 10]], category=[4]), "frame numbers"),
        (Results.from_arrays([1], [1], [[0, 0, -1, 10]], category=[4]), "width, height"),
        (Results.from_arrays([1], [1], [[np.nan, 0, 1, 1]], category=[4]), "finite"),
    ):
        with pytest.raises(DataError, match=f"results of sequence seq0: .*{message}"):
            evaluate(gt, {"seq0": bad, "seq1": good, "seq2": good}, image_sizes=SIZES)
    with pytest.raises(StcmotError, match=r"results\['seq0'\] is a list"):
        evaluate(gt, {"seq0": [], "seq1": good, "seq2": good})
