"""``stcmot export``: arguments and the command (the export itself is :mod:`stcmot.export`)."""

from __future__ import annotations

import argparse
import re

from stcmot.errors import StcmotError

__all__ = ["add_cli_arguments", "run_cli"]


def add_cli_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``stcmot export`` options."""
    parser.add_argument(
        "--ckpt", required=True, help="trained checkpoint, or demo: the model shipped with stcmot"
    )
    parser.add_argument("--out", required=True, help="output file")
    parser.add_argument(
        "--format",
        choices=("onnx", "safetensors"),
        default=None,
        help="onnx (the streaming graph, for ONNX Runtime) or safetensors (the weights and "
        "the recipe, no pickle: the format to share); default: from --out's suffix, else onnx",
    )
    parser.add_argument(
        "--input-size",
        help="the graph's network input, height x width (HxW, as data.input_size: the tensor's order), e.g. 608x1088 (default: the recipe's)",
    )


def run_cli(args: argparse.Namespace) -> int:
    """Export to ONNX, check it with onnxruntime when installed, print the file; returns 0.

    Raises:
        StcmotError: a malformed ``--input-size``, a bad checkpoint, an unexportable network.
    """
    from stcmot._io import check_output_file
    from stcmot.export import export_onnx, is_stcmot_export, verify_onnx
    from stcmot.models import load_model

    # before the export, not after it; an existing file is replaced only if it is an export
    check_output_file(args.out, what="--out", replaces=is_stcmot_export, kind="an stcmot export")
    fmt = args.format or ("safetensors" if str(args.out).endswith(".safetensors") else "onnx")
    if fmt == "safetensors":
        if args.input_size:
            raise StcmotError("--input-size is for ONNX (a fixed graph); safetensors holds weights")
        from stcmot.export import write_model_safetensors

        path = write_model_safetensors(load_model(args.ckpt, device="cpu"), args.out)
        print(f"wrote {path} (weights and recipe; opens without pickle)")
        return 0

    size = None
    if args.input_size:
        m = re.fullmatch(r"(\d+)x(\d+)", args.input_size)
        if not m:
            raise StcmotError(
                "--input-size: expected height x width (HxW) such as 608x1088, got "
                f"{args.input_size!r}"
            )
        size = (int(m.group(1)), int(m.group(2)))
    net = load_model(args.ckpt, device="cpu")  # the exporter traces on the CPU
    path = export_onnx(net, args.out, input_size=size)
    diff = verify_onnx(net, path, input_size=size)
    note = (
        "" if diff is None else f"; onnxruntime matches PyTorch to {diff:.2e} (max abs difference)"
    )
    h, w = size or tuple(net.input_size)
    print(f"wrote {path} (input {h}x{w}, height x width){note}")
    return 0
