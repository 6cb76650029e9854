"""A recipe-free Python use: a network composed from its classes, the DataModule from keyword
arguments, STCMOTModule from explicit arguments, trained by a plain ``lightning.Trainer``."""

from __future__ import annotations

import math

import pytest
import torch

from stcmot import StcmotError
from stcmot.data.datamodule import PairDataModule
from stcmot.heads.centernet import CenterNetHead, ReIDHead
from stcmot.heads.tdrm import TDRM
from stcmot.heads.tebm import TEBM
from stcmot.lit import STCMOTModule
from stcmot.models.network import STCMOTNet
from stcmot.optim import OptimConfig
from stcmot.synth import SynthConfig, synthesize


def _net(num_classes: int = 10, dim: int = 32) -> STCMOTNet:
    from stcmot.backbones import BACKBONES

    backbone = BACKBONES.build({"name": "tiny", "out_channels": 16})
    return STCMOTNet(
        backbone,
        CenterNetHead(in_channels=16, num_classes=num_classes, head_conv=16),
        ReIDHead(in_channels=16, dim=dim, head_conv=16),
        tebm=TEBM(dim=dim),
        tdrm=TDRM(in_channels=16, num_classes=num_classes, dim=dim, top_k=dim),
        input_size=(64, 96),
    )


def test_a_plain_lightning_trainer_fits_a_python_composed_network(tmp_path):
    import lightning as L

    synthesize(tmp_path / "train", SynthConfig(sequences=1, frames=4, size=(160, 96), seed=3))
    dm = PairDataModule(
        train=str(tmp_path / "train"), input_size=(64, 96), batch_size=2, num_workers=0
    )
    dm.setup("fit")
    module = STCMOTModule(_net(), num_ids=dm.num_ids, lr=1e-3, lr_steps=(1,))
    assert module.optim == OptimConfig(lr=1e-3, lr_steps=(1,))
    before = [p.detach().clone() for p in module.net.parameters()]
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
    assert trainer.global_step == 2
    assert math.isfinite(float(trainer.callback_metrics["train/loss"]))
    assert any(not torch.equal(a, b) for a, b in zip(before, module.net.parameters(), strict=True))
    # the optimiser and schedule are the configured ones
    opt = trainer.optimizers[0]
    assert isinstance(opt, torch.optim.Adam) and opt.param_groups[0]["initial_lr"] == 1e-3
    # what a Python user passed is what the checkpoint keeps
    assert module.hparams["optim"]["lr"] == 1e-3 and module.hparams["num_ids"] == dm.num_ids


def test_module_arguments_are_checked():
    with pytest.raises(StcmotError, match="unknown argument.*lrr"):
        STCMOTModule(_net(), num_ids=[1] * 10, lrr=1.0)
    with pytest.raises(StcmotError, match="positive learning rate"):
        STCMOTModule(_net(), num_ids=[1] * 10, lr=0.0)
    with pytest.raises(StcmotError, match="no reid head"):
        STCMOTModule(torch.nn.Linear(2, 2), num_ids=[1])
