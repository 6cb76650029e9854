"""The training losses against element-wise references written from their definitions
(the authors' ``McMotLoss``), the per-class heatmap weights, and their recipe check."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from stcmot.config import load_recipe
from stcmot.errors import RecipeError, StcmotError
from stcmot.losses import STCMOTLoss, balanced_class_weights, focal_loss, reg_l1_loss


def _focal_reference(logits, target, ignore=None, pos_weight=None) -> float:
    """CornerNet's penalty-reduced focal loss, one map element at a time."""
    p = np.clip(1 / (1 + np.exp(-logits.astype(np.float64))), 1e-4, 1 - 1e-4)
    total, positives = 0.0, 0
    b, c, h, w = logits.shape
    for n, k, i, j in np.ndindex(b, c, h, w):
        y, q = target[n, k, i, j], p[n, k, i, j]
        if y == 1:
            weight = 1.0 if pos_weight is None else pos_weight[k]
            total += weight * math.log(q) * (1 - q) ** 2
            positives += 1
        elif ignore is None or ignore[n, i, j] == 0:
            total += math.log(1 - q) * q**2 * (1 - y) ** 4
    return -total / max(positives, 1)


@pytest.fixture
def heatmap():
    rng = np.random.default_rng(0)
    logits = rng.normal(0, 2, (2, 3, 5, 6)).astype(np.float32)
    target = (rng.random((2, 3, 5, 6)) * 0.95).astype(np.float32)
    for n, k, i, j in [(0, 0, 1, 1), (0, 2, 3, 4), (1, 1, 2, 2), (1, 2, 0, 5)]:
        target[n, k, i, j] = 1.0
    ignore = np.zeros((2, 5, 6), np.float32)
    ignore[0, 0:3, 0:3] = 1  # holds the positive (0, 0, 1, 1): it still counts
    return logits, target, ignore


def test_focal_loss_matches_the_elementwise_definition(heatmap):
    logits, target, ignore = heatmap
    t = [torch.from_numpy(a) for a in heatmap]
    got = focal_loss(t[0], t[1], t[2]).item()
    assert got == pytest.approx(_focal_reference(logits, target, ignore), rel=1e-5)
    # ignored negatives are gone, and nothing else changes
    plain = focal_loss(t[0], t[1]).item()
    assert plain == pytest.approx(_focal_reference(logits, target), rel=1e-5)
    assert got < plain
    # no positives: the negative term alone (divided by 1)
    no_pos = target.copy()
    no_pos[no_pos == 1] = 0.5
    assert focal_loss(t[0], torch.from_numpy(no_pos)).item() == pytest.approx(
        _focal_reference(logits, no_pos), rel=1e-5
    )


def test_class_weights_scale_only_that_class_positive_term(heatmap):
    logits, target, ignore = heatmap
    t = [torch.from_numpy(a) for a in heatmap]
    ones = focal_loss(t[0], t[1], t[2], torch.ones(3)).item()
    assert ones == pytest.approx(focal_loss(t[0], t[1], t[2]).item(), rel=1e-6)
    weights = np.array([1.0, 3.0, 0.5])
    got = focal_loss(t[0], t[1], t[2], torch.from_numpy(weights)).item()
    assert got == pytest.approx(_focal_reference(logits, target, ignore, weights), rel=1e-5)
    # class 1's one positive (1, 1, 2, 2) counting three times raises the loss
    assert focal_loss(t[0], t[1], t[2], torch.tensor([1.0, 3.0, 1.0])).item() > ones


def test_reg_l1_is_divided_by_twice_the_objects():
    pred = torch.arange(2 * 2 * 3 * 4, dtype=torch.float32).reshape(2, 2, 3, 4)
    ind = torch.tensor([[0, 5, 7], [11, 0, 0]])
    mask = torch.tensor([[1, 1, 0], [1, 0, 0]])
    target = torch.zeros(2, 3, 2)
    flat = pred.reshape(2, 2, 12)
    diffs = [flat[0, :, 0], flat[0, :, 5], flat[1, :, 11]]  # the three labelled objects
    expected = sum(d.abs().sum() for d in diffs) / (2 * 3 + 1e-4)
    assert reg_l1_loss(pred, ind, mask, target).item() == pytest.approx(expected.item())


def _frame(rng, classes, ids, h=4, w=5, k=4):
    n = len(classes)
    ind = torch.zeros(1, k, dtype=torch.long)
    ind[0, :n] = torch.from_numpy(rng.choice(h * w, n, replace=False))
    mask = torch.zeros(1, k, dtype=torch.long)
    mask[0, :n] = 1
    pad = [0] * (k - n)
    hm = torch.from_numpy((rng.random((1, 2, h, w)) * 0.9).astype(np.float32))
    for c, i in zip(classes, ind[0, :n].tolist(), strict=True):
        hm[0, c].view(-1)[i] = 1.0
    return {
        "hm": hm,
        "ind": ind,
        "mask": mask,
        "wh": torch.rand(1, k, 2),
        "reg": torch.rand(1, k, 2),
        "cls": torch.tensor([[*classes, *pad]]),
        "ids": torch.tensor([[*ids, *[-1] * (k - n)]]),
    }


def _outputs(rng, c=2, d=8, h=4, w=5):
    def t(*shape):
        return torch.from_numpy(rng.normal(size=shape).astype(np.float32))

    return {"hm": t(1, c, h, w), "id": t(1, d, h, w)}, {
        "hm": t(1, c, h, w),
        "wh": t(1, 2, h, w),
        "reg": t(1, 2, h, w),
        "id": t(1, d, h, w),
    }


