"""Local weights: reading checkpoint files, loading by name, and the key report."""

from __future__ import annotations

import argparse
import logging

import pytest
import torch

from stcmot.backbones import BACKBONES
from stcmot.checkpoints import UntrustedFileError, load_state_dict_report, read_checkpoint, trusted
from stcmot.errors import StcmotError


@pytest.fixture(scope="module")
def tiny_dla_state() -> dict[str, torch.Tensor]:
    torch.manual_seed(7)
    model = BACKBONES.build("dla_tiny")
    with torch.no_grad():  # make BN buffers distinguishable from a fresh model's
        for name, buf in model.named_buffers():
            if name.endswith("running_mean"):
                buf.normal_()
    return {k: v.clone() for k, v in model.state_dict().items()}


def _assert_same(model: torch.nn.Module, state: dict[str, torch.Tensor]) -> None:
    for k, v in model.state_dict().items():
        torch.testing.assert_close(v, state[k], rtol=0, atol=0, msg=k)


def test_official_layout_round_trip(tmp_path, tiny_dla_state):
    """An official-style file: {'epoch', 'state_dict'}, DataParallel prefix, heads, base.fc."""
    state = {f"module.{k}": v for k, v in tiny_dla_state.items()}
    state["module.hm.0.weight"] = torch.zeros(256, 16, 3, 3)  # a head: not the backbone's
    state["module.base.fc.weight"] = torch.zeros(1000, 64, 1, 1)  # ImageNet classifier: dropped
    path = tmp_path / "model_last.pth"
    torch.save({"epoch": 30, "state_dict": state, "optimizer": {}}, path)

    model = BACKBONES.build({"name": "dla_tiny", "weights": str(path)})
    report = model.load_report
    assert report.ok, report.summary()
    assert report.matched == list(model.state_dict())
    _assert_same(model, tiny_dla_state)


def test_stcmot_checkpoint_with_prefix_loads(tmp_path, tiny_dla_state):
    state = {f"model.backbone.{k}": v for k, v in tiny_dla_state.items()}
    state["model.heads.hm.0.weight"] = torch.zeros(3)
    path = tmp_path / "last.ckpt"
    torch.save({"state_dict": state, "epoch": 1}, path)
    model = BACKBONES.build({"name": "dla_tiny", "weights": str(path)})
    assert model.load_report.ok, model.load_report.summary()
    _assert_same(model, tiny_dla_state)


def test_report_lists_exactly_the_renamed_removed_and_reshaped_keys(tmp_path, tiny_dla_state):
    state = dict(tiny_dla_state)
    state["base.level0.0.weight_renamed"] = state.pop("base.level0.0.weight")
    del state["ida_up.up_1.weight"]
    del state["ida_up.node_1.actf.0.num_batches_tracked"]  # a counter, not reported missing
    state["dla_up.ida_0.proj_1.conv.bias"] = torch.zeros(5)
    path = tmp_path / "edited.pt"
    torch.save(state, path)

    torch.manual_seed(11)
    model = BACKBONES.build({"name": "dla_tiny", "weights": str(path)})
    before = model.state_dict()["dla_up.ida_0.proj_1.conv.bias"].clone()
    report = model.load_report
    assert report.missing == ["base.level0.0.weight", "ida_up.up_1.weight"]
    assert report.unexpected == ["base.level0.0.weight_renamed"]
    assert report.mismatched_shape == ["dla_up.ida_0.proj_1.conv.bias"]
    assert report.shapes["dla_up.ida_0.proj_1.conv.bias"] == ((5,), (32,))
    assert len(report.matched) == len(tiny_dla_state) - 4
    assert "2 missing" in report.summary() and "(5,)->(32,)" in report.summary()
    torch.testing.assert_close(model.state_dict()["dla_up.ida_0.proj_1.conv.bias"], before)
    torch.testing.assert_close(model.base.level1[0].weight, state["base.level1.0.weight"])


def test_plain_conv_model_loads_a_dcn_checkpoint(tmp_path, tiny_dla_state):
    """dcn: false keeps the DCN weights (same shapes) and drops the 16 offset/mask convs."""
    path = tmp_path / "dcn.pth"
    torch.save({"state_dict": tiny_dla_state}, path)
    model = BACKBONES.build({"name": "dla_tiny", "dcn": False, "weights": str(path)})
    report = model.load_report
    assert report.missing == [] and report.mismatched_shape == []
    assert len(report.unexpected) == 32
    assert all("conv_offset_mask" in k for k in report.unexpected)
    torch.testing.assert_close(
        model.ida_up.node_2.conv.weight, tiny_dla_state["ida_up.node_2.conv.weight"]
    )


def test_load_state_dict_report_prefix_map_and_non_tensors():
    lin = torch.nn.Linear(2, 3)
    state = {"net.weight": torch.ones(3, 2), "net.bias": torch.ones(4), "_meta": "x"}
    report = load_state_dict_report(lin, state, prefix_map={"net.": ""})
    assert report.matched == ["weight"]
    assert report.mismatched_shape == ["bias"] and report.missing == []
    assert report.unexpected == []
    assert torch.equal(lin.weight, torch.ones(3, 2))


def test_nothing_matching_is_an_error(tmp_path):
    path = tmp_path / "other.pth"
    torch.save({"state_dict": {"encoder.weight": torch.zeros(2)}}, path)
    with pytest.raises(StcmotError, match="no tensor in the weights file fits") as exc:
        BACKBONES.build({"name": "dla_tiny", "weights": str(path)})
    assert str(path) in str(exc.value)


def test_read_checkpoint_errors_name_the_file(tmp_path):
    missing = tmp_path / "nope.pth"
    with pytest.raises(StcmotError, match="not found") as exc:
        read_checkpoint(missing)
    assert exc.value.file == str(missing)

    corrupt = tmp_path / "corrupt.pth"
    corrupt.write_bytes(b"\x00not a checkpoint" * 10)
    with pytest.raises(StcmotError, match="cannot read weights file") as exc:
        read_checkpoint(corrupt)
    assert exc.value.file == str(corrupt)

    bad_st = tmp_path / "bad.safetensors"
    bad_st.write_bytes(b"garbage")
    with pytest.raises(StcmotError, match="safetensors"):
        read_checkpoint(bad_st)

    listing = tmp_path / "list.pt"
    torch.save([1, 2, 3], listing)
    with pytest.raises(StcmotError, match="holds a list, not a state dict"):
        read_checkpoint(listing)

    no_tensors = tmp_path / "meta.pt"
    torch.save({"epoch": 3}, no_tensors)
    with pytest.raises(StcmotError, match="no tensors"):
        read_checkpoint(no_tensors)


def test_read_checkpoint_model_key_and_pickled_objects(tmp_path, caplog):
    path = tmp_path / "with_args.pth"
    torch.save({"model": {"w": torch.ones(2)}, "args": argparse.Namespace(lr=1e-4)}, path)
    # old training scripts store argparse namespaces: unpickling one needs code from the file
    with pytest.raises(UntrustedFileError, match="argparse.Namespace") as refused:
        read_checkpoint(path)
    assert "--trust-checkpoint" in refused.value.one_line()
    with caplog.at_level(logging.WARNING, logger="stcmot.checkpoints"), trusted():
        state = read_checkpoint(path)
    assert list(state) == ["w"]
    assert "full unpickling because it is trusted" in caplog.text
