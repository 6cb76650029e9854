"""`stcmot track` from detection files and from a trained model, then `stcmot eval` on the results."""

from __future__ import annotations

import json

import numpy as np
import pytest

from stcmot import load_sequences
from stcmot.cli import main
from stcmot.eval.results import read_results
from stcmot.synth import SynthConfig, synthesize


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    root = tmp_path_factory.mktemp("trk")
    synthesize(root / "data", SynthConfig(sequences=2, frames=12, size=(320, 192), seed=4))
    dets = root / "dets"
    dets.mkdir()
    rng = np.random.default_rng(0)
    for s in load_sequences(root / "data"):
        a = s.annotations
        keep = rng.random(len(a)) > 0.1  # drop 10% of the boxes, jitter the rest
        n = int(keep.sum())
        rows = np.column_stack(
            [
                a.frame[keep],
                -np.ones(n),
                a.boxes[keep] + rng.normal(0, 0.5, (n, 4)),
                rng.uniform(0.6, 1.0, n),
                a.category[keep],
                -np.ones(n),
                -np.ones(n),
            ]
        )
        np.savetxt(
            dets / f"{s.name}.txt", rows[rows[:, 0] != 5], fmt="%.3f", delimiter=","
        )  # frame 5 empty
    return root


def test_track_detections_then_eval(synth, tmp_path, capsys):
    out = tmp_path / "res"
    assert (
        main(
            [
                "track",
                "--detections",
                str(synth / "dets"),
                "--out",
                str(out),
                "--no-progress",
                "tracker.mode=iou",
                "tracker.track_thresh=0.5",
            ]
        )
        == 0
    )
    files = sorted(p.name for p in out.iterdir())
    assert files == ["synth_0000.txt", "synth_0001.txt"]
    res = read_results(out / "synth_0000.txt", "visdrone")
    assert res.frame.min() >= 1 and res.frame.max() <= 12
    # every id is unique within a frame, and categories are VisDrone ids
    pairs = res.frame * 100000 + res.track_id
    assert len(np.unique(pairs)) == len(pairs)
    assert set(np.unique(res.category)) <= set(range(1, 11))
    capsys.readouterr()
    report = tmp_path / "m.json"
    assert (
        main(["eval", "--gt", str(synth / "data"), "--results", str(out), "--json", str(report)])
        == 0
    )
    m = json.loads(report.read_text())["overall"]
    # GT-derived detections with 10% dropped and one frame empty: a good but imperfect score
    assert 30 < m["MOTA"] < 100 and m["IDSW"] >= 0 and m["TP"] > 0


def test_resume_skips_finished_sequences(synth, tmp_path, capsys):
    out = tmp_path / "res"
    assert (
        main(
            [
                "track",
                "--detections",
                str(synth / "dets"),
                "--out",
                str(out),
                "--no-progress",
                "--tracker",
                "sort",
            ]
        )
        == 0
    )
    first = (out / "synth_0000.txt").read_bytes()
    second = (out / "synth_0001.txt").read_bytes()
    # a run killed while writing synth_0001 leaves only its half-written temporary file
    (out / "synth_0001.txt").unlink()
    (out / ".synth_0001.txt.abc123.tmp").write_bytes(second[: len(second) // 2])
    capsys.readouterr()
    assert (
        main(
            [
                "track",
                "--detections",
                str(synth / "dets"),
                "--out",
                str(out),
                "--no-progress",
                "--tracker",
                "sort",
                "--resume",
            ]
        )
        == 0
    )
    err = capsys.readouterr().err
    assert "synth_0000: done already" in err and "synth_0001: done already" not in err
    assert (out / "synth_0000.txt").read_bytes() == first
    assert (out / "synth_0001.txt").read_bytes() == second  # redone, whole
    assert not list(out.glob(".*.tmp"))  # the partial file is gone


def test_track_errors_leave_nothing(synth, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    # reid mode needs embeddings, which detection files do not have
    code = main(
        ["track", "--detections", str(synth / "dets"), "tracker.mode=reid", "--no-progress"]
    )
    assert code == 2 and "embeddings" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()
    assert main(["track", "--source", str(synth / "data")]) == 2
    assert "--ckpt" in capsys.readouterr().err
    assert main(["track", "--detections", str(tmp_path / "nope")]) == 2
    assert main(["track", "--detections", str(synth / "dets"), "--tracker", "bytetrak"]) == 2
    assert "did you mean 'bytetrack'" in capsys.readouterr().err


def test_tracks_in_memory_score_as_their_result_files(synth, tmp_path):
    from stcmot import track
    from stcmot.eval import evaluate

    sources = track.detection_sources(synth / "dets")
    spec = {"name": "bytetrack", "mode": "iou", "track_thresh": 0.5}
    done = track.run_tracking(sources, spec, tmp_path / "res", progress=False)
    files = evaluate(synth / "data", tmp_path / "res")
    assert files.overall.tp > 0 and files.overall.fn > 0
    memory = evaluate(synth / "data", {r.name: r.as_results() for r in done})
    assert memory.to_dict() == files.to_dict() and memory.per_unit == files.per_unit


def test_python_tracking_gets_the_cli_default_recipe_and_refusals(synth, tmp_path, capsys):
    from stcmot import track
    from stcmot.errors import StcmotError

    dets = str(synth / "dets")
    assert (
        main(["track", "--detections", dets, "--out", str(tmp_path / "cli"), "--no-progress"]) == 0
    )
    folder = track.track(detections=dets, out=tmp_path / "py", progress=False)
    for name in ("synth_0000.txt", "synth_0001.txt"):  # the IoU tracker of the default recipe
        assert (folder / name).read_bytes() == (tmp_path / "cli" / name).read_bytes()
    for kwargs, argv in (
        ({"source": synth / "data"}, ["--source", str(synth / "data")]),
        ({}, []),
        (
            {"detections": dets, "tracker": "bytetrak"},
            ["--detections", dets, "--tracker", "bytetrak"],
        ),
    ):
        with pytest.raises(StcmotError) as refused:
            track.track(**kwargs, out=tmp_path / "none")
        capsys.readouterr()
        assert main(["track", *argv, "--out", str(tmp_path / "none")]) == 2
        assert capsys.readouterr().err == f"stcmot: error: {refused.value.one_line()}\n"
    assert not (tmp_path / "none").exists()
