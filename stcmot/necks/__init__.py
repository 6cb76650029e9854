"""Necks: multi-scale backbone features to one stride-4 map (DLAUp/IDAUp, FPN-like)."""

from stcmot._registry import Registry

NECKS = Registry(
    "necks",
    contract="neck(in_channels, strides, **kwargs) -> nn.Module to a stride-4 map",
    builtins=("stcmot.necks.upsample",),
)

__all__ = ["NECKS"]
