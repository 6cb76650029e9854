"""The slots of the network, and what a module needs to fill one.

:class:`~stcmot.models.network.STCMOTNet` has five slots; a module put in one is checked when
the network is built, so a head in the wrong slot is refused at once with one line naming the
slot, the module and what it lacks (instead of an ``AttributeError`` at the first forward).
Shapes: B batch, F backbone channels, C classes, D embedding width, H x W the input, h x w =
H/4 x W/4 the stride-4 map.

=========  ==========================================================================  =========
slot       interface                                                                    built-in
=========  ==========================================================================  =========
backbone   ``forward(images (B,3,H,W)) -> (B,F,h,w)``; ``out_channels`` = F              ``dla34``, ``timm:*``, ``tiny``
det        ``heatmap(fm) -> (B,C,h,w)`` logits; ``wh``, ``reg``: ``fm -> (B,2,h,w)``      ``centernet``
           branches; ``num_classes`` = C
reid       ``forward(fm (B,F,h,w)) -> (B,D,h,w)``; ``dim`` = D (else pass ``reid_dim``)    ``reid``
tebm       ``forward(prev_id (B,D,h,w), cur_id (B,D,h,w)) -> (B,D,h,w)``                   ``tebm``
tdrm       ``forward(prev_hm (B,C,h,w), prev_id, cur_id (B,D,h,w), cur_fm (B,F,h,w))``   ``tdrm``
           ``-> (B,F,h,w)`` fed to ``det.heatmap``, or ``(B,C,h,w)`` logits when
           ``outputs_heatmap`` is true
=========  ==========================================================================  =========

The :class:`typing.Protocol` classes below say the same for static type checkers; :data:`SLOTS`
holds the run-time checks. Light at import (no torch).
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

from stcmot.errors import StcmotError

if TYPE_CHECKING:  # pragma: no cover
    from torch import Tensor

__all__ = [
    "Backbone",
    "DetectionHead",
    "EmbeddingHead",
    "TemporalEmbedding",
    "TemporalDetection",
    "Slot",
    "SLOTS",
    "check_slot",
]


@runtime_checkable
class Backbone(Protocol):
    """``backbone`` slot: images (B, 3, H, W) -> the stride-4 feature map (B, F, H/4, W/4)."""

    out_channels: int

    def __call__(self, images: Tensor) -> Tensor: ...


@runtime_checkable
class DetectionHead(Protocol):
    """``det`` slot: the CenterNet maps of a feature map (B, F, h, w)."""

    num_classes: int

    def heatmap(self, fm: Tensor) -> Tensor:
        """(B, C, h, w) class heatmap logits."""
        ...

    def wh(self, fm: Tensor) -> Tensor:
        """(B, 2, h, w) box width and height in map cells (a module: trained at the centres)."""
        ...

    def reg(self, fm: Tensor) -> Tensor:
        """(B, 2, h, w) sub-cell centre offsets (a module, as ``wh``)."""
        ...


@runtime_checkable
class EmbeddingHead(Protocol):
    """``reid`` slot: a D-dimensional embedding at every map position (``dim`` = D, read by
    :class:`~stcmot.lit.STCMOTModule` unless it is given ``reid_dim``)."""

    def __call__(self, fm: Tensor) -> Tensor: ...


@runtime_checkable
class TemporalEmbedding(Protocol):
    """``tebm`` slot: frame t's ReID map re-weighted from frame t-1's (detached)."""

    def __call__(self, prev_id: Tensor, cur_id: Tensor) -> Tensor: ...


@runtime_checkable
class TemporalDetection(Protocol):
    """``tdrm`` slot: a refined map for frame t's heatmap from frame t-1's maps."""

    def __call__(
        self, prev_hm: Tensor, prev_id: Tensor, cur_id: Tensor, cur_fm: Tensor
    ) -> Tensor: ...


@dataclass(frozen=True)
class Slot:
    """One slot of the network and its run-time check.

    Attributes:
        name: ``backbone``, ``det``, ``reid``, ``tebm`` or ``tdrm``.
        what: what the slot does, for messages.
        call: the ``forward`` a module needs, for messages.
        args: how many tensors ``forward`` is called with.
        attributes: attributes a module must have (``out_channels``, ``dim``, ...).
        methods: callables a module must have (``heatmap``, ``wh``, ``reg``).
    """

    name: str
    what: str
    call: str
    args: int
    attributes: tuple[str, ...] = ()
    methods: tuple[str, ...] = ()

    def problem(self, module: Any) -> str | None:
        """What ``module`` lacks for this slot, or None when it fits."""
        missing = [a for a in self.attributes if not hasattr(module, a)]
        missing += [f"{m}()" for m in self.methods if not callable(getattr(module, m, None))]
        if missing:
            return f"it has no {', '.join(missing)}"
        forward = getattr(module, "forward", None)
        if not callable(forward):
            return "it has no forward()"
        try:
            sig = inspect.signature(forward)
        except (TypeError, ValueError):  # no signature (a builtin): accepted
            return None
        try:
            sig.bind(*([None] * self.args))
        except TypeError:
            names = ", ".join(sig.parameters)
            return f"its forward({names}) does not take {self.args} tensor(s)"
        return None


SLOTS: dict[str, Slot] = {
    s.name: s
    for s in (
        Slot(
            "backbone",
            "images to the stride-4 feature map",
            "forward(images)",
            1,
            attributes=("out_channels",),
        ),
        Slot(
            "det",
            "the detection head",
            "heatmap(fm), wh(fm), reg(fm)",
            1,
            attributes=("num_classes",),
            methods=("heatmap", "wh", "reg"),
        ),
        Slot("reid", "the embedding head", "forward(fm)", 1),
        Slot(
            "tebm",
            "temporal embedding boosting",
            "forward(prev_id, cur_id)",
            2,
        ),
        Slot(
            "tdrm",
            "temporal detection refinement",
            "forward(prev_hm, prev_id, cur_id, cur_fm)",
            4,
        ),
    )
}


def check_slot(slot: str, module: Any, field: str | None = None) -> None:
    """Refuse ``module`` for ``slot`` with one line naming the slot, the module and what it
    lacks.

    Raises:
        StcmotError: the module does not fit (``field`` names the recipe key, if any).
    """
    spec = SLOTS[slot]
    problem = spec.problem(module)
    if problem is not None:
        raise StcmotError(
            f"{type(module).__name__} cannot fill the {slot} slot ({spec.what}): {problem}; "
            f"a {slot} module needs {spec.call}"
            + (f" and {', '.join(spec.attributes)}" if spec.attributes else ""),
            field=field,
        )
