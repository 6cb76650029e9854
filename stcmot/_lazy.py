"""Lazy public names of a package: imported from their module on first use, so that importing
the package stays light (no torch, opencv or Lightning until a heavy name is asked for)."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping


def lazy(package: str, names: Mapping[str, str]) -> tuple[Callable, Callable]:
    """``(__getattr__, __dir__)`` for ``package`` serving ``names`` (public name -> module)."""

    def __getattr__(name: str):
        if name in names:
            value = getattr(importlib.import_module(names[name]), name)
            globals_of_package = importlib.import_module(package).__dict__
            globals_of_package[name] = value  # later lookups skip __getattr__
            return value
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__() -> list[str]:
        own = importlib.import_module(package).__dict__
        return sorted({*own, *names})

    return __getattr__, __dir__
