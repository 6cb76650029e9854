"""Heads: stride-4 feature maps to named output maps (hm, wh, reg, id) and temporal heads."""

from stcmot._registry import Registry

HEADS = Registry(
    "heads",
    contract="head(**offered) -> nn.Module for one STCMOTNet slot (det, reid, tebm, tdrm; "
    "stcmot.slots), given the in_channels / num_classes / dim / head_conv it accepts",
    builtins=("stcmot.heads.centernet", "stcmot.heads.tebm", "stcmot.heads.tdrm"),
)

__all__ = ["HEADS"]
