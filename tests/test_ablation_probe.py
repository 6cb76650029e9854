"""benchmarks/ablation_probe.py's interventions on a real (tiny) network: each removes exactly
the part it names, and the network is as trained again after it."""

from __future__ import annotations

import copy
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import ablation_probe as probe  # noqa: E402

from stcmot import build_model, load_recipe  # noqa: E402

TINY = ["model.backbone={name: tiny}", "model.head_conv=16", "data.input_size=[64,96]"]


@pytest.fixture(scope="module")
def net():
    torch.manual_seed(0)
    net = build_model(load_recipe("synthetic", TINY)).eval()
    # TEBM's descriptor norm starts at gamma = beta = 0 (W_s = 0): give it weights, as training does
    with torch.no_grad():
        net.tebm.W[1].weight.normal_(0, 1)
        net.tebm.W[1].bias.normal_(0, 0.5)
        net.tebm.W[1].running_var.fill_(0.5)
    return net


def _frames():
    g = torch.Generator().manual_seed(1)
    # two unlike frames (a dark one, then a bright one), so frame t-1 matters
    return 0.2 * torch.rand(1, 3, 64, 96, generator=g), torch.rand(1, 3, 64, 96, generator=g)


def test_interventions_apply_to_the_heads_present(net):
    assert probe.interventions_of(net) == [
        "as trained",
        "no temporal",
        "descriptor off",
        "correlation off",
        "tdrm bypassed",
    ]
    fair = build_model(load_recipe("synthetic-fairmot", TINY))
    assert probe.interventions_of(fair) == ["as trained"]
    psi = build_model(load_recipe("synthetic-tebm-psi", TINY)).eval()
    assert probe.interventions_of(psi) == ["as trained", "no temporal"]
    with torch.no_grad(), probe.HeadRecorder(psi, 0.1) as rec:  # nothing of a descriptor
        psi.step(np.zeros((64, 96, 3), np.uint8))
    assert rec.summary() == {}


def _same(a, b):
    """Equal up to float32 rounding: the intervention recomputes the same graph, but
    another kernel path (thread count, CPU) may sum in another order."""
    torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-4)


def _differs(a, b):
    """Changed by far more than rounding."""
    return (a - b).abs().max().item() > 1e-2


@torch.no_grad()
def test_each_intervention_removes_its_part_and_only_while_active(net):
    prev_img, cur_img = _frames()
    _, trained = net(prev_img, cur_img)
    fm = net.backbone(cur_img)
    fm_prev = net.backbone(prev_img)
    prev = net.previous_outputs(fm_prev)

    with probe.intervention(net, "descriptor off"):
        _, out = net(prev_img, cur_img)
    psi_only = net.tebm.psi(net.reid(fm))  # ID-hat = psi(ID_t)
    _same(out["id"], psi_only)
    assert _differs(out["id"], trained["id"])

    with probe.intervention(net, "correlation off"):
        _, out = net(prev_img, cur_img)
    boosted = net.tebm(prev["id"], net.reid(fm))
    m_hat = net.tdrm.conv(
        net.tdrm.SAAN(net.tdrm.pick_and_correlate(prev["hm"], prev["id"], boosted))
    )
    fused = torch.cat((torch.zeros_like(m_hat), fm), dim=1)  # official order [M-hat, FM_t]
    _same(out["hm"], net.det.heatmap(net.tdrm.psi(fused)))
    assert _differs(out["hm"], trained["hm"])

    with probe.intervention(net, "tdrm bypassed"):
        _, out = net(prev_img, cur_img)
    _same(out["hm"], net.det.heatmap(fm))
    _same(out["id"], trained["id"])  # TEBM untouched

    _, again = net(prev_img, cur_img)  # hooks gone: as trained
    _same(again["hm"], trained["hm"])
    _same(again["id"], trained["id"])


def test_no_temporal_pairs_every_frame_with_itself(net):
    rng = np.random.default_rng(2)
    a, b = (rng.integers(0, 255, (64, 96, 3), dtype=np.uint8) for _ in range(2))
    net.reset()
    net.step(a)
    streamed = net.step(b)  # b after a
    net.reset()
    alone = net.step(b)  # b as a first frame: its own previous frame
    with probe.intervention(net, "no temporal") as target:
        target.reset()
        target.step(a)
        selfpaired = target.step(b)
    np.testing.assert_array_equal(selfpaired.scores, alone.scores)
    np.testing.assert_array_equal(selfpaired.embeddings, alone.embeddings)
    assert not np.array_equal(streamed.embeddings, alone.embeddings)


