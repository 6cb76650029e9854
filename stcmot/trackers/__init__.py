"""Trackers: per-frame detections to tracks, one interface (update(detections) / reset()).

``build("bytetrack", mode="iou")`` is ``TRACKERS.build({"name": "bytetrack", "mode": "iou"})``.
The built-in trackers (``bytetrack``, ``sort``) load on the first registry lookup; their classes
are importable from here too (``from stcmot.trackers import ByteTrack``), also lazily.
"""

from __future__ import annotations

from typing import Any

from stcmot._registry import Registry
from stcmot.trackers.base import InvalidDetectionsWarning, Tracker, Tracks

TRACKERS = Registry(
    "trackers",
    contract="tracker(**params) with update(detections, frame=None) -> Tracks and reset()",
    builtins=("stcmot.trackers.bytetrack", "stcmot.trackers.sort"),
)

_LAZY = {
    "ByteTrack": "stcmot.trackers.bytetrack",
    "Sort": "stcmot.trackers.sort",
    "CameraMotion": "stcmot.trackers.cmc",
}

__all__ = [
    "TRACKERS",
    "build",
    "Tracker",
    "Tracks",
    "InvalidDetectionsWarning",
    "ByteTrack",
    "Sort",
    "CameraMotion",
]


def build(name: str, **params: Any) -> Tracker:
    """A tracker by registered name: ``build("bytetrack", mode="iou", per_class=True)``."""
    return TRACKERS.build({"name": name, **params})


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'stcmot.trackers' has no attribute {name!r}")
