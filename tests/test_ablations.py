"""The four Table II recipes build their networks and train a few steps each; DDP on CPU."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import pytest
import torch

from stcmot.config import load_recipe
from stcmot.models import load_model
from stcmot.synth import SynthConfig, synthesize
from stcmot.train import fit

TABLE_II = {
    "visdrone-fairmot": (False, False),
    "visdrone-tebm": (True, False),
    "visdrone-tdrm": (False, True),
    "visdrone": (True, True),
}


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("abl")
    synthesize(root / "train", SynthConfig(sequences=1, frames=4, size=(320, 192), seed=9))
    return root


def _small(root, tmp):
    return [
        f"data.train={root}/train",
        "data.val=null",
        "data.test=null",
        "data.input_size=[64,96]",
        "data.batch_size=2",
        "data.num_workers=0",
        "model.backbone={name: tiny}",
        "model.head_conv=16",
        "trainer.max_epochs=1",
        "trainer.limit_train_batches=2",
        "trainer.accelerator=cpu",
        "trainer.devices=1",
        "callbacks.progress_bar=none",
        "logger=none",
        f"run.root={tmp}",
    ]


@pytest.mark.parametrize("recipe", list(TABLE_II))
def test_table_ii_recipe_trains(recipe, data, tmp_path):
    cfg = load_recipe(recipe, _small(data, tmp_path))
    run = fit(cfg)
    net = load_model(run / "checkpoints" / "last.ckpt")
    has_tebm, has_tdrm = TABLE_II[recipe]
    assert (net.tebm is not None, net.tdrm is not None) == (has_tebm, has_tdrm)
    ckpt = torch.load(run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    assert ckpt["global_step"] == 2
    assert any(k.startswith("net.tdrm.") for k in ckpt["state_dict"]) == has_tdrm


def test_two_process_ddp_on_cpu(data, tmp_path):
    """`trainer.strategy=ddp` with 2 CPU processes (gloo), through the console script."""
    exe = shutil.which("stcmot")
    if exe is None:
        pytest.skip("stcmot console script not on PATH")
    args = [exe, "fit", "--recipe", "visdrone", *_small(data, tmp_path)]
    args = [a for a in args if not a.startswith("trainer.devices")]
    args += ["trainer.devices=2", "trainer.strategy=ddp"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    out = subprocess.run(args, capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    runs = list((tmp_path / "fit").iterdir())
    assert [r.name for r in runs] == ["visdrone"]  # both ranks used one run folder
    ckpt = torch.load(runs[0] / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    # 4 frames, 2 per device and batch: one optimizer step per epoch on each rank
    assert ckpt["global_step"] == 1
    assert "ddp" in str(ckpt["hyper_parameters"]["recipe"]["trainer"]["strategy"])
    assert sys.executable


SYNTHETIC_ARMS = {  # the four Table II rows and the control arm
    "synthetic-fairmot": (False, False),
    "synthetic-tebm": (True, False),
    "synthetic-tdrm": (False, True),
    "synthetic": (True, True),
    "synthetic-tebm-paper": (True, False),
    "synthetic-tebm-psi": (True, False),
}


@pytest.mark.parametrize("recipe", list(SYNTHETIC_ARMS))
def test_synthetic_arms_differ_only_in_the_temporal_heads(recipe):
    """benchmarks/ablation.py's arms: the same recipe but for model.heads.tebm/tdrm."""
    from omegaconf import OmegaConf

    from stcmot import build_model

    arm = OmegaConf.to_container(load_recipe(recipe), resolve=True)
    full = OmegaConf.to_container(load_recipe("synthetic"), resolve=True)
    for cfg in (arm, full):
        cfg.pop("name")
        cfg["model"]["heads"].pop("tebm")
        cfg["model"]["heads"].pop("tdrm")
    assert arm == full
    net = build_model(load_recipe(recipe, ["model.backbone={name: tiny}", "model.head_conv=16"]))
    assert (net.tebm is not None, net.tdrm is not None) == SYNTHETIC_ARMS[recipe]
    if net.tebm is not None:
        assert net.tebm.variant == ("paper" if recipe.endswith("-paper") else "official")
        assert (net.tebm.W is None) == recipe.endswith("-psi")


@pytest.mark.parametrize(
    ("recipe", "base"),
    [
        ("synthetic-fairmot-tr", "synthetic-fairmot"),
        ("synthetic-tdrm-cos-tr", "synthetic-tdrm-cos"),
    ],
)
def test_transient_trained_arms_differ_only_in_their_training_data(recipe, base):
    """The transient-trained arms are their base arm with transient degradation in the
    training (and validation) data, written to folders of their own so that the other arms'
    cached data sets are not regenerated under them."""
    from omegaconf import OmegaConf

    arm = OmegaConf.to_container(load_recipe(recipe), resolve=True)
    ref = OmegaConf.to_container(load_recipe(base), resolve=True)
    assert arm["data"]["synth"]["transient_fraction"] == 0.3
    assert ref["data"]["synth"].get("transient_fraction", 0.0) == 0.0  # the generator's default
    for split in ("train", "val"):
        assert arm["data"][split] != ref["data"][split]
        assert arm["data"][split].endswith(f"synthetic-transient/{split}")
    for cfg in (arm, ref):
        cfg.pop("name")
        for key in ("train", "val"):
            cfg["data"].pop(key)
        cfg["data"]["synth"].pop("transient_fraction", None)
    assert arm == ref
