"""``stcmot curves RUN``: a PNG of a fit run's training curves (its metrics.csv)."""

from __future__ import annotations

import argparse


def add_cli_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run", help="a fit run folder (runs/fit/<name>)")
    parser.add_argument("--out", help="the PNG to write (default: <run>/curves.png)")


def run_cli(args: argparse.Namespace) -> int:
    from stcmot._io import check_output_file, is_png
    from stcmot.render import training_curves

    if args.out:  # before the plot; an existing file is replaced only if it is a picture
        check_output_file(args.out, what="--out", replaces=is_png, kind="a PNG")
    print(f"wrote {training_curves(args.run, args.out)}")
    return 0
