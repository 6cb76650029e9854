"""Framework notices stcmot causes and understands, silenced; what a user must act on stays.

Lightning and torch print a few lines on every run that say nothing a stcmot user can act on:
Lightning's advertisement of its cloud logger, its list of accelerators (GPU, TPU, HPU
available) and its mixed-precision line (stcmot's training line says the precision and the
device), the model summary's note that it cannot size a
bf16 model, torch's deprecation of ``LeafSpec`` that Lightning itself still triggers, the
logging-interval note of a short run, the empty-validation note of a fit without a
validation split and DDP's note on channels_last gradient strides.
:func:`quiet` filters exactly those (by message), once per process.
"""

from __future__ import annotations

import functools
import logging
import warnings

__all__ = ["quiet"]

# Lightning's rank_zero_info advertisements, and what stcmot's own training line says (the
# precision and the device; accelerators a CPU user does not have). Lightning's warning that
# a GPU is available but not used is a warning, not one of these, and stays.
_LOG_PREFIXES = (
    "💡 Tip:",
    "GPU available:",
    "TPU available:",
    "HPU available:",
    "Using bfloat16 Automatic Mixed Precision",
    "Using 16bit Automatic Mixed Precision",
    "`Trainer.fit` stopped: `max_",  # the schedule's end (not "No training batches")
)


class _DropTips(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return not str(record.getMessage()).startswith(_LOG_PREFIXES)


@functools.cache
def quiet() -> None:
    """Install the filters (idempotent)."""
    warnings.filterwarnings(
        "ignore",
        message=r"`isinstance\(treespec, LeafSpec\)` is deprecated",
        category=FutureWarning,
    )
    warnings.filterwarnings(
        "ignore",
        message=r"Precision .* is not supported by the model summary",
        category=UserWarning,
    )
    # a short run (fewer batches than log_every_n_steps: the epoch's mean is logged anyway)
    # and a fit without a validation split (its empty validation loader list)
    # and DDP's note on channels_last weights (the layout stcmot trains in): their gradients
    # are copied into its buckets, which costs a copy per step, not correctness
    for message in (
        r"The number of training batches \(\d+\) is smaller than the logging interval",
        r"Total length of `.*` across ranks is zero",
        r"Grad strides do not match bucket view strides",
    ):
        warnings.filterwarnings("ignore", message=message)
    for name in ("lightning.pytorch.utilities.rank_zero", "lightning.fabric.utilities.rank_zero"):
        logging.getLogger(name).addFilter(_DropTips())
