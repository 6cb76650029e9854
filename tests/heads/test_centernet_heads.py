"""CenterNet detection head and ReID head: shapes, official init and state-dict names."""

from __future__ import annotations

import pytest
import torch

from stcmot import HEADS, StcmotError
from stcmot.heads.blocks import head_branch
from stcmot.heads.centernet import CenterNetHead, ReIDHead
from stcmot.ops import _plain_branch, branch_at, gather_at

B, F_CH, H, W = 2, 64, 16, 24


@pytest.fixture(scope="module")
def fm() -> torch.Tensor:
    return torch.randn(B, F_CH, H, W, generator=torch.Generator().manual_seed(0))


def test_registry_finds_builtin_heads() -> None:
    assert HEADS.get("centernet") is CenterNetHead
    assert HEADS.get("reid") is ReIDHead
    assert {"centernet", "reid", "tebm", "tdrm"} <= set(HEADS.list())


def test_centernet_shapes_and_heatmap(fm: torch.Tensor) -> None:
    head = CenterNetHead(in_channels=F_CH, num_classes=3, head_conv=32)
    out = head(fm)
    assert set(out) == {"hm", "wh", "reg"}
    assert out["hm"].shape == (B, 3, H, W)
    assert out["wh"].shape == (B, 2, H, W)
    assert out["reg"].shape == (B, 2, H, W)
    torch.testing.assert_close(head.heatmap(fm), out["hm"], rtol=0, atol=0)


def test_centernet_init_values() -> None:
    head = CenterNetHead(num_classes=10)
    assert torch.all(head.hm[2].bias == torch.tensor(-2.19))
    for name in ("hm.0.bias", "wh.0.bias", "wh.2.bias", "reg.0.bias", "reg.2.bias"):
        assert torch.count_nonzero(head.get_parameter(name)) == 0, name
    # weights keep PyTorch's default (kaiming-uniform with a = sqrt(5)): bound 1/sqrt(fan_in)
    bound = 1 / (64 * 9) ** 0.5
    assert head.hm[0].weight.abs().max() <= bound
    assert head.hm[0].weight.std() > 0.5 * bound / 3**0.5
    assert CenterNetHead(hm_bias=-4.6).hm[2].bias.item() == pytest.approx(-4.6)


def test_centernet_state_dict_names_are_official() -> None:
    keys = set(CenterNetHead().state_dict())
    assert keys == {
        f"{h}.{i}.{p}" for h in ("hm", "wh", "reg") for i in (0, 2) for p in ("weight", "bias")
    }
    sd = CenterNetHead(num_classes=10, head_conv=256).state_dict()
    assert sd["hm.0.weight"].shape == (256, 64, 3, 3)
    assert sd["hm.2.weight"].shape == (10, 256, 1, 1)


def test_reid_head(fm: torch.Tensor) -> None:
    head = ReIDHead(in_channels=F_CH, dim=128, head_conv=32)
    assert head(fm).shape == (B, 128, H, W)
    assert set(ReIDHead().state_dict()) == {"id.0.weight", "id.0.bias", "id.2.weight", "id.2.bias"}
    assert torch.count_nonzero(head.id[0].bias) == 0
    assert torch.count_nonzero(head.id[2].bias) == 0


def test_build_from_spec_and_bad_head_conv() -> None:
    head = HEADS.build({"name": "centernet", "num_classes": 2}, in_channels=32)
    assert head.hm[0].in_channels == 32 and head.hm[2].out_channels == 2
    with pytest.raises(StcmotError, match="head_conv"):
        CenterNetHead(head_conv=0)


@pytest.mark.parametrize("kernel", [3, 5])
def test_branch_at_positions_equals_the_whole_map_gathered(kernel) -> None:
    # the training path evaluates wh/reg at the object centres only; corners and edges
    # exercise the zero padding of the gathered neighbourhoods
    torch.manual_seed(0)
    branch = head_branch(6, 5, 2).double()
    branch[0] = torch.nn.Conv2d(6, 5, kernel, padding=kernel // 2).double()
    fm = torch.randn(2, 6, 7, 9, dtype=torch.double, requires_grad=True)
    ind = torch.tensor([[0, 8, 62, 31, 54], [9, 17, 45, 53, 30]])  # corners, edges, inside
    at = branch_at(branch, fm, ind)
    full = gather_at(branch(fm), ind)
    assert at.shape == (2, 5, 2)
    torch.testing.assert_close(at, full, rtol=0, atol=1e-12)
    w = torch.randn(2, 5, 2, dtype=torch.double)
    params = [fm, *branch.parameters()]
    for g_at, g_full in zip(
        torch.autograd.grad((at * w).sum(), params),
        torch.autograd.grad((full * w).sum(), params),
        strict=True,
    ):
        torch.testing.assert_close(g_at, g_full, rtol=0, atol=1e-12)


class _Doubled(torch.nn.Sequential):
    def forward(self, x):
        return super().forward(x) * 2


def _with_bn():
    return torch.nn.Sequential(
        torch.nn.Conv2d(4, 3, 3, padding=1), torch.nn.BatchNorm2d(3), torch.nn.Conv2d(3, 2, 1)
    ).eval()


def _hooked():
    branch = head_branch(4, 3, 2)
    branch[0].register_forward_hook(lambda m, args, out: out + 1.0)
    return branch


def _weight_normed():
    branch = head_branch(4, 3, 2)
    branch[0] = torch.nn.utils.parametrizations.weight_norm(branch[0])
    return branch


@pytest.mark.parametrize(
    "make",
    [_with_bn, lambda: _Doubled(*head_branch(4, 3, 2)), _hooked, _weight_normed],
    ids=["batchnorm", "sequential-subclass", "forward-hook", "parametrized"],
)
def test_branch_at_runs_other_modules_on_the_whole_map(make) -> None:
    # anything that is not exactly conv, ReLU, 1x1 conv is computed in full, then gathered
    torch.manual_seed(0)
    branch = make()
    with torch.no_grad():
        branch[0].bias.fill_(0.3)  # a bias or a hook the fast path would get wrong
    assert _plain_branch(branch) is None
    fm = torch.randn(1, 4, 5, 6)
    ind = torch.tensor([[0, 7, 29]])
    torch.testing.assert_close(branch_at(branch, fm, ind), gather_at(branch(fm), ind))
