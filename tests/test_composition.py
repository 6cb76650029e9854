"""A network composed in Python: trained through stcmot.fit or a plain lightning.Trainer, its
checkpoint describes each slot (registry spec, or class and constructor arguments) and
load_model rebuilds it exactly, in a fresh process too; what cannot be described is refused
when the module is built."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import torch
from torch import nn

import stcmot
from stcmot import HEADS, StcmotError
from stcmot.imports import import_modules
from stcmot.lit import STCMOTModule
from stcmot.models.network import STCMOTNet
from stcmot.synth import SynthConfig, synthesize

USER_CODE = textwrap.dedent(
    """
    import torch
    from torch import nn


    class Backbone(nn.Module):
        def __init__(self, out_channels=16):
            super().__init__()
            self.out_channels = out_channels
            self.body = nn.Conv2d(3, out_channels, kernel_size=4, stride=4)

        def forward(self, images):
            return self.body(images)


    class ReID(nn.Module):
        def __init__(self, in_channels=16, dim=8):
            super().__init__()
            self.in_channels, self.dim = in_channels, dim
            self.proj = nn.Conv2d(in_channels, dim, 1)

        def forward(self, fm):
            return self.proj(fm)
    """
)


@pytest.fixture
def user_module(tmp_path):
    path = tmp_path / "composed_user_code.py"
    path.write_text(USER_CODE)
    import_modules([str(path)])
    name = next(m for m in sys.modules if m.startswith("stcmot_user_composed_user_code_"))
    return sys.modules[name]


def _net(user, num_classes=10):
    det = HEADS.build(
        {"name": "centernet"},
        offer={"in_channels": 16, "num_classes": num_classes, "head_conv": 16},
    )
    return STCMOTNet(
        user.Backbone(16),
        det,
        user.ReID(16, 8),
        tebm=HEADS.build({"name": "tebm", "dim": 8}),
        input_size=(64, 96),
    )


def test_a_composed_network_trains_saves_and_reloads_exactly_in_a_fresh_process(
    tmp_path, user_module
):
    import lightning as L

    from stcmot.data.datamodule import PairDataModule

    synthesize(tmp_path / "train", SynthConfig(sequences=1, frames=4, size=(160, 96), seed=3))
    dm = PairDataModule(
        train=str(tmp_path / "train"), input_size=(64, 96), batch_size=2, num_workers=0
    )
    dm.setup("fit")
    module = STCMOTModule(_net(user_module), num_ids=dm.num_ids, lr=1e-3)
    slots = module.hparams["network"]["slots"]
    assert slots["det"] == {
        "registry": "heads",
        "spec": {"name": "centernet", "in_channels": 16, "num_classes": 10, "head_conv": 16},
    }
    assert slots["backbone"]["kwargs"] == {"out_channels": 16} and slots["tdrm"] is None
    trainer = L.Trainer(
        max_steps=2,
        accelerator="cpu",
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        default_root_dir=tmp_path,
    )
    trainer.fit(module, datamodule=dm)
    ckpt = tmp_path / "composed.ckpt"
    trainer.save_checkpoint(ckpt)

    frames = np.random.default_rng(0).integers(0, 255, (3, 64, 96, 3), dtype=np.uint8)
    np.save(tmp_path / "frames.npy", frames)
    module.net.eval()
    want = [module.net.step(f) for f in frames]
    # a fresh process: the user's file is imported again from the checkpoint's record
    code = (
        "import sys, numpy as np, stcmot; "
        f"net = stcmot.load_model({str(ckpt)!r}); "
        f"frames = np.load({str(tmp_path / 'frames.npy')!r}); "
        "print(repr([d.boxes.round(4).tolist() for d in map(net.step, frames)]))"
    )
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == repr([d.boxes.round(4).tolist() for d in want])
    # and in this process, every weight is the trained one
    net = stcmot.load_model(ckpt)
    for k, v in module.net.state_dict().items():
        assert torch.equal(net.state_dict()[k], v), k


def test_stcmot_fit_trains_a_given_network(tmp_path, user_module):
    from stcmot import load_recipe

    cfg = load_recipe(
        "synthetic",
        [
            f"data.train={tmp_path}/data/train",
            "data.val=null",
            "data.synth={sequences: 1, frames: 4, size: [160, 96], seed: 2}",
            "data.input_size=[64,96]",
            "data.batch_size=2",
            "trainer.max_steps=2",
            "callbacks.progress_bar=none",
            "logger=none",
            f"run.root={tmp_path}/runs",
        ],
    )
    run = stcmot.fit(cfg, net=_net(user_module))
    net = stcmot.load_model(run / "checkpoints" / "last.ckpt")
    assert type(net.backbone).__name__ == "Backbone" and net.reid.dim == 8 and net.tdrm is None


def test_a_network_that_cannot_be_described_is_refused_when_the_module_is_built(user_module):
    class LocalReID(nn.Module):  # defined in a function: no process can import it again
        dim = 8

        def __init__(self):
            super().__init__()
            self.proj = nn.Conv2d(16, 8, 1)

        def forward(self, fm):
            return self.proj(fm)

    net = _net(user_module)
    net.reid = LocalReID()
    with pytest.raises(StcmotError, match="reid slot's LocalReID cannot be saved.*in a function"):
        STCMOTModule(net, num_ids=[1] * 10)
    net = _net(user_module)
    net.backbone = _Forgetful(16)
    with pytest.raises(StcmotError, match="constructor argument 'width' is not kept"):
        STCMOTModule(net, num_ids=[1] * 10)


class _Forgetful(nn.Module):
    """A backbone that does not keep its constructor argument."""

    out_channels = 16

    def __init__(self, width):
        super().__init__()
        self.body = nn.Conv2d(3, width, kernel_size=4, stride=4)

    def forward(self, images):
        return self.body(images)
