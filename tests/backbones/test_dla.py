"""DLA-34 + DLAUp + IDAUp: shapes, official state-dict names, sizes, DCN numerics, errors."""

from __future__ import annotations

import socket

import pytest
import torch
import torch.nn.functional as F

from stcmot.backbones import BACKBONES
from stcmot.backbones.dla import DLABackbone, ModulatedDeformConv2d, fill_up_weights
from stcmot.errors import StcmotError

H, W = 64, 96  # small multiples of 32


@pytest.fixture(scope="module")
def images() -> torch.Tensor:
    return torch.randn(2, 3, H, W, generator=torch.Generator().manual_seed(0))


@pytest.fixture(scope="module")
def dla34_dcn() -> DLABackbone:
    torch.manual_seed(0)
    return BACKBONES.build({"name": "dla34", "dcn": True})


def test_registered_names():
    names = BACKBONES.list()
    assert {"dla34", "dla_tiny", "tiny", "timm:"} <= set(names)


@pytest.mark.parametrize("dcn", [True, False])
def test_dla34_output_is_64_channels_at_stride_4(dcn, images, dla34_dcn):
    model = dla34_dcn if dcn else BACKBONES.build({"name": "dla34", "dcn": False})
    assert (model.out_channels, model.stride) == (64, 4)
    with torch.no_grad():
        y = model.eval()(images)
    assert y.shape == (2, 64, H // 4, W // 4)
    assert torch.isfinite(y).all()


def test_dla34_official_state_dict_names(dla34_dcn):
    keys = set(dla34_dcn.state_dict())
    # the authors' state-dict names: CenterNet's pose_dla_dcn.py naming
    for k in [
        "base.base_layer.0.weight",
        "base.base_layer.1.running_var",
        "base.level0.0.weight",
        "base.level1.1.weight",
        "base.level2.tree1.conv1.weight",
        "base.level2.tree2.bn2.bias",
        "base.level2.root.conv.weight",
        "base.level2.project.0.weight",
        "base.level3.tree1.tree1.conv1.weight",
        "base.level3.tree2.root.conv.weight",
        "base.level3.project.1.running_mean",  # the official, never-used projection
        "base.level5.root.bn.weight",
        "dla_up.ida_0.proj_1.conv.weight",
        "dla_up.ida_0.proj_1.conv.bias",
        "dla_up.ida_0.proj_1.conv.conv_offset_mask.weight",
        "dla_up.ida_0.proj_1.conv.conv_offset_mask.bias",
        "dla_up.ida_0.proj_1.actf.0.weight",
        "dla_up.ida_0.up_1.weight",
        "dla_up.ida_1.node_2.conv.weight",
        "dla_up.ida_2.proj_3.conv.weight",
        "dla_up.ida_2.node_3.actf.0.running_mean",
        "ida_up.proj_1.conv.weight",
        "ida_up.proj_2.conv.conv_offset_mask.weight",
        "ida_up.up_2.weight",
        "ida_up.node_2.actf.0.running_mean",
    ]:
        assert k in keys, k
    assert "dla_up.ida_0.up_1.bias" not in keys  # upsampling has no bias
    assert "dla_up.ida_2.proj_4.conv.weight" not in keys
    # 16 DCN layers: 2 + 4 + 6 in DLAUp and 4 in the final IDAUp (CenterNet's DLA-34 with DCN)
    dcn_layers = [k for k in keys if k.endswith("conv_offset_mask.weight")]
    assert len(dcn_layers) == 16
    assert dla34_dcn.state_dict()["ida_up.up_2.weight"].shape == (64, 1, 8, 8)  # x4: k = 8


def test_dla34_parameter_counts(dla34_dcn):
    def count(m):
        return sum(p.numel() for p in m.parameters())

    # DLA-34 body: 15,229,104 (= timm's dla34 features_only) + 41,728 for the
    # never-used projections of level3 (64->128: 8192 + 256) and level4 (128->256: 32768 + 512).
    assert count(dla34_dcn.base) == 15_229_104 + 41_728 == 15_270_832
    # DLAUp, by hand: ida_0 (o=256) 1,304,859 proj + 4,096 up + 652,827 node = 1,961,782;
    # ida_1 (o=128) 2 x 357,531 + 2 x 2,048 + 2 x 178,971 = 1,077,100; ida_2 (o=64)
    # 3 x 105,051 + 3 x 1,024 + 3 x 52,635 = 476,130. A DeformConv(ci, co) has
    # 9*ci*co + co (DCN weight, bias) + 27*9*ci + 27 (offset/mask conv) + 2*co (BN).
    assert count(dla34_dcn.dla_up) == 1_961_782 + 1_077_100 + 476_130 == 3_515_012
    # final IDAUp: 105,051 + 1,024 + 52,635 + 209,883 + 4,096 + 52,635
    assert count(dla34_dcn.ida_up) == 425_324
    assert count(dla34_dcn) == 19_211_168
    # without DCN the 16 offset/mask convs (27*9*ci + 27 each) are gone
    assert count(BACKBONES.build({"name": "dla34", "dcn": False})) == 18_573_104
    frozen = sum(p.numel() for p in dla34_dcn.parameters() if not p.requires_grad)
    assert frozen == 41_728


def test_dla_body_matches_timm_dla34_exactly(dla34_dcn):
    """timm's dla34 is an independent port of the same network: equal weights, equal maps."""
    timm = pytest.importorskip("timm")
    ref = timm.create_model("dla34", features_only=True, out_indices=(0, 1, 2, 3, 4, 5))
    body = dla34_dcn.base
    missing = body.load_state_dict(ref.state_dict(), strict=False).missing_keys
    # timm drops the never-used projections of the two 2-level trees
    assert sorted({k.rsplit(".", 2)[0] for k in missing}) == ["level3.project", "level4.project"]
    x = torch.randn(1, 3, 64, 64)
    with torch.no_grad():
        ours, theirs = body.eval()(x), ref.eval()(x)
    assert [o.shape[1] for o in ours] == [16, 32, 64, 128, 256, 512]
    for a, b in zip(ours, theirs, strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_dla_tiny_shapes_and_out_channels(images):
    for c in (16, 32):
        model = BACKBONES.build({"name": "dla_tiny", "out_channels": c})
        assert (model.out_channels, model.stride) == (c, 4)
        assert model(images).shape == (2, c, H // 4, W // 4)
    plain = BACKBONES.build({"name": "dla_tiny", "dcn": False})
    assert not any("conv_offset_mask" in k for k in plain.state_dict())
    assert "ida_up.node_2.conv.weight" in plain.state_dict()


def test_backward_reaches_every_trainable_parameter(images):
    torch.manual_seed(0)
    model = BACKBONES.build("dla_tiny").train()
    model(images).square().mean().backward()
    no_grad = [n for n, p in model.named_parameters() if p.requires_grad and p.grad is None]
    assert no_grad == []  # DDP without find_unused_parameters needs this
    frozen = [n for n, p in model.named_parameters() if not p.requires_grad]
    assert frozen and all(".project." in n for n in frozen)
    for name, p in model.named_parameters():
        if name.endswith("conv_offset_mask.weight"):
            assert p.grad[:18].abs().sum() > 0, f"{name}: no offset gradient"
            assert p.grad[18:].abs().sum() > 0, f"{name}: no mask gradient"


def test_zero_init_dcn_is_half_a_plain_conv():
    torch.manual_seed(0)
    dcn = ModulatedDeformConv2d(5, 7)
    with torch.no_grad():
        dcn.bias.normal_()  # bias is added after the mask, not halved
    x = torch.randn(2, 5, 9, 11)
    expected = 0.5 * F.conv2d(x, dcn.weight, None, padding=1) + dcn.bias[None, :, None, None]
    torch.testing.assert_close(dcn(x), expected, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("axis", ["y", "x"])
def test_dcn_offset_layout_is_dy_dx_per_tap(axis):
    """A constant +1 offset on one axis (mask ~ 1) equals a plain conv of the shifted input.

    This pins DCNv2's channel order (dy, dx for each tap) that official checkpoints rely on.
    """
    torch.manual_seed(0)
    dcn = ModulatedDeformConv2d(3, 4)
    with torch.no_grad():
        bias = dcn.conv_offset_mask.bias  # (27,): 18 offsets then 9 mask logits
        bias[0:18:2] = 1.0 if axis == "y" else 0.0
        bias[1:18:2] = 1.0 if axis == "x" else 0.0
        bias[18:] = 40.0  # sigmoid(40) == 1 in float32
    x = torch.randn(1, 3, 8, 10)
    # tap (i, j) at output (r, c) reads x[r + i - 1 + 1, c + j - 1] (axis y): a plain conv of
    # x padded by one more zero row below, evaluated one row further down
    if axis == "y":
        expected = F.conv2d(F.pad(x, (0, 0, 0, 1)), dcn.weight, dcn.bias, padding=1)[:, :, 1:]
    else:
        expected = F.conv2d(F.pad(x, (0, 1)), dcn.weight, dcn.bias, padding=1)[..., 1:]
    torch.testing.assert_close(dcn(x), expected, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("factor", [2, 4])
def test_upsampling_starts_as_bilinear(factor):
    up = torch.nn.ConvTranspose2d(
        3, 3, 2 * factor, stride=factor, padding=factor // 2, groups=3, bias=False
    )
    fill_up_weights(up)
    x = torch.randn(1, 3, 6, 7)
    y = up(x)
    ref = F.interpolate(x, scale_factor=factor, mode="bilinear", align_corners=False)
    assert y.shape == ref.shape
    m = factor  # the borders differ (zero padding vs edge clamping); the interior is equal
    torch.testing.assert_close(y[..., m:-m, m:-m], ref[..., m:-m, m:-m], rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("size", [(64, 80), (48, 96), (100, 100)])
def test_input_not_a_multiple_of_32_is_a_clear_error(size):
    model = BACKBONES.build({"name": "dla_tiny", "dcn": False})
    with pytest.raises(StcmotError, match=f"{size[0]}x{size[1]}.*multiples of 32"):
        model(torch.zeros(1, 3, *size))
    with pytest.raises(StcmotError, match=r"\(B, 3, H, W\)"):
        model(torch.zeros(1, 1, 64, 64))


def test_pretrained_without_weights_is_an_error_and_no_network(monkeypatch):
    def no_network(*args, **kwargs):
        raise AssertionError("the network was touched")

    monkeypatch.setattr(socket, "getaddrinfo", no_network)
    monkeypatch.setattr(socket.socket, "connect", no_network)
    with pytest.raises(StcmotError, match="cannot be downloaded.*model.backbone.weights"):
        BACKBONES.build({"name": "dla34", "pretrained": True})
