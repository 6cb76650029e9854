"""Whole-network weights: the authors' key names load into STCMOTNet, with a report."""

from __future__ import annotations

import torch

from stcmot.checkpoints import OFFICIAL_PREFIXES, load_network_weights
from stcmot.models import build_model

SMALL = [
    "model.backbone={name: dla34, dcn: true}",
    "model.head_conv=16",
    "data.input_size=[64,96]",
]


def _official_names(state: dict) -> dict:
    """Our names -> the authors' names (the inverse of OFFICIAL_PREFIXES)."""
    inverse = {v: k for k, v in OFFICIAL_PREFIXES.items()}
    out = {}
    for key, value in state.items():
        for ours in sorted(inverse, key=len, reverse=True):
            if key.startswith(ours):
                out[inverse[ours] + key[len(ours) :]] = value
                break
    return out


def test_official_stcmot_checkpoint_loads_by_name(tmp_path):
    src = build_model("visdrone", SMALL)
    official = _official_names(src.state_dict())
    assert "base.base_layer.0.weight" in official and "reid_cnn.W.1.weight" in official
    assert "hm_cnn.SAAN.c_attention.1.weight" in official and "id.0.weight" in official
    path = tmp_path / "model_30.pth"
    torch.save({"epoch": 30, "state_dict": official, "optimizer": {}}, path)
    dst = build_model("visdrone", SMALL)
    report = load_network_weights(dst, path)
    assert report.ok, report.summary()
    for k, v in src.state_dict().items():
        assert torch.equal(dst.state_dict()[k], v), k
    x = torch.rand(2, 3, 64, 96)
    src.eval(), dst.eval()
    with torch.no_grad():
        assert torch.allclose(src(x, x)[1]["hm"], dst(x, x)[1]["hm"])


def test_centernet_coco_file_reports_the_80_class_head(tmp_path):
    src = build_model("visdrone-fairmot", SMALL)
    official = _official_names(src.state_dict())
    official = {
        k: v for k, v in official.items() if not k.startswith("id.")
    }  # CenterNet has no ReID
    official["hm.2.weight"] = torch.zeros(80, 16, 1, 1)
    official["hm.2.bias"] = torch.zeros(80)
    path = tmp_path / "ctdet_coco_dla_2x.pth"
    torch.save({"epoch": 140, "state_dict": official}, path)
    net = build_model("visdrone-fairmot", [*SMALL, f"model.weights={path}"])
    rep = net.load_report
    assert rep.mismatched_shape == ["det.hm.2.weight", "det.hm.2.bias"]
    assert set(rep.missing) == {
        "reid.id.0.weight",
        "reid.id.0.bias",
        "reid.id.2.weight",
        "reid.id.2.bias",
    }
    assert not rep.unexpected
    assert torch.equal(
        net.backbone.base.base_layer[0].weight, src.backbone.base.base_layer[0].weight
    )
