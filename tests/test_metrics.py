"""Validation detection metrics (torchmetrics) on small cases counted by hand."""

from __future__ import annotations

import pytest
import torch

from stcmot.metrics import DetectionF1, greedy_matches, mean_average_precision


def _t(rows):
    return torch.tensor(rows, dtype=torch.float32)


def test_detection_f1_counts_a_hand_checked_case():
    # image 1: GT cars A, B. Detections: A exactly (0.9, TP), a far box (0.8, FP), B shifted
    # to IoU 0.6 but scoring 0.3 (below the 0.4 threshold: not counted).
    gt1 = _t([[0, 0, 10, 10, 1], [20, 20, 30, 30, 1]])
    boxes1 = _t([[0, 0, 10, 10], [50, 50, 60, 60], [22, 22, 32, 32]])
    scores1, classes1 = _t([0.9, 0.8, 0.3]), torch.tensor([1, 1, 1])
    # image 2: GT pedestrian C. Detections: C as a car (0.95, wrong class: FP), C as a
    # pedestrian (0.5, TP).
    gt2 = _t([[5, 5, 15, 25, 0]])
    boxes2 = _t([[5, 5, 15, 25], [5, 5, 15, 25]])
    scores2, classes2 = _t([0.95, 0.5]), torch.tensor([1, 0])
    metric = DetectionF1(threshold=0.4)
    metric.update([boxes1], [scores1], [classes1], [gt1])
    metric.update([boxes2], [scores2], [classes2], [gt2])
    got = metric.compute()
    # 2 TP of 4 counted detections and 3 GT boxes
    assert float(got["precision"]) == pytest.approx(2 / 4)
    assert float(got["recall"]) == pytest.approx(2 / 3)
    assert float(got["f1"]) == pytest.approx(2 * 0.5 * (2 / 3) / (0.5 + 2 / 3))
    metric.reset()
    assert float(metric.compute()["f1"]) == 0.0


def test_greedy_matching_gives_a_ground_truth_to_one_detection_only():
    gt = _t([[0, 0, 10, 10, 2]])
    # two detections on one object: the first (higher score) takes it, the second is a FP
    assert greedy_matches(_t([[0, 0, 10, 10], [1, 1, 10, 10]]), torch.tensor([2, 2]), gt) == 1
    # IoU 0.49 is not a match
    assert greedy_matches(_t([[0, 0, 10, 4.9]]), torch.tensor([2]), gt) == 0


def test_map_of_a_hand_checked_case():
    metric = mean_average_precision()
    target = [{"boxes": _t([[0, 0, 10, 10]]), "labels": torch.tensor([0])}]
    perfect = [{"boxes": _t([[0, 0, 10, 10]]), "scores": _t([0.9]), "labels": torch.tensor([0])}]
    metric.update(perfect, target)
    assert float(metric.compute()["map_50"]) == pytest.approx(1.0)
    # a false positive scoring above the true one: precision 1/2 at recall 1, AP50 = 0.5
    metric = mean_average_precision()
    worse = [
        {
            "boxes": _t([[40, 40, 50, 50], [0, 0, 10, 10]]),
            "scores": _t([0.95, 0.9]),
            "labels": torch.tensor([0, 0]),
        }
    ]
    metric.update(worse, target)
    got = metric.compute()
    assert float(got["map_50"]) == pytest.approx(0.5, abs=1e-3)
    assert got["classes"].tolist() == [0] or int(got["classes"]) == 0
