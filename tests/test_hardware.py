"""``trainer.precision: auto`` and ``model.channels_last: auto``: the fast choice per machine."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest
import torch

from stcmot import _hardware
from stcmot._hardware import (
    cpu_has_native_bf16,
    is_mixed,
    resolve_channels_last,
    resolve_precision,
)


@pytest.fixture
def bf16_cpu(monkeypatch):
    """Pretend the CPU does (True) or does not (False) compute bf16 natively."""

    def set_to(value: bool) -> None:
        monkeypatch.setattr(_hardware, "cpu_has_native_bf16", lambda: value)

    return set_to


@pytest.mark.parametrize(("native", "expected"), [(True, "bf16-mixed"), (False, "32-true")])
def test_auto_precision_on_a_cpu_follows_native_bf16(bf16_cpu, native, expected):
    bf16_cpu(native)
    assert resolve_precision({"precision": "auto", "accelerator": "cpu"}) == expected
    if not torch.cuda.is_available():  # "auto" accelerator is the CPU here
        assert resolve_precision({"precision": "auto"}) == expected


def test_explicit_bf16_on_a_cpu_without_it_warns_and_is_kept(bf16_cpu):
    bf16_cpu(False)
    with pytest.warns(UserWarning, match="without native bf16.*trainer.precision=auto"):
        assert resolve_precision({"precision": "bf16-mixed", "accelerator": "cpu"}) == "bf16-mixed"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert resolve_precision({"precision": "32-true", "accelerator": "cpu"}) == "32-true"
        assert resolve_precision({"precision": 32, "accelerator": "cpu"}) == "32"
    bf16_cpu(True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert resolve_precision({"precision": "bf16-mixed", "accelerator": "cpu"}) == "bf16-mixed"


def test_mixed_precisions():
    assert is_mixed("bf16-mixed") and is_mixed("16-mixed") and is_mixed("16")
    assert not any(is_mixed(p) for p in ("32-true", "32", "64-true", "bf16-true", "16-true"))


@pytest.mark.parametrize(("native", "expected"), [(True, True), (False, False)])
def test_auto_channels_last_goes_with_16_bit_autocast(bf16_cpu, native, expected):
    bf16_cpu(native)
    trainer = {"precision": "auto", "accelerator": "cpu"}
    assert resolve_channels_last({"channels_last": "auto"}, trainer) is expected
    # a named value wins; fp32 with auto is NCHW
    assert resolve_channels_last({"channels_last": True}, trainer) is True
    assert resolve_channels_last({"channels_last": False}, trainer) is False
    fp32 = {"precision": "32-true", "accelerator": "cpu"}
    assert resolve_channels_last({"channels_last": "auto"}, fp32) is False


def test_native_bf16_agrees_with_the_cpu_flags():
    cpuinfo = Path("/proc/cpuinfo")
    if not cpuinfo.is_file():
        pytest.skip("no /proc/cpuinfo")
    flags = set(cpuinfo.read_text().split())
    if flags & {"amx_bf16", "avx512_bf16"}:
        assert cpu_has_native_bf16()
    if "avx512f" not in flags and "avx_ne_convert" not in flags:
        assert not cpu_has_native_bf16()  # AVX2 only: oneDNN emulates bf16


def test_the_module_follows_the_recipe_s_auto_layout(bf16_cpu):
    from omegaconf import OmegaConf

    from stcmot.config import load_recipe
    from stcmot.lit import STCMOTModule

    overrides = ["model.backbone={name: tiny}", "model.head_conv=8", "data.input_size=[64,96]"]
    cfg = OmegaConf.to_container(load_recipe("synthetic", overrides))
    assert cfg["model"]["channels_last"] == "auto" and cfg["trainer"]["precision"] == "auto"
    for native in (True, False):
        bf16_cpu(native)
        assert STCMOTModule.from_recipe(cfg, [2] * 10).channels_last is native


@pytest.mark.parametrize(
    ("preset", "import_torch_first", "expected"),
    [(None, False, "PASSIVE"), ("ACTIVE", False, "ACTIVE"), (None, True, "unset")],
)
def test_the_cli_lets_openmp_threads_sleep_unless_told_otherwise(
    preset, import_torch_first, expected
):
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    if preset:
        env["OMP_WAIT_POLICY"] = preset
    code = (
        ("import torch; " if import_torch_first else "")
        + "import os; from stcmot.cli import _passive_openmp; _passive_openmp(); "
        + "print(os.environ.get('OMP_WAIT_POLICY', 'unset'))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == expected
