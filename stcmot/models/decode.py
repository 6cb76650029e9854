"""Decode the network's maps into detections: sigmoid, 3x3 max-pool NMS, top-K, boxes (and an
optional class-agnostic box NMS)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from stcmot.detections import Detections
from stcmot.errors import StcmotError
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
    box_nms_iou: float | None = DecodeConfig.box_nms_iou,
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
        box_nms_iou: class-agnostic box NMS on the K boxes: a detection whose box overlaps a
            higher-scored one by IoU > this gets score 0 and goes to the end (so a score
            threshold drops it); None: off (official). The 3x3 peak NMS keeps two peaks two
            cells apart, and ``one_per_location`` merges classes only at one position, so one
            object can give two overlapping boxes (docs/trackers.md, "One object, one track").

    Returns:
        The K detections, scores descending per image (with ``box_nms_iou``, the kept ones
        first, then the suppressed ones with score 0).

    The maps are decoded in fp32 whatever their dtype: in bf16 (8 bits of mantissa) a map
    position above 128 plus its sub-pixel offset would round to half a cell (2 input pixels),
    and scores to 3 significant digits.
    """
    hm, wh = hm.float(), wh.float()
    reg = None if reg is None else reg.float()
    emb = None if emb is None else emb.float()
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
    if box_nms_iou is not None:
        scores, order = suppress_overlaps(boxes, scores, box_nms_iou)
        boxes = boxes.gather(1, order[..., None].expand(-1, -1, 4))
        classes, index = classes.gather(1, order), index.gather(1, order)
        if embeddings is not None:
            embeddings = embeddings.gather(1, order[..., None].expand(-1, -1, embeddings.shape[2]))
    return DecodedBatch(boxes, scores, classes, embeddings, index)


def suppress_overlaps(boxes: Tensor, scores: Tensor, iou: float) -> tuple[Tensor, Tensor]:
    """Class-agnostic greedy box NMS of each image's detections.

    Args:
        boxes: (B, K, 4) ``x1, y1, x2, y2``.
        scores: (B, K) scores, descending per image.
        iou: a box overlapping a kept higher-scored box by IoU > this is suppressed.

    Returns:
        ``(scores, order)``: (B, K) scores re-ordered by ``order`` (the kept detections first,
        in their order, then the suppressed ones with score 0), and (B, K) int64 ``order``,
        the original position of each.
    """
    from torchvision.ops import nms

    kept = torch.zeros_like(scores, dtype=torch.bool)  # (B, K)
    for i in range(boxes.shape[0]):
        kept[i, nms(boxes[i].float(), scores[i].float(), float(iou))] = True
    masked = torch.where(kept, scores, torch.zeros_like(scores))
    # kept detections first, each group in its original (descending) order
    position = torch.arange(scores.shape[1], device=scores.device).expand_as(scores)
    order = (position + (~kept) * scores.shape[1]).argsort(dim=1)  # (B, K)
    return masked.gather(1, order), order


class DecodeOptions:
    """The decode options of a streaming model (``model.decode``) and the decode of one frame's
    maps with them; shared by the PyTorch network and the ONNX Runtime model."""

    DECODE_KEYS = tuple(f.name for f in dataclasses.fields(DecodeConfig))

    def configure_decode(self, decode: DecodeConfig | Mapping[str, Any]) -> None:
        """Set the decode options: a :class:`~stcmot.models.config.DecodeConfig` or a recipe's
        ``model.decode`` mapping (missing keys: the defaults; an unknown key is an error)."""
        if not isinstance(decode, DecodeConfig):
            from stcmot.config import instantiate

            decode = instantiate(DecodeConfig, dict(decode), "model.decode")
        self.top_k = decode.top_k
        self.score_threshold = decode.score_threshold
        self.one_per_location = decode.one_per_location
        self.box_nms_iou = decode.box_nms_iou

    def decode_settings(self) -> dict[str, Any]:
        """The decode options in force, as a ``model.decode`` mapping (what files record)."""
        return {k: getattr(self, k) for k in self.DECODE_KEYS}

    def decode_maps(self, out: Mapping[str, Tensor], with_embeddings: bool = True):
        """:func:`decode` of a frame's head outputs with these options (no score threshold)."""
        return decode(
            out["hm"],
            out["wh"],
            out["reg"],
            out["id"] if with_embeddings else None,
            top_k=self.top_k,
            one_per_location=self.one_per_location,
            box_nms_iou=self.box_nms_iou,
        )

    def frame_detections(
        self, out: Mapping[str, Tensor], matrix: np.ndarray, image_shape: tuple[int, ...]
    ) -> Detections:
        """One frame's head outputs (batch 1) -> its detections in the image's own pixels.

        Args:
            out: ``hm``, ``wh``, ``reg``, ``id`` maps of the letterboxed frame.
            matrix: the letterbox matrix (original pixels -> input pixels).
            image_shape: the original frame's ``(H, W, ...)``.

        Returns:
            The detections scoring at least ``score_threshold``, boxes clipped to the image;
            boxes left with no area (a negative predicted size, or wholly in the padding) are
            not detections.
        """
        dec = self.decode_maps(out)
        keep = dec.scores[0] >= self.score_threshold
        boxes = dec.boxes[0][keep].float().cpu().numpy()
        scale, tx, ty = matrix[0, 0], matrix[0, 2], matrix[1, 2]  # input = s * original + t
        boxes[:, [0, 2]] = (boxes[:, [0, 2]] - tx) / scale
        boxes[:, [1, 3]] = (boxes[:, [1, 3]] - ty) / scale
        h, w = image_shape[:2]
        boxes[:, [0, 2]] = boxes[:, [0, 2]].clip(0, w)
        boxes[:, [1, 3]] = boxes[:, [1, 3]].clip(0, h)
        valid = (boxes[:, 2] > boxes[:, 0]) & (boxes[:, 3] > boxes[:, 1])
        return Detections(
            boxes=boxes[valid].astype(np.float32),
            scores=dec.scores[0][keep].float().cpu().numpy()[valid],
            classes=dec.classes[0][keep].cpu().numpy().astype(np.int64)[valid],
            embeddings=dec.embeddings[0][keep].float().cpu().numpy()[valid],
        )


def prepare_frame(image: np.ndarray, input_size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """A video frame as the streaming input: ``(x, matrix)``, x the (1, 3, h, w) float32 RGB
    letterboxed frame in [0, 1], matrix the letterbox matrix (original -> input pixels).

    Raises:
        StcmotError: ``image`` is not an (H, W, 3) uint8 BGR array.
    """
    from stcmot.data.letterbox import letterbox, to_tensor_layout

    if not (
        isinstance(image, np.ndarray)
        and image.ndim == 3
        and image.shape[2] == 3
        and image.dtype == np.uint8
    ):
        raise StcmotError("step() expects an (H, W, 3) uint8 BGR image")
    boxed, matrix = letterbox(image, input_size)
    return to_tensor_layout(boxed)[None], matrix
