"""The STCMOT network, its decode, and building / loading it from recipes and checkpoints."""

from __future__ import annotations

from stcmot._lazy import lazy
from stcmot.models.api import build_model, load_model

_LAZY = {  # heavy (torch) public names, imported on first use
    "STCMOTNet": "stcmot.models.network",
    "build_network": "stcmot.models.network",
    "decode": "stcmot.models.decode",
    "ModelConfig": "stcmot.models.config",
    "DecodeConfig": "stcmot.models.config",
}
__getattr__, __dir__ = lazy(__name__, _LAZY)

__all__ = [
    "build_model",
    "load_model",
    "STCMOTNet",
    "build_network",
    "decode",
    "ModelConfig",
    "DecodeConfig",
]
