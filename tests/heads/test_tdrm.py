"""TDRM: pick-up against the authors' two-stage top-K and per-image gather, the official
correlation's view-without-transpose, the full official forward against a straight-line
reference (the authors' ``Exteact_ID_feature``, ``TDRM`` and ``MAX_CSAM``), the paper variant, names, init and gradient flow."""

from __future__ import annotations

import pytest
import torch
from torch.nn import functional as F

from stcmot import HEADS, StcmotError
from stcmot.heads.tdrm import TDRM
from stcmot.ops import correlate, pick_up

B, D, F_CH, H, W = 2, 128, 64, 16, 24
TOL = {"rtol": 1e-5, "atol": 1e-5}


def _peaky_heatmap(c: int, seed: int = 0) -> torch.Tensor:
    """Logits whose 3x3 NMS leaves c * 8 * 12 distinct peaks (every even-even pixel), >= 128
    for c >= 2, so that top-128 has no ties and the pick order is unique."""
    g = torch.Generator().manual_seed(seed)
    hm = torch.rand(B, c, H, W, generator=g) - 3.0
    hm[:, :, ::2, ::2] += 2.0
    return hm


def _inputs(c: int = 2, seed: int = 0) -> tuple[torch.Tensor, ...]:
    g = torch.Generator().manual_seed(seed + 100)
    prev_id = torch.randn(B, D, H, W, generator=g) * 0.1
    cur_id = torch.randn(B, D, H, W, generator=g) * 0.1
    cur_fm = torch.randn(B, F_CH, H, W, generator=g)
    return _peaky_heatmap(c, seed), prev_id, cur_id, cur_fm


def reference_pick_up(prev_hm: torch.Tensor, prev_id: torch.Tensor, k: int) -> torch.Tensor:
    """The authors' pick-up (§1.5): sigmoid, 3x3 NMS, top-K per class then top-K of the C*K
    candidates, then a per-image loop gathering ID_{t-1} columns. Returns ID_K (B, D, K)."""
    heat = torch.sigmoid(prev_hm)
    keep = (F.max_pool2d(heat, 3, stride=1, padding=1) == heat).float()
    heat = heat * keep
    b, c, h, w = heat.shape
    class_scores, class_inds = torch.topk(heat.view(b, c, -1), k)  # (B, C, K)
    _, best = torch.topk(class_scores.view(b, -1), k)  # (B, K) into the C*K candidates
    spatial = torch.gather(class_inds.view(b, -1), 1, best)  # (B, K)
    d = prev_id.shape[1]
    out = []
    for n in range(b):
        columns = prev_id[n].view(d, h * w)
        out.append(torch.stack([columns[:, int(i)] for i in spatial[n]], dim=1))
    return torch.stack(out)


def reference_official_tdrm(
    tdrm: TDRM, prev_hm: torch.Tensor, prev_id: torch.Tensor, cur_id: torch.Tensor, fm: torch.Tensor
) -> torch.Tensor:
    """The authors' TDRM + MAX_CSAM (§1.6) step by step, on tdrm's weights."""
    p = dict(tdrm.named_parameters())
    k = tdrm.top_k
    b, d, h, w = cur_id.shape
    id_k = reference_pick_up(prev_hm, prev_id, k)  # (B, 128, K)
    # 1. correlation: view (B, 128, K) as (B, K, 128), no transpose
    m = torch.matmul(id_k.view(b, k, d), cur_id.view(b, d, h * w)).view(b, k, h, w)
    # 2. MAX_CSAM: channel branch
    y = F.adaptive_max_pool2d(m, 1).squeeze(-1).transpose(-1, -2)  # (B, 1, K)
    y = F.conv1d(y, p["SAAN.c_attention.0.weight"], padding=1)
    y = F.layer_norm(y, [1, k], p["SAAN.c_attention.1.weight"], p["SAAN.c_attention.1.bias"])
    y = F.leaky_relu(y, 0.3)
    y = F.linear(y, p["SAAN.c_attention.3.weight"])
    y_c = torch.sigmoid(y.transpose(-1, -2).unsqueeze(-1))  # (B, K, 1, 1)
    #    spatial branch
    s = torch.max(m, 1, keepdim=True)[0]
    y_s = torch.sigmoid(F.conv2d(s, p["SAAN.s_attention.weight"], padding=3))
    m = m * y_s * y_c + m
    # 3. compress, 4. concat [M-hat, FM_t], 5. psi
    m = F.conv2d(m, p["conv.weight"])
    x = torch.cat([m, fm], 1)
    x = F.conv2d(x, p["c_attention.0.weight"], p["c_attention.0.bias"], padding=1)
    x = F.leaky_relu(F.instance_norm(x), 0.3)
    return F.conv2d(x, p["c_attention.3.weight"], p["c_attention.3.bias"])


