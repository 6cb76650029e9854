"""TDRM, the temporal detection refinement module (paper Sec. II-C, Algorithm 1, Eq. (4)-(5)),
and its MAX-CSAM attention."""

from __future__ import annotations

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from stcmot.errors import StcmotError
from stcmot.heads import HEADS
from stcmot.heads.blocks import HM_BIAS, check_variant
from stcmot.ops import correlate, pick_up

__all__ = ["TDRM", "MaxCSAM"]


class MaxCSAM(nn.Module):
    """MAX-CSAM (Eq. (4)): channel and spatial attention from max-pooled statistics of M.

    - channel: spatial global max -> (B, 1, K) -> ``c_attention`` = Conv1d(1, 1, 3, pad 1,
      no bias), LayerNorm([1, K]), LeakyReLU(0.3), Linear(K, K, no bias) -> sigmoid.
      The paper only says "a 1D convolution layer"; both variants use the official stack.
    - spatial: channel-wise max -> (B, 1, H, W) -> ``s_attention`` = 7x7 conv 1 -> 1 (no bias)
      -> sigmoid.
    - combine: M * y_s * y_c, plus M when ``residual`` (official) or not (Eq. (4)).

    Names match the official ``SAAN`` submodule. The LayerNorm/Linear width fixes K.

    Args:
        k: channels K of M.
        residual: add M to the attended map (official) or not (paper).
        gate_bias: None (both sources: the 7x7 spatial conv has no bias) or the initial value
            of a learned bias of that conv (a repair: 2.0 starts the gate at sigmoid(2) = 0.88,
            open, where the official gate starts half open and closes in training).

    Shapes:
        m: (B, K, H, W) -> (B, K, H, W).
    """

    def __init__(self, k: int, residual: bool, gate_bias: float | None = None) -> None:
        super().__init__()
        self.k = k
        self.residual = residual
        self.c_attention = nn.Sequential(
            nn.Conv1d(1, 1, kernel_size=3, padding=1, bias=False),
            nn.LayerNorm([1, k]),
            nn.LeakyReLU(0.3),
            nn.Linear(k, k, bias=False),
        )
        self.s_attention = nn.Conv2d(1, 1, kernel_size=7, padding=3, bias=gate_bias is not None)
        if gate_bias is not None:
            nn.init.constant_(self.s_attention.bias, float(gate_bias))

    def forward(self, m: Tensor) -> Tensor:
        b, k = m.shape[:2]
        if k != self.k:
            raise StcmotError(f"MAX-CSAM was built for K={self.k} channels, got {k}")
        channel_max = m.amax(dim=(2, 3)).reshape(b, 1, k)  # (B, 1, K) M_c^max
        y_c = self.c_attention(channel_max).sigmoid().reshape(b, k, 1, 1)  # (B, K, 1, 1)
        spatial_max = m.amax(dim=1, keepdim=True)  # (B, 1, H, W) M_s^max
        y_s = self.s_attention(spatial_max).sigmoid()  # (B, 1, H, W)
        spatially_attended = m * y_s  # (B, K, H, W)
        if self.residual:  # official: M * y_s * y_c + M, fused to save one K x H x W pass
            return torch.addcmul(m, spatially_attended, y_c)
        return spatially_attended * y_c  # Eq. (4)


