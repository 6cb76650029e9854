"""Every plugin kind in one place: the registries of the plugin packages, above all of them.

The plugin packages (``backbones``, ``necks``, ``heads``, ``trackers``, ``data``) each create
their registry from :class:`stcmot.Registry`; this module imports them, so it sits above them in
the import graph and nothing below imports it.
"""

from __future__ import annotations

from stcmot._registry import Registry, registries

__all__ = ["all_registries"]


def all_registries() -> dict[str, Registry]:
    """Every registry by kind (``backbones``, ``heads``, ...), importing their packages first."""
    import stcmot.backbones  # noqa: F401  (each package creates and fills its registry)
    import stcmot.data  # noqa: F401
    import stcmot.heads  # noqa: F401
    import stcmot.necks  # noqa: F401
    import stcmot.trackers  # noqa: F401

    return registries()
