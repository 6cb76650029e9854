"""TEBM: shapes, official names and init, equivalence with straight-line references of the
authors' operations (their ``TEBM`` of ``STCMOT.py``) and of the paper's Eq. (1)-(3), gradients, batch 1."""

from __future__ import annotations

import pytest
import torch
from torch import nn
from torch.nn import functional as F

from stcmot import HEADS, StcmotError
from stcmot.heads.tebm import TEBM

B, D, H, W = 2, 128, 16, 24
TOL = {"rtol": 1e-5, "atol": 1e-5}


def _maps(seed: int = 0, b: int = B, scale: float = 0.1) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    prev = torch.randn(b, D, H, W, generator=g) * scale
    cur = torch.randn(b, D, H, W, generator=g) * scale
    return prev, cur


def _randomise_descriptor_norm(tebm: TEBM, seed: int = 1) -> None:
    """Give the zero-initialised W norm random affine parameters so W_s is not trivially 0."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        tebm.W[1].weight.copy_(torch.randn(D, generator=g))
        tebm.W[1].bias.copy_(torch.randn(D, generator=g))


def reference_official(tebm: TEBM, prev: torch.Tensor, cur: torch.Tensor) -> torch.Tensor:
    """The authors' TEBM step by step (their ``STCMOT.py``), functional calls on tebm's weights.

    The BatchNorm statistics are passed as copies so that the module's own are not touched.
    """
    p = dict(tebm.named_parameters())
    bn = tebm.W[1]
    b, d, h, w = cur.shape
    # 1. query: GAP of the current map, B x 1 x 128
    query = F.adaptive_avg_pool2d(cur, 1).view(b, d, 1).permute(0, 2, 1)
    # 2. memory: previous map after 3x3 stride-1 max-pool, B x 128 x HW
    memory = F.max_pool2d(prev, kernel_size=3, stride=1, padding=1).view(b, d, h * w)
    # 3. plain dot product, B x 1 x HW
    f = torch.matmul(query, memory)
    # 4. aggregation f x memory^T, B x 1 x 128 -> B x 128 x 1 x 1
    y = torch.matmul(f, memory.permute(0, 2, 1)).permute(0, 2, 1).unsqueeze(-1)
    # 5. W: 1x1 conv + BatchNorm2d
    y = F.conv2d(y, p["W.0.weight"], p["W.0.bias"])
    y = F.batch_norm(
        y,
        bn.running_mean.clone(),
        bn.running_var.clone(),
        p["W.1.weight"],
        p["W.1.bias"],
        training=tebm.training,
        momentum=0.1,
        eps=1e-5,
    )
    # 6. re-weighting with residual
    x = cur * y + cur
    # 7. psi: 1x1 conv, InstanceNorm2d (no affine), LeakyReLU(0.3), 1x1 conv
    x = F.conv2d(x, p["c_attention.0.weight"], p["c_attention.0.bias"])
    x = F.instance_norm(x)
    x = F.leaky_relu(x, 0.3)
    return F.conv2d(x, p["c_attention.3.weight"], p["c_attention.3.bias"])


def reference_paper(tebm: TEBM, prev: torch.Tensor, cur: torch.Tensor) -> torch.Tensor:
    """Eq. (1)-(3) written out per position, on tebm's weights (psi BatchNorm in train mode)."""
    p = dict(tebm.named_parameters())
    b, d, h, w = cur.shape
    query = prev.mean(dim=(2, 3))  # ID_{t-1}^Q, (B, D)
    key = cur.reshape(b, d, h * w)  # ID_t^R, (B, D, HW)
    w_c = F.cosine_similarity(query[:, :, None].expand_as(key), key, dim=1)  # Eq. (1), (B, HW)
    agg = torch.stack([key[n] @ w_c[n] for n in range(b)])  # (B, D)
    y = F.conv2d(agg[:, :, None, None], p["W.0.weight"], p["W.0.bias"]).flatten(1)
    w_s = F.layer_norm(y, (d,), p["W.1.weight"], p["W.1.bias"])  # Eq. (2)
    x = cur * w_s[:, :, None, None] + cur  # Eq. (3)
    x = F.conv2d(x, p["c_attention.0.weight"], p["c_attention.0.bias"])
    x = F.batch_norm(
        x, None, None, p["c_attention.1.weight"], p["c_attention.1.bias"], training=True
    )
    x = F.relu(x)
    return F.conv2d(x, p["c_attention.3.weight"], p["c_attention.3.bias"])


