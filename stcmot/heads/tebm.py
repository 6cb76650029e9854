"""TEBM, the temporal embedding boosting module (paper Sec. II-B, Eq. (1)-(3))."""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from stcmot.errors import StcmotError
from stcmot.heads import HEADS
from stcmot.heads.blocks import LayerNorm2d, check_variant
from stcmot.ops import full_precision, max_pool3x3

__all__ = ["TEBM"]


@HEADS.register("tebm")
class TEBM(nn.Module):
    """Boost the current ReID map with a channel descriptor computed from both frames.

    Both variants compute ID-hat_t = psi(ID_t * W_s + ID_t) (Eq. (3)) with a (B, D, 1, 1)
    channel descriptor W_s; they differ in how W_s is made (see ``docs/variants.md``):

    - ``"official"`` (the authors' ``TEBM``): query = GAP of the **current** ID_t; memory =
      ID_{t-1} after a 3x3 stride-1 max-pool; raw dot products query . memory over HW; the
      aggregation is the similarity-weighted sum of the memory; ``W`` = 1x1 conv (bias) +
      BatchNorm2d with gamma = beta = 0 at init (so W_s = 0 and the module starts as psi(ID_t));
      psi = 1x1 conv, InstanceNorm2d, LeakyReLU(0.3), 1x1 conv. Conv weights are
      normal(0, sqrt(2 / (k*k*C_out))), conv biases PyTorch's default.
    - ``"paper"`` (Eq. (1)-(3)): query = GAP of the **previous** ID_{t-1}; W_c = cosine
      similarity of the query with ID_t at every position (Eq. (1)); aggregation ID_t^R . W_c;
      ``W`` = 1x1 conv + LayerNorm over the D channels (Eq. (2)); psi = 1x1 conv, BatchNorm2d,
      ReLU, 1x1 conv (the paper gives no kernel sizes: the official 1x1). What the paper leaves
      open takes the official choice: conv init, and the descriptor's norm starting at
      gamma = beta = 0, so this variant also starts as psi(ID_t).

    Submodule names follow the official state dict (``reid_cnn.`` prefix there): ``W.{0,1}``
    (descriptor) and ``c_attention.{0,1,3}`` (psi; in ``paper`` ``c_attention.1`` is a
    BatchNorm with parameters). :attr:`psi` and :attr:`descriptor` are readable aliases.

    Gradients: nothing is detached here. The official network detaches ``prev_id`` before the
    call (so TEBM does not train the previous-frame branch); the caller does that.

    Batch size: the official descriptor BatchNorm sees one value per channel per sample, so in
    training it needs at least 2 samples per device (the authors' code fails there too); this
    module raises :class:`StcmotError` for batch 1 in train mode. Eval mode, and the ``paper``
    variant, accept batch 1. Its statistics are per-device batch statistics (no SyncBN in the
    official code).

    Args:
        dim: ReID channels D (128 official).
        variant: ``"official"`` or ``"paper"``.
        boost: False drops the temporal boosting altogether (no descriptor ``W``, nothing read
            from ``prev_id``): ID-hat_t = psi(ID_t). Not in either source: the ablation's
            control for "is it the boosting or the extra psi block?" (docs/ablation.md).
        descriptor_norm: the norm of ``W``: ``None`` the variant's own (official
            ``"batch"``, paper ``"layer"``), or ``"batch"`` / ``"layer"`` (a LayerNorm over the
            D channels of each sample: no batch statistics, so at a per-device batch of 2 W_s
            is more than a per-channel sign, passes a gradient to the aggregate, and is the
            same in training and at test time). Zero-initialised either way. A repair, not in
            either source (docs/variants.md, "Repairs").
        boost_at: where W_s acts: ``"input"`` (Eq. (3), both sources: psi(ID_t * (1 + W_s)),
            whose official psi, a 1x1 conv and an affine-free InstanceNorm, cancels any scale
            shared by all channels) or ``"output"`` (psi(ID_t) * (1 + W_s): nothing after it
            normalises the boosting away). A repair, not in either source.

    Shapes:
        prev_id: (B, D, H, W) ID_{t-1}; cur_id: (B, D, H, W) ID_t -> (B, D, H, W) ID-hat_t.

    Raises:
        StcmotError: unknown variant or option; mismatched inputs; a BatchNorm descriptor, train
            mode, B == 1.
    """

    def __init__(
        self,
        dim: int = 128,
        variant: str = "official",
        boost: bool = True,
        descriptor_norm: str | None = None,
        boost_at: str = "input",
    ) -> None:
        super().__init__()
        self.dim = dim
        self.variant = check_variant("TEBM", variant)
        self.boost = boost
        norm = descriptor_norm or ("batch" if variant == "official" else "layer")
        if norm not in ("batch", "layer"):
            raise StcmotError(
                f"expected 'batch' or 'layer' (or null: the variant's own), got {norm!r}",
                field="descriptor_norm",
            )
        if boost_at not in ("input", "output"):
            raise StcmotError(
                f"expected 'input' (Eq. (3)) or 'output', got {boost_at!r}", field="boost_at"
            )
        if not boost and (descriptor_norm is not None or boost_at != "input"):
            raise StcmotError(
                "boost: false has no descriptor, so descriptor_norm and boost_at do nothing; "
                "leave them out",
                field="boost",
            )
        self.descriptor_norm, self.boost_at = norm, boost_at
        self.W = nn.Sequential(
            nn.Conv2d(dim, dim, 1), nn.BatchNorm2d(dim) if norm == "batch" else LayerNorm2d(dim)
        )  # Eq. (2)
        if variant == "official":
            self.c_attention = nn.Sequential(
                nn.Conv2d(dim, dim, 1),
                nn.InstanceNorm2d(dim),  # default: no affine, no running stats (official)
                nn.LeakyReLU(0.3),
                nn.Conv2d(dim, dim, 1),
            )
        else:
            self.c_attention = nn.Sequential(  # Eq. (3): Conv2d-BatchNorm-ReLU-Conv2d
                nn.Conv2d(dim, dim, 1),
                nn.BatchNorm2d(dim),
                nn.ReLU(inplace=True),
                nn.Conv2d(dim, dim, 1),
            )
        self._init_weights()
        if not boost:
            self.W = None  # psi alone

    def _init_weights(self) -> None:
        # official: normal(0, sqrt(2 / n)), n = k*k*C_out, on every conv; BN 1 / 0.
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                n = m.kernel_size[0] * m.kernel_size[1] * m.out_channels
                nn.init.normal_(m.weight, 0.0, math.sqrt(2.0 / n))
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)
        # official: the descriptor's norm starts at 0, so W_s = 0 and ID_t passes unchanged.
        nn.init.zeros_(self.W[1].weight)
        nn.init.zeros_(self.W[1].bias)

    @property
    def psi(self) -> nn.Sequential:
        """The output block psi of Eq. (3) (``c_attention`` in the official names)."""
        return self.c_attention

    @property
    def descriptor(self) -> nn.Sequential | None:
        """The conv + norm making W_s in Eq. (2) (``W`` in the official names); None without
        ``boost``."""
        return self.W

    def _aggregate_official(self, prev_id: Tensor, cur_id: Tensor) -> Tensor:
        b, d, h, w = cur_id.shape
        query = cur_id.mean(dim=(2, 3)).reshape(b, 1, d)  # (B, 1, D) GAP of the *current* map
        memory = max_pool3x3(prev_id).reshape(b, d, h * w)  # (B, D, HW)
        similarity = torch.bmm(query, memory)  # (B, 1, HW) official: dot product, not cosine
        aggregated = torch.bmm(memory, similarity.transpose(1, 2))  # (B, D, 1) sum over HW
        return aggregated.reshape(b, d, 1, 1)  # (B, D, 1, 1)

    def _aggregate_paper(self, prev_id: Tensor, cur_id: Tensor) -> Tensor:
        b, d, h, w = cur_id.shape
        query = F.normalize(prev_id.mean(dim=(2, 3)), dim=1).reshape(b, 1, d)  # (B, 1, D) Q
        key = cur_id.reshape(b, d, h * w)  # (B, D, HW) ID_t^R
        key_norm = key.norm(dim=1, keepdim=True).clamp_min(1e-12)  # (B, 1, HW)
        w_c = torch.bmm(query, key) / key_norm  # (B, 1, HW) Eq. (1), cosine similarity
        aggregated = torch.bmm(key, w_c.transpose(1, 2))  # (B, D, 1) ID_t^R . W_c, Eq. (2)
        return aggregated.reshape(b, d, 1, 1)  # (B, D, 1, 1)

    def forward(self, prev_id: Tensor, cur_id: Tensor) -> Tensor:
        if prev_id.shape != cur_id.shape or cur_id.ndim != 4 or cur_id.shape[1] != self.dim:
            raise StcmotError(
                f"TEBM(dim={self.dim}) needs prev_id and cur_id of one shape (B, {self.dim}, H, W); "
                f"got {tuple(prev_id.shape)} and {tuple(cur_id.shape)}"
            )
        if self.W is None:  # boost=False: the ablation's control, psi alone
            return self.c_attention(cur_id)
        if self.descriptor_norm == "batch":
            if self.training and cur_id.shape[0] < 2:
                raise StcmotError(
                    "TEBM with a BatchNorm descriptor (the official variant's) needs batch >= 2 "
                    "per device in training (it normalises one value per sample over the "
                    "batch); use a larger per-device batch, eval mode, or descriptor_norm 'layer'"
                )
        w_s = self.channel_descriptor(prev_id, cur_id)  # (B, D, 1, 1), no gate (as both sources)
        if self.boost_at == "output":  # repair: after psi, where no norm can cancel it
            psi = self.c_attention(cur_id)
            return psi * w_s + psi
        return self.c_attention(cur_id * w_s + cur_id)  # Eq. (3)

    @full_precision
    def channel_descriptor(self, prev_id: Tensor, cur_id: Tensor) -> Tensor:
        """W_s of Eq. (2): the aggregate of both frames through ``W`` (conv + norm), (B, D, 1, 1).

        Always float32, also under bf16 / fp16 autocast: at a per-device batch of 2 the
        official BatchNorm divides by half the difference of the two samples' values, which
        bf16 rounds to exactly 0 in some channel every few dozen steps; the gradient then came
        back multiplied by gamma / sqrt(eps) (a 1e4 spike into the ReID head and backbone that
        froze Adam's steps: issue 24). The aggregate, a sum over H*W positions, would also
        overflow fp16. Nothing changes in fp32.
        """
        if self.variant == "official":
            aggregated = self._aggregate_official(prev_id, cur_id)
        else:
            aggregated = self._aggregate_paper(prev_id, cur_id)
        return self.W(aggregated)
