"""Your own code in a run: modules or files imported before a recipe is checked, so that the
plugins they register (``@HEADS.register(...)``) can be named in it.

A spec is a module name (``my_pkg.heads``) or a path to a Python file (``./my_heads.py``,
anything ending in ``.py`` or holding a path separator), imported by path. What a process
imported is remembered: :func:`stcmot.load_recipe` writes it into the recipe's ``imports``
(with files as absolute paths), so a run's ``config.yaml`` and checkpoints name the code they
need, and :func:`stcmot.load_model` imports it again.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import os
import sys
from collections.abc import Iterable
from pathlib import Path

from stcmot.errors import StcmotError

__all__ = ["import_modules", "imported", "is_path"]

_IMPORTED: dict[str, str] = {}  # resolved spec -> module name, in import order


def is_path(spec: str) -> bool:
    """A file path (imported by path) rather than a module name."""
    return spec.endswith(".py") or "/" in spec or os.sep in spec


def _resolve(spec: str, base_dir: str | os.PathLike | None) -> str:
    if not is_path(spec):
        return spec
    path = Path(spec).expanduser()
    if not path.is_absolute():
        path = Path(base_dir or os.getcwd()) / path
    return str(path.resolve())


def import_modules(
    specs: Iterable[str], base_dir: str | os.PathLike | None = None, *, what: str = ""
) -> list[str]:
    """Import each spec once (a second call with the same module or file does nothing, so its
    registrations are not repeated).

    Args:
        specs: module names or ``.py`` file paths.
        base_dir: what relative file paths are relative to (default: the working directory).
        what: where the specs come from, for the error (``"the checkpoint's recipe"``).

    Returns:
        The resolved specs (files as absolute paths), in order.

    Raises:
        StcmotError: one line naming the module and the exception (a missing file, a missing
            module, an error while it runs).
    """
    resolved = []
    for spec in specs:
        spec = str(spec).strip()
        if not spec:
            continue
        key = _resolve(spec, base_dir)
        resolved.append(key)
        if key in _IMPORTED:
            continue
        source = f" (named by {what})" if what else ""
        try:
            if is_path(spec):
                _import_file(Path(key))
            else:
                importlib.import_module(key)
        except StcmotError:
            raise
        except FileNotFoundError:
            raise StcmotError(f"cannot import {spec!r}{source}: no such file {key}") from None
        except BaseException as exc:  # noqa: BLE001 - the user's code: any failure is one line
            if isinstance(exc, (KeyboardInterrupt, SystemExit)):
                raise
            text = " ".join(str(exc).split()) or type(exc).__name__
            raise StcmotError(
                f"cannot import {spec!r}{source}: {type(exc).__name__}: {text}"
            ) from None
        _IMPORTED[key] = spec
    return resolved


def _import_file(path: Path) -> None:
    if not path.is_file():
        raise FileNotFoundError(path)
    digest = hashlib.sha1(str(path).encode()).hexdigest()[:10]
    name = f"stcmot_user_{path.stem}_{digest}"
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise ImportError(f"{path} is not a Python file")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        sys.modules.pop(name, None)
        raise


def imported() -> list[str]:
    """The resolved specs this process imported, in order."""
    return list(_IMPORTED)