@torch.no_grad()
def test_recorder_reads_the_heads(net):
    rng = np.random.default_rng(3)
    frames = [rng.integers(0, 255, (64, 96, 3), dtype=np.uint8) for _ in range(3)]
    net.reset()
    with probe.HeadRecorder(net, 0.1) as rec:
        for f in frames:
            net.step(f)
    stats = rec.summary()
    assert len(rec.rows["tebm_w_s"]) == 3 and len(rec.rows["tdrm_mhat_effect"]) == 3
    # the descriptor the recorder saw is the module's: W(aggregate) of the last frame
    assert stats["tebm_ws_abs"] > 0 and 0 < stats["tdrm_mhat_effect"]
    # the training-time normalisation is BatchNorm's own on consecutive frames as a batch of 2
    bn = copy.deepcopy(net.tebm.W[1]).train().double()
    x = torch.stack(rec.rows["tebm_x"])  # (3, D)
    z = [
        (bn(x[i : i + 2, :, None, None]) - bn.bias[:, None, None]) / bn.weight[:, None, None]
        for i in range(2)
    ]
    assert stats["tebm_z_train_abs"] == pytest.approx(float(torch.stack(z).abs().mean()), rel=1e-6)
    # ... which is +-1 wherever the two differ by much more than sqrt(eps)
    far = torch.stack([x[0], x[0] + 1.0])[:, :, None, None]
    out = (bn(far) - bn.bias[:, None, None]) / bn.weight[:, None, None]
    torch.testing.assert_close(out.abs(), torch.ones_like(out), atol=1e-4, rtol=0)
    assert 0 <= stats["tdrm_channel_saturated"] <= 1 and 0 <= stats["tdrm_picks_above"] <= 128
    assert 0 < stats["tdrm_spatial_open"] < 1 and 0 < stats["tdrm_channel_open"] < 1
    assert stats["tdrm_m_abs"] > 0 and len(rec.rows["tdrm_m_channel_max"]) == 3
    assert stats["tdrm_spatial_kernel_sum"] == pytest.approx(
        float(net.tdrm.SAAN.s_attention.weight.sum())
    )
    # hooks removed on exit
    net.step(frames[0])
    assert len(rec.rows["tebm_w_s"]) == 3


@torch.no_grad()
def test_recorder_embedding_distances_are_the_interventions(net):
    """The recorded 1 - cos to 'descriptor off' / 'no temporal' are those of the two
    interventions' own ReID maps (and recording them adds no rows of their own)."""
    prev_img, cur_img = _frames()
    fm, fm_prev = net.backbone(cur_img), net.backbone(prev_img)
    prev = net.previous_outputs(fm_prev)
    with probe.HeadRecorder(net, 0.1) as rec:
        _, trained = net(prev_img, cur_img)
    assert len(rec.rows["tebm_w_s"]) == 1
    cur = net.reid(fm)
    expect = probe._cosine_distance(trained["id"], net.tebm.psi(cur))
    assert rec.rows["tebm_descriptor_cos"] == [pytest.approx(expect, rel=1e-3)]
    expect = probe._cosine_distance(trained["id"], net.tebm(cur, cur))
    assert rec.rows["tebm_temporal_cos"] == [pytest.approx(expect, rel=1e-3)]
    assert rec.rows["tebm_descriptor_cos"][0] > 1e-3 and rec.rows["tebm_temporal_cos"][0] > 1e-6
    assert prev["id"].shape == cur.shape


def test_reid_probe_scores_nearest_neighbours_on_ground_truth(tmp_path):
    """ReID-NN on a real synthetic sequence: it counts every object present in two consecutive
    frames once, and an embedding map that is the same vector everywhere (which cannot tell
    objects apart) scores exactly the share of queries whose nearest pick, the first object of
    the previous frame, happens to be themselves."""
    from omegaconf import OmegaConf

    from stcmot.data import load_sequences
    from stcmot.synth import SynthConfig, ensure_synthesized
    from stcmot.track import categories_of

    root = tmp_path / "seq"
    ensure_synthesized(root, SynthConfig(sequences=1, frames=4, size=(192, 128), seed=5))
    seq = load_sequences(root)[0]
    torch.manual_seed(0)
    recipe = load_recipe("synthetic-fairmot", TINY)
    net = build_model(recipe).eval()
    categories = categories_of(OmegaConf.to_container(recipe, resolve=True))
    probe_ = probe.GroundTruthProbe(net, net, seq, categories)
    probe_.reset()
    for f in range(1, seq.num_frames + 1):
        dets = probe_.step(seq.read_frame(f))
        assert dets.boxes.shape[1] == 4  # the detections pass through unchanged
    # every object of frames 2..4 that was in the frame before is counted once
    ann = seq.annotations
    expect = sum(
        int(np.isin(ann.track_id[ann.frame == f], ann.track_id[ann.frame == f - 1]).sum())
        for f in range(2, seq.num_frames + 1)
        if (ann.frame == f - 1).sum() > 1
    )
    assert probe_.total == expect > 0 and 0 <= probe_.hits <= probe_.total
    # one detection and one GT record per frame, GT labels the data set's categories
    assert len(probe_.preds) == len(probe_.targets) == seq.num_frames
    assert sum(len(t["boxes"]) for t in probe_.targets) == len(ann.frame)
    assert set(torch.cat([t["labels"] for t in probe_.targets]).tolist()) <= set(
        categories.tolist()
    )
    assert all(len(p["boxes"]) <= 100 for p in probe_.preds)

    # a constant embedding map: argmax picks the first previous object for every query
    class Constant(torch.nn.Module):
        def forward(self, fm):
            return torch.ones(fm.shape[0], 128, *fm.shape[2:])

    net.reid = Constant()
    const = probe.GroundTruthProbe(net, net, seq, categories)
    const.reset()
    for f in range(1, seq.num_frames + 1):
        const.step(seq.read_frame(f))
    first = sum(
        int(
            (
                ann.track_id[ann.frame == f - 1][0]
                == ann.track_id[ann.frame == f][
                    np.isin(ann.track_id[ann.frame == f], ann.track_id[ann.frame == f - 1])
                ]
            ).sum()
        )
        for f in range(2, seq.num_frames + 1)
        if (ann.frame == f - 1).sum() > 1
    )
    assert const.total == expect and const.hits == first < expect