@pytest.mark.parametrize("variant", ["official", "paper"])
def test_shapes(variant: str) -> None:
    prev, cur = _maps()
    tebm = HEADS.build({"name": "tebm", "variant": variant})
    assert tebm(prev, cur).shape == (B, D, H, W)
    assert TEBM(dim=32, variant=variant)(prev[:, :32], cur[:, :32]).shape == (B, 32, H, W)


def test_official_state_dict_names() -> None:
    keys = set(TEBM().state_dict())
    expected = {f"W.0.{p}" for p in ("weight", "bias")}
    expected |= {f"W.1.{p}" for p in ("weight", "bias", "running_mean", "running_var")}
    expected |= {"W.1.num_batches_tracked"}
    expected |= {f"c_attention.{i}.{p}" for i in (0, 3) for p in ("weight", "bias")}
    assert keys == expected


def test_official_init() -> None:
    torch.manual_seed(0)
    tebm = TEBM()
    assert torch.count_nonzero(tebm.W[1].weight) == 0
    assert torch.count_nonzero(tebm.W[1].bias) == 0
    for conv in (tebm.W[0], tebm.c_attention[0], tebm.c_attention[3]):
        # normal(0, sqrt(2 / (1 * 1 * 128))) = 0.125
        assert conv.weight.std().item() == pytest.approx(0.125, rel=0.05)
        assert abs(conv.weight.mean().item()) < 0.01
    assert isinstance(tebm.c_attention[1], torch.nn.InstanceNorm2d)
    assert not tebm.c_attention[1].affine
    assert tebm.c_attention[2].negative_slope == pytest.approx(0.3)
    assert tebm.psi is tebm.c_attention and tebm.descriptor is tebm.W


@pytest.mark.parametrize("train", [True, False])
def test_official_matches_authors_operations(train: bool) -> None:
    torch.manual_seed(0)
    tebm = TEBM(variant="official")
    _randomise_descriptor_norm(tebm)
    with torch.no_grad():  # non-trivial running statistics for eval mode
        tebm.W[1].running_mean.uniform_(-1, 1)
        tebm.W[1].running_var.uniform_(0.5, 2.0)
    tebm.train(train)
    prev, cur = _maps(seed=3)
    with torch.no_grad():
        expected = reference_official(tebm, prev, cur)
        got = tebm(prev, cur)
    torch.testing.assert_close(got, expected, **TOL)
    assert not torch.allclose(got, tebm.c_attention(cur), atol=1e-3)  # W_s is really in play


def test_paper_matches_equations() -> None:
    torch.manual_seed(0)
    tebm = TEBM(variant="paper").train()
    _randomise_descriptor_norm(tebm)
    prev, cur = _maps(seed=4)
    with torch.no_grad():
        torch.testing.assert_close(tebm(prev, cur), reference_paper(tebm, prev, cur), **TOL)


def test_variants_differ() -> None:
    prev, cur = _maps(seed=5)
    torch.manual_seed(0)
    official = TEBM(variant="official")
    torch.manual_seed(0)
    paper = TEBM(variant="paper")
    for m in (official, paper):
        _randomise_descriptor_norm(m)
    assert not torch.allclose(official(prev, cur), paper(prev, cur), atol=1e-3)


@pytest.mark.parametrize("variant", ["official", "paper"])
def test_identity_reweighting_at_init(variant: str) -> None:
    """Zero-initialised descriptor norm: W_s = 0, so the output is exactly psi(ID_t)."""
    prev, cur = _maps(seed=6, scale=1.0)
    tebm = TEBM(variant=variant).train()
    with torch.no_grad():
        out = tebm(prev, cur)
        assert torch.equal(out, tebm.c_attention(cur))


def test_gradients_reach_parameters_and_inputs() -> None:
    tebm = TEBM().train()
    _randomise_descriptor_norm(tebm)
    prev, cur = _maps(seed=7)
    prev.requires_grad_(True)
    cur.requires_grad_(True)
    tebm(prev, cur).square().mean().backward()
    for name, p in tebm.named_parameters():
        assert p.grad is not None and torch.count_nonzero(p.grad) > 0, name
    # nothing is detached inside: the caller detaches prev_id (official)
    assert prev.grad is not None and torch.count_nonzero(prev.grad) > 0
    assert cur.grad is not None


