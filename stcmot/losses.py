"""STCMOT training losses: focal heatmap loss (both frames), L1 size/offset, per-class ReID
cross-entropy, and the uncertainty weighting of detection against ReID (paper Eq. (6)).

Defaults reproduce the authors' ``McMotLoss`` (``src/lib/trains/mot.py``; docs/training.md); ``variant: paper`` switches
the weighting formula and ``classifier: single`` the ReID classifier to the paper's.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from stcmot.errors import StcmotError
from stcmot.ops import gather_at


def focal_loss(
    logits: Tensor,
    target: Tensor,
    ignore: Tensor | None = None,
    pos_weight: Tensor | None = None,
) -> Tensor:
    """CornerNet/CenterNet penalty-reduced focal loss, summed and divided by the positives.

    Args:
        logits: (B, C, H, W) heatmap logits.
        target: (B, C, H, W) Gaussian targets, exactly 1 at object centres.
        ignore: (B, H, W) 1 inside ignored regions: no negative loss there (positives count).
        pos_weight: (C,) weight of each class's positive term (None: all 1, the official loss);
            the divisor stays the plain number of positives.
    """
    pred = logits.float().sigmoid().clamp(1e-4, 1 - 1e-4)  # official clamp
    target = target.float()
    pos = target.eq(1).float()
    neg = 1.0 - pos
    weighted_pos = pos if pos_weight is None else pos * pos_weight.to(pos)[None, :, None, None]
    if ignore is not None:
        neg = neg * (1.0 - ignore.float()[:, None])  # (B, 1, H, W) broadcast over classes
    pos_loss = (torch.log(pred) * (1 - pred).pow(2) * weighted_pos).sum()
    neg_loss = (torch.log(1 - pred) * pred.pow(2) * (1 - target).pow(4) * neg).sum()
    num_pos = pos.sum()
    return -(pos_loss + neg_loss) / num_pos.clamp(min=1.0)


def reg_l1_loss(pred: Tensor, ind: Tensor, mask: Tensor, target: Tensor) -> Tensor:
    """L1 at the object centres, divided by 2 x the number of objects (official RegL1Loss)."""
    return l1_at(gather_at(pred, ind), mask, target)


def l1_at(got: Tensor, mask: Tensor, target: Tensor) -> Tensor:
    """:func:`reg_l1_loss` of predictions already taken at the centres, (B, K, 2)."""
    got = got.float()
    m = mask.float()[..., None].expand_as(got)
    return (torch.abs(got * m - target.float() * m)).sum() / (m.sum() + 1e-4)


def _at_centres(out: Mapping, key: str, ind: Tensor) -> Tensor:
    """A box branch at the object centres: ``key_at`` when the network computed it there
    (training), else the ``key`` map gathered."""
    at = out.get(f"{key}_at")
    return at if at is not None else gather_at(out[key], ind)


def balanced_class_weights(counts: Sequence[int], power: float = 0.5) -> list[float]:
    """Heatmap positive weights ``(n_max / n_c) ** power`` from per-class box counts.

    The most frequent class gets 1, rarer ones more (``power`` 0.5: the square root of the
    frequency ratio); a class with no boxes gets 1 (it has no positives to weigh).
    """
    top = max([int(n) for n in counts] + [1])
    return [round((top / n) ** power, 4) if n > 0 else 1.0 for n in map(int, counts)]


class STCMOTLoss(nn.Module):
    """The whole training loss, with its learnable parts (ReID classifiers, s_det, s_id).

    Args:
        num_ids: identities per class in the training split (sizes the classifiers).
        dim: ReID embedding width.
        variant: ``official``: ``0.5 (e^-s_det (det_t + det_t-1) + e^-s_id reid + s_det + s_id)``;
            ``paper``: Eq. (6), ``0.5 (e^-b1 L_det + e^-b2 L_reid) + b1 + b2``.
        classifier: ``per_class`` (official: one Linear per class and a separate set for frame
            t-1) or ``single`` (paper: one classifier over all identities, both frames).
        wh_weight, off_weight, hm_weight: detection term weights (official 0.1, 1, 1).
        hm_class_weights: one weight per class for the heatmap loss's positive term, both
            frames (None: all 1, official). Weights above 1 raise the scores of rare classes;
            a recipe's ``balanced`` is turned into :func:`balanced_class_weights` of the
            training split's box counts by `stcmot fit`.
        s_det, s_id: initial uncertainty parameters (official -1.85, -1.05).
        id_norm: ``official`` (mean CE divided again by the sample count) or ``mean``.
    """

    def __init__(
        self,
        num_ids: Sequence[int],
        dim: int = 128,
        *,
        variant: str = "official",
        classifier: str = "per_class",
        wh_weight: float = 0.1,
        off_weight: float = 1.0,
        hm_weight: float = 1.0,
        hm_class_weights: Sequence[float] | None = None,
        s_det: float = -1.85,
        s_id: float = -1.05,
        id_norm: str = "official",
    ) -> None:
        super().__init__()
        for name, value, valid in (
            ("variant", variant, ("official", "paper")),
            ("classifier", classifier, ("per_class", "single")),
            ("id_norm", id_norm, ("official", "mean")),
        ):
            if value not in valid:
                raise StcmotError(
                    f"expected one of {valid}, got {value!r}", field=f"model.loss.{name}"
                )
        self.num_ids = [int(n) for n in num_ids]
        weights = None
        if isinstance(hm_class_weights, str):
            raise StcmotError(
                f"{hm_class_weights!r} is resolved from the training split by `stcmot fit`; "
                "pass one weight per class (see balanced_class_weights)",
                field="model.loss.hm_class_weights",
            )
        if hm_class_weights is not None:
            weights = [float(w) for w in hm_class_weights]
            if len(weights) != len(self.num_ids) or not all(
                math.isfinite(w) and w > 0 for w in weights
            ):
                raise StcmotError(
                    f"expected {len(self.num_ids)} positive weights (one per class), "
                    f"got {list(hm_class_weights)}",
                    field="model.loss.hm_class_weights",
                )
            weights = torch.tensor(weights)
        self.register_buffer("hm_class_weights", weights, persistent=False)
        self.variant, self.classifier, self.id_norm = variant, classifier, id_norm
        self.wh_weight, self.off_weight, self.hm_weight = wh_weight, off_weight, hm_weight
        self.s_det = nn.Parameter(torch.tensor(float(s_det)))
        self.s_id = nn.Parameter(torch.tensor(float(s_id)))
        if classifier == "per_class":
            self.classifiers = nn.ModuleList(nn.Linear(dim, max(n, 1)) for n in self.num_ids)
            self.classifiers_pre = nn.ModuleList(nn.Linear(dim, max(n, 1)) for n in self.num_ids)
        else:
            self.classifier_all = nn.Linear(dim, max(sum(self.num_ids), 1))
        offsets = torch.tensor([0, *self.num_ids]).cumsum(0)[:-1]
        self.register_buffer("id_offsets", offsets, persistent=False)

    @staticmethod
    def emb_scale(n: int) -> float:
        """Official ``sqrt(2) * ln(nID - 1)``, kept >= 1 (the official one is 0 or -inf for n <= 2)."""
        return max(math.sqrt(2) * math.log(max(n - 1, 1)), 1.0)

    def _samples(
        self, id_map: Tensor, frame: Mapping[str, Tensor]
    ) -> tuple[Tensor, Tensor, Tensor]:
        """Embeddings (N, D), classes (N,), ids (N,) at the labelled centres of one frame."""
        emb = gather_at(id_map, frame["ind"])  # (B, K, D)
        valid = frame["mask"].bool() & (frame["ids"] >= 0)
        return emb[valid], frame["cls"][valid], frame["ids"][valid]

    def reid_loss(self, prev_id: Tensor, cur_id: Tensor, prev: Mapping, cur: Mapping) -> Tensor:
        """Cross-entropy of identities over both frames (t from TEBM output, t-1 raw)."""
        e_c, c_c, i_c = self._samples(cur_id, cur)
        e_p, c_p, i_p = self._samples(prev_id, prev)
        total = cur_id.new_zeros((), dtype=torch.float32)
        if self.classifier == "single":
            emb = F.normalize(torch.cat([e_c, e_p]).float(), dim=1) * self.emb_scale(
                sum(self.num_ids)
            )
            if emb.shape[0] == 0:
                return total
            target = torch.cat([i_c + self.id_offsets[c_c], i_p + self.id_offsets[c_p]])
            loss = F.cross_entropy(self.classifier_all(emb), target)
            return loss / emb.shape[0] if self.id_norm == "official" else loss
        for c, n in enumerate(self.num_ids):
            sc, sp = c_c == c, c_p == c
            count = int(sc.sum()) + int(sp.sum())
            if n == 0 or count == 0:
                continue
            scale = self.emb_scale(n)
            logits = torch.cat(
                [
                    self.classifiers[c](F.normalize(e_c[sc].float(), dim=1) * scale),
                    self.classifiers_pre[c](F.normalize(e_p[sp].float(), dim=1) * scale),
                ]
            )
            loss = F.cross_entropy(logits, torch.cat([i_c[sc], i_p[sp]]))
            total = total + (loss / count if self.id_norm == "official" else loss)
        return total

    def forward(
        self, prev_out: Mapping, cur_out: Mapping, batch: Mapping, *, with_id: bool = True
    ) -> tuple[Tensor, dict[str, Tensor]]:
        """Total loss and its terms (for logging).

        Args:
            prev_out, cur_out: the network's outputs for frames t-1 and t.
            batch: ``{"prev": targets, "cur": targets}`` from the pair data set.
            with_id: False skips the ReID term (validation on identities the classifiers never saw).
        """
        prev, cur = batch["prev"], batch["cur"]
        w = self.hm_class_weights
        hm = focal_loss(cur_out["hm"], cur["hm"], cur.get("ignore"), w)
        pre_hm = focal_loss(prev_out["hm"], prev["hm"], prev.get("ignore"), w)
        wh = l1_at(_at_centres(cur_out, "wh", cur["ind"]), cur["mask"], cur["wh"])
        off = l1_at(_at_centres(cur_out, "reg", cur["ind"]), cur["mask"], cur["reg"])
        det = self.hm_weight * hm + self.wh_weight * wh + self.off_weight * off
        reid = (
            self.reid_loss(prev_out["id"], cur_out["id"], prev, cur)
            if with_id
            else hm.new_zeros(())
        )
        s_det, s_id = self.s_det, self.s_id
        if self.variant == "official":
            total = 0.5 * (
                torch.exp(-s_det) * (det + self.hm_weight * pre_hm)
                + torch.exp(-s_id) * reid
                + s_det
                + s_id
            )
        else:
            total = (
                0.5
                * (torch.exp(-s_det) * (det + self.hm_weight * pre_hm) + torch.exp(-s_id) * reid)
                + s_det
                + s_id
            )
        terms = {
            "loss": total,
            "hm": hm,
            "pre_hm": pre_hm,
            "wh": wh,
            "off": off,
            "id": reid,
            "s_det": s_det.detach(),
            "s_id": s_id.detach(),
        }
        return total, {k: v.detach() for k, v in terms.items()}
