"""stcmot: STCMOT multiple object tracking for UAV video, as a modular PyTorch Lightning library.

Light at import: torch, opencv, Lightning and motmetrics are imported by the modules that use
them, not here.
"""

from stcmot._registry import Registry
from stcmot._version import __version__
from stcmot.backbones import BACKBONES
from stcmot.config import list_recipes, load_recipe
from stcmot.data import DATASETS, SAMPLERS, Annotations, Sequence, load_sequences
from stcmot.errors import DataError, RecipeError, RegistryError, StcmotError
from stcmot.heads import HEADS
from stcmot.necks import NECKS
from stcmot.trackers import TRACKERS

_LAZY = {  # heavy (torch) entry points, imported on first use
    "build_model": "stcmot.models.api",
    "load_model": "stcmot.models.api",
    "Detections": "stcmot.detections",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'stcmot' has no attribute {name!r}")


__all__ = [
    "__version__",
    "build_model",
    "load_model",
    "Detections",
    "Registry",
    "BACKBONES",
    "NECKS",
    "HEADS",
    "TRACKERS",
    "SAMPLERS",
    "DATASETS",
    "Annotations",
    "Sequence",
    "load_sequences",
    "load_recipe",
    "list_recipes",
    "StcmotError",
    "RecipeError",
    "DataError",
    "RegistryError",
]
