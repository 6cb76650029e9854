"""The data plugin registries: readers (``DATASETS``) and pair samplers (``SAMPLERS``).

A module of their own, below the readers and samplers that register into them and the
package that re-exports them, so that nothing imports back up.
"""

from __future__ import annotations

from stcmot._registry import Registry

__all__ = ["DATASETS", "SAMPLERS"]

DATASETS = Registry(
    "datasets",
    contract="reader(root, *, sequences=None, require_images=True) -> list[Sequence]",
    builtins=("stcmot.data.visdrone", "stcmot.data.uavdt", "stcmot.data.mot"),
)
SAMPLERS = Registry(
    "samplers",
    contract="sampler(**kwargs) with .previous(frames, num_frames, rng) -> previous frame numbers",
    builtins=("stcmot.data.samplers",),
    cheap=True,
)
