"""stcmot: STCMOT multiple object tracking for UAV video, as a modular PyTorch Lightning library.

Light at import: torch, opencv, Lightning and motmetrics are imported by the modules that use
them, not here.
"""

from stcmot._lazy import lazy
from stcmot._registry import Registry
from stcmot._version import __version__
from stcmot.backbones import BACKBONES
from stcmot.config import list_recipes, load_recipe
from stcmot.data import DATASETS, SAMPLERS, Annotations, Sequence, load_sequences
from stcmot.errors import DataError, RecipeError, RegistryError, StcmotError
from stcmot.heads import HEADS
from stcmot.necks import NECKS
from stcmot.trackers import TRACKERS

_LAZY = {  # heavy (torch, Lightning) entry points, imported on first use
    "build_model": "stcmot.models.api",
    "load_model": "stcmot.models.api",
    "Detections": "stcmot.detections",
    "STCMOTNet": "stcmot.models.network",
    "STCMOTModule": "stcmot.lit",
    "PairDataModule": "stcmot.data.datamodule",
    "fit": "stcmot.train",
}
__getattr__, __dir__ = lazy(__name__, _LAZY)


__all__ = [
    "__version__",
    "build_model",
    "load_model",
    "Detections",
    "STCMOTNet",
    "STCMOTModule",
    "PairDataModule",
    "fit",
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
