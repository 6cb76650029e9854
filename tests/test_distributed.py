"""A multi-process fit on the CPU: 2 processes, DDP over gloo (Lightning launches the second
one), trains, validates (tracking included) and checkpoints once, and resumes with the same
two processes; DDP looks for unused parameters however it was chosen."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
import torch

TINY = [
    "data.synth={sequences: 2, frames: 6, size: [320, 192], seed: 2}",
    "data.input_size=[64,96]",
    "data.batch_size=2",
    "data.max_objects=64",
    "model.backbone={name: tiny}",
    "model.head_conv=16",
    "trainer.limit_train_batches=3",
    "trainer.limit_val_batches=1",
    "trainer.log_every_n_steps=1",
    "trainer.check_val_every_n_epoch=1",
    "callbacks.progress_bar=none",
]


def _stcmot(cwd, *args):
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, "-m", "stcmot.cli", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


def test_two_process_fit_trains_checkpoints_and_resumes(tmp_path):
    data = [f"data.train={tmp_path}/data/train", f"data.val={tmp_path}/data/val"]
    ddp = ["trainer.accelerator=cpu", "trainer.devices=2"]  # strategy auto: DDP
    fit = _stcmot(
        tmp_path,
        "fit",
        "--recipe",
        "synthetic",
        *data,
        *TINY,
        *ddp,
        "trainer.max_epochs=1",
        "callbacks.checkpoint.monitor=val/MOTA",  # logged by the validation tracking
        f"run.root={tmp_path}/runs",
    )
    assert "distributed_backend=gloo" in fit.stderr and "Starting with 2 processes" in fit.stderr
    run = tmp_path / "runs" / "fit" / "synthetic"
    assert fit.stdout.count("run folder:") == 1 and sorted(
        (tmp_path / "runs" / "fit").iterdir()
    ) == [run]
    # every rank tracked its share of the validation sequences and logged the whole split's
    # MOTA, so the best checkpoint (monitoring it) was written
    assert "MOTA" in fit.stderr and len(list((run / "checkpoints").glob("epoch=*.ckpt"))) == 1
    first = torch.load(run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    assert first["epoch"] == 0 and first["global_step"] > 0
    _stcmot(tmp_path, "fit", "--resume", str(run), "trainer.max_epochs=2")
    second = torch.load(run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    assert second["epoch"] == 1 and second["global_step"] == 2 * first["global_step"]
    # the weights moved, and every process trained the same network (DDP): finite and changed
    w0, w1 = first["state_dict"], second["state_dict"]
    assert any(not torch.equal(w0[k], w1[k]) for k in w0 if w0[k].is_floating_point())
    assert all(torch.isfinite(v).all() for v in w1.values() if v.is_floating_point())


@pytest.mark.parametrize(
    ("strategy", "devices", "finds"),
    [
        ("auto", 2, True),  # Lightning picks DDP for several devices
        ("ddp", 2, True),
        ("ddp_spawn", 2, True),
        ("ddp_find_unused_parameters_false", 2, False),  # the user's explicit choice is kept
        ("auto", 1, None),  # one process: no DDP at all
    ],
)
def test_ddp_finds_the_parameters_a_batch_did_not_use(tmp_path, strategy, devices, finds):
    """A batch trains only the ReID classifiers of the classes it holds; DDP without
    find_unused_parameters stops at the first batch that lacks one (seen with three CPU
    processes on the synthetic recipe), so every DDP strategy stcmot builds looks for them."""
    from lightning.pytorch.strategies import DDPStrategy

    from stcmot.config import TRAINING_PLUGINS, load_recipe
    from stcmot.train import make_trainer

    cfg = load_recipe(
        "synthetic",
        [*TINY, "trainer.accelerator=cpu", f"trainer.devices={devices}",
         f"trainer.strategy={strategy}", f"run.root={tmp_path}"],
        plugins=TRAINING_PLUGINS,
    )  # fmt: skip
    trainer = make_trainer(cfg, tmp_path / "run", fitting=True)
    if finds is None:
        assert not isinstance(trainer.strategy, DDPStrategy)
    else:
        assert isinstance(trainer.strategy, DDPStrategy) and trainer.num_devices == devices
        assert trainer.strategy._ddp_kwargs["find_unused_parameters"] is finds
