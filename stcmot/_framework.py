"""Framework notices stcmot causes and understands, silenced; what a user must act on stays.

Lightning and torch print a few lines on every run that say nothing a stcmot user can act on:
Lightning's advertisement of its cloud logger, the model summary's note that it cannot size a
bf16 model, and torch's deprecation of ``LeafSpec`` that Lightning itself still triggers.
:func:`quiet` filters exactly those (by message), once per process.
"""

from __future__ import annotations

import functools
import logging
import warnings

__all__ = ["quiet"]

_LOG_PREFIXES = ("💡 Tip:",)  # Lightning's rank_zero_info advertisements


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
    for name in ("lightning.pytorch.utilities.rank_zero", "lightning.fabric.utilities.rank_zero"):
        logging.getLogger(name).addFilter(_DropTips())