def test_total_and_reid_loss_follow_the_official_formulas():
    rng = np.random.default_rng(1)
    batch = {"prev": _frame(rng, [0, 1], [2, 0]), "cur": _frame(rng, [0, 0, 1], [2, 1, 0])}
    prev_out, cur_out = _outputs(rng)
    num_ids = [4, 5]  # scales sqrt(2) ln 3 and sqrt(2) ln 4 (>= 1, so not clamped)
    torch.manual_seed(0)
    loss = STCMOTLoss(num_ids, 8, wh_weight=0.1)
    total, terms = loss(prev_out, cur_out, batch)

    # ReID: per class, both frames' normalised, scaled embeddings through their own
    # classifiers, one mean cross-entropy, divided again by the sample count, summed
    reid = 0.0
    for c, n in enumerate(num_ids):
        rows, targets = [], []
        for frame, out, heads in (
            ("cur", cur_out, loss.classifiers),
            ("prev", prev_out, loss.classifiers_pre),
        ):
            f = batch[frame]
            emb = out["id"].reshape(8, -1).T  # (h*w, D)
            for j in range(int(f["mask"].sum())):
                if int(f["cls"][0, j]) != c:
                    continue
                e = emb[int(f["ind"][0, j])]
                e = e / e.norm() * math.sqrt(2) * math.log(n - 1)
                rows.append(heads[c](e))
                targets.append(int(f["ids"][0, j]))
        logits = torch.stack(rows).detach().double()
        logp = logits - torch.logsumexp(logits, dim=1, keepdim=True)
        ce = -np.mean([logp[i, y].item() for i, y in enumerate(targets)])
        reid += ce / len(targets)
    assert terms["id"].item() == pytest.approx(reid, rel=1e-5)
    # the official scale is 0 for 2 identities and -inf for 1; here it is kept >= 1
    assert STCMOTLoss.emb_scale(2) == STCMOTLoss.emb_scale(1) == 1.0

    det = terms["hm"] + 0.1 * terms["wh"] + terms["off"]
    s_det, s_id = -1.85, -1.05  # the official initial values
    official = 0.5 * (
        math.exp(-s_det) * (det + terms["pre_hm"]) + math.exp(-s_id) * terms["id"] + s_det + s_id
    )
    assert total.item() == pytest.approx(official.item(), rel=1e-5)
    # the paper's Eq. (6): the b-terms are not halved
    torch.manual_seed(0)  # the same classifiers
    paper_total, _ = STCMOTLoss(num_ids, 8, wh_weight=0.1, variant="paper")(
        prev_out, cur_out, batch
    )
    assert paper_total.item() == pytest.approx(official.item() + 0.5 * (s_det + s_id), rel=1e-5)
    # every term is returned for logging, detached
    assert set(terms) == {"loss", "hm", "pre_hm", "wh", "off", "id", "s_det", "s_id"}
    assert not any(v.requires_grad for v in terms.values())
    assert total.requires_grad


def test_class_weights_reach_both_heatmap_terms():
    rng = np.random.default_rng(2)
    batch = {"prev": _frame(rng, [1], [0]), "cur": _frame(rng, [1, 0], [0, 0])}
    prev_out, cur_out = _outputs(rng)
    torch.manual_seed(0)  # the same classifiers in both
    _, plain = STCMOTLoss([2, 2], 8)(prev_out, cur_out, batch)
    torch.manual_seed(0)
    _, weighted = STCMOTLoss([2, 2], 8, hm_class_weights=[1.0, 4.0])(prev_out, cur_out, batch)
    assert weighted["hm"] > plain["hm"] and weighted["pre_hm"] > plain["pre_hm"]
    assert weighted["wh"] == plain["wh"] and weighted["id"] == plain["id"]


def test_balanced_weights_from_box_counts():
    assert balanced_class_weights([400, 100, 25, 0]) == [1.0, 2.0, 4.0, 1.0]
    assert balanced_class_weights([9, 1], power=1.0) == [1.0, 9.0]
    with pytest.raises(StcmotError, match="one per class"):
        STCMOTLoss([3, 3], 8, hm_class_weights=[1.0])
    with pytest.raises(StcmotError, match="resolved from the training split"):
        STCMOTLoss([3, 3], 8, hm_class_weights="balanced")


@pytest.mark.parametrize("value", ["[1, 2]", "[1, 1, 1, 1, 1, 1, 1, 1, 1, 0]", "equal"])
def test_recipe_check_names_the_line_of_bad_class_weights(tmp_path, value):
    path = tmp_path / "w.yaml"
    path.write_text(f"base: synthetic\nmodel:\n  loss:\n    hm_class_weights: {value}\n")
    with pytest.raises(RecipeError) as exc:
        load_recipe(path)
    err = exc.value
    assert (err.file, err.line, err.field) == (str(path), 4, "model.loss.hm_class_weights")
    assert "expected 'balanced' or a list of 10 positive numbers" in err.one_line()
    # 'balanced' is accepted (resolved later by fit)
    cfg = load_recipe(path, ["model.loss.hm_class_weights=balanced"])
    assert cfg.model.loss.hm_class_weights == "balanced"


def test_unknown_loss_setting_names_file_line_and_suggests(tmp_path):
    path = tmp_path / "typo.yaml"
    path.write_text("base: synthetic\nmodel:\n  loss:\n    wh_wieght: 1.0\n")
    with pytest.raises(RecipeError) as exc:
        load_recipe(path)
    err = exc.value
    assert (err.file, err.line, err.field) == (str(path), 4, "model.loss.wh_wieght")
    assert "did you mean 'wh_weight'" in err.one_line()
