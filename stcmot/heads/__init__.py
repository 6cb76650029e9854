"""Heads: stride-4 feature maps to named output maps (hm, wh, reg, id) and temporal heads."""

from stcmot._lazy import lazy
from stcmot._registry import Registry

HEADS = Registry(
    "heads",
    contract="head(**offered) -> nn.Module for one STCMOTNet slot (det, reid, tebm, tdrm; "
    "stcmot.slots), given the in_channels / num_classes / dim / head_conv it accepts",
    builtins=("stcmot.heads.centernet", "stcmot.heads.tebm", "stcmot.heads.tdrm"),
)

_LAZY = {  # heavy (torch) public names, imported on first use
    "CenterNetHead": "stcmot.heads.centernet",
    "ReIDHead": "stcmot.heads.centernet",
    "TEBM": "stcmot.heads.tebm",
    "TDRM": "stcmot.heads.tdrm",
    "MaxCSAM": "stcmot.heads.tdrm",
}
__getattr__, __dir__ = lazy(__name__, _LAZY)

__all__ = ["HEADS", "CenterNetHead", "ReIDHead", "TEBM", "TDRM", "MaxCSAM"]
