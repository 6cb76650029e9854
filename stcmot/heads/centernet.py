"""The one-shot detection head (CenterNet hm/wh/reg) and the ReID embedding head, as in FairMOT."""

from __future__ import annotations

from torch import Tensor, nn

from stcmot.heads import HEADS
from stcmot.heads.blocks import HM_BIAS, head_branch

__all__ = ["CenterNetHead", "ReIDHead"]


@HEADS.register("centernet")
class CenterNetHead(nn.Module):
    """CenterNet detection head: class heatmap, box size and centre offset on the stride-4 map.

    Each branch is 3x3 conv ``in_channels -> head_conv`` (bias), ReLU, 1x1 conv
    ``head_conv -> out`` (bias), with submodule names ``hm``, ``wh``, ``reg`` matching the
    official state dict (``hm.0.weight`` ... ``reg.2.bias``). Init: the last ``hm`` bias is
    ``hm_bias`` (prior probability 0.1), every other conv bias is 0, weights keep PyTorch's
    default. (The official code leaves the first ``hm`` bias at PyTorch's default; the COCO
    CenterNet checkpoint overwrites it anyway.) The same module serves frame t-1 (through
    :meth:`heatmap`) and frame t; the official network also runs ``hm`` on the TDRM output.

    Args:
        in_channels: channels F of the feature map FM (64 for DLA-34).
        num_classes: C heatmap channels.
        head_conv: hidden width of every branch (256 official).
        hm_bias: final bias of the ``hm`` branch.

    Shapes:
        fm: (B, F, H, W) -> ``{"hm": (B, C, H, W) logits, "wh": (B, 2, H, W), "reg": (B, 2, H, W)}``.
    """

    def __init__(
        self,
        in_channels: int = 64,
        num_classes: int = 1,
        head_conv: int = 256,
        hm_bias: float = HM_BIAS,
    ) -> None:
        super().__init__()
        self.in_channels = in_channels
        self.num_classes = num_classes
        self.head_conv = head_conv
        self.hm_bias = hm_bias
        self.hm = head_branch(in_channels, head_conv, num_classes, final_bias=hm_bias)
        self.wh = head_branch(in_channels, head_conv, 2)
        self.reg = head_branch(in_channels, head_conv, 2)

    def heatmap(self, fm: Tensor) -> Tensor:
        """The ``hm`` branch alone: (B, F, H, W) -> (B, C, H, W) logits."""
        return self.hm(fm)

    def forward(self, fm: Tensor) -> dict[str, Tensor]:
        return {"hm": self.hm(fm), "wh": self.wh(fm), "reg": self.reg(fm)}


@HEADS.register("reid")
class ReIDHead(nn.Module):
    """FairMOT ReID head: a ``dim``-channel embedding at every stride-4 position.

    Submodule ``id`` (``id.0``, ``id.2`` in the state dict): 3x3 conv ``in_channels -> head_conv``,
    ReLU, 1x1 conv ``head_conv -> dim``; both biases 0, default weights. The embeddings are not
    normalised here (the loss and the tracker do that).

    Args:
        in_channels: channels F of FM.
        dim: embedding size D (128 official).
        head_conv: hidden width (256 official).

    Shapes:
        fm: (B, F, H, W) -> (B, D, H, W).
    """

    def __init__(self, in_channels: int = 64, dim: int = 128, head_conv: int = 256) -> None:
        super().__init__()
        self.in_channels = in_channels
        self.dim = dim
        self.head_conv = head_conv
        self.id = head_branch(in_channels, head_conv, dim)

    def forward(self, fm: Tensor) -> Tensor:
        return self.id(fm)