def reference_paper_tdrm(
    tdrm: TDRM, prev_hm: torch.Tensor, prev_id: torch.Tensor, cur_id: torch.Tensor, fm: torch.Tensor
) -> torch.Tensor:
    """Algorithm 1 with a true transpose, Eq. (4) without residual, Eq. (5) to C channels."""
    p = dict(tdrm.named_parameters())
    k = tdrm.top_k
    b, d, h, w = cur_id.shape
    id_k = reference_pick_up(prev_hm, prev_id, k).transpose(1, 2)  # (B, K, D)
    m = torch.matmul(id_k, cur_id.view(b, d, h * w)).view(b, k, h, w)
    y = F.adaptive_max_pool2d(m, 1).view(b, 1, k)
    y = F.conv1d(y, p["SAAN.c_attention.0.weight"], padding=1)
    y = F.layer_norm(y, [1, k], p["SAAN.c_attention.1.weight"], p["SAAN.c_attention.1.bias"])
    y = F.linear(F.leaky_relu(y, 0.3), p["SAAN.c_attention.3.weight"])
    y_c = torch.sigmoid(y).view(b, k, 1, 1)
    y_s = torch.sigmoid(F.conv2d(m.amax(1, keepdim=True), p["SAAN.s_attention.weight"], padding=3))
    m = F.conv2d(m * y_s * y_c, p["conv.weight"])
    x = torch.cat([fm, m], 1)
    x = F.conv2d(x, p["c_attention.0.weight"], p["c_attention.0.bias"], padding=1)
    x = F.batch_norm(
        x, None, None, p["c_attention.1.weight"], p["c_attention.1.bias"], training=True
    )
    return F.conv2d(F.relu(x), p["c_attention.3.weight"], p["c_attention.3.bias"])


def test_flat_top_k_selects_the_two_stage_set_in_order() -> None:
    prev_hm, prev_id, _, _ = _inputs(c=3)
    picks = pick_up(prev_hm, prev_id, 128)
    assert picks.embeddings.shape == (B, D, 128)
    assert picks.index.shape == picks.classes.shape == picks.scores.shape == (B, 128)
    assert torch.all(picks.scores[:, :-1] >= picks.scores[:, 1:])
    torch.testing.assert_close(
        picks.embeddings, reference_pick_up(prev_hm, prev_id, 128), rtol=0, atol=0
    )
    # scores/classes/index point at the NMS peaks they claim
    heat = prev_hm.sigmoid()
    for n in range(B):
        ys, xs = picks.index[n] // W, picks.index[n] % W
        torch.testing.assert_close(heat[n, picks.classes[n], ys, xs], picks.scores[n])


def test_pick_up_with_ties_still_selects_the_same_scores() -> None:
    """One class, 16x24: fewer than 128 peaks, so background zeros tie; the score multiset
    (and hence every picked peak) is still the authors'."""
    g = torch.Generator().manual_seed(1)
    prev_hm = torch.randn(B, 1, H, W, generator=g)
    prev_id = torch.randn(B, D, H, W, generator=g)
    picks = pick_up(prev_hm, prev_id, 128)
    heat = prev_hm.sigmoid()
    heat = heat * (F.max_pool2d(heat, 3, 1, 1) == heat)
    ref_scores, _ = torch.topk(torch.topk(heat.view(B, 1, -1), 128)[0].view(B, -1), 128)
    torch.testing.assert_close(picks.scores, ref_scores, rtol=0, atol=0)
    n_peaks = int((ref_scores[0] > 0).sum())
    assert 0 < n_peaks < 128
    torch.testing.assert_close(
        picks.embeddings[:, :, :n_peaks], reference_pick_up(prev_hm, prev_id, 128)[:, :, :n_peaks]
    )


