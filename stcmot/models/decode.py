"""Decode the network's maps into detections: sigmoid, 3x3 max-pool NMS, top-K, boxes."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor

from stcmot.models.config import DecodeConfig
from stcmot.ops import peak_nms


@dataclass
class DecodedBatch:
    """Top-K detections of a batch, in input-image pixels (before undoing the letterbox).

    Attributes:
        boxes: (B, K, 4) float ``x1, y1, x2, y2`` in input pixels.
        scores: (B, K) sigmoid scores, descending per image.
        classes: (B, K) int64 class indices.
        embeddings: (B, K, D) L2-normalised embeddings, or None.
        index: (B, K) int64 flat ``y * W + x`` of each detection on the output map.
    """

    boxes: Tensor
    scores: Tensor
    classes: Tensor
    embeddings: Tensor | None
    index: Tensor


def decode(
    hm: Tensor,
    wh: Tensor,
    reg: Tensor | None,
    emb: Tensor | None = None,
    *,
    top_k: int = DecodeConfig.top_k,
    stride: int = 4,
    one_per_location: bool = DecodeConfig.one_per_location,
) -> DecodedBatch:
    """Top-K peaks over all classes and positions (one flat top-K over C*H*W).

    Args:
        hm: (B, C, H, W) heatmap logits.
        wh: (B, 2, H, W) box width and height in output-map pixels.
        reg: (B, 2, H, W) sub-pixel centre offsets, or None.
        emb: (B, D, H, W) embeddings, or None.
        top_k: K, detections per image (official 200).
        stride: input pixels per output-map pixel.
        one_per_location: keep only the best class of each map position (official: False, a
            position can give one detection per class, e.g. both ``car`` and ``van`` for one
            vehicle the network finds ambiguous).
    """
    b, c, h, w = hm.shape
    k = min(top_k, c * h * w)
    heat = peak_nms(hm.sigmoid())
    if one_per_location and c > 1:
        best = heat.argmax(dim=1, keepdim=True)  # (B, 1, H, W); ties go to the lower class
        heat = torch.zeros_like(heat).scatter_(1, best, heat.gather(1, best))
    scores, flat = heat.reshape(b, -1).topk(k)  # (B, K)
    classes = torch.div(flat, h * w, rounding_mode="floor")
    index = flat - classes * (h * w)  # (B, K) position on the map
    ys = torch.div(index, w, rounding_mode="floor").to(hm.dtype)
    xs = (index - ys.long() * w).to(hm.dtype)

    def gather(m: Tensor) -> Tensor:  # (B, D, H, W) -> (B, K, D)
        return (
            m.reshape(b, m.shape[1], h * w)
            .gather(2, index[:, None, :].expand(-1, m.shape[1], -1))
            .transpose(1, 2)
        )

    size = gather(wh)  # (B, K, 2)
    if reg is not None:
        off = gather(reg)
        xs, ys = xs + off[..., 0], ys + off[..., 1]
    else:
        xs, ys = xs + 0.5, ys + 0.5
    half_w, half_h = size[..., 0] / 2, size[..., 1] / 2
    boxes = torch.stack([xs - half_w, ys - half_h, xs + half_w, ys + half_h], dim=-1) * stride
    embeddings = None if emb is None else F.normalize(gather(emb), dim=-1)
    return DecodedBatch(boxes, scores, classes, embeddings, index)
