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
    """User modules a test imports (stcmot.imports) and the plugins they register are undone
    after it: not recorded in later tests' recipes, not registered twice when a later test
    imports the same file afresh."""
    from stcmot import imports
    from stcmot.plugins import all_registries

    before = dict(imports._IMPORTED)
    regs = all_registries()
    for reg in regs.values():
        reg.list()  # the built-ins loaded first, so that they are part of the snapshot
    entries = {kind: dict(reg._entries) for kind, reg in regs.items()}
    yield
    imports._IMPORTED.clear()
    imports._IMPORTED.update(before)
    for kind, reg in all_registries().items():
        reg._entries.clear()
        reg._entries.update(entries.get(kind, {}))


@pytest.fixture(scope="session")
def peaked_onnx(tmp_path_factory) -> Path:
    """An exported tiny synthetic-recipe network (input 64x96) with its recipe in the file:
    untrained, but with boxes of a few cells and a heatmap with distinct peaks, so that it
    gives many arbitrary boxes that any numeric difference between two runs would move."""
    pytest.importorskip("onnxruntime")
    import torch
    from omegaconf import OmegaConf

    from stcmot import build_model, load_recipe
    from stcmot.export import export_onnx

    tiny = ["model.backbone={name: tiny}", "model.head_conv=16", "data.input_size=[64,96]"]
    torch.manual_seed(0)
    net = build_model("synthetic", tiny).eval()
    with torch.no_grad():
        net.det.wh[-1].bias.fill_(4.0)
        net.det.hm[-1].weight.mul_(30.0)
    recipe = load_recipe("synthetic", [*tiny, "tracker.track_thresh=0.2"], check_trainer=False)
    net.recipe = OmegaConf.to_container(recipe, resolve=True)
    return export_onnx(net, tmp_path_factory.mktemp("peaked") / "m.onnx")
