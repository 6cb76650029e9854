"""Necks: multi-scale backbone features to one stride-4 map (DLAUp/IDAUp, FPN-like)."""

from stcmot._registry import Registry

NECKS = Registry(
    "necks",
    contract="neck(in_channels=[...], strides=[...], out_channels=F, **kwargs) -> nn.Module "
    "fusing the feature list to one (B, F, H/4, W/4) map; .out_channels",
    builtins=("stcmot.necks.upsample",),
)

__all__ = ["NECKS"]
