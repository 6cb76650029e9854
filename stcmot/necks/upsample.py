"""A light top-down neck: multi-scale features (strides 4..32) to one stride-4 map."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from stcmot.errors import StcmotError
from stcmot.necks import NECKS

__all__ = ["UpsampleNeck"]


def _conv_bn_relu(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, padding=1, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


@NECKS.register("upsample")
class UpsampleNeck(nn.Module):
    """Top-down fusion of feature maps to ``out_channels`` at stride 4 (an FPN-like path).

    The features with strides 4 to 32 are used (finer ones, e.g. a stride-2 stem, are
    ignored). From the coarsest: 1x1 ``lateral`` conv; then for each finer map, upsample the
    running map to its size, add its 1x1 lateral, and apply a 3x3 conv + BN + ReLU
    (``smooth``). If the finest used map is coarser than stride 4, it is upsampled x2 with a
    3x3 conv + BN + ReLU (``extra``) until stride 4.

    Args:
        in_channels: channels of each input feature, in the order ``forward`` receives them.
        strides: stride of each input feature (powers of 2), same order.
        out_channels: channels of the output map.
        mode: ``"bilinear"`` or ``"nearest"`` upsampling.

    Raises:
        StcmotError: lengths differ, a stride is not a power of 2, or no feature has a
            stride between 4 and 32.
    """

    stride = 4

    def __init__(
        self,
        in_channels: Sequence[int],
        strides: Sequence[int],
        out_channels: int = 64,
        mode: str = "bilinear",
    ) -> None:
        super().__init__()
        in_channels, strides = [int(c) for c in in_channels], [int(s) for s in strides]
        if len(in_channels) != len(strides):
            raise StcmotError(
                f"neck 'upsample' got {len(in_channels)} channel counts and {len(strides)} strides"
            )
        if any(s <= 0 or s & (s - 1) for s in strides):
            raise StcmotError(f"neck 'upsample' needs power-of-2 strides, got {strides}")
        if mode not in ("bilinear", "nearest"):
            raise StcmotError(f"neck 'upsample' mode must be 'bilinear' or 'nearest', got {mode!r}")
        used = [i for i, s in enumerate(strides) if 4 <= s <= 32]
        if not used:
            raise StcmotError(
                f"neck 'upsample' needs at least one feature with stride 4 to 32, got {strides}"
            )
        # finest first; a later map of the same stride (e.g. a ViT's blocks) is fused as well
        used.sort(key=lambda i: strides[i])
        self.used = used
        self.mode = mode
        self.out_channels = int(out_channels)
        self.lateral = nn.ModuleList(nn.Conv2d(in_channels[i], out_channels, 1) for i in used)
        self.smooth = nn.ModuleList(
            _conv_bn_relu(out_channels, out_channels) for _ in range(len(used) - 1)
        )
        finest = strides[used[0]]
        self.extra = nn.ModuleList(
            _conv_bn_relu(out_channels, out_channels) for _ in range(int(math.log2(finest // 4)))
        )

    def _up(self, x: torch.Tensor, size: Sequence[int] | None = None) -> torch.Tensor:
        align = False if self.mode == "bilinear" else None
        if size is None:
            return F.interpolate(x, scale_factor=2.0, mode=self.mode, align_corners=align)
        return F.interpolate(x, size=tuple(size), mode=self.mode, align_corners=align)

    def forward(self, features: Sequence[torch.Tensor]) -> torch.Tensor:
        """Feature maps (B, C_i, H/s_i, W/s_i) in ``in_channels`` order -> (B, out, H/4, W/4)."""
        feats = [features[i] for i in self.used]  # finest first
        y = self.lateral[-1](feats[-1])  # coarsest, (B, out, H/s, W/s)
        for k in range(len(feats) - 2, -1, -1):
            lat = self.lateral[k](feats[k])  # (B, out, H/s_k, W/s_k)
            if lat.shape[-2:] != y.shape[-2:]:
                y = self._up(y, lat.shape[-2:])
            y = self.smooth[k](lat + y)
        for block in self.extra:  # finest used stride > 4
            y = block(self._up(y))
        return y
