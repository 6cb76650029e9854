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


def _two_peaks():
    """One object seen as two peaks two cells apart (3x3 peak NMS keeps both), in two classes
    (one_per_location cannot merge them), and a separate object far away."""
    logit = torch.full((1, 2, 8, 12), -8.0)
    logit[0, 0, 3, 4] = 1.0  # car at 0.73, centre cell (4, 3)
    logit[0, 1, 3, 6] = 0.5  # van at 0.62, two cells to the right: the same vehicle
    logit[0, 0, 6, 10] = 0.0  # another car at 0.5
    wh = torch.full((1, 2, 8, 12), 8.0)  # 8 x 8 cells: the two first boxes overlap at IoU 0.6
    reg = torch.zeros((1, 2, 8, 12))
    emb = torch.randn(1, 4, 8, 12, generator=torch.Generator().manual_seed(0))
    return logit, wh, reg, emb


def test_box_nms_is_off_by_default_and_keeps_two_peaks_of_one_object():
    out = decode(*_two_peaks(), top_k=4, one_per_location=True)
    assert out.classes[0, :3].tolist() == [0, 1, 0]
    assert [round(float(s), 2) for s in out.scores[0, :3]] == [0.73, 0.62, 0.5]


@pytest.mark.parametrize("iou, kept", [(0.5, 2), (0.59, 2), (0.61, 3), (0.7, 3)])
def test_box_nms_drops_the_lower_of_two_overlapping_boxes_whatever_their_classes(iou, kept):
    base = decode(*_two_peaks(), top_k=4, one_per_location=True)
    out = decode(*_two_peaks(), top_k=4, one_per_location=True, box_nms_iou=iou)
    # IoU of the two first boxes: 8x8 cells shifted by 2 -> 6 * 8 / (2 * 64 - 48) = 0.6 (> 0.5)
    assert int((out.scores[0] > 0.3).sum()) == kept
    if kept == 2:
        assert out.classes[0, :2].tolist() == [0, 0]  # the van, the lower score, went
        assert out.index[0, :2].tolist() == [3 * 12 + 4, 6 * 12 + 10]
        assert float(out.scores[0, 2]) < 1e-3  # a background peak, kept
        assert float(out.scores[0, 3]) == 0.0  # the suppressed one, at the end with score 0
        assert out.index[0, 3] == 3 * 12 + 6
        # every field moved with its detection
        for k in range(4):
            j = int((base.index[0] == out.index[0, k]).nonzero()[0, 0])
            assert torch.equal(out.boxes[0, k], base.boxes[0, j])
            assert torch.equal(out.embeddings[0, k], base.embeddings[0, j])
            assert out.classes[0, k] == base.classes[0, j]
    else:
        for name in ("boxes", "scores", "classes", "index", "embeddings"):
            assert torch.equal(getattr(out, name), getattr(base, name))


def test_box_nms_iou_reaches_the_streaming_step_from_the_recipe():
    net = build_model(
        "synthetic",
        overrides=[
            "model.backbone={name: tiny}",
            "model.head_conv=16",
            "data.input_size=[64,96]",
            "model.decode.box_nms_iou=0.7",
        ],
    )
    assert net.box_nms_iou == 0.7
    net.configure_decode({})
    assert net.box_nms_iou is None
    with pytest.raises(StcmotError, match="box_nms_iou"):
        net.configure_decode({"box_nms_iou": 1.5})


def test_16_bit_maps_are_decoded_in_fp32():
    """Maps from a bf16 autocast forward decode as their fp32 values do: in bf16 a position
    past 128 plus its offset (200.37) would round to 200.5, two input pixels off."""
    from stcmot.models.decode import decode

    hm = torch.full((1, 1, 8, 256), -9.0)
    hm[0, 0, 3, 200] = 2.0
    wh = torch.full((1, 2, 8, 256), 10.0)
    reg = torch.full((1, 2, 8, 256), 0.37)
    ref = decode(hm, wh, reg, top_k=1)
    low = decode(hm.bfloat16(), wh.bfloat16(), reg.bfloat16(), top_k=1)
    assert low.boxes.dtype == torch.float32
    # the maps' own bf16 rounding of 0.37 (0.3691...) is all that differs: 0.004 px, not 2
    torch.testing.assert_close(low.boxes, ref.boxes, atol=0.01, rtol=0)
    assert abs(float(low.boxes[0, 0, 0]) - (200.37 - 5) * 4) < 0.01
