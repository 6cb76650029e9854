"""Faults: `stcmot fit` killed with SIGKILL mid-epoch and resumed ends with the same weights as
an uninterrupted run; checkpoints are written to a temporary name and renamed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
import torch
from torch import nn

from stcmot import HEADS
from stcmot.synth import SynthConfig, synthesize

EPOCHS = 3
STEPS = 40  # per epoch: 80 pairs, batch 2


@pytest.fixture(scope="module")
def data_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("faults")
    synthesize(root / "train", SynthConfig(sequences=2, frames=40, size=(192, 128), seed=3))
    return root


def _fit_cmd(data_root, runs, *extra):
    return [
        sys.executable,
        "-m",
        "stcmot.cli",
        "fit",
        "--recipe",
        "synthetic",
        f"data.train={data_root}/train",
        "data.val=null",
        "data.synth=null",
        "data.input_size=[128,192]",
        "data.batch_size=2",
        "data.max_objects=32",
        "model.backbone={name: tiny}",
        "model.head_conv=16",
        f"trainer.max_epochs={EPOCHS}",
        "trainer.log_every_n_steps=1",
        "callbacks.progress_bar=none",
        "logger=none",
        f"run.root={runs}",
        *extra,
    ]


def _env():
    # the same thread count in every process: CPU kernels are then deterministic
    return {**os.environ, "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1"}


def _weights(run):
    ckpt = torch.load(run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    return ckpt, ckpt["state_dict"]


@pytest.mark.parametrize("extra", [(), ("optim.ema_decay=0.99",)], ids=["plain", "ema"])
def test_sigkill_mid_epoch_then_resume_equals_an_uninterrupted_run(data_root, tmp_path, extra):
    done = subprocess.run(
        _fit_cmd(data_root, tmp_path / "a", *extra), env=_env(), capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr[-2000:]
    ref_ckpt, ref = _weights(tmp_path / "a" / "fit" / "synthetic")
    assert ref_ckpt["global_step"] == EPOCHS * STEPS

    run = tmp_path / "b" / "fit" / "synthetic"
    last = run / "checkpoints" / "last.ckpt"
    proc = subprocess.Popen(
        _fit_cmd(data_root, tmp_path / "b", *extra),
        env=_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 240
        while not last.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert last.exists(), "no checkpoint after the first epoch"
        time.sleep(0.5)  # into the second epoch (40 steps of about 50 ms)
        assert proc.poll() is None, "the run finished before it could be killed"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    killed_ckpt, _ = _weights(run)
    assert killed_ckpt["global_step"] < EPOCHS * STEPS  # the kill came before the end

    resumed = subprocess.run(
        [sys.executable, "-m", "stcmot.cli", "fit", "--resume", str(run)],
        env=_env(),
        capture_output=True,
        text=True,
    )
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    got_ckpt, got = _weights(run)
    assert got_ckpt["global_step"] == ref_ckpt["global_step"]
    assert got.keys() == ref.keys()
    different = [k for k in ref if not torch.equal(ref[k], got[k])]
    assert not different, f"resumed weights differ from the uninterrupted run: {different[:5]}"
    if extra:  # with optim.ema_decay, state_dict is the average; the training weights too
        ref_w, got_w = ref_ckpt["current_model_state"], got_ckpt["current_model_state"]
        assert not torch.equal(ref_w["net.det.hm.0.weight"], ref["net.det.hm.0.weight"])
        different = [k for k in ref_w if not torch.equal(ref_w[k], got_w[k])]
        assert not different, f"resumed training weights differ: {different[:5]}"


@HEADS.register("oom_on_forward_test")
class _OutOfMemoryHead(nn.Module):
    """A ReID head that fails the way a too-large batch fails on a GPU."""

    def __init__(self, in_channels: int, dim: int = 128):
        super().__init__()
        self.proj = nn.Conv2d(in_channels, dim, 1)

    def forward(self, fm):
        raise torch.OutOfMemoryError("CUDA out of memory. Tried to allocate 2.00 GiB")


def test_out_of_memory_names_batch_and_input_size(data_root, tmp_path, capsys):
    from stcmot.cli import main

    code = main(
        [
            *_fit_cmd(data_root, tmp_path / "runs")[3:],
            "trainer.max_epochs=1",
            "model.heads.reid={name: oom_on_forward_test}",
        ]
    )
    stderr = capsys.readouterr().err
    err = [line for line in stderr.splitlines() if line.startswith("stcmot: error")]
    assert code == 2 and len(err) == 1 and "Traceback" not in stderr, stderr[-2000:]
    assert err[0].startswith("stcmot: error: data.batch_size: out of accelerator memory in fit")
    assert "data.batch_size=2 (per device), data.input_size=[128, 192]" in err[0]
    assert "Tried to allocate 2.00 GiB" in err[0] and "accumulate_grad_batches" in err[0]
    # the recipe's `auto` precision is shown with what it resolved to on this machine
    from stcmot._hardware import resolve_precision

    resolved = resolve_precision({"precision": "auto", "accelerator": "cpu"})
    assert f"trainer.precision=auto ({resolved})" in err[0]
