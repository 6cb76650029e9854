"""The public names: every package's ``__all__`` resolves, the heavy ones lazily (importing the
packages stays light), and docs/architecture.md's table lists them."""

from __future__ import annotations

import importlib
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGES = [
    "stcmot",
    "stcmot.backbones",
    "stcmot.heads",
    "stcmot.models",
    "stcmot.data",
    "stcmot.trackers",
    "stcmot.eval",
    "stcmot.slots",
    "stcmot.metrics",
]
DOC = Path(__file__).resolve().parents[1] / "docs" / "architecture.md"


@pytest.mark.parametrize("package", PACKAGES)
def test_every_public_name_resolves(package):
    mod = importlib.import_module(package)
    assert mod.__all__, package
    for name in mod.__all__:
        assert getattr(mod, name) is not None, f"{package}.{name}"


def test_the_packages_import_light():
    code = (
        "import sys, stcmot, stcmot.backbones, stcmot.heads, stcmot.models, stcmot.data, "
        "stcmot.trackers, stcmot.slots; "
        "print([m for m in ('torch', 'cv2', 'lightning', 'motmetrics') if m in sys.modules])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_the_lazy_names_are_the_classes_themselves():
    import stcmot
    from stcmot.heads import TEBM
    from stcmot.heads.tebm import TEBM as Direct
    from stcmot.lit import STCMOTModule

    assert TEBM is Direct and stcmot.STCMOTModule is STCMOTModule
    with pytest.raises(AttributeError, match="no attribute 'Nope'"):
        stcmot.heads.Nope  # noqa: B018


def test_the_architecture_doc_lists_the_public_names():
    text = DOC.read_text(encoding="utf-8")
    table = text[text.index("## Public names") :]
    for package in ("stcmot.heads", "stcmot.models", "stcmot.data", "stcmot.backbones"):
        mod = importlib.import_module(package)
        for name in mod.__all__:
            assert f"`{name}`" in table, f"{package}.{name} missing from docs/architecture.md"
