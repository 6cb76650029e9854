"""Backbones: images (B, 3, H, W) to a 64-channel stride-4 feature map (B, 64, H/4, W/4)."""

from stcmot._registry import Registry

BACKBONES = Registry(
    "backbones",
    contract="backbone(**kwargs) -> nn.Module mapping (B,3,H,W) to (B,C,H/4,W/4); .out_channels",
    builtins=("stcmot.backbones.dla", "stcmot.backbones.timm_backbone"),
)

__all__ = ["BACKBONES"]
