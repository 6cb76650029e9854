"""Heads: stride-4 feature maps to named output maps (hm, wh, reg, id) and temporal heads."""

from stcmot._registry import Registry

HEADS = Registry(
    "heads",
    contract="head(in_channels, **kwargs) -> nn.Module returning named maps",
    builtins=("stcmot.heads.centernet", "stcmot.heads.tebm", "stcmot.heads.tdrm"),
)

__all__ = ["HEADS"]
