"""``stcmot version``: the versions of stcmot, Python and torch, and this CPU's bf16 support."""

from __future__ import annotations

import argparse
import platform

__all__ = ["add_cli_arguments", "run_cli"]


def add_cli_arguments(parser: argparse.ArgumentParser) -> None:
    """``stcmot version`` has no options of its own."""


def run_cli(args: argparse.Namespace) -> int:
    """Print the versions; returns 0."""
    from stcmot import __version__

    print(f"stcmot {__version__}")
    print(f"python {platform.python_version()}")
    try:
        import torch

        cuda = torch.version.cuda if torch.cuda.is_available() else "not available"
        print(f"torch {torch.__version__} (CUDA {cuda})")
        from stcmot._hardware import cpu_has_native_bf16, resolve_precision

        bf16 = "yes" if cpu_has_native_bf16() else "no (emulated, slow)"
        print(
            f"cpu bf16 {bf16}; trainer.precision auto -> {resolve_precision({'precision': 'auto'})}"
        )
    except ImportError:  # pragma: no cover
        print("torch not installed")
    return 0
