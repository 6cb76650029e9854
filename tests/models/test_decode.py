"""The decode: peaks, top-K, boxes, and the one-class-per-location option."""

from __future__ import annotations

import pytest
import torch

from stcmot.errors import StcmotError
from stcmot.models import build_model
from stcmot.models.decode import decode


def _maps():
    """Two classes on a 6x8 map: a car/van look-alike at (2, 3), a lone van at (4, 6)."""
    logit = torch.full((1, 2, 6, 8), -8.0)
    logit[0, 0, 2, 3] = 1.0  # class 0 at 0.73
    logit[0, 1, 2, 3] = 0.0  # class 1 at 0.5, same position
    logit[0, 1, 4, 6] = -0.5  # class 1 alone at 0.38
    wh = torch.full((1, 2, 6, 8), 2.0)
    reg = torch.zeros((1, 2, 6, 8))
    return logit, wh, reg


def test_official_decode_reports_every_class_peak_of_a_location():
    out = decode(*_maps(), top_k=3)
    got = [(int(c), round(float(s), 3)) for c, s in zip(out.classes[0], out.scores[0], strict=True)]
    assert got[:3] == [(0, 0.731), (1, 0.5), (1, 0.378)]
    assert out.index[0, :3].tolist() == [2 * 8 + 3, 2 * 8 + 3, 4 * 8 + 6]
    # box: centre (x, y) = (3, 2) cells, 2x2 cells, stride 4, no offset
    assert out.boxes[0, 0].tolist() == [8.0, 4.0, 16.0, 12.0]


def test_one_per_location_keeps_the_best_class_of_each_position():
    out = decode(*_maps(), top_k=3, one_per_location=True)
    got = [(int(c), round(float(s), 3)) for c, s in zip(out.classes[0], out.scores[0], strict=True)]
    assert got[:2] == [(0, 0.731), (1, 0.378)]  # the 0.5 second class at (2, 3) is gone
    assert float(out.scores[0, 2]) < 1e-3  # background (sigmoid(-8)) after that


def test_the_recipe_sets_the_decode_of_the_streaming_step():
    net = build_model(
        "synthetic",
        overrides=[
            "model.backbone={name: tiny}",
            "model.head_conv=16",
            "data.input_size=[64,96]",
            "model.decode={top_k: 7, score_threshold: 0.0, one_per_location: true}",
        ],
    )
    assert (net.top_k, net.score_threshold, net.one_per_location) == (7, 0.0, True)
    net.eval()
    with torch.inference_mode():
        det = net.step(torch.zeros((64, 96, 3), dtype=torch.uint8).numpy())
    assert len(det.scores) <= 7
    net.configure_decode({})
    assert (net.top_k, net.score_threshold, net.one_per_location) == (200, 0.1, False)
    # a misspelt key is an error naming it, not silently the default
    with pytest.raises(StcmotError, match="one_per_locaton") as err:
        net.configure_decode({"one_per_locaton": True})
    assert err.value.field == "model.decode.one_per_locaton"
    with pytest.raises(StcmotError, match="model.decode"):
        build_model("synthetic", overrides=["model.backbone={name: tiny}", "model.decode.topk=3"])
