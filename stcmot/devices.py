"""Device and precision names, resolved: ``--device auto|cpu|cuda|cuda:N`` and
``--precision auto|32|bf16|16`` (what :mod:`stcmot.runtime` and ``load_model`` accept)."""

from __future__ import annotations

import os
from typing import Any

from stcmot.errors import StcmotError

__all__ = [
    "DEVICES",
    "PRECISIONS",
    "resolve_device",
    "resolve_inference_precision",
    "is_onnx_path",
]

DEVICES = "auto, cpu, cuda or cuda:N"
PRECISIONS = ("auto", "32", "bf16", "16")


def resolve_device(spec: Any = "auto", *, field: str = "--device"):
    """The ``torch.device`` of a device name.

    Args:
        spec: ``auto`` (CUDA when available, else the CPU), ``cpu``, ``cuda``, ``cuda:N``, or
            a ``torch.device``.
        field: the option named in errors.

    Raises:
        StcmotError: an unknown name, or a CUDA device this machine does not have.
    """
    import torch

    if isinstance(spec, torch.device):
        spec = str(spec)
    name = str(spec or "auto").strip().lower()
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "gpu":  # Lightning's word for it
        name = "cuda"
    try:
        device = torch.device(name)
    except (RuntimeError, ValueError):
        raise StcmotError(f"{field} {spec}: unknown device; expected {DEVICES}") from None
    if device.type == "cpu":
        return torch.device("cpu")
    if device.type != "cuda":
        raise StcmotError(f"{field} {spec}: unsupported device; expected {DEVICES}")
    if not torch.cuda.is_available():
        why = (
            "this torch build has no CUDA"
            if torch.version.cuda is None
            else "no CUDA device is visible (torch.cuda.is_available() is False)"
        )
        raise StcmotError(f"{field} {spec}: {why}; use cpu (or auto)")
    count = torch.cuda.device_count()
    index = 0 if device.index is None else device.index
    if index >= count:
        raise StcmotError(
            f"{field} {spec}: this machine has {count} CUDA device(s) (cuda:0..cuda:{count - 1})"
        )
    return torch.device("cuda", index)


def resolve_inference_precision(spec: Any, device, *, field: str = "--precision") -> str:
    """``32``, ``bf16`` or ``16`` for a precision name on a device.

    ``auto`` is what the device computes natively, as ``trainer.precision: auto`` decides:
    bf16 on a CUDA GPU with bf16 (fp16 on an older one) and on a CPU with AMX or AVX512-BF16,
    fp32 elsewhere. Lightning's spellings (``32-true``, ``bf16-mixed``, ``16-mixed``) are
    accepted.
    """
    import torch

    from stcmot._hardware import cpu_has_native_bf16

    name = str(spec if spec is not None else "auto").strip().lower()
    name = {"32-true": "32", "fp32": "32", "bf16-mixed": "bf16", "16-mixed": "16"}.get(name, name)
    if name not in PRECISIONS:
        raise StcmotError(
            f"{field} {spec}: unknown precision; expected one of {', '.join(PRECISIONS)}"
        )
    if name != "auto":
        return name
    if device.type == "cuda":
        return "bf16" if torch.cuda.is_bf16_supported() else "16"
    return "bf16" if cpu_has_native_bf16() else "32"


def is_onnx_path(path: Any) -> bool:
    """True for a path that names an ONNX file (by its suffix)."""
    return isinstance(path, (str, os.PathLike)) and str(path).lower().endswith(".onnx")
