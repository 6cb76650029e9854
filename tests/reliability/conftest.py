"""Small real inputs shared by the reliability tests: a synthetic VisDrone set and a checkpoint."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from stcmot.synth import SynthConfig, synthesize

SEQ = "synth_0000"
# the network of the tiny checkpoint: the synthetic recipe with the smallest parts
TINY = [
    "model.backbone={name: tiny}",
    "model.head_conv=16",
    "data.input_size=[64,96]",
    "data.train=unused",
    "data.val=null",
]


@pytest.fixture(scope="session")
def synth_master(tmp_path_factory) -> Path:
    """One sequence of 4 frames, 160 x 96, in the VisDrone layout (never modified)."""
    root = tmp_path_factory.mktemp("synth") / "data"
    synthesize(root, SynthConfig(sequences=1, frames=4, size=(160, 96), seed=1))
    return root


@pytest.fixture
def visdrone(synth_master, tmp_path) -> Path:
    """A fresh copy of the synthetic data set, to break."""
    root = tmp_path / "data"
    shutil.copytree(synth_master, root)
    return root


def save_checkpoint(path: Path, overrides=(), state_overrides=()) -> dict:
    """A checkpoint as ``stcmot fit`` writes it (recipe + ``net.*`` weights), untrained.

    ``state_overrides``: recipe overrides of a second network whose weights are saved instead
    (a checkpoint whose weights belong to another architecture).
    """
    import torch
    from omegaconf import OmegaConf

    from stcmot.config import TRAINING_PLUGINS, load_recipe
    from stcmot.models.network import build_network

    def network(extra):
        cfg = load_recipe(
            "synthetic", [*TINY, *extra], plugins=TRAINING_PLUGINS, check_trainer=False
        )
        recipe = OmegaConf.to_container(cfg, resolve=True)
        return recipe, build_network(recipe["model"], recipe["data"]["input_size"])

    torch.manual_seed(0)
    recipe, net = network(overrides)
    if state_overrides:
        _, net = network(state_overrides)
    state = {f"net.{k}": v for k, v in net.state_dict().items()}
    torch.save({"hyper_parameters": {"recipe": recipe}, "state_dict": state, "epoch": 0}, path)
    return recipe


@pytest.fixture(scope="session")
def tiny_ckpt(tmp_path_factory) -> Path:
    """A loadable stcmot checkpoint of a tiny, untrained network."""
    path = tmp_path_factory.mktemp("ckpt") / "tiny.ckpt"
    save_checkpoint(path)
    return path


@pytest.fixture
def small_fs(tmp_path):
    """A mount factory: ``mount(size="16k", ro=False) -> Path`` (tmpfs); skips where mounting
    is not allowed (not root, no mount namespace)."""
    mounted = []

    def mount(size: str = "16k", ro: bool = False) -> Path:
        where = tmp_path / f"fs{len(mounted)}"
        where.mkdir()
        opts = f"size={size}" + (",ro" if ro else "")
        if shutil.which("mount") is None:
            pytest.skip("no mount command")
        proc = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(where)],
            capture_output=True,
            text=True,
        )
        if proc.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here: {proc.stderr.strip()}")
        mounted.append(where)
        return where

    yield mount
    for where in mounted:
        subprocess.run(["umount", str(where)], capture_output=True)