def test_official_correlation_is_the_view_not_the_transpose() -> None:
    g = torch.Generator().manual_seed(2)
    id_k = torch.randn(B, D, D, generator=g)  # (B, D, K), K == D
    cur = torch.randn(B, D, H, W, generator=g)
    official = correlate(id_k, cur, transpose=False)
    paper = correlate(id_k, cur, transpose=True)
    assert official.shape == paper.shape == (B, D, H, W)
    flat = cur.reshape(B, D, H * W)
    # official: output channel i = sum_j (channel i of pick j) * (channel j of ID-hat_t)
    torch.testing.assert_close(
        official, torch.einsum("bij,bjp->bip", id_k, flat).reshape(B, D, H, W), **TOL
    )
    # paper: output channel k = sum_c (channel c of pick k) * (channel c of ID-hat_t)
    torch.testing.assert_close(
        paper, torch.einsum("bck,bcp->bkp", id_k, flat).reshape(B, D, H, W), **TOL
    )
    assert not torch.allclose(official, paper, atol=1e-2)
    # they agree exactly when the D x K pick matrix is symmetric
    sym = id_k + id_k.transpose(1, 2)
    torch.testing.assert_close(correlate(sym, cur, False), correlate(sym, cur, True), **TOL)


def test_official_needs_k_equal_to_d() -> None:
    with pytest.raises(StcmotError, match="top_k == dim"):
        TDRM(top_k=100, variant="official")
    id_k = torch.randn(B, D, 100)
    with pytest.raises(StcmotError, match="K == D"):
        correlate(id_k, torch.randn(B, D, H, W), transpose=False)
    assert correlate(id_k, torch.randn(B, D, H, W), transpose=True).shape == (B, 100, H, W)
    assert TDRM(variant="paper", top_k=100).top_k == 100


@pytest.mark.parametrize("variant", ["official", "paper"])
def test_shapes_and_output_kind(variant: str) -> None:
    prev_hm, prev_id, cur_id, cur_fm = _inputs(c=3)
    tdrm = HEADS.build({"name": "tdrm", "variant": variant, "num_classes": 3})
    out = tdrm(prev_hm, prev_id, cur_id, cur_fm)
    if variant == "official":
        assert tdrm.top_k == 128 and tdrm.outputs_heatmap is False
        assert out.shape == (B, F_CH, H, W)
    else:
        assert tdrm.top_k == 100 and tdrm.outputs_heatmap is True
        assert out.shape == (B, 3, H, W)
        assert torch.all(tdrm.c_attention[3].bias == torch.tensor(-2.19))
    assert tdrm.out_channels == out.shape[1]
    assert tdrm.max_csam is tdrm.SAAN and tdrm.psi is tdrm.c_attention


def test_official_state_dict_names() -> None:
    sd = TDRM().state_dict()
    assert set(sd) == {
        "conv.weight",
        "c_attention.0.weight",
        "c_attention.0.bias",
        "c_attention.3.weight",
        "c_attention.3.bias",
        "SAAN.c_attention.0.weight",
        "SAAN.c_attention.1.weight",
        "SAAN.c_attention.1.bias",
        "SAAN.c_attention.3.weight",
        "SAAN.s_attention.weight",
    }
    shapes = {
        "conv.weight": (32, 128, 1, 1),
        "c_attention.0.weight": (96, 96, 3, 3),
        "c_attention.3.weight": (64, 96, 1, 1),
        "SAAN.c_attention.0.weight": (1, 1, 3),
        "SAAN.c_attention.1.weight": (1, 128),
        "SAAN.c_attention.3.weight": (128, 128),
        "SAAN.s_attention.weight": (1, 1, 7, 7),
    }
    for key, shape in shapes.items():
        assert tuple(sd[key].shape) == shape, key


def test_official_matches_authors_operations() -> None:
    torch.manual_seed(0)
    tdrm = TDRM(num_classes=2, variant="official")
    inputs = _inputs(c=2, seed=3)
    with torch.no_grad():
        torch.testing.assert_close(tdrm(*inputs), reference_official_tdrm(tdrm, *inputs), **TOL)