def test_gradients_at_init_train_the_descriptor_norm() -> None:
    tebm = TEBM().train()
    prev, cur = _maps(seed=8)
    tebm(prev, cur).square().mean().backward()
    assert torch.count_nonzero(tebm.W[1].weight.grad) > 0
    assert torch.count_nonzero(tebm.c_attention[0].weight.grad) > 0
    # gamma = 0 blocks the gradient to the descriptor conv at the very first step (official)
    assert torch.count_nonzero(tebm.W[0].weight.grad) == 0


def test_official_batch_one_in_training_is_a_clear_error() -> None:
    prev, cur = _maps(b=1)
    tebm = TEBM(variant="official").train()
    with pytest.raises(StcmotError, match="batch >= 2 per device in training"):
        tebm(prev, cur)
    assert tebm.eval()(prev, cur).shape == (1, D, H, W)
    assert TEBM(variant="paper").train()(prev, cur).shape == (1, D, H, W)


def test_bad_variant_and_shapes() -> None:
    with pytest.raises(StcmotError, match="'official', 'paper'"):
        TEBM(variant="fancy")
    prev, cur = _maps()
    with pytest.raises(StcmotError, match="one shape"):
        TEBM()(prev[:, :, :8], cur)


def test_max_pool3x3_equals_the_pooling_layer_with_gradients():
    import torch.nn.functional as F

    from stcmot.ops import max_pool3x3

    x = torch.randn(2, 5, 7, 9, requires_grad=True)
    y = x.detach().clone().requires_grad_(True)
    a, b = max_pool3x3(x), F.max_pool2d(y, 3, stride=1, padding=1)
    assert torch.equal(a, b)
    g = torch.randn_like(a)
    a.backward(g), b.backward(g)
    assert torch.allclose(x.grad, y.grad)


def test_official_psi_cancels_a_common_scale_of_the_boost() -> None:
    """Official psi begins with a 1x1 conv and an affine-free InstanceNorm: a positive scale
    shared by every channel of ID_t * (1 + W_s) is normalised away, so only the descriptor's
    pattern across channels can move the embeddings (docs/ablation.md). The paper's psi
    (BatchNorm with running statistics in eval) keeps the scale."""
    _, cur = _maps(seed=9, scale=1.0)
    for variant, invariant in (("official", True), ("paper", False)):
        tebm = TEBM(variant=variant).eval()
        with torch.no_grad():
            if variant == "paper":
                tebm.c_attention[1].running_var.fill_(0.5)
            one, scaled = tebm.psi(cur), tebm.psi(cur * 1.7)
        assert torch.allclose(one, scaled, atol=1e-4) is invariant, variant


@pytest.mark.parametrize("variant", ["official", "paper"])
def test_without_boost_it_is_psi_alone(variant: str) -> None:
    """boost=False (the ablation's control): no descriptor parameters, frame t-1 unused, the
    output psi(ID_t) with the same psi init as the boosted module of the same seed."""
    prev, cur = _maps(seed=10)
    torch.manual_seed(3)
    boosted = TEBM(variant=variant)
    torch.manual_seed(3)
    plain = TEBM(variant=variant, boost=False).train()
    assert plain.W is None and plain.descriptor is None
    assert not any(k.startswith("W.") for k in plain.state_dict())
    for k, v in plain.state_dict().items():
        assert torch.equal(v, boosted.state_dict()[k]), k
    with torch.no_grad():
        out = plain(prev, cur)
        assert torch.equal(out, plain.psi(cur))
        assert torch.equal(out, plain(torch.zeros_like(prev), cur))
    # batch 1 in training is fine without the descriptor BatchNorm
    assert plain(prev[:1], cur[:1]).shape == (1, D, H, W)


