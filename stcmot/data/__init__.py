"""Data sets: readers, the sequence data model, pair samplers, augmentation and targets.

Public entry point: :func:`load_sequences`. Also here: table and image I/O (:mod:`.io`), the
frame sources of ``stcmot track`` (:mod:`.sources`) and the letterbox (:mod:`.letterbox`).
Heavy pieces (opencv, torch, Lightning) are only imported by the modules that need them.
"""

from __future__ import annotations

from stcmot._lazy import lazy
from stcmot.data.registries import DATASETS, SAMPLERS
from stcmot.data.sequence import Annotations, Sequence


def load_sequences(root, format: str | None = None, **kwargs) -> list[Sequence]:
    """Read every sequence of a data set root.

    Args:
        root: the data set folder (``VisDrone2019-MOT-train``, the UAVDT root holding
            ``UAV-benchmark-M`` and ``GT``, a MOTChallenge split folder, ...).
        format: ``visdrone``, ``uavdt``, ``mot`` or any registered reader; detected from the
            folder layout when None.
        **kwargs: passed to the reader (``sequences=[names]``, ``require_images=False``).

    Returns:
        The sequences sorted by name.

    Raises:
        stcmot.errors.DataError: missing folders, malformed files (with file and line).
    """
    from stcmot.data import formats

    return formats.load_sequences(root, format, **kwargs)


_LAZY = {  # heavy (torch) public names, imported on first use
    "PairDataModule": "stcmot.data.datamodule",
    "FramePairDataset": "stcmot.data.pairs",
    "DataConfig": "stcmot.data.config",
    "AugmentConfig": "stcmot.data.transforms",
}
__getattr__, __dir__ = lazy(__name__, _LAZY)

__all__ = [
    "Annotations",
    "Sequence",
    "DATASETS",
    "SAMPLERS",
    "load_sequences",
    "PairDataModule",
    "FramePairDataset",
    "DataConfig",
    "AugmentConfig",
]