@HEADS.register("tdrm")
class TDRM(nn.Module):
    """Refine the current detection from previous-frame picks correlated with the current ReID map.

    Steps: pick-up (sigmoid, 3x3 NMS and top-K over C*H*W of HM_{t-1}, gather ID_{t-1} ->
    ID_K (B, D, K)); correlation with ID-hat_t -> M (B, K, H, W); MAX-CSAM (``SAAN``);
    1x1 conv K -> ``compress`` (``conv``, no bias); concatenation with FM_t; psi
    (``c_attention``). See ``docs/variants.md``.

    - ``"official"``: K = 128 (= dim, required); the correlation re-views ID_K as (B, K, D)
      without a transpose (the authors' bug, kept); MAX-CSAM adds +M; concat
      [M-hat, FM_t]; psi = 3x3 conv 96 -> 96, InstanceNorm2d, LeakyReLU(0.3), 1x1 conv 96 -> F.
      Returns a (B, F, H, W) map for the shared ``hm`` head (``outputs_heatmap = False``).
      PyTorch default init throughout.
    - ``"paper"``: K = 100; true transpose; MAX-CSAM without residual (Eq. (4)); concat
      [FM_t, M-hat] (Eq. (5)); psi = 3x3 conv, BatchNorm2d, ReLU, 1x1 conv -> C channels with
      final bias -2.19: returns HM-hat_t logits (``outputs_heatmap = True``).

    Gradients: ``prev_hm`` and ``prev_id`` are detached here, before the pick-up (official).
    ``cur_id`` is NOT detached here: the official network passes ID-hat_t detached, so the
    heatmap loss does not reach TEBM or the ReID head; the caller detaches it. ``cur_fm`` keeps
    its gradient (the heatmap loss trains the backbone through TDRM).

    Args:
        dim: ReID channels D.
        in_channels: channels F of FM_t (64).
        num_classes: heatmap channels C.
        top_k: picks K; None -> ``dim`` (128) for official, 100 for paper.
        variant: ``"official"`` or ``"paper"``.
        compress: channels of M-hat after the 1x1 compression (32).
        correlation: ``"dot"`` (both sources: raw dot products, which grow with the
            embeddings: a channel max about 50 in trained networks, where MAX-CSAM's spatial
            gate saturates closed) or ``"cosine"`` (a repair: picks and ID-hat_t L2-normalised
            over D, times a learned temperature starting at ``temperature``, so M is bounded
            whatever the embeddings' scale: by the temperature with ``paper``'s transpose, by
            sqrt(K) times it in the official re-view; docs/variants.md, "Repairs").
        temperature: the cosine correlation's initial scale (learned, as its log).
        gate_bias: MAX-CSAM's spatial-gate bias (see :class:`MaxCSAM`; None: none, official).

    Shapes:
        prev_hm: (B, C, H, W) logits of frame t-1; prev_id: (B, D, H, W) ID_{t-1};
        cur_id: (B, D, H, W) ID-hat_t; cur_fm: (B, F, H, W) FM_t
        -> (B, F, H, W) (official) or (B, C, H, W) logits (paper).

    Raises:
        StcmotError: unknown variant; official with top_k != dim; K > C*H*W; bad input shapes.
    """

    def __init__(
        self,
        dim: int = 128,
        in_channels: int = 64,
        num_classes: int = 1,
        top_k: int | None = None,
        variant: str = "official",
        compress: int = 32,
        correlation: str = "dot",
        temperature: float = 1.0,
        gate_bias: float | None = None,
    ) -> None:
        super().__init__()
        self.variant = check_variant("TDRM", variant)
        if correlation not in ("dot", "cosine"):
            raise StcmotError(
                f"expected 'dot' (both sources) or 'cosine', got {correlation!r}",
                field="correlation",
            )
        if not temperature > 0:
            raise StcmotError(
                f"expected a positive temperature, got {temperature}", field="temperature"
            )
        self.correlation = correlation
        official = variant == "official"
        if top_k is None:
            top_k = dim if official else 100  # official: 128 hard-coded (= D); Algorithm 1: 100
        if official and top_k != dim:
            raise StcmotError(
                f"TDRM official variant needs top_k == dim (its correlation re-views ID_K without "
                f"a transpose); got top_k={top_k}, dim={dim}. Use variant 'paper' for other K.",
                field="top_k",
            )
        self.dim = dim
        self.in_channels = in_channels
        self.num_classes = num_classes
        self.top_k = top_k
        self.compress = compress
        self.outputs_heatmap = not official
        self.out_channels = in_channels if official else num_classes

        self.SAAN = MaxCSAM(top_k, residual=official, gate_bias=gate_bias)
        if correlation == "cosine":  # (): log of the learned temperature
            self.log_temperature = nn.Parameter(torch.tensor(float(temperature)).log())
        self.conv = nn.Conv2d(top_k, compress, kernel_size=1, bias=False)  # K -> 32
        width = compress + in_channels  # 96 official
        if official:
            self.c_attention = nn.Sequential(
                nn.Conv2d(width, width, kernel_size=3, padding=1),
                nn.InstanceNorm2d(width),  # default: no affine, no running stats
                nn.LeakyReLU(0.3),
                nn.Conv2d(width, in_channels, kernel_size=1),
            )
        else:
            self.c_attention = nn.Sequential(  # Eq. (5): Conv2d-BatchNorm-ReLU-Conv2d
                nn.Conv2d(width, width, kernel_size=3, padding=1),
                nn.BatchNorm2d(width),
                nn.ReLU(inplace=True),
                nn.Conv2d(width, num_classes, kernel_size=1),
            )
            nn.init.constant_(self.c_attention[3].bias, HM_BIAS)

    @property
    def max_csam(self) -> MaxCSAM:
        """MAX-CSAM (``SAAN`` in the official names)."""
        return self.SAAN

    @property
    def psi(self) -> nn.Sequential:
        """The output block psi of Eq. (5) (``c_attention`` in the official names)."""
        return self.c_attention

    def pick_and_correlate(self, prev_hm: Tensor, prev_id: Tensor, cur_id: Tensor) -> Tensor:
        """Algorithm 1: pick the top-K previous embeddings and correlate them with ``cur_id``.

        ``prev_hm`` and ``prev_id`` are detached first (official). Returns M: (B, K, H, W).
        """
        official = self.variant == "official"  # the authors' two top-K calls (their tie order)
        picks = pick_up(prev_hm.detach(), prev_id.detach(), self.top_k, two_stage=official)
        if self.correlation == "dot":
            return correlate(picks.embeddings, cur_id, transpose=self.variant == "paper")
        # repair: cosine similarities, then the variant's layout: M bounded, scale-free
        id_k = F.normalize(picks.embeddings, dim=1)  # (B, D, K), each pick unit length
        m = correlate(id_k, F.normalize(cur_id, dim=1), transpose=self.variant == "paper")
        return m * self.log_temperature.exp()  # (B, K, H, W)

    def forward(self, prev_hm: Tensor, prev_id: Tensor, cur_id: Tensor, cur_fm: Tensor) -> Tensor:
        if prev_hm.shape[1] != self.num_classes or cur_fm.shape[1] != self.in_channels:
            raise StcmotError(
                f"TDRM(num_classes={self.num_classes}, in_channels={self.in_channels}) got "
                f"prev_hm {tuple(prev_hm.shape)} and cur_fm {tuple(cur_fm.shape)}"
            )
        if prev_id.shape[1] != self.dim or cur_id.shape[1] != self.dim:
            raise StcmotError(
                f"TDRM(dim={self.dim}) got prev_id {tuple(prev_id.shape)} and cur_id "
                f"{tuple(cur_id.shape)}"
            )
        m = self.pick_and_correlate(prev_hm, prev_id, cur_id)  # (B, K, H, W)
        m_hat = self.conv(self.SAAN(m))  # (B, compress, H, W)
        if self.variant == "official":
            fused = torch.cat((m_hat, cur_fm), dim=1)  # (B, compress + F, H, W) official order
        else:
            fused = torch.cat(
                (cur_fm, m_hat), dim=1
            )  # (B, F + compress, H, W) Eq. (5): [FM_t, M-hat]
        return self.c_attention(fused)
