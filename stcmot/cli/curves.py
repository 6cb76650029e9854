"""``stcmot curves RUN``: a PNG of a fit run's training curves (its metrics.csv)."""

from __future__ import annotations

import argparse


def add_cli_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run", help="a fit run folder (runs/fit/<name>)")
    parser.add_argument("--out", help="the PNG to write (default: <run>/curves.png)")


def run_cli(args: argparse.Namespace) -> int:
    from stcmot.render import training_curves

    print(f"wrote {training_curves(args.run, args.out)}")
    return 0
