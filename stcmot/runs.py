"""Run folders: ``<root>/<verb>/<name>``, with a fresh ``-2``, ``-3``, ... suffix, never overwritten."""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

from stcmot.errors import StcmotError

_NAME_RE = re.compile(r"^[\w.+-]+$")


@dataclass(frozen=True)
class RunConfig:
    """Where a run's folder goes (the recipe's ``run`` section).

    Attributes:
        root: runs go to ``<root>/<verb>/<name>``.
        name: the run name (default: the recipe's name).
        exist_ok: reuse the folder instead of adding ``-2``, ``-3``, ...
    """

    root: str = "runs"
    name: str | None = None
    exist_ok: bool = False


def new_run_dir(root: str | os.PathLike, verb: str, name: str, *, exist_ok: bool = False) -> Path:
    """Create and return a new run folder.

    ``runs/fit/visdrone`` is taken first; if it exists, ``visdrone-2``, ``visdrone-3``, ... The
    folder is created with an exclusive ``mkdir``, so two runs started at once never share one.
    With ``exist_ok=True`` the plain name is reused.

    Raises:
        StcmotError: a name with path separators or odd characters.
    """
    if not _NAME_RE.match(name):
        raise StcmotError(
            f"run name {name!r} may only hold letters, digits and . _ + -", field="run.name"
        )
    parent = Path(root) / verb
    parent.mkdir(parents=True, exist_ok=True)
    if exist_ok:
        path = parent / name
        path.mkdir(exist_ok=True)
        return path
    for i in range(1, 100_000):
        path = parent / (name if i == 1 else f"{name}-{i}")
        try:
            path.mkdir()
            return path
        except FileExistsError:
            continue
    raise StcmotError(f"no free run folder name under {parent} for {name!r}")  # pragma: no cover


def latest_run_dir(root: str | os.PathLike, verb: str, name: str) -> Path | None:
    """The newest existing ``<root>/<verb>/<name>[-N]`` folder (the highest N), or None."""
    parent = Path(root) / verb
    if not parent.is_dir():
        return None
    found = []
    for p in parent.iterdir():
        if p.is_dir() and (p.name == name or re.fullmatch(re.escape(name) + r"-(\d+)", p.name)):
            found.append((1 if p.name == name else int(p.name.rsplit("-", 1)[1]), p))
    return max(found)[1] if found else None


def start_run(cfg, verb: str, name: str | None = None) -> Path:
    """Create the run folder of a recipe and write the resolved recipe into it as ``config.yaml``.

    The folder is ``<cfg.run.root>/<verb>/<name or cfg.run.name or cfg.name>`` with a fresh
    suffix unless ``cfg.run.exist_ok``.
    """
    from stcmot.config import save_recipe

    run_name = name or cfg.run.name or cfg.name
    path = new_run_dir(cfg.run.root, verb, run_name, exist_ok=bool(cfg.run.exist_ok))
    save_recipe(cfg, path / "config.yaml")
    return path
