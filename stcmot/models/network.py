"""The STCMOT network: backbone -> detection and ReID heads -> temporal heads (TEBM, TDRM).

Training sees two frames (t-1, t) of one video; inference streams one frame at a time and
keeps the previous frame's head outputs, so each frame costs one backbone pass.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from stcmot.detections import Detections
from stcmot.errors import StcmotError
from stcmot.models.config import DecodeConfig
from stcmot.models.decode import DecodeOptions, prepare_frame
from stcmot.ops import branch_at


class STCMOTNet(DecodeOptions, nn.Module):
    """One-shot detector + ReID network with optional temporal heads.

    Each module is checked against its slot's interface (:mod:`stcmot.slots`) here: one in a
    slot it cannot fill is refused with one line naming the slot and what it lacks.

    Args:
        backbone: images (B, 3, H, W) -> (B, F, H/4, W/4); has ``out_channels``.
        det: detection head with ``hm``, ``wh``, ``reg`` branches and ``heatmap(fm)``.
        reid: ReID head, (B, F, h, w) -> (B, D, h, w).
        tebm: temporal embedding boosting, ``(prev_id, cur_id) -> boosted cur_id``, or None.
        tdrm: temporal detection refinement,
            ``(prev_hm, prev_id, cur_id, cur_fm) -> map for the hm head`` (or heatmap logits
            when ``tdrm.outputs_heatmap``), or None.
        input_size: ``(height, width)`` the streaming step letterboxes frames to.
        top_k: detections kept per frame by the decode (official 200).
        score_threshold: the streaming step drops detections scoring below this.
        one_per_location: the decode keeps only the best class of each map position.
        box_nms_iou: the decode's class-agnostic box NMS IoU, or None (off).

    Outputs of :meth:`forward`: ``(prev, cur)`` dicts; ``prev`` has ``hm`` (B, C, h, w) logits
    and ``id`` (B, D, h, w) from the plain heads; ``cur`` has ``hm`` (refined by TDRM when
    present), ``wh``, ``reg`` (B, 2, h, w) and ``id`` (boosted by TEBM when present); with
    ``box_at``, ``wh_at`` and ``reg_at`` (B, K, 2) replace ``wh`` and ``reg``.
    """

    def __init__(
        self,
        backbone: nn.Module,
        det: nn.Module,
        reid: nn.Module,
        tebm: nn.Module | None = None,
        tdrm: nn.Module | None = None,
        *,
        input_size: tuple[int, int] = (608, 1088),
        top_k: int = DecodeConfig.top_k,
        score_threshold: float = DecodeConfig.score_threshold,
        one_per_location: bool = DecodeConfig.one_per_location,
        box_nms_iou: float | None = DecodeConfig.box_nms_iou,
    ) -> None:
        super().__init__()
        from stcmot.slots import check_slot

        slots = {"backbone": backbone, "det": det, "reid": reid, "tebm": tebm, "tdrm": tdrm}
        for slot, module in slots.items():
            if module is not None or slot in ("backbone", "det", "reid"):
                check_slot(slot, module, field=slot)
        self.backbone = backbone
        self.det = det
        self.reid = reid
        self.tebm = tebm
        self.tdrm = tdrm
        self.input_size = (int(input_size[0]), int(input_size[1]))
        self.configure_decode(
            {
                "top_k": top_k,
                "score_threshold": score_threshold,
                "one_per_location": one_per_location,
                "box_nms_iou": box_nms_iou,
            }
        )
        self._prev: dict[str, Tensor] | None = None

    # -- the two-frame forward (training, validation) -------------------------------------------
    def previous_outputs(self, fm: Tensor) -> dict[str, Tensor]:
        """Frame t-1: only the heatmap and the ReID map (official: no wh/reg for t-1)."""
        return {"hm": self.det.heatmap(fm), "id": self.reid(fm)}

    def current_outputs(
        self,
        fm: Tensor,
        prev: Mapping[str, Tensor],
        plain: Mapping[str, Tensor] | None = None,
        box_at: Tensor | None = None,
    ) -> dict[str, Tensor]:
        """Frame t: all heads, with TEBM and TDRM applied (the authors' detach points).

        ``plain``: :meth:`previous_outputs` of this same ``fm`` when already computed
        (streaming), so the ReID head and the plain heatmap are not run twice.
        ``box_at``: (B, K) flat map positions; the ``wh`` and ``reg`` branches are then
        evaluated there only and returned as ``wh_at`` and ``reg_at`` (B, K, 2) instead of
        maps (training: the loss reads them at the object centres alone).
        """
        cur_id = self.reid(fm) if plain is None else plain["id"]  # (B, D, h, w)
        if self.tebm is not None:
            cur_id = self.tebm(prev["id"].detach(), cur_id)
        if self.tdrm is not None:
            refined = self.tdrm(prev["hm"], prev["id"], cur_id.detach(), fm)
            hm = (
                refined
                if getattr(self.tdrm, "outputs_heatmap", False)
                else self.det.heatmap(refined)
            )
        else:
            hm = self.det.heatmap(fm) if plain is None else plain["hm"]
        if box_at is not None:
            return {
                "hm": hm,
                "wh_at": branch_at(self.det.wh, fm, box_at),
                "reg_at": branch_at(self.det.reg, fm, box_at),
                "id": cur_id,
            }
        return {"hm": hm, "wh": self.det.wh(fm), "reg": self.det.reg(fm), "id": cur_id}

    def forward(
        self, prev_images: Tensor, cur_images: Tensor, box_at: Tensor | None = None
    ) -> tuple[dict, dict]:
        """Both frames through the backbone in one batched call, then the heads.

        Args:
            prev_images: frame t-1, (B, 3, H, W) float RGB in [0, 1].
            cur_images: frame t, the same shape.
            box_at: (B, K) flat map positions: frame t's ``wh`` and ``reg`` only there
                (:meth:`current_outputs`).
        """
        if prev_images.shape != cur_images.shape:
            raise StcmotError(
                f"frames t-1 and t must have the same shape, got {tuple(prev_images.shape)} "
                f"and {tuple(cur_images.shape)}"
            )
        b = prev_images.shape[0]
        fm = self.backbone(torch.cat([prev_images, cur_images], dim=0))  # (2B, F, h, w)
        fm_prev, fm_cur = fm[:b], fm[b:]
        prev = self.previous_outputs(fm_prev)
        return prev, self.current_outputs(fm_cur, prev, box_at=box_at)

    # -- streaming inference ------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the previous frame (call between videos)."""
        self._prev = None

    @torch.inference_mode()
    def step(self, image: np.ndarray) -> Detections:
        """Detect in one video frame, using the previous frame's cached head outputs.

        Args:
            image: (H, W, 3) uint8 BGR frame of any size (letterboxed to ``input_size``).

        Returns:
            The frame's detections with boxes in the image's own pixel coordinates, scores,
            classes and L2-normalised embeddings. The first frame after :meth:`reset` uses
            itself as its previous frame (the official behaviour).
        """
        x, matrix = prepare_frame(image, self.input_size)
        device = next(self.parameters()).device
        fm = self.backbone(torch.from_numpy(x).to(device))  # (1, F, h, w)
        plain = self.previous_outputs(fm)
        cur = self.current_outputs(fm, plain if self._prev is None else self._prev, plain)
        self._prev = plain
        return self.frame_detections(cur, matrix, image.shape)


def _build_at(key: str, registry, spec, **kwargs):
    """Build a plugin; a user error inside it names the recipe key (``model.heads.tebm.variant``)."""
    try:
        return registry.build(spec, **kwargs)
    except StcmotError as exc:
        if exc.file is not None:
            raise
        field = key if not exc.field else f"{key}.{exc.field}"
        raise type(exc)(exc.message, field=field) from exc.__cause__  # --debug shows the cause


def build_network(model: Mapping[str, Any], input_size=(608, 1088)) -> STCMOTNet:
    """The network from a recipe's ``model`` section, through the registries.

    Each head is offered ``in_channels`` (the backbone's), ``num_classes``, ``dim`` (the ReID
    width) and ``head_conv``; it receives those its constructor accepts.
    """
    from stcmot.backbones import BACKBONES
    from stcmot.heads import HEADS

    backbone = _build_at("model.backbone", BACKBONES, model["backbone"])
    heads = dict(model.get("heads") or {})
    for required in ("det", "reid"):
        if not heads.get(required):
            raise StcmotError(
                f"model.heads.{required} is required", field=f"model.heads.{required}"
            )
    offer = {
        "in_channels": int(getattr(backbone, "out_channels", 64)),
        "num_classes": int(model["num_classes"]),
        "dim": int(model["reid_dim"]),
        "head_conv": int(model["head_conv"]),
    }
    built = {
        k: _build_at(f"model.heads.{k}", HEADS, v, offer=offer)
        for k, v in heads.items()
        if v is not None
    }
    unknown = set(built) - {"det", "reid", "tebm", "tdrm"}
    if unknown:
        raise StcmotError(
            f"unknown head slot(s) {sorted(unknown)}: the network has det, reid, tebm, tdrm",
            field="model.heads",
        )
    try:
        net = STCMOTNet(
            backbone,
            built["det"],
            built["reid"],
            built.get("tebm"),
            built.get("tdrm"),
            input_size=tuple(input_size),
        )
    except StcmotError as exc:  # a module in a slot it cannot fill: name the recipe key
        if exc.field not in ("backbone", "det", "reid", "tebm", "tdrm"):
            raise
        key = "model.backbone" if exc.field == "backbone" else f"model.heads.{exc.field}"
        raise StcmotError(exc.message, field=key) from None
    net.configure_decode(model.get("decode") or {})
    if model.get("weights"):
        from stcmot.checkpoints import load_network_weights

        net.load_report = load_network_weights(net, model["weights"])
    return net
