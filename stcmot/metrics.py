"""Validation detection metrics as ``torchmetrics`` metrics: their states are summed across DDP
ranks by torchmetrics itself.

* :class:`DetectionF1`: precision, recall and F1 of the detections scoring at least a threshold
  (0.4, the official high-score band), each greedily matched in score order to an unmatched
  ground-truth box of its class at IoU >= 0.5. ``val/f1`` is the best-checkpoint monitor of
  the bundled recipes.
* :func:`mean_average_precision`: COCO-style mAP (torchmetrics' ``MeanAveragePrecision``, the
  ``pycocotools`` backend) with per-class AP.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor
from torchmetrics import Metric
from torchvision.ops import box_iou

__all__ = ["DetectionF1", "greedy_matches", "mean_average_precision", "MAP_DETECTIONS"]

MAP_DETECTIONS = 100  # detections per image scored by the mAP (COCO's maxDets)


def greedy_matches(boxes: Tensor, classes: Tensor, gt: Tensor, iou: float = 0.5) -> int:
    """True positives of one image: detections (sorted by score) ``boxes`` (P, 4) xyxy and
    ``classes`` (P,), each matched to the unmatched ground truth ``gt`` (G, 5: xyxy, class) of
    its class with the highest IoU, when that IoU is at least ``iou``."""
    if boxes.shape[0] == 0 or gt.shape[0] == 0:
        return 0
    ious = box_iou(boxes, gt[:, :4]) * (classes[:, None] == gt[None, :, 4].long())  # (P, G)
    used = torch.zeros(gt.shape[0], dtype=torch.bool, device=gt.device)
    tp = 0
    for row in ious:  # greedy in score order: each step depends on the previous ones
        row = row.masked_fill(used, 0)
        j = int(row.argmax())
        if row[j] >= iou:
            used[j] = True
            tp += 1
    return tp


class DetectionF1(Metric):
    """Precision, recall and F1 at a score threshold (greedy IoU matching per class).

    Args:
        threshold: detections scoring below it are not counted.
        iou: the IoU a match needs.

    ``update(boxes, scores, classes, gt)`` takes per-image sequences: ``boxes`` (K, 4) xyxy,
    ``scores`` (K,) descending, ``classes`` (K,), ``gt`` (G, 5) xyxy + class; ``compute()``
    returns ``{"precision", "recall", "f1"}`` (0 where nothing was counted).
    """

    full_state_update = False

    def __init__(self, threshold: float = 0.4, iou: float = 0.5, **kwargs) -> None:
        super().__init__(**kwargs)
        self.threshold = float(threshold)
        self.iou = float(iou)
        for name in ("tp", "detections", "ground_truths"):
            self.add_state(
                name, default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum"
            )

    def update(
        self,
        boxes: Sequence[Tensor],
        scores: Sequence[Tensor],
        classes: Sequence[Tensor],
        gt: Sequence[Tensor],
    ) -> None:
        for b, s, c, g in zip(boxes, scores, classes, gt, strict=True):
            keep = s >= self.threshold
            self.tp += greedy_matches(b[keep], c[keep], g, self.iou)
            self.detections += int(keep.sum())
            self.ground_truths += int(g.shape[0])

    def compute(self) -> dict[str, Tensor]:
        precision = self.tp / self.detections.clamp(min=1)
        recall = self.tp / self.ground_truths.clamp(min=1)
        f1 = 2 * precision * recall / (precision + recall).clamp(min=1e-9)
        return {"precision": precision, "recall": recall, "f1": f1}


def mean_average_precision():
    """torchmetrics' ``MeanAveragePrecision`` on xyxy boxes with per-class AP (pycocotools)."""
    from torchmetrics.detection import MeanAveragePrecision

    return MeanAveragePrecision(
        box_format="xyxy", iou_type="bbox", class_metrics=True, backend="pycocotools"
    )
