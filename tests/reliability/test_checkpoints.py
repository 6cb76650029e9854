"""Bad checkpoints for ``stcmot.load_model`` / ``stcmot track --ckpt``: one error line naming
the file and what is wrong (the mismatching keys for another architecture), no output."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from stcmot import load_model
from stcmot.errors import StcmotError

from ._helpers import cli, nothing_left, user_error
from .conftest import save_checkpoint


def _track(capsys, ckpt, source, out):
    return cli(capsys, "track", "--ckpt", ckpt, "--source", source, "--out", out, "--no-progress")


def _fails(capsys, tmp_path, visdrone, ckpt: Path, *parts: str) -> None:
    with pytest.raises(StcmotError) as exc:
        load_model(ckpt)
    assert exc.value.file == str(ckpt)
    for part in parts:
        assert part in exc.value.message, exc.value.message
    code, _, err = _track(capsys, ckpt, visdrone, tmp_path / "out")
    user_error(code, err, f"{ckpt}: ", *parts)
    nothing_left(tmp_path, "out")


def test_the_tiny_checkpoint_loads(tiny_ckpt):
    net = load_model(tiny_ckpt)
    assert net.recipe["model"]["backbone"] == {"name": "tiny"}


@pytest.mark.parametrize(
    "content",
    [b"name: a recipe, not weights\n", b"\xff\xd8\xff\xe0 a JPEG header" * 10, b"PK\x03\x04zip"],
    ids=["text", "jpeg", "zip-header"],
)
def test_file_that_is_not_a_checkpoint(tmp_path, visdrone, capsys, content):
    ckpt = tmp_path / "model.ckpt"
    ckpt.write_bytes(content)
    _fails(capsys, tmp_path, visdrone, ckpt, "cannot read checkpoint: truncated, corrupt or not")


def test_torch_file_that_is_not_an_stcmot_checkpoint(tmp_path, visdrone, capsys):
    ckpt = tmp_path / "weights.pth"
    torch.save({"conv.weight": torch.zeros(2, 3)}, ckpt)  # e.g. the authors' raw state dict
    _fails(capsys, tmp_path, visdrone, ckpt, "not an stcmot training checkpoint (no recipe inside)")


def test_truncated_checkpoint(tmp_path, visdrone, capsys, tiny_ckpt):
    ckpt = tmp_path / "last.ckpt"
    data = tiny_ckpt.read_bytes()
    ckpt.write_bytes(data[: len(data) // 2])
    _fails(capsys, tmp_path, visdrone, ckpt, "cannot read checkpoint: truncated, corrupt")


def test_empty_checkpoint_file(tmp_path, visdrone, capsys):
    ckpt = tmp_path / "last.ckpt"
    ckpt.write_bytes(b"")
    _fails(capsys, tmp_path, visdrone, ckpt, "the file is empty (0 bytes)")


def test_missing_checkpoint_file(tmp_path, visdrone, capsys):
    _fails(capsys, tmp_path, visdrone, tmp_path / "nope.ckpt", "checkpoint not found")


def test_weights_of_another_head_size_report_the_shapes(tmp_path, visdrone, capsys):
    ckpt = tmp_path / "mixed.ckpt"
    save_checkpoint(ckpt, state_overrides=["model.head_conv=32"])  # recipe says 16
    _fails(
        capsys,
        tmp_path,
        visdrone,
        ckpt,
        "checkpoint does not match the network of its recipe",
        "shape mismatches [det.hm.0.weight (32, 32, 3, 3)->(16, 32, 3, 3)",
    )


def test_weights_of_another_network_report_missing_and_unexpected_keys(tmp_path, visdrone, capsys):
    ckpt = tmp_path / "other.ckpt"
    # the same recipe, the weights of a network without the temporal heads (FairMOT-style)
    save_checkpoint(ckpt, state_overrides=["model.heads.tebm=null", "model.heads.tdrm=null"])
    _fails(capsys, tmp_path, visdrone, ckpt, "missing [tebm.", "does not match the network")


def test_keys_renamed_by_another_version_are_listed(tmp_path, visdrone, capsys, tiny_ckpt):
    ckpt = tmp_path / "renamed.ckpt"
    data = torch.load(tiny_ckpt, map_location="cpu", weights_only=False)
    data["state_dict"] = {
        k.replace("net.det.", "net.detector."): v for k, v in data["state_dict"].items()
    }
    torch.save(data, ckpt)
    _fails(capsys, tmp_path, visdrone, ckpt, "missing [det.", "unexpected [detector.")


def test_validate_needs_a_fit_checkpoint_not_a_network_alone(visdrone, tiny_ckpt, tmp_path, capsys):
    # a checkpoint with the recipe and weights but not the training split's identities
    # (written by hand or by another tool): one line, not a KeyError
    args = ["validate", "--recipe", "synthetic", "--ckpt", tiny_ckpt, f"data.train={visdrone}",
            f"data.val={visdrone}", "data.synth=null", "model.backbone={name: tiny}",
            "model.head_conv=16", "data.input_size=[64,96]", f"run.root={tmp_path}/runs"]  # fmt: skip
    code, _, err = cli(capsys, *args)
    user_error(code, err, f"{tiny_ckpt}: validate needs a checkpoint that stcmot fit wrote")
