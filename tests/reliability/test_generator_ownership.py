"""The synthetic writer writes only where it owns the folder: a data root moved on the command
line is never filled unasked, someone's own data (even with ``synth_*`` names) is never
rewritten, and each refusal is one line that says how to go on."""

from __future__ import annotations

import json

from stcmot.synth import SynthConfig, synthesize

from ._helpers import TINY_FIT, cli, nothing_left, user_error


def _tree(root):
    return sorted(
        (str(p.relative_to(root)), p.read_bytes()) for p in root.rglob("*") if p.is_file()
    )


def test_a_missing_root_from_the_command_line_is_not_filled(tmp_path, capsys):
    typo = tmp_path / "my-visdrnoe"
    code, _, err = cli(
        capsys, "fit", "--recipe", "synthetic", f"data.train={typo}", f"data.val={tmp_path}/v",
        f"run.root={tmp_path}/runs", *TINY_FIT,
    )  # fmt: skip
    user_error(code, err, f"{typo}: data.train: does not exist", "data.synth=null")
    assert not typo.exists()
    nothing_left(tmp_path, "runs", "v")


def test_the_users_visdrone_copy_named_synth_is_never_rewritten(tmp_path, capsys):
    own = tmp_path / "visdrone"
    synthesize(own, SynthConfig(sequences=1, frames=3, size=(160, 96), seed=9))
    (own / "synth.json").unlink()  # a copy of real data that happens to use these names
    (own / "annotations" / "synth_0000.txt").write_text("1,1,10,10,8,8,1,4,0,0\n")
    before = _tree(own)
    code, _, err = cli(
        capsys, "fit", "--recipe", "synthetic", f"data.train={own}", f"data.val={own}",
        f"run.root={tmp_path}/runs", *TINY_FIT,
    )  # fmt: skip
    user_error(code, err, f"{own}: data.train: holds files stcmot synth did not write")
    code, _, err = cli(capsys, "synth", "--out", own, "--overwrite")
    user_error(code, err, f"{own}: --out: holds files stcmot synth did not write")
    assert _tree(own) == before  # nothing replaced, nothing added
    # what the message says works: train on the data that is there
    code, _, err = cli(
        capsys, "fit", "--recipe", "synthetic", f"data.train={own}", f"data.val={own}",
        "data.synth=null", f"run.root={tmp_path}/runs", *TINY_FIT,
    )  # fmt: skip
    assert code == 0, err
    assert _tree(own) == before


def test_asking_on_the_command_line_writes_there(tmp_path, capsys):
    root = tmp_path / "elsewhere"
    code, _, err = cli(
        capsys, "fit", "--recipe", "synthetic", f"data.train={root}", "data.val=null",
        "data.synth={sequences: 1, frames: 4, size: [160, 96], seed: 2}",
        f"run.root={tmp_path}/runs", *TINY_FIT,
    )  # fmt: skip
    assert code == 0, err
    marker = json.loads((root / "synth.json").read_text())
    assert marker["complete"] is True and marker["config"]["seed"] == 2
