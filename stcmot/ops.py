"""Tensor operations shared by the heads, the network, decode and the losses.

Gathering maps at object centres (:func:`gather_at`, and :func:`branch_at`, a head branch
computed only there), peak NMS on heatmaps (:func:`peak_nms`, :func:`max_pool3x3`), TDRM's
pick-up of previous-frame embeddings and their correlation with the current ReID map
(:func:`pick_up`, :func:`correlate`), and :func:`full_precision` for the few computations
that must not run in 16 bits under autocast. Shapes are in each docstring.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple, TypeVar

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from stcmot.errors import StcmotError

__all__ = [
    "gather_at",
    "branch_at",
    "max_pool3x3",
    "peak_nms",
    "Picks",
    "pick_up",
    "correlate",
    "full_precision",
]

_F = TypeVar("_F", bound=Callable)
_AUTOCAST_DEVICES = ("cpu", "cuda", "xpu", "mps")


def _is_16_bit(x: object) -> bool:
    return isinstance(x, Tensor) and x.dtype in (torch.float16, torch.bfloat16)


def full_precision(fn: _F) -> _F:
    """Run ``fn`` in float32 when it is called under autocast (bf16 or fp16 mixed precision).

    When autocast is on for the device of ``fn``'s first tensor argument, it is switched off
    inside ``fn`` and the 16-bit tensor arguments (positional and keyword) are cast to
    float32; the parameters of a mixed-precision module are float32 already, so everything it
    computes is. Without autocast nothing is cast: fp32 training, exported graphs and the
    official equivalence stay exactly as they were, and a module run wholly in 16 or 64 bits
    (``bf16-true``, ``.half()``, ``.double()``) keeps its dtype.

    For the few computations whose numerics 16 bits break (docs/training.md, "Mixed
    precision"): TEBM's channel descriptor, whose per-device BatchNorm over 2 samples divides by
    the difference of two aggregates that bf16 rounds to equal. The caller's next autocast op
    casts the float32 result back down.
    """

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        first = next((a for a in (*args, *kwargs.values()) if isinstance(a, Tensor)), None)
        device = first.device.type if first is not None else "cpu"
        if device not in _AUTOCAST_DEVICES or not torch.is_autocast_enabled(device):
            return fn(*args, **kwargs)
        with torch.autocast(device, enabled=False):
            args = tuple(a.float() if _is_16_bit(a) else a for a in args)
            kwargs = {k: v.float() if _is_16_bit(v) else v for k, v in kwargs.items()}
            return fn(*args, **kwargs)

    return wrapper  # type: ignore[return-value]


def gather_at(maps: Tensor, ind: Tensor) -> Tensor:
    """(B, D, H, W) maps gathered at flat positions (B, K) of the H x W grid -> (B, K, D)."""
    b, d = maps.shape[:2]
    flat = maps.reshape(b, d, -1)  # a view for NCHW tensors
    return flat.gather(2, ind[:, None, :].expand(-1, d, -1)).transpose(1, 2)


def branch_at(branch: nn.Module, fm: Tensor, ind: Tensor) -> Tensor:
    """A head branch's output at a few map positions, without computing the whole map.

    For a :func:`head_branch` (k x k conv with 'same' padding, ReLU, 1x1 conv) the k x k
    neighbourhoods of the positions are gathered from ``fm`` (zeros outside the map, as the
    padding) and both convolutions become matrix products over those positions alone: the same
    values and gradients as ``branch(fm)`` gathered there, at a fraction of the cost when the
    positions are few (the training loss reads ``wh`` and ``reg`` at the object centres only).
    Any other module is run on the whole map and gathered.

    Args:
        branch: the head branch.
        fm: (B, F, H, W) feature map.
        ind: (B, K) int64 flat positions ``y * W + x``.

    Returns:
        (B, K, out_channels).
    """
    convs = _plain_branch(branch)
    if convs is None:
        return gather_at(branch(fm), ind)
    first, last = convs
    h, w = fm.shape[-2:]
    kh, kw = first.kernel_size
    dy, dx = torch.meshgrid(
        torch.arange(kh, device=ind.device) - kh // 2,
        torch.arange(kw, device=ind.device) - kw // 2,
        indexing="ij",
    )
    ys = (ind // w)[..., None] + dy.reshape(-1)  # (B, K, kh * kw), taps in weight order
    xs = (ind % w)[..., None] + dx.reshape(-1)
    inside = (ys >= 0) & (ys < h) & (xs >= 0) & (xs < w)
    taps = ys.clamp(0, h - 1) * w + xs.clamp(0, w - 1)
    b, k = ind.shape
    patches = gather_at(fm, taps.reshape(b, -1)).reshape(b, k, kh * kw, -1)  # (B, K, T, F)
    patches = patches * inside[..., None].to(patches.dtype)
    weight = first.weight.permute(0, 2, 3, 1).reshape(first.out_channels, -1)  # (hc, T * F)
    hidden = F.linear(patches.reshape(b, k, -1), weight, first.bias).relu()
    return F.linear(hidden, last.weight.flatten(1), last.bias)


def _plain_branch(branch: nn.Module) -> tuple[nn.Conv2d, nn.Conv2d] | None:
    """The two convolutions of a :func:`head_branch`-shaped module, or None for anything else
    (a subclass, a hook or a parametrization may change what the module computes)."""
    if not (type(branch) is nn.Sequential and len(branch) == 3):
        return None
    first, act, last = branch
    if any(m._forward_hooks or m._forward_pre_hooks for m in (branch, first, act, last)):
        return None
    plain = (
        type(first) is nn.Conv2d
        and type(last) is nn.Conv2d
        and type(act) is nn.ReLU
        and first.groups == 1
        and first.stride == (1, 1)
        and first.dilation == (1, 1)
        and first.padding_mode == "zeros"
        and all(k % 2 == 1 for k in first.kernel_size)
        and first.padding == tuple(k // 2 for k in first.kernel_size)
        and last.kernel_size == (1, 1)
        and last.stride == (1, 1)
        and last.groups == 1
        and last.padding in ((0, 0), "valid")
    )
    return (first, last) if plain else None


def max_pool3x3(x: Tensor) -> Tensor:
    """``F.max_pool2d(x, 3, stride=1, padding=1)``, exactly, as two separable shifted maxima.

    Same values and gradients as the pooling layer, and several times faster on CPU for
    contiguous (B, C, H, W) maps (the pooling kernel is slow there). Shapes: unchanged.
    """
    p = F.pad(x, (1, 1, 1, 1), value=float("-inf"))  # (B, C, H+2, W+2)
    rows = torch.maximum(torch.maximum(p[..., :-2], p[..., 1:-1]), p[..., 2:])  # (B, C, H+2, W)
    return torch.maximum(torch.maximum(rows[..., :-2, :], rows[..., 1:-1, :]), rows[..., 2:, :])


def peak_nms(heat: Tensor, kernel: int = 3) -> Tensor:
    """Keep a value only where it is the maximum of its ``kernel`` x ``kernel`` window, else 0.

    Shapes: (B, C, H, W) -> (B, C, H, W). Used on sigmoid probabilities, where 0 is below every
    kept value.
    """
    if kernel == 3:
        pooled = max_pool3x3(heat)
    else:
        pooled = F.max_pool2d(heat, kernel, stride=1, padding=(kernel - 1) // 2)
    return heat * (pooled == heat)


class Picks(NamedTuple):
    """The K previous-frame embeddings picked at the heatmap peaks.

    Attributes:
        embeddings: (B, D, K) the ID_{t-1} columns at the picks, highest score first.
        index: (B, K) int64 flat spatial index y * W + x of each pick.
        classes: (B, K) int64 class channel whose peak was picked.
        scores: (B, K) sigmoid score after NMS, descending.
    """

    embeddings: Tensor
    index: Tensor
    classes: Tensor
    scores: Tensor


def pick_up(prev_hm: Tensor, prev_id: Tensor, k: int, two_stage: bool = False) -> Picks:
    """Pick-up of Algorithm 1: the K highest NMS peaks of HM_{t-1} over C*H*W and their embeddings.

    Without ties, a flat top-K over C*H*W and the authors' two-stage top-K (the top K per class
    on H*W, then the top K of those C*K candidates) select the same picks in the same
    descending order. Under exactly tied scores (a sigmoid saturated at 1.0 above a logit of
    about 16.6 in float32, flat regions, NMS zeros, low precision) both select a set with the
    same scores, but order the tied picks differently; the official correlation re-views the
    picks without a transpose, so its output depends on that order. ``two_stage=True`` makes
    the authors' two calls in their order and reproduces their order under ties as well (TDRM's
    ``official`` variant); the default is the single flat call. There is no score threshold:
    with few objects most picks are background. A pixel that peaks in several class channels
    is picked once per channel.

    Args:
        prev_hm: (B, C, H, W) heatmap logits of frame t-1.
        prev_id: (B, D, H, W) ReID map of frame t-1.
        k: number of picks K; needs K <= C*H*W.
        two_stage: the authors' per-class then global top-K (their order under ties).

    Returns:
        :class:`Picks`. Nothing is detached here (TDRM detaches its inputs first).
    """
    b, c, h, w = prev_hm.shape
    if prev_id.shape[0] != b or prev_id.shape[-2:] != (h, w):
        raise StcmotError(
            f"prev_hm {tuple(prev_hm.shape)} and prev_id {tuple(prev_id.shape)} need the same "
            "batch and map size"
        )
    if k > c * h * w:
        raise StcmotError(f"cannot pick top_k={k} peaks from a {c}x{h}x{w} heatmap")
    heat = peak_nms(prev_hm.sigmoid())  # (B, C, H, W)
    if two_stage:
        # the authors' calls: top K per class over H*W (at most H*W), then top K of the C*K
        class_scores, class_index = heat.reshape(b, c, h * w).topk(min(k, h * w), dim=2)
        scores, best = class_scores.reshape(b, -1).topk(k, dim=1)  # (B, K) into the candidates
        index = class_index.reshape(b, -1).gather(1, best)  # (B, K) spatial index
        classes = best // class_scores.shape[2]  # (B, K) the candidate's class row
    else:
        scores, flat = heat.reshape(b, c * h * w).topk(k, dim=1)  # (B, K), (B, K) over C*H*W
        index = flat % (h * w)  # (B, K) spatial index
        classes = flat // (h * w)  # (B, K)
    d = prev_id.shape[1]
    columns = prev_id.reshape(b, d, h * w)  # (B, D, H*W)
    embeddings = columns.gather(2, index.unsqueeze(1).expand(b, d, k))  # (B, D, K)
    return Picks(embeddings, index, classes, scores)


def correlate(id_k: Tensor, cur_id: Tensor, transpose: bool) -> Tensor:
    """Correlation M of the K picked embeddings with every position of the current ReID map.

    Args:
        id_k: (B, D, K) picked embeddings (the layout :func:`pick_up` returns).
        cur_id: (B, D, H, W) current ReID map (ID-hat_t).
        transpose: True for the paper's M = ID_K^T ID-hat_t (each pick's D-vector dotted with
            the D-vector at each pixel). False reproduces the official code, which re-views the
            (B, D, K) tensor as (B, K, D) without transposing, so channel i of the output is
            sum_j (channel i of pick j) * (channel j of ID-hat_t): pick index against channel
            index. That is only shape-valid for K == D, which is required here.

    Returns:
        (B, K, H, W) raw dot products (no normalisation, as in the official code). One bmm on
        views of the inputs; no copies.
    """
    b, d, k = id_k.shape
    _, d_cur, h, w = cur_id.shape
    if d_cur != d:
        raise StcmotError(f"picked embeddings have {d} channels but cur_id has {d_cur}")
    if transpose:
        left = id_k.transpose(1, 2)  # (B, K, D), a strided view
    else:
        if k != d:
            raise StcmotError(
                f"the official correlation re-views ID_K (B, D={d}, K={k}) as (B, K, D) without "
                "a transpose, which needs K == D; use top_k == dim or variant 'paper'"
            )
        left = id_k.reshape(b, k, d)  # (B, K, D), a view of the (B, D, K) memory: official bug
    right = cur_id.reshape(b, d, h * w)  # (B, D, H*W)
    return torch.bmm(left, right).reshape(b, k, h, w)  # (B, K, H*W) -> (B, K, H, W)
