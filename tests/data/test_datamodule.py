"""The pair data set and the LightningDataModule on a small synthetic data set."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from stcmot import StcmotError, load_recipe, load_sequences
from stcmot.data.datamodule import PairDataModule
from stcmot.synth import SynthConfig, synthesize


@pytest.fixture(scope="module")
def synth_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth")
    synthesize(root / "train", SynthConfig(sequences=2, frames=12, size=(320, 192), seed=5))
    synthesize(root / "one", SynthConfig(sequences=1, frames=1, size=(320, 192), seed=6))
    return root


def _dm(root, *overrides):
    cfg = load_recipe(
        "synthetic",
        [
            f"data.train={root}/train",
            "data.val=null",
            "data.synth=null",
            "data.input_size=[96,160]",
            "data.batch_size=3",
            "data.classes=[1,2,3,4,5,6,7,8,9,10]",
            "data.num_classes=10",
            *overrides,
        ],
    )
    dm = PairDataModule.from_recipe(cfg)
    dm.prepare_data()
    dm.setup("fit")
    return dm


def test_pairs_respect_the_sampler(synth_root):
    for spec, max_gap in (
        ("{name: adjacent, max_gap: 3}", 3),
        ("{name: official}", 5),
        ("{name: fixed, gap: 2}", 2),
    ):
        ds = _dm(synth_root, f"data.sampler={spec}").datasets["train"]
        assert len(ds) == 24  # every frame of both sequences is a sample
        gaps = []
        for epoch in range(3):
            for i in range(len(ds)):
                s, p, t = ds.pair_frames(i, ds._rng(i, epoch))
                assert 1 <= p <= t and t - p <= max_gap
                assert p < t or t == 1  # only the first frame pairs with itself
                gaps.append(t - p)
        assert max(gaps) == max_gap


def test_batch_shapes_and_targets(synth_root):
    dm = _dm(synth_root)
    batch = next(iter(dm.train_dataloader()))
    for key in ("prev", "cur"):
        f = batch[key]
        assert f["image"].shape == (3, 3, 96, 160) and f["image"].dtype == torch.float32
        assert 0.0 <= float(f["image"].min()) and float(f["image"].max()) <= 1.0
        assert f["hm"].shape == (3, 10, 24, 40) and f["ignore"].shape == (3, 24, 40)
        assert f["wh"].shape == (3, 128, 2) and f["ind"].shape == (3, 128)
        # every filled slot has a Gaussian peak of 1 at its centre in its class channel
        m = f["mask"].bool()
        b, k = torch.nonzero(m, as_tuple=True)
        ind, cls = f["ind"][b, k], f["cls"][b, k]
        peaks = f["hm"].flatten(2)[b, cls, ind]
        assert torch.all(peaks == 1.0)
        assert torch.all(f["ids"][b, k] >= 0)
    assert torch.all(batch["meta"]["frame"] - batch["meta"]["prev_frame"] <= 3)


def test_training_windows_shrink_images_and_targets_not_validation(synth_root):
    dm = _dm(synth_root, "data.augment.crop=[64,96]")
    batch = next(iter(dm.train_dataloader()))
    for key in ("prev", "cur"):
        f = batch[key]
        assert f["image"].shape == (3, 3, 64, 96)
        assert f["hm"].shape == (3, 10, 16, 24) and f["ignore"].shape == (3, 16, 24)
        m = f["mask"].bool()
        b, k = torch.nonzero(m, as_tuple=True)
        assert torch.all(f["ind"][b, k] < 16 * 24)  # centres index the window's map
        assert torch.all(f["hm"].flatten(2)[b, f["cls"][b, k], f["ind"][b, k]] == 1.0)
    val = dm._dataset("train", train=False)[3]
    assert val["cur"]["image"].shape == (3, 96, 160) and val["cur"]["hm"].shape == (10, 24, 40)


def test_training_order_and_draws_are_functions_of_seed_and_epoch(synth_root):
    # What makes --resume exact: a fresh data module (a resumed process) yields the same
    # batches for an epoch as one that already ran earlier epochs, and epochs differ.
    def epoch_batches(dm, epoch):
        loader = dm.train_dataloader()
        loader.sampler.set_epoch(epoch)
        return list(loader)

    a, b = _dm(synth_root), _dm(synth_root)
    epoch_batches(a, 0)
    first, again = epoch_batches(a, 1), epoch_batches(b, 1)
    assert len(first) == len(again) == 8
    for x, y in zip(first, again, strict=True):
        assert torch.equal(x["meta"]["frame"], y["meta"]["frame"])
        assert torch.equal(x["cur"]["image"], y["cur"]["image"])
        assert torch.equal(x["prev"]["hm"], y["prev"]["hm"])
    other = epoch_batches(b, 2)
    assert not all(
        torch.equal(x["meta"]["frame"], y["meta"]["frame"])
        for x, y in zip(first, other, strict=True)
    )


def test_identities_cover_the_training_labels(synth_root):
    dm = _dm(synth_root)
    seqs = load_sequences(synth_root / "train")
    cats = np.concatenate([s.annotations.category for s in seqs])
    ids = np.concatenate([s.annotations.track_id + 100000 * i for i, s in enumerate(seqs)])
    occl = np.concatenate([s.annotations.occlusion for s in seqs])
    keep = occl < 2  # the recipe's drop_occlusion: 2
    expected = [len(np.unique(ids[keep & (cats == c)])) for c in range(1, 11)]
    assert dm.num_ids == expected
    ls = dm.datasets["train"].sequences[0]
    for c in range(10):
        got = ls.identity[ls.cls == c]
        if len(got):
            assert got.min() >= 0 and got.max() < dm.num_ids[c]


def test_pair_consistent_augmentation_shares_the_warp(synth_root):
    ds = _dm(synth_root, "data.sampler={name: fixed, gap: 0}", "data.augment.hsv=null").datasets[
        "train"
    ]
    item = ds[7]  # frame paired with itself: identical images when the draw is shared
    assert torch.equal(item["prev"]["image"], item["cur"]["image"])
    ds = _dm(
        synth_root, "data.sampler={name: fixed, gap: 0}", "data.augment.pair_consistent=false"
    ).datasets["train"]
    item = ds[7]
    assert not torch.equal(item["prev"]["image"], item["cur"]["image"])


def test_validation_is_letterbox_only_and_deterministic(synth_root):
    dm = _dm(synth_root)
    val = dm._dataset("train", train=False)
    a, b = val[3], val[3]
    assert (
        torch.equal(a["cur"]["image"], b["cur"]["image"]) and a["meta"]["prev_frame"] == 3
    )  # fixed gap 1


def test_single_frame_sequence(synth_root):
    cfg = load_recipe(
        "synthetic",
        [
            f"data.train={synth_root}/one",
            "data.val=null",
            "data.synth=null",
            "data.input_size=[96,160]",
        ],
    )
    dm = PairDataModule.from_recipe(cfg)
    dm.setup("fit")
    item = dm.datasets["train"][0]
    assert item["meta"]["frame"] == item["meta"]["prev_frame"] == 1


def test_prepare_data_writes_the_synthetic_set(tmp_path):
    cfg = load_recipe(
        "synthetic",
        [
            f"data.train={tmp_path}/syn/train",
            f"data.val={tmp_path}/syn/val",
            "data.synth={sequences: 2, frames: 4, size: [320, 192], seed: 1}",
        ],
    )
    dm = PairDataModule.from_recipe(cfg)
    dm.prepare_data()
    assert len(load_sequences(tmp_path / "syn" / "train")) == 2
    assert len(load_sequences(tmp_path / "syn" / "val")) == 1
    before = (tmp_path / "syn" / "train" / "annotations" / "synth_0000.txt").read_bytes()
    dm.prepare_data()  # cached: not rewritten
    assert (tmp_path / "syn" / "train" / "annotations" / "synth_0000.txt").read_bytes() == before


def test_reduced_decode_gives_the_same_targets_and_nearly_the_same_pixels(synth_root):
    # 320x192 frames letterboxed to 96x160 shrink by 1/2; with an augmentation zoom <= 1 the
    # JPEG is decoded at half size (r = 2), with a zoom > 1 in full (r = 1). Boxes are scaled
    # by 1/r exactly, so the targets are identical and the image differs only by resampling
    full = _dm(synth_root, "data.reduced_decode=false").datasets["train"]
    reduced = _dm(synth_root).datasets["train"]
    assert reduced.reduced_decode and not full.reduced_decode
    from stcmot.data.transforms import sample_params

    draws = [sample_params(reduced.augment, reduced.input_size, reduced._rng(i)) for i in range(8)]
    assert {reduced._reduction(reduced.sequences[0], d) for d in draws} == {1, 2}
    for i in range(len(full)):
        a, b = full[(i, 1)], reduced[(i, 1)]
        for frame in ("prev", "cur"):
            for key in ("hm", "wh", "reg", "ind", "mask", "ids", "cls", "ignore"):
                torch.testing.assert_close(b[frame][key], a[frame][key], rtol=0, atol=1e-5)
            diff = (b[frame]["image"] - a[frame]["image"]).abs()
            assert float(diff.mean()) < 0.03
        assert b["meta"] == a["meta"]


def test_reduced_decode_is_off_for_validation_and_when_it_would_lose_detail(synth_root):
    # frames at the input size: no reduction, items bit-identical to the full decode
    big = _dm(synth_root, "data.input_size=[192,320]")
    off = _dm(synth_root, "data.input_size=[192,320]", "data.reduced_decode=false")
    for i in range(4):
        a, b = off.datasets["train"][i], big.datasets["train"][i]
        assert all(torch.equal(a["cur"][k], b["cur"][k]) for k in a["cur"])
    val = _dm(synth_root, f"data.val={synth_root}/train").datasets["val"]
    assert not val.reduced_decode


def test_heatmap_width_settings_reach_the_targets(synth_root):
    def nonzero(*overrides):
        dm = _dm(synth_root, "data.augment.enabled=false", *overrides)
        item = dm.datasets["train"][5]["cur"]
        return int(torch.count_nonzero(item["hm"])), item

    base, plain = nonzero("data.min_radius=0", "data.min_overlap=0.7")
    for setting in ("data.min_radius=2", "data.min_overlap=0.1"):
        wide, item = nonzero("data.min_radius=0", "data.min_overlap=0.7", setting)
        assert wide > base, setting
        np.testing.assert_array_equal(item["ind"], plain["ind"])  # the same objects, centres
        m = item["mask"].bool()
        assert torch.all(item["hm"].flatten(1)[item["cls"][m], item["ind"][m]] == 1.0)


@pytest.mark.parametrize("value", [0, 1, 1.5, -0.2])
def test_min_overlap_outside_the_open_unit_interval_is_refused(synth_root, value):
    from stcmot.errors import DataError, RecipeError

    # by the recipe check (where it was written, before any data work) ...
    with pytest.raises(
        RecipeError, match=r": data\.min_overlap: expected an IoU strictly between 0 and 1"
    ):
        _dm(synth_root, f"data.min_overlap={value}")
    # ... and by the dataset itself, for Python callers
    with pytest.raises(DataError, match="^min_overlap: must lie strictly between 0 and 1"):
        _dataset(synth_root, min_overlap=value)


def test_negative_min_radius_is_refused_naming_the_recipe_field(synth_root):
    from stcmot.errors import DataError, RecipeError

    with pytest.raises(RecipeError, match=r": data\.min_radius: expected an integer >= 0, got -1"):
        _dm(synth_root, "data.min_radius=-1")
    with pytest.raises(DataError, match="^min_radius: must be >= 0, got -1"):
        _dataset(synth_root, min_radius=-1)


def _dataset(root, **kwargs):
    """A FramePairDataset built directly (no recipe validation in between)."""
    from stcmot.data import SAMPLERS
    from stcmot.data.labels import ClassMap, label_sequences
    from stcmot.data.pairs import FramePairDataset, augment_config

    data = load_recipe("synthetic", [f"data.train={root}/train"]).data
    labelled, _ = label_sequences(
        load_sequences(f"{root}/train"), ClassMap.from_recipe(data.classes)
    )
    return FramePairDataset(
        labelled,
        num_classes=data.num_classes,
        input_size=(64, 96),
        sampler=SAMPLERS.build("adjacent"),
        augment=augment_config(data.augment, train=True),
        **kwargs,
    )


def test_every_augment_setting_reaches_the_items(synth_root):
    """The AugmentConfig fields a recipe could not reach before (min_size, min_area_ratio,
    max_aspect, antialias) now change what a training item holds."""

    def item(*overrides):
        dm = _dm(synth_root, "data.reduced_decode=false", *overrides)
        return dm.datasets["train"][(4, 0)]["cur"]

    def boxes(*overrides):  # kept boxes over eight items
        dm = _dm(synth_root, "data.reduced_decode=false", *overrides)
        return sum(int(dm.datasets["train"][(i, 0)]["cur"]["mask"].sum()) for i in range(8))

    base = item()
    assert int(base["mask"].sum()) > 0
    # antialias: an area resize before the warp, so other pixels, the same boxes
    smooth = item("data.augment.antialias=true")
    assert not torch.equal(smooth["image"], base["image"])
    torch.testing.assert_close(smooth["wh"], base["wh"])
    # box filters: larger minimum size / area share / a tighter aspect cap keep fewer boxes
    for setting in (
        "data.augment.min_size=12",
        "data.augment.min_area_ratio=1.5",
        "data.augment.max_aspect=1.2",
    ):
        assert boxes(setting) < boxes(), setting


def test_a_python_data_module_needs_no_recipe(synth_root):
    """PairDataModule from keyword arguments equals the one of the same recipe settings."""
    from stcmot.data.config import DataConfig

    dm = PairDataModule(
        train=f"{synth_root}/train",
        input_size=(96, 160),
        batch_size=3,
        classes=list(range(1, 11)),
        num_classes=10,
        num_workers=0,
        seed=317,
    )
    assert isinstance(dm.config, DataConfig)
    dm.setup("fit")
    defaults = ["data.augment.scale=[0.5,1.2]", "data.min_radius=0", "data.max_objects=200"]
    ref = _dm(synth_root, "data.num_workers=0", *defaults)
    assert dm.num_ids == ref.num_ids
    a, b = dm.datasets["train"][(3, 1)], ref.datasets["train"][(3, 1)]
    assert all(torch.equal(a["cur"][k], b["cur"][k]) for k in a["cur"])
    with pytest.raises(StcmotError, match="input_size"):
        PairDataModule(train="x", input_size=(100, 160))
