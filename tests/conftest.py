"""Shared test set-up: offline hubs, few threads, the real UAVDT ground truth when present."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("OMP_NUM_THREADS", "2")
# idle OpenMP threads sleep instead of spinning, as the stcmot CLI sets it (2 to 3x faster
# training steps on a 2-core machine shared with another process); torch is not imported yet
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def uavdt_root() -> Path:
    """The real UAVDT GT folder's parent (``STCMOT_UAVDT_ROOT``), or skip."""
    root = Path(os.environ.get("STCMOT_UAVDT_ROOT", REPO.parent / "shared" / "data" / "uavdt"))
    if not (root / "GT").is_dir():
        pytest.skip(f"UAVDT ground truth not found at {root} (set STCMOT_UAVDT_ROOT)")
    return root


@pytest.fixture(autouse=True)
def _user_imports_stay_in_their_test():
    """User modules a test imports (stcmot.imports) are not recorded in later tests' recipes."""
    from stcmot import imports

    before = dict(imports._IMPORTED)
    yield
    imports._IMPORTED.clear()
    imports._IMPORTED.update(before)
