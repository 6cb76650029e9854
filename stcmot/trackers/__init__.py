"""Trackers: per-frame detections to tracks, one interface (update(detections) / reset()).

``build("bytetrack", mode="iou")`` is ``TRACKERS.build({"name": "bytetrack", "mode": "iou"})``.
A tracker is one module of this package with one ``@TRACKERS.register`` decorator: the modules
are found by listing the package and imported on the first registry lookup (so ``import
stcmot`` stays light). Every built-in tracker class is importable from here by its class name
(``from stcmot.trackers import ByteTrack``), also lazily. The subclass contract is in
:class:`~stcmot.trackers.base.Tracker`.
"""

from __future__ import annotations

import pkgutil
from typing import Any

from stcmot._registry import Registry
from stcmot.trackers.base import InvalidDetectionsWarning, Tracker, TrackerOptions, Tracks

# every public module of this package (a listing: nothing is imported until the first lookup)
_MODULES = tuple(
    f"{__name__}.{m.name}" for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_")
)

TRACKERS = Registry(
    "trackers",
    contract="tracker(**params) with update(detections, frame=None) -> Tracks and reset()",
    builtins=_MODULES,
    cheap=True,
)

__all__ = [
    "TRACKERS",
    "build",
    "Tracker",
    "TrackerOptions",
    "Tracks",
    "InvalidDetectionsWarning",
    "CameraMotion",
]


def build(name: str, **params: Any) -> Tracker:
    """A tracker by registered name: ``build("bytetrack", mode="iou", per_class=True)``."""
    return TRACKERS.build({"name": name, **params})


def __getattr__(name: str) -> Any:
    if name == "CameraMotion":
        from stcmot.trackers.cmc import CameraMotion

        return CameraMotion
    if name[:1].isupper():  # a built-in tracker class, by its class name
        for key in TRACKERS.list():
            cls = TRACKERS.get(key)
            if getattr(cls, "__name__", None) == name and cls.__module__.startswith(__name__):
                return cls
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
