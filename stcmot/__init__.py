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

__all__ = [
    "__version__",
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
