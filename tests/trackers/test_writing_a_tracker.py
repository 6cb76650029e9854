"""The "Writing a tracker" example of docs/trackers.md: it runs, registers with one decorator
and passes the tracker contract of test_interface.py without an edit there."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import test_interface as contract

from stcmot.errors import RegistryError
from stcmot.trackers import TRACKERS, TrackerOptions, build

DOC = Path(__file__).resolve().parents[2] / "docs" / "trackers.md"


def _example_blocks() -> list[str]:
    section = DOC.read_text().split("## Writing a tracker", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, flags=re.S)


@pytest.fixture
def example(monkeypatch):
    """Run the example's class definition with the registry restored afterwards."""
    monkeypatch.setattr(TRACKERS, "_entries", dict(TRACKERS._entries))
    code = _example_blocks()[0]
    namespace: dict = {}
    exec(compile(code, str(DOC), "exec"), namespace)
    monkeypatch.setitem(contract.CONFIGS, "iou_tracker", ("iou_tracker", {}))
    return namespace["IoUTracker"]


def test_the_example_is_one_decorator_and_passes_the_contract(example):
    assert "iou_tracker" in TRACKERS.list()
    assert TRACKERS.describe("iou_tracker").startswith("Boxes linked frame to frame by IoU")
    assert not contract._needs_embeddings("iou_tracker")
    key = "iou_tracker"
    contract.test_signature_lists_every_option_with_its_default(key)
    contract.test_unknown_option_is_refused_with_did_you_mean(key)
    contract.test_array_and_detections_inputs_agree(key)
    contract.test_output_layout_and_det_index(key)
    for empty in [np.zeros((0, 6)), np.zeros((0, 5)), [], np.zeros(0)]:
        contract.test_empty_frames_age_and_remove_tracks(key, empty)
    contract.test_ids_per_instance_and_reset(key)
    contract.test_per_class_pools_have_unique_ids(key)
    contract.test_invalid_boxes_are_dropped_with_warning(key)
    contract.test_class_vote_reports_the_class_of_largest_score_sum(key)
    contract.test_ten_thousand_boxes(key)


def test_the_example_usage_lines(example):
    usage = _example_blocks()[1].splitlines()
    tracker = build("iou_tracker", max_age=10, per_class=True)  # the usage's first call
    assert any("max_age=10, per_class=True" in line for line in usage)
    assert isinstance(tracker, example) and tracker.max_age == 10 and tracker.per_class
    assert tracker.options == TrackerOptions(per_class=True)
    with pytest.raises(RegistryError, match=r"no parameter 'max_ag'; did you mean 'max_age'\?"):
        build("iou_tracker", max_ag=10)
    # the example links a box moving 2 px a frame into one track, a far jump into a new one
    t = build("iou_tracker", max_age=1)
    ids = [
        t.update(np.array([[10.0 + 2 * f, 20, 50 + 2 * f, 80, 0.9, 0]])).ids.tolist()
        for f in range(4)
    ]
    assert ids == [[1], [1], [1], [1]]
    assert t.update(np.array([[500.0, 20, 540, 80, 0.9, 0]])).ids.tolist() == [2]
    t.update(np.zeros((0, 6)))
    assert t.num_tracks == 1  # track 1 missed 2 frames > max_age: gone; track 2 missed 1
    t.update(np.zeros((0, 6)))
    assert t.num_tracks == 0


def test_the_registry_is_restored_after_the_example():
    assert "iou_tracker" not in TRACKERS.list()
