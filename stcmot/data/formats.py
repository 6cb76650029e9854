"""Choosing a reader: :func:`load_sequences` by format name or by the folder layout."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

from stcmot.data.mot import looks_like_mot, read_mot
from stcmot.data.registries import DATASETS
from stcmot.data.sequence import Sequence
from stcmot.data.uavdt import looks_like_uavdt, read_uavdt
from stcmot.data.visdrone import looks_like_visdrone, read_visdrone
from stcmot.errors import DataError

__all__ = ["LAYOUTS", "detect_format", "load_sequences", "read_mot", "read_uavdt", "read_visdrone"]

# Built-in layouts, in the order they are tried. Readers from plugins are chosen by name.
LAYOUTS: dict[str, tuple[str, Callable[[Path], bool]]] = {
    "visdrone": ("sequences/ and annotations/<seq>.txt", looks_like_visdrone),
    "uavdt": ("GT/<seq>_gt.txt or UAV-benchmark-M/", looks_like_uavdt),
    "mot": ("<seq>/gt/gt.txt, <seq>/seqinfo.ini or <seq>/img1/", looks_like_mot),
}


def _check_root(root: str | os.PathLike) -> Path:
    root = Path(root)
    if not root.exists():
        raise DataError("data set root does not exist", file=root)
    if not root.is_dir():
        raise DataError("data set root is not a folder", file=root)
    return root


def detect_format(root: str | os.PathLike) -> str:
    """The built-in format whose layout ``root`` has (``visdrone``, ``uavdt`` or ``mot``).

    Raises:
        DataError: the root is missing, matches no layout (the message lists those looked
            for), or matches more than one.
    """
    root = _check_root(root)
    found = [name for name, (_, test) in LAYOUTS.items() if test(root)]
    if len(found) == 1:
        return found[0]
    if found:
        raise DataError(
            f"the folder matches several data set layouts ({', '.join(found)}); pass format=",
            file=root,
        )
    looked = "; ".join(f"{name}: {desc}" for name, (desc, _) in LAYOUTS.items())
    hint = ""
    if (root / "gt" / "gt.txt").is_file() or (root / "img1").is_dir():
        hint = f" (this looks like one MOTChallenge sequence: pass its parent with sequences=['{root.name}'])"
    raise DataError(f"no known data set layout (looked for {looked}){hint}", file=root)


def load_sequences(root: str | os.PathLike, format: str | None = None, **kwargs) -> list[Sequence]:
    """Read every sequence of a data set root with the reader registered as ``format``.

    Args:
        root: the data set folder.
        format: a name in :data:`stcmot.data.DATASETS`; detected from the layout when None.
        **kwargs: passed to the reader (``sequences=[names]``, ``require_images=False``,
            ``bad_frames="skip"``: missing frames are left for the frame check to find;
            a plugin reader without that parameter is called without it).

    Returns:
        The sequences sorted by name.

    Raises:
        DataError: see :func:`detect_format` and the readers.
        RegistryError: an unknown ``format``.
    """
    root = _check_root(root)
    reader = DATASETS.get(format if format is not None else detect_format(root))
    if "bad_frames" in kwargs and not _takes(reader, "bad_frames"):
        kwargs.pop("bad_frames")
    sequences = reader(root, **kwargs)
    return sorted(sequences, key=lambda s: s.name)


def _takes(fn: Callable, name: str) -> bool:
    import inspect

    try:
        params = inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return True
    return name in params or any(p.kind is p.VAR_KEYWORD for p in params.values())
