"""The STCMOT network, its decode, and building / loading it from recipes and checkpoints."""

from __future__ import annotations

from stcmot.models.api import build_model, load_model

__all__ = ["build_model", "load_model"]
