"""A researcher's own head, registered by name, used from a recipe without touching stcmot."""

from __future__ import annotations

import torch
from torch import nn

from stcmot import HEADS, build_model


@HEADS.register("light_reid_test")
class LightReID(nn.Module):
    """A 1x1-conv ReID head (takes only what it needs from what the network offers)."""

    def __init__(self, in_channels: int, dim: int = 128):
        super().__init__()
        self.proj = nn.Conv2d(in_channels, dim, 1)

    def forward(self, fm):
        return self.proj(fm)


def test_custom_head_from_a_recipe_trains():
    net = build_model(
        "visdrone",
        [
            "model.backbone={name: tiny}",
            "model.heads.reid={name: light_reid_test}",
            "model.reid_dim=128",
            "data.input_size=[64,96]",
            "model.head_conv=16",
        ],
    )
    assert (
        isinstance(net.reid, LightReID) and net.reid.proj.in_channels == net.backbone.out_channels
    )
    x = torch.rand(2, 3, 64, 96)
    prev, cur = net(x, x)
    assert cur["id"].shape == (2, 128, 16, 24)
    cur["id"].sum().backward()
    assert net.reid.proj.weight.grad is not None


def test_prebuilt_module_passes_through_the_registry():
    head = LightReID(32)
    assert HEADS.build(head) is head
