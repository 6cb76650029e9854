"""An output option pointed at the wrong file (found by the CLI fuzz: ``eval --json`` given a
checkpoint's path replaced the checkpoint) replaces only a file of the kind the command
writes: an earlier report, export or picture; anything else is refused in one line, intact."""

from __future__ import annotations

import shutil

from ._helpers import cli, user_error
from .conftest import SEQ


def test_eval_json_replaces_a_report_never_a_checkpoint(visdrone, tiny_ckpt, tmp_path, capsys):
    results = tmp_path / "results"
    results.mkdir()
    shutil.copy(visdrone / "annotations" / f"{SEQ}.txt", results / f"{SEQ}.txt")
    victim = tmp_path / "model.ckpt"
    shutil.copy(tiny_ckpt, victim)
    before = victim.read_bytes()
    args = ["eval", "--gt", visdrone, "--results", results, "--json"]
    code, _, err = cli(capsys, *args, victim)
    user_error(code, err, f"{victim}: --json: a file that is not an stcmot eval report")
    assert victim.read_bytes() == before
    report = tmp_path / "r.json"
    for _ in range(2):  # a report of its own is replaced, as a rerun expects
        code, out, err = cli(capsys, *args, report)
        assert code == 0 and f"wrote {report}" in out, err


def test_export_replaces_an_export_never_a_checkpoint(tiny_ckpt, tmp_path, capsys):
    victim = tmp_path / "victim.ckpt"
    shutil.copy(tiny_ckpt, victim)
    code, _, err = cli(capsys, "export", "--ckpt", tiny_ckpt, "--out", victim)
    user_error(code, err, f"{victim}: --out: a file that is not an stcmot export")
    assert victim.read_bytes() == tiny_ckpt.read_bytes()
    for name in ("m.safetensors", "m.onnx"):
        for _ in range(2):
            code, _, err = cli(capsys, "export", "--ckpt", tiny_ckpt, "--out", tmp_path / name)
            assert code == 0, err


def test_zero_tracks_say_why(visdrone, tiny_ckpt, tmp_path, capsys):
    """An untrained checkpoint tracks nothing: the run says whether the model detected nothing
    or detected too weakly for the tracker, instead of an unexplained "0 tracks"."""
    base = ["track", "--ckpt", tiny_ckpt, "--source", visdrone, "--no-progress"]
    code, _, err = cli(capsys, *base, "--out", tmp_path / "a", "model.decode.score_threshold=0.99")
    assert code == 0, err
    assert any(
        line.startswith(f"stcmot: note: {SEQ}: 0 tracks because the model detected nothing")
        for line in err
    ), err
    code, _, err = cli(capsys, *base, "--out", tmp_path / "b", "model.decode.score_threshold=0.01")
    assert code == 0, err
    note = [line for line in err if line.startswith(f"stcmot: note: {SEQ}: 0 tracks from ")]
    assert note and "too weak for the tracker" in note[0] and "train longer" in note[0], err
