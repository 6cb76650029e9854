"""Trackers: per-frame detections to tracks, one interface (update(detections) / reset())."""

from stcmot._registry import Registry

TRACKERS = Registry(
    "trackers", contract="tracker(**params) with update(detections, frame=None) and reset()"
)

__all__ = ["TRACKERS"]
