"""Building blocks of the heads: the FairMOT/CenterNet conv branch, a channel LayerNorm, the
heatmap prior and the ``official`` / ``paper`` variant names."""

from __future__ import annotations

from torch import Tensor, nn

from stcmot.errors import StcmotError

__all__ = ["VARIANTS", "HM_BIAS", "check_variant", "head_branch", "LayerNorm2d"]

VARIANTS = ("official", "paper")

# -log((1 - 0.1) / 0.1): the CenterNet prior of a 0.1 object probability per heatmap cell.
HM_BIAS = -2.19


def check_variant(module: str, variant: str) -> str:
    """Return ``variant`` if it is ``"official"`` or ``"paper"``; raise StcmotError otherwise."""
    if variant not in VARIANTS:
        valid = ", ".join(repr(v) for v in VARIANTS)
        raise StcmotError(f"unknown {module} variant {variant!r} (valid: {valid})", field="variant")
    return variant


def head_branch(
    in_channels: int, head_conv: int, out_channels: int, final_bias: float = 0.0
) -> nn.Sequential:
    """The FairMOT/CenterNet head: 3x3 conv (bias), ReLU, 1x1 conv (bias).

    Weights keep PyTorch's default init; the first bias is 0 and the last is ``final_bias``
    (``-2.19`` for heatmaps, 0 otherwise). Indices 0 and 2 hold the parameters, as in the
    official state dict (``hm.0.weight``, ``hm.2.bias``).
    """
    if head_conv <= 0:
        raise StcmotError(f"head_conv must be a positive channel count, got {head_conv}")
    branch = nn.Sequential(
        nn.Conv2d(in_channels, head_conv, kernel_size=3, padding=1, bias=True),
        nn.ReLU(inplace=True),
        nn.Conv2d(head_conv, out_channels, kernel_size=1, bias=True),
    )
    nn.init.zeros_(branch[0].bias)
    nn.init.constant_(branch[2].bias, final_bias)
    return branch


class LayerNorm2d(nn.LayerNorm):
    """LayerNorm over the channel dimension of a (B, C, H, W) map, at every position.

    Parameters are those of ``nn.LayerNorm(channels)`` (``weight``, ``bias``, shape (C,)).

    Shapes: (B, C, H, W) -> (B, C, H, W).
    """

    def __init__(self, channels: int, eps: float = 1e-5) -> None:
        super().__init__(channels, eps=eps)

    def forward(self, x: Tensor) -> Tensor:
        x = super().forward(x.permute(0, 2, 3, 1))  # (B, H, W, C)
        return x.permute(0, 3, 1, 2)  # (B, C, H, W)
