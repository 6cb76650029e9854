"""From a data set's categories and raw ids to training labels: class index, identity, ignore.

Follows the authors' data set code (``jde_stcmot.py``) where it is sound: the trained classes are configurable (the
paper's 10 VisDrone classes or the 5 evaluated ones), identities are renumbered per class so
that each class's ReID classifier has contiguous labels 0..n-1 across all sequences, and boxes
that are not trained (ignored regions, untrained categories, heavy occlusion, GT score 0) become
ignore regions that are masked out of the heatmap loss instead of being trained as background.
"""

from __future__ import annotations

from collections.abc import Sequence as Seq
from dataclasses import dataclass

import numpy as np

from stcmot.data import uavdt, visdrone
from stcmot.data.sequence import Annotations, Sequence
from stcmot.errors import StcmotError

# Names of the data sets' categories live with their readers.
VISDRONE_CATEGORIES = visdrone.CATEGORIES
UAVDT_CATEGORIES = uavdt.CATEGORIES


@dataclass(frozen=True)
class ClassMap:
    """Class index i is trained from the data set categories ``groups[i]``.

    Args:
        groups: per class index, the tuple of data set category ids merged into it.
        untrained: ``ignore`` (boxes of other categories become ignore regions) or ``drop``.
    """

    groups: tuple[tuple[int, ...], ...]
    untrained: str = "ignore"

    @classmethod
    def from_recipe(cls, classes: Seq, untrained: str = "ignore") -> ClassMap:
        groups = tuple(
            tuple(int(c) for c in (g if isinstance(g, (list, tuple)) else [g])) for g in classes
        )
        flat = [c for g in groups for c in g]
        if len(flat) != len(set(flat)):
            raise StcmotError(
                f"a category appears in two classes: {list(classes)}", field="data.classes"
            )
        if untrained not in ("ignore", "drop"):
            raise StcmotError(
                f"expected 'ignore' or 'drop', got {untrained!r}", field="data.untrained"
            )
        return cls(groups, untrained)

    @property
    def num_classes(self) -> int:
        return len(self.groups)

    def lookup(self, category: np.ndarray) -> np.ndarray:
        """(N,) category ids to (N,) int64 class indices, -1 for untrained categories."""
        category = np.asarray(category, dtype=np.int64)
        top = max(max(g) for g in self.groups) if self.groups else 0
        table = np.full(max(top, int(category.max(initial=0))) + 1, -1, dtype=np.int64)
        for i, g in enumerate(self.groups):
            table[list(g)] = i
        out = np.full(category.shape, -1, dtype=np.int64)
        ok = category >= 0
        out[ok] = table[category[ok]]
        return out


@dataclass(frozen=True)
class LabelledSequence:
    """A sequence with per-row training labels.

    Attributes:
        sequence: the source sequence.
        objects: the trained rows of ``sequence.annotations`` (sorted by frame).
        cls: (N,) int64 class index of each row of ``objects``.
        identity: (N,) int64 identity 0..n_c-1, contiguous per class over the whole split.
        ignore: ignore regions (the sequence's own plus untrained / heavily occluded / score-0
            boxes), sorted by frame.
    """

    sequence: Sequence
    objects: Annotations
    cls: np.ndarray
    identity: np.ndarray
    ignore: Annotations

    def frame_objects(self, frame: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(boxes (n,4) xyxy px, cls (n,), identity (n,)) of one frame."""
        lo, hi = np.searchsorted(self.objects.frame, [frame, frame + 1])
        rows = self.objects.take(slice(int(lo), int(hi)))
        return rows.boxes_xyxy(), self.cls[lo:hi], self.identity[lo:hi]

    def frame_ignore(self, frame: int) -> np.ndarray:
        """(m, 4) xyxy px ignore boxes of one frame."""
        return self.ignore.in_frame(frame).boxes_xyxy()


def _concat(parts: list[Annotations]) -> Annotations:
    parts = [p for p in parts if len(p)]
    if not parts:
        return Annotations.empty()
    cols = {
        k: np.concatenate([getattr(p, k) for p in parts]) for k in Annotations.__dataclass_fields__
    }
    return Annotations.from_arrays(**cols)


def label_sequences(
    sequences: Seq[Sequence],
    class_map: ClassMap,
    *,
    drop_occlusion: float | None = None,
) -> tuple[list[LabelledSequence], list[int]]:
    """Training labels for a split.

    Identities: per (sequence, class), the sorted raw track ids are renumbered 0..n-1 and offset
    by the number of identities of that class in the sequences before it (sorted by name), so
    ids are unique per class across the split (as the authors' ``jde_stcmot.py`` does).

    Args:
        sequences: the split's sequences.
        class_map: which categories are trained as which class.
        drop_occlusion: rows with ``occlusion >= drop_occlusion`` become ignore regions
            (VisDrone: 2 = heavy occlusion); None keeps them.

    Returns:
        The labelled sequences (in name order) and the number of identities of each class.
    """
    num_ids = [0] * class_map.num_classes
    out = []
    for seq in sorted(sequences, key=lambda s: s.name):
        ann = seq.annotations
        cls = class_map.lookup(ann.category)
        trained = cls >= 0
        ignored = ~trained if class_map.untrained == "ignore" else np.zeros_like(trained)
        low_score = ann.score <= 0  # GT "ignore" flag (VisDrone score 0, MOT flag 0)
        occluded = (
            ann.occlusion >= drop_occlusion
            if drop_occlusion is not None
            else np.zeros_like(trained)
        )
        drop = trained & (low_score | occluded)
        keep = trained & ~drop
        objects = ann.take(keep)
        kcls = cls[keep]
        identity = np.empty(len(objects), dtype=np.int64)
        for c in np.unique(kcls):
            rows = kcls == c
            uniq, inverse = np.unique(objects.track_id[rows], return_inverse=True)
            identity[rows] = inverse + num_ids[c]
            num_ids[c] += len(uniq)
        ignore = _concat([seq.ignore, ann.take(ignored | drop)])
        out.append(LabelledSequence(seq, objects, kcls, identity, ignore))
    return out, num_ids
