"""timm backbones, the ``upsample`` neck and the ``tiny`` test backbone."""

from __future__ import annotations

import socket

import pytest
import torch

from stcmot.backbones import BACKBONES
from stcmot.errors import StcmotError
from stcmot.necks import NECKS
from stcmot.necks.upsample import UpsampleNeck

H, W = 64, 96


@pytest.fixture(scope="module")
def images() -> torch.Tensor:
    return torch.randn(2, 3, H, W, generator=torch.Generator().manual_seed(1))


def test_tiny_backbone(images):
    model = BACKBONES.build("tiny")
    assert (model.out_channels, model.stride) == (32, 4)
    assert model.feature_strides == [4, 8, 16, 32]
    # body 25,816 (five 3x3 convs + BN) + neck 31,808 (4 laterals + 3 smooth convs at 32 ch)
    assert sum(p.numel() for p in model.parameters()) == 57_624
    y = model(images)
    assert y.shape == (2, 32, H // 4, W // 4)
    y.mean().backward()
    assert all(p.grad is not None for p in model.parameters())
    assert BACKBONES.build({"name": "tiny", "out_channels": 8})(images).shape[1] == 8


def test_tiny_rejects_sizes_not_multiple_of_32():
    with pytest.raises(StcmotError, match="64x112"):
        BACKBONES.build("tiny")(torch.zeros(1, 3, 64, 112))


def test_timm_resnet18(images):
    model = BACKBONES.build({"name": "timm:resnet18"})
    assert (model.out_channels, model.stride) == (64, 4)
    assert model.feature_strides == [2, 4, 8, 16, 32]
    assert model.neck.used == [1, 2, 3, 4]  # the stride-2 stem is not fused
    with torch.no_grad():
        assert model.eval()(images).shape == (2, 64, H // 4, W // 4)


def test_timm_out_indices_without_stride_4_upsamples_from_the_finest(images):
    model = BACKBONES.build({"name": "timm:resnet18", "out_indices": [3, 4], "out_channels": 16})
    assert model.feature_strides == [16, 32]
    assert len(model.neck.extra) == 2  # 16 -> 8 -> 4
    assert model(images).shape == (2, 16, H // 4, W // 4)


def test_timm_kwargs_reach_timm_and_bad_ones_are_stcmot_errors():
    model = BACKBONES.build({"name": "timm:resnet18", "drop_path_rate": 0.1})
    assert model.body.layer4[1].drop_path.drop_prob == pytest.approx(0.1)  # last block
    with pytest.raises(StcmotError, match="timm cannot build 'resnet18'"):
        BACKBONES.build({"name": "timm:resnet18", "out_indices": [7]})


def test_unknown_timm_name_lists_close_matches():
    with pytest.raises(StcmotError, match="unknown timm model 'resnet81'") as exc:
        BACKBONES.build("timm:resnet81")
    assert "resnet18" in str(exc.value)
    with pytest.raises(StcmotError) as exc:
        BACKBONES.build("timm:convnxt_tiny")
    assert "convnext_tiny" in str(exc.value)


def test_timm_pretrained_without_weights_is_an_error_and_no_network(monkeypatch):
    def no_network(*args, **kwargs):
        raise AssertionError("the network was touched")

    monkeypatch.setattr(socket, "getaddrinfo", no_network)
    monkeypatch.setattr(socket.socket, "connect", no_network)
    with pytest.raises(StcmotError, match="cannot be downloaded.*model.backbone.weights"):
        BACKBONES.build({"name": "timm:resnet18", "pretrained": True})


@pytest.mark.parametrize("suffix", [".safetensors", ".pth"])
def test_timm_local_weights_load_into_the_body(tmp_path, suffix):
    timm = pytest.importorskip("timm")
    torch.manual_seed(3)
    full = timm.create_model("resnet18")  # a classifier model, as timm's weight files are
    path = tmp_path / f"resnet18{suffix}"
    if suffix == ".safetensors":
        from safetensors.torch import save_file

        save_file(full.state_dict(), str(path))
    else:
        torch.save(full.state_dict(), path)
    model = BACKBONES.build({"name": "timm:resnet18", "pretrained": True, "weights": str(path)})
    report = model.load_report
    assert report.missing == [] and report.mismatched_shape == []
    assert sorted(report.unexpected) == ["fc.bias", "fc.weight"]
    torch.testing.assert_close(model.body.conv1.weight, full.conv1.weight, rtol=0, atol=0)
    torch.testing.assert_close(
        model.body.layer4[1].bn2.running_var, full.layer4[1].bn2.running_var, rtol=0, atol=0
    )


def test_neck_registered_and_fuses_to_stride_4():
    assert "upsample" in NECKS.list()
    neck = NECKS.build(
        {"name": "upsample", "mode": "nearest"}, in_channels=[8, 16, 32], strides=[4, 8, 16]
    )
    feats = [torch.randn(2, c, 32 // s, 48 // s) for c, s in [(8, 4), (16, 8), (32, 16)]]
    assert neck(feats).shape == (2, 64, 8, 12)
    # one stride only (a ViT's blocks at stride 16): fused, then two x2 steps to stride 4
    vit = UpsampleNeck([24, 24], [16, 16], out_channels=8)
    assert len(vit.extra) == 2
    assert vit([torch.randn(1, 24, 2, 3)] * 2).shape == (1, 8, 8, 12)


@pytest.mark.parametrize(
    ("channels", "strides", "message"),
    [
        ([8, 16], [4], "2 channel counts and 1 strides"),
        ([8], [6], "power-of-2"),
        ([8], [2], "4 to 32"),
    ],
)
def test_neck_errors(channels, strides, message):
    with pytest.raises(StcmotError, match=message):
        UpsampleNeck(channels, strides)
