"""The network's slots: the documented minimal modules compose and run (docs/plugins.md), and
a module in a slot it cannot fill is refused when the network is built, in one line."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import torch
from torch import nn

from stcmot import StcmotError, build_model
from stcmot.models.network import STCMOTNet
from stcmot.slots import SLOTS, check_slot

DOC = Path(__file__).resolve().parents[1] / "docs" / "plugins.md"


def _slot_example() -> dict:
    text = DOC.read_text(encoding="utf-8")
    section = text[text.index("## The network's slots") :]
    section = section[: section.index("\n## ", 5)]
    (code,) = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    namespace: dict = {}
    exec(compile(code, str(DOC), "exec"), namespace)  # the doc's own asserts run too
    return namespace


def test_the_documented_slot_modules_compose_and_run():
    ns = _slot_example()
    net = ns["net"]
    assert isinstance(net, STCMOTNet) and net.tebm is not None and net.tdrm is not None
    # streaming works with them too
    net.eval()
    dets = net.step(torch.randint(0, 255, (64, 96, 3), dtype=torch.uint8).numpy())
    assert dets.embeddings.shape[1] == 8


@pytest.mark.parametrize(
    ("override", "slot", "lacks"),
    [
        ("model.heads.tebm={name: tdrm}", "tebm", "does not take 2 tensor(s)"),
        ("model.heads.tdrm={name: tebm}", "tdrm", "does not take 4 tensor(s)"),
        ("model.heads.det={name: reid}", "det", "it has no num_classes, heatmap(), wh(), reg()"),
    ],
)
def test_a_head_in_the_wrong_slot_is_refused_at_build_time(override, slot, lacks):
    with pytest.raises(StcmotError) as info:
        build_model("synthetic", ["model.backbone={name: tiny}", "model.head_conv=16", override])
    err = info.value
    assert err.field == f"model.heads.{slot}" and f"cannot fill the {slot} slot" in err.message
    assert lacks in err.message and "\n" not in err.one_line()


def test_python_composition_is_checked_too():
    ns = _slot_example()
    with pytest.raises(StcmotError, match="ReID cannot fill the tebm slot"):
        STCMOTNet(ns["Backbone"](), ns["Det"](), ns["ReID"](), tebm=ns["ReID"]())
    with pytest.raises(StcmotError, match="Linear cannot fill the backbone slot.*out_channels"):
        STCMOTNet(nn.Linear(2, 2), ns["Det"](), ns["ReID"]())


def test_every_slot_has_a_check_and_the_builtins_fit_theirs():
    assert set(SLOTS) == {"backbone", "det", "reid", "tebm", "tdrm"}
    net = build_model("synthetic", ["model.backbone={name: tiny}", "model.head_conv=16"])
    for slot in SLOTS:
        check_slot(slot, getattr(net, slot))  # raises if a built-in did not fit