# -- mixed precision -------------------------------------------------------------------------
def _close_pair(seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """A batch of 2 ReID maps (D = 64, a 20 x 32 map) whose two samples are alike, as two
    frames of mostly background are: sample 2 is sample 1 changed by 1e-3. Their descriptor
    aggregates then differ in the third significant digit, below bf16's resolution (2^-8)."""
    g = torch.Generator().manual_seed(seed)
    prev = torch.randn(1, 64, 20, 32, generator=g) + 1.0  # a shared background component
    cur = prev + 0.3 * torch.randn(1, 64, 20, 32, generator=g)
    wiggle = 1e-3 * torch.randn(2, 64, 20, 32, generator=g)
    return prev.expand(2, -1, -1, -1) + wiggle, cur.expand(2, -1, -1, -1) + wiggle


def test_bf16_autocast_gives_the_fp32_gradient_at_batch_2():
    """At a per-device batch of 2 the official descriptor's BatchNorm normalises each channel
    by half the difference of the two samples' values. bf16 rounded two close values to the
    same number, the variance to 0, and the gradient came back multiplied by
    gamma / sqrt(eps): in training, spikes of 1e4 into the ReID head and the backbone, after
    which Adam's steps froze and the synthetic recipe in bf16-mixed did not learn to detect
    (issue 24). The descriptor runs in float32 under autocast: bf16 gives fp32's gradient, up
    to the bf16 rounding of psi's convolutions."""
    torch.manual_seed(0)
    tebm = TEBM(dim=64).train()  # official (the paper variant's LayerNorm has no batch stats)
    with torch.no_grad():  # a trained descriptor: the zero-initialised norm has grown
        tebm.W[1].weight.fill_(0.5)
        tebm.W[1].bias.fill_(0.1)
    prev, cur = _close_pair(3)
    weight = torch.randn(2, 64, 20, 32, generator=torch.Generator().manual_seed(4))

    def grad(autocast: bool) -> torch.Tensor:
        x = cur.clone().requires_grad_()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=autocast):
            out = tebm(prev, x)
        (out.float() * weight).sum().backward()
        return x.grad

    exact, mixed = grad(False), grad(True)
    assert torch.isfinite(mixed).all()
    assert (mixed - exact).norm() / exact.norm() < 0.05


def test_descriptor_is_float32_under_autocast_and_unchanged_without():
    tebm = TEBM(dim=64).train()
    prev, cur = _close_pair(5)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        w_s = tebm.channel_descriptor(prev, cur)
        assert torch.is_autocast_enabled("cpu")  # switched off inside only
    assert w_s.dtype == torch.float32 and w_s.shape == (2, 64, 1, 1)
    # outside autocast, exactly the plain computation
    plain = tebm.W(tebm._aggregate_official(prev, cur))
    assert torch.equal(tebm.channel_descriptor(prev, cur), plain)


def test_fp16_autocast_does_not_overflow_the_aggregate():
    """The aggregate sums H*W products of D-sums: about 6.5e5 for a 40 x 64 map of entries
    near 1, above fp16's largest number (65504). Computed in fp16 (a GPU's 16-mixed) it was
    inf and the output NaN; the descriptor's float32 keeps it finite and equal to fp32's."""
    g = torch.Generator().manual_seed(0)
    prev = torch.randn(2, 64, 40, 64, generator=g) + 1.0
    cur = prev + 0.3 * torch.randn(2, 64, 40, 64, generator=g)
    tebm = TEBM(dim=64).train()
    with torch.no_grad():
        tebm.W[1].weight.fill_(0.5)
    with torch.autocast("cpu", dtype=torch.float16):
        assert not torch.isfinite(tebm._aggregate_official(prev, cur)).all()  # fp16 overflows
        w_s = tebm.channel_descriptor(prev, cur)
        out = tebm(prev, cur)
    assert torch.isfinite(out).all()
    exact = tebm.channel_descriptor(prev, cur)
    assert torch.allclose(w_s, exact, rtol=1e-4, atol=1e-4)
    ref = tebm(prev, cur)
    assert ((out.float() - ref).norm() / ref.norm()) < 0.01


