"""The network's composition settings (the recipe's ``model`` section) and its decode options.

Light at import (no torch): the recipe schema is built from these classes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Literal

from stcmot.config import KwargsOf, Plugin, removed
from stcmot.errors import StcmotError

__all__ = ["DecodeConfig", "ModelConfig", "HEAD_SLOTS"]

# The network's head slots (STCMOTNet(backbone, det, reid, tebm, tdrm)).
HEAD_SLOTS = ("det", "reid", "tebm", "tdrm")


@dataclass(frozen=True)
class DecodeConfig:
    """How the heatmaps become detections (``model.decode``).

    Attributes:
        top_k: K, detections per image (official 200).
        score_threshold: detections below it are not passed to the tracker (official 0.1).
        one_per_location: keep only the best class of each map position (official: False, a
            position can give one detection per class).
        box_nms_iou: class-agnostic box NMS after the top-K: a detection whose box overlaps a
            higher-scored one by IoU > this is dropped (score 0), whatever the classes. None
            (default, official): off; only the 3x3 peak NMS of each class map.
    """

    top_k: int = 200
    score_threshold: float = 0.1
    one_per_location: bool = False
    box_nms_iou: float | None = None

    def __post_init__(self) -> None:
        if self.top_k < 1:
            raise StcmotError(f"expected a positive integer, got {self.top_k}", field="top_k")
        if not 0 <= self.score_threshold <= 1:
            raise StcmotError(
                f"expected a score in [0, 1], got {self.score_threshold}", field="score_threshold"
            )
        if self.box_nms_iou is not None and not 0 < self.box_nms_iou <= 1:
            raise StcmotError(
                f"expected an IoU in (0, 1] or null, got {self.box_nms_iou}", field="box_nms_iou"
            )


@removed(
    neck=(
        "model.neck was never used: a neck is an argument of its backbone, model.backbone.neck "
        "(for example model.backbone={name: 'timm:regnetx_002', neck: upsample})",
        None,
    )
)
@dataclass(frozen=True)
class ModelConfig:
    """The network: backbone -> heads (det, reid) -> temporal heads (tebm, tdrm).

    Attributes:
        backbone: a ``backbones`` plugin spec (the neck, where one is needed, is its argument).
        heads: slot (``det``, ``reid``, ``tebm``, ``tdrm``) -> a ``heads`` plugin spec, or null
            for an empty temporal slot; ``det`` and ``reid`` are required.
        num_classes: C, heatmap channels.
        reid_dim: D, the embedding width.
        head_conv: hidden channels of the head branches.
        weights: a local whole-network checkpoint (stcmot's or the authors') to start from.
        loss: keyword arguments of :class:`stcmot.losses.STCMOTLoss`.
        decode: :class:`DecodeConfig`.
        channels_last: fit/validate/test run the network on NHWC tensors (faster with 16-bit
            autocast, slower in fp32 on AVX2 CPUs); ``auto``: on with 16-bit autocast.
    """

    backbone: Annotated[str | dict, Plugin("backbones")] = field(
        default_factory=lambda: {"name": "dla34"}
    )
    heads: dict[str, Annotated[str | dict | None, Plugin("heads")]] = field(default_factory=dict)
    num_classes: int = 10
    reid_dim: int = 128
    head_conv: int = 256
    weights: str | None = None
    loss: Annotated[
        dict,
        KwargsOf(
            "stcmot.losses:STCMOTLoss",
            exclude=("num_ids", "dim"),
            what="not a loss setting",
            # 'balanced' or one weight per class: a rule of the recipe (it needs the classes)
            ruled=("hm_class_weights",),
        ),
    ] = field(default_factory=dict)
    decode: DecodeConfig = field(default_factory=DecodeConfig)
    channels_last: bool | Literal["auto"] = False

    def __post_init__(self) -> None:
        unknown = sorted(set(self.heads) - set(HEAD_SLOTS))
        if unknown:
            raise StcmotError(
                f"unknown head slot {unknown[0]!r}: the network has {', '.join(HEAD_SLOTS)}",
                field=f"heads.{unknown[0]}",
            )
        for name in ("num_classes", "reid_dim", "head_conv"):
            if getattr(self, name) < 1:
                raise StcmotError(
                    f"expected a positive integer, got {getattr(self, name)}", field=name
                )
