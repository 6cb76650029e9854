"""``stcmot validate`` and ``stcmot test``: the same arguments; the verb picks the split."""

from __future__ import annotations

import argparse

from stcmot.cli.fit import CKPT_HELP, add_recipe_arguments

__all__ = ["add_cli_arguments", "run_cli"]


def add_cli_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``stcmot validate`` / ``stcmot test`` options."""
    add_recipe_arguments(parser, required=True)
    parser.add_argument("--ckpt", required=True, help=CKPT_HELP)
    parser.add_argument("--name", help="run name (default: the recipe's name)")


def run_cli(args: argparse.Namespace) -> int:
    """Run the validation loop on ``data.val`` (``validate``) or ``data.test`` (``test``)
    (:func:`stcmot.train.evaluate`) and print the run folder; returns 0."""
    from stcmot import train
    from stcmot.config import TRAINING_PLUGINS, load_recipe

    cfg = load_recipe(args.recipe, args.overrides, plugins=TRAINING_PLUGINS)
    run_dir = train.evaluate(cfg, args.verb, args.ckpt, name=args.name)
    print(f"run folder: {run_dir}")
    return 0