# -- repairs (docs/variants.md, "Repairs") ----------------------------------------------------
def test_layer_norm_descriptor_passes_a_gradient_at_batch_2_and_has_no_batch_statistics():
    """The probe's TEBM failure at a per-device batch of 2: the official descriptor's
    BatchNorm makes W_s a per-channel sign (two samples normalised by their own mean and
    variance), passes no gradient to the aggregate, and sees other statistics at test time.
    ``descriptor_norm: layer`` normalises each sample over its D channels instead: a gradient
    reaches frame t's embeddings through the descriptor, train and eval modes agree, and one
    sample's W_s does not depend on the other sample of the batch."""
    torch.manual_seed(0)
    prev, cur = _close_pair(7)
    prev, cur = prev + torch.randn_like(prev), cur + torch.randn_like(cur)  # two different frames
    grads = {}
    for norm in ("batch", "layer"):
        tebm = TEBM(dim=64, descriptor_norm=norm).train().double()  # float64: exact zeros
        with torch.no_grad():
            tebm.W[1].weight.fill_(0.5)
        x = cur.double().requires_grad_()
        w_s = tebm.channel_descriptor(prev.double(), x)
        (w_s * torch.randn_like(w_s)).sum().backward()
        grads[norm] = float(x.grad.norm())
        if norm == "batch":
            assert torch.allclose(w_s.abs(), torch.full_like(w_s, 0.5))  # a sign per channel
        else:
            assert isinstance(tebm.W[1], nn.LayerNorm)
            with torch.no_grad():
                single = tebm.channel_descriptor(prev[:1].double(), cur[:1].double())
                tebm.eval()
                assert torch.allclose(tebm.channel_descriptor(prev.double(), x), w_s)
            assert torch.allclose(single, w_s[:1])
            assert w_s.flatten(1).std(1).min() > 0.1  # a channel pattern
    assert grads["batch"] < 1e-8 and grads["layer"] > 1e-5  # none through the BatchNorm


def test_boosting_after_psi_is_not_normalised_away():
    """The official psi begins with a 1x1 conv and an affine-free InstanceNorm: a boost that
    scales every channel alike (W_s the same across channels) is cancelled, and frame t-1 does
    not reach the output. With ``boost_at: output`` (psi(ID_t) * (1 + W_s)) it does."""
    torch.manual_seed(0)
    prev, cur = _reid_like_pair()
    other = torch.roll(prev, shifts=5, dims=3) * 1.5  # another previous frame
    outs = {}
    for at in ("input", "output"):
        tebm = TEBM(dim=16, boost_at=at).eval()
        with torch.no_grad():  # W_s shared by all channels: equal conv rows, equal norm affine
            tebm.W[0].weight.copy_(torch.randn(1, 16, 1, 1).expand(16, -1, -1, -1))
            tebm.W[0].bias.zero_()
            tebm.W[1].weight.fill_(0.5)
            tebm.W[1].bias.fill_(0.2)
            tebm.W[1].running_mean.zero_()
            tebm.W[1].running_var.fill_(1e4)
            w_s = tebm.channel_descriptor(prev, cur)
            assert torch.allclose(w_s, w_s[:, :1].expand_as(w_s))  # one scale per sample
            assert not torch.allclose(w_s, tebm.channel_descriptor(other, cur))  # from t-1
            outs[at] = (tebm(prev, cur), tebm(other, cur))
    same, changed = outs["input"], outs["output"]
    assert torch.allclose(same[0], same[1], atol=1e-4)  # official placement: t-1 cancelled
    assert (changed[0] - changed[1]).norm() / changed[0].norm() > 1e-2


def _reid_like_pair() -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(11)
    prev = torch.randn(2, 16, 8, 12, generator=g) + 0.5
    return prev, prev + 0.3 * torch.randn(2, 16, 8, 12, generator=g)


def test_tebm_repair_options_are_checked():
    with pytest.raises(StcmotError, match="'batch' or 'layer'"):
        TEBM(dim=16, descriptor_norm="group")
    with pytest.raises(StcmotError, match="'input'.*'output'"):
        TEBM(dim=16, boost_at="middle")
    with pytest.raises(StcmotError, match="boost: false has no descriptor"):
        TEBM(dim=16, boost=False, boost_at="output")
    assert (
        TEBM(dim=16).descriptor_norm == "batch"
        and TEBM(dim=16, variant="paper").descriptor_norm == "layer"
    )
    # a layer-norm descriptor trains at batch 1 (no batch statistics)
    out = TEBM(dim=16, descriptor_norm="layer").train()(*(t[:1] for t in _reid_like_pair()))
    assert out.shape == (1, 16, 8, 12)
