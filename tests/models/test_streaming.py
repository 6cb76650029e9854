"""The streaming step (one backbone pass per frame, cached t-1 outputs) computes what the
two-frame forward computes, for the full model and for the FairMOT baseline."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from stcmot import build_model
from stcmot.data.letterbox import letterbox, to_tensor_layout
from stcmot.models.decode import decode


@pytest.mark.parametrize("heads", [[], ["model.heads.tebm=null", "model.heads.tdrm=null"]])
def test_step_matches_the_two_frame_forward(heads):
    torch.manual_seed(0)
    net = build_model(
        "visdrone",
        ["model.backbone={name: tiny}", "model.head_conv=16", "data.input_size=[64,96]", *heads],
    ).eval()
    net.score_threshold = 0.0  # keep every decoded peak
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 255, (64, 96, 3), dtype=np.uint8) for _ in range(2)]
    x = [torch.from_numpy(to_tensor_layout(letterbox(f, (64, 96))[0]))[None] for f in frames]
    with torch.inference_mode():
        _, cur = net(x[0], x[1])
        fm = net.backbone(x[1])
        plain = net.previous_outputs(fm)
        streamed = net.current_outputs(fm, net.previous_outputs(net.backbone(x[0])), plain)
    for key in ("hm", "wh", "reg", "id"):
        # float32 rounding only: oneDNN picks other kernels for a batch of 2 than of 1 (an
        # AVX2 CPU gave 1.5e-5 on one embedding value); a wrong cache differs by ~0.1
        torch.testing.assert_close(streamed[key], cur[key], rtol=1e-3, atol=1e-4)
    net.reset()
    net.step(frames[0])
    dets = net.step(frames[1])
    ref = decode(cur["hm"], cur["wh"], cur["reg"], cur["id"], top_k=net.top_k)
    ref_scores = ref.scores[0].numpy()
    assert 0 < len(dets) <= len(ref_scores)
    # step() keeps the decoded peaks whose box has area left after the letterbox is undone
    gap = np.abs(dets.scores[:, None] - ref_scores[None, :]).min(1)
    assert gap.max() < 1e-5
