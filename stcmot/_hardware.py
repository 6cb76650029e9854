"""What the machine can do fast: the ``auto`` values of ``trainer.precision`` and
``model.channels_last``.

bf16 autocast is faster per training step on a CPU with native bf16 arithmetic (AMX or
AVX512-BF16) and several times slower on one without (an AVX2-only CPU emulates it; measured
in docs/benchmarks.md), so a recipe that should train anywhere asks for ``auto`` instead of
naming one.
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Mapping
from typing import Any

_CPU_BF16_FLAGS = ("amx_bf16", "avx512_bf16")


@functools.cache
def cpu_has_native_bf16() -> bool:
    """True when this CPU computes bf16 natively (oneDNN's test; /proc/cpuinfo's flags else)."""
    import torch

    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):  # an older or unusual torch build
        pass
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            flags = f.read()
    except OSError:
        return False
    return not set(flags.split()).isdisjoint(_CPU_BF16_FLAGS)


def _on_gpu(accelerator: Any) -> bool:
    import torch

    name = str(accelerator or "auto").lower()
    if name in ("gpu", "cuda"):
        return True
    return name == "auto" and torch.cuda.is_available()


def resolve_precision(trainer: Mapping[str, Any]) -> str:
    """The ``lightning.Trainer`` precision for a recipe's ``trainer`` section.

    ``auto`` (stcmot's own value) is ``bf16-mixed`` where it is fast (a CUDA GPU with bf16,
    a CPU with native bf16), ``16-mixed`` on older GPUs and ``32-true`` elsewhere. Any other
    value is passed on unchanged; ``bf16-mixed`` on a CPU without native bf16 warns that it
    is emulated.
    """
    import torch

    value = trainer.get("precision") or "32-true"  # null: Lightning's default
    gpu = _on_gpu(trainer.get("accelerator"))
    if str(value) == "auto":
        if gpu:
            return "bf16-mixed" if torch.cuda.is_bf16_supported() else "16-mixed"
        return "bf16-mixed" if cpu_has_native_bf16() else "32-true"
    if not gpu and "bf16" in str(value) and not cpu_has_native_bf16():
        warnings.warn(
            f"trainer.precision={value} on a CPU without native bf16 (no AMX or AVX512-BF16): "
            "the arithmetic is emulated and training is several times slower than "
            "trainer.precision=32; trainer.precision=auto picks the faster one",
            stacklevel=2,
        )
    return str(value)


def is_mixed(precision: str) -> bool:
    """True for the 16-bit autocast precisions (``bf16-mixed``, ``16-mixed``, ...)."""
    return "16" in str(precision) and "true" not in str(precision)


def resolve_channels_last(model: Mapping[str, Any], trainer: Mapping[str, Any]) -> bool:
    """``model.channels_last``; ``auto``: on with 16-bit autocast (oneDNN's AMX and cuDNN's
    tensor-core kernels prefer NHWC), off in fp32 (where NCHW was faster per step on an AVX2
    CPU; docs/benchmarks.md)."""
    value = model.get("channels_last", False)
    if value == "auto":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # resolve_precision warns once, from the trainer
            return is_mixed(resolve_precision(trainer))
    return bool(value)