def test_paper_matches_algorithm_and_equations() -> None:
    torch.manual_seed(0)
    tdrm = TDRM(num_classes=2, variant="paper").train()
    inputs = _inputs(c=2, seed=4)
    with torch.no_grad():
        torch.testing.assert_close(tdrm(*inputs), reference_paper_tdrm(tdrm, *inputs), **TOL)


@pytest.mark.parametrize("variant", ["official", "paper"])
def test_gradient_flow(variant: str) -> None:
    prev_hm, prev_id, cur_id, cur_fm = (t.requires_grad_(True) for t in _inputs(c=2))
    tdrm = TDRM(num_classes=2, variant=variant).train()
    tdrm(prev_hm, prev_id, cur_id, cur_fm).square().mean().backward()
    assert cur_fm.grad is not None and torch.count_nonzero(cur_fm.grad) > 0
    assert prev_hm.grad is None and prev_id.grad is None  # detached inside (official)
    assert cur_id.grad is not None  # NOT detached inside: the caller detaches ID-hat_t
    for name, p in tdrm.named_parameters():
        assert p.grad is not None and torch.count_nonzero(p.grad) > 0, name


def test_bad_inputs() -> None:
    prev_hm, prev_id, cur_id, cur_fm = _inputs(c=2)
    with pytest.raises(StcmotError, match="'official', 'paper'"):
        TDRM(variant="v2")
    with pytest.raises(StcmotError, match="num_classes=1"):
        TDRM()(prev_hm, prev_id, cur_id, cur_fm)
    with pytest.raises(StcmotError, match="top_k=128 peaks"):
        TDRM(num_classes=2)(
            prev_hm[:, :, :4, :4], prev_id[:, :, :4, :4], cur_id[:, :, :4, :4], cur_fm[:, :, :4, :4]
        )


