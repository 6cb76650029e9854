"""Backbones: images (B, 3, H, W) to a 64-channel stride-4 feature map (B, 64, H/4, W/4)."""

from stcmot._lazy import lazy
from stcmot._registry import Registry

BACKBONES = Registry(
    "backbones",
    contract="backbone(**kwargs) -> nn.Module mapping (B,3,H,W) to (B,C,H/4,W/4); .out_channels",
    builtins=("stcmot.backbones.dla", "stcmot.backbones.timm_backbone"),
)

_LAZY = {  # heavy (torch) public names, imported on first use
    "DLABackbone": "stcmot.backbones.dla",
    "PyramidBackbone": "stcmot.backbones.timm_backbone",
}
__getattr__, __dir__ = lazy(__name__, _LAZY)

__all__ = ["BACKBONES", "DLABackbone", "PyramidBackbone"]