def _tied_inputs() -> tuple[torch.Tensor, ...]:
    """Saturated logits: half of the 3 * 8 * 12 peaks at a logit of 20 (sigmoid exactly 1.0 in
    float32), the rest distinct, so the top 128 holds many exact ties."""
    prev_hm, prev_id, cur_id, cur_fm = _inputs(c=3, seed=4)
    g = torch.Generator().manual_seed(5)
    saturated = torch.rand(B, 3, H // 2, W // 2, generator=g) < 0.5
    peaks = prev_hm[:, :, ::2, ::2]
    prev_hm[:, :, ::2, ::2] = torch.where(saturated, torch.full_like(peaks, 20.0), peaks)
    assert int((prev_hm.sigmoid() == 1.0).sum()) > 2 * 128  # more tied peaks than picks
    return prev_hm, prev_id, cur_id, cur_fm


def test_two_stage_pick_up_keeps_the_authors_order_under_ties() -> None:
    prev_hm, prev_id, _, _ = _tied_inputs()
    reference = reference_pick_up(prev_hm, prev_id, 128)
    picks = pick_up(prev_hm, prev_id, 128, two_stage=True)
    torch.testing.assert_close(picks.embeddings, reference, rtol=0, atol=0)
    heat = prev_hm.sigmoid()
    for n in range(B):
        ys, xs = picks.index[n] // W, picks.index[n] % W
        torch.testing.assert_close(heat[n, picks.classes[n], ys, xs], picks.scores[n])
    # the premise: one flat top-K orders (here: even selects) the tied peaks differently
    flat = pick_up(prev_hm, prev_id, 128)
    torch.testing.assert_close(flat.scores, picks.scores, rtol=0, atol=0)
    assert not torch.equal(flat.embeddings, reference)


def test_official_tdrm_equals_the_authors_under_ties() -> None:
    prev_hm, prev_id, cur_id, cur_fm = _tied_inputs()
    torch.manual_seed(0)
    tdrm = TDRM(num_classes=3)
    with torch.no_grad():
        out = tdrm(prev_hm, prev_id, cur_id, cur_fm)
        ref = reference_official_tdrm(tdrm, prev_hm, prev_id, cur_id, cur_fm)
    torch.testing.assert_close(out, ref, **TOL)


# -- repairs (docs/variants.md, "Repairs") ----------------------------------------------------
def _spatial_gate(tdrm: TDRM, prev_hm, prev_id, cur_id) -> torch.Tensor:
    """MAX-CSAM's spatial gate y_s (B, 1, H, W) for these inputs."""
    m = tdrm.pick_and_correlate(prev_hm, prev_id, cur_id)
    return tdrm.SAAN.s_attention(m.amax(dim=1, keepdim=True)).sigmoid()


def _saturated(gate: torch.Tensor) -> float:
    return float(((gate < 0.01) | (gate > 0.99)).float().mean())


@pytest.mark.parametrize("variant", ["official", "paper"])
def test_cosine_correlation_does_not_grow_with_the_embeddings(variant):
    """The probe's TDRM failure: trained embeddings grow (the raw correlation's channel max is
    about 50), the 7x7 spatial gate's input with them, and the gate saturates (closed at
    > 99.99 % of positions on every seed). With ``correlation: cosine`` M does not depend on
    the embeddings' scale at all: embeddings 100x larger give the same M and the same gate,
    where the dot product's gate goes from unsaturated to saturated almost everywhere."""
    torch.manual_seed(0)
    k = D if variant == "official" else 32
    prev_hm, prev_id, cur_id, cur_fm = _inputs()
    dot = TDRM(dim=D, in_channels=F_CH, num_classes=2, top_k=k, variant=variant)
    cos = TDRM(
        dim=D, in_channels=F_CH, num_classes=2, top_k=k, variant=variant, correlation="cosine"
    )
    cos.SAAN.load_state_dict(dot.SAAN.state_dict())  # the same gate kernel
    with torch.no_grad():
        m = cos.pick_and_correlate(prev_hm, prev_id, cur_id)
        m_big = cos.pick_and_correlate(prev_hm, 100 * prev_id, 100 * cur_id)
        assert torch.allclose(m, m_big, atol=1e-5)
        bound = 1.0 if variant == "paper" else k**0.5  # times the temperature, 1 at init
        assert float(m.abs().max()) <= bound + 1e-5
        assert _saturated(_spatial_gate(cos, prev_hm, 100 * prev_id, 100 * cur_id)) == 0.0
        assert _saturated(_spatial_gate(dot, prev_hm, prev_id, cur_id)) == 0.0
        assert _saturated(_spatial_gate(dot, prev_hm, 100 * prev_id, 100 * cur_id)) > 0.9
    # the temperature is learned: the heatmap loss reaches it
    out = cos(prev_hm, prev_id, cur_id, cur_fm)
    out.square().mean().backward()
    assert cos.log_temperature.grad is not None and cos.log_temperature.grad != 0


def test_gate_bias_starts_the_spatial_gate_open():
    torch.manual_seed(0)
    prev_hm, prev_id, cur_id, _ = _inputs()
    plain = TDRM(dim=D, in_channels=F_CH, num_classes=2, correlation="cosine")
    opened = TDRM(dim=D, in_channels=F_CH, num_classes=2, correlation="cosine", gate_bias=2.0)
    assert plain.SAAN.s_attention.bias is None  # both sources: no bias
    with torch.no_grad():
        opened.SAAN.s_attention.weight.copy_(plain.SAAN.s_attention.weight)
        base = _spatial_gate(plain, prev_hm, prev_id, cur_id)
        gate = _spatial_gate(opened, prev_hm, prev_id, cur_id)
    assert float(gate.min()) > float(base.max()) and float(gate.mean()) > 0.8
    assert opened.SAAN.s_attention.bias.requires_grad  # learned


def test_repair_options_are_checked_and_default_to_the_sources():
    net = TDRM(dim=D, in_channels=F_CH, num_classes=2)
    assert net.correlation == "dot" and not hasattr(net, "log_temperature")
    assert "SAAN.s_attention.bias" not in net.state_dict()  # official state dict unchanged
    with pytest.raises(StcmotError, match="'dot'.*'cosine'"):
        TDRM(dim=D, correlation="l2")
    with pytest.raises(StcmotError, match="positive temperature"):
        TDRM(dim=D, correlation="cosine", temperature=0)
    built = HEADS.build(
        {"name": "tdrm", "correlation": "cosine", "temperature": 5.0, "gate_bias": 1.0},
        offer={"in_channels": F_CH, "num_classes": 2, "dim": D},
    )
    assert built.log_temperature.exp().item() == pytest.approx(5.0)
