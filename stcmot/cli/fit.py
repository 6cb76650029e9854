"""``stcmot fit``: arguments and the command (training lives in :mod:`stcmot.train`)."""

from __future__ import annotations

import argparse

from stcmot.errors import StcmotError

__all__ = ["add_cli_arguments", "run_cli", "add_recipe_arguments", "CKPT_HELP"]

CKPT_HELP = (
    "fit: stcmot checkpoint (or demo, the model shipped with stcmot) whose weights start the "
    "training; validate/test: the checkpoint to evaluate"
)


def add_recipe_arguments(parser: argparse.ArgumentParser, required: bool = True) -> None:
    """``--recipe`` and the ``key=value`` overrides (``fit``, ``validate``, ``test``)."""
    parser.add_argument(
        "--recipe", "-r", required=required, help="bundled recipe name or YAML path"
    )
    parser.add_argument(
        "overrides",
        nargs="*",
        metavar="key=value",
        help="recipe overrides, e.g. trainer.max_epochs=2",
    )


def add_cli_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``stcmot fit`` options."""
    add_recipe_arguments(parser, required=False)
    parser.add_argument("--ckpt", help=CKPT_HELP)
    parser.add_argument("--name", help="run name (default: the recipe's name)")
    parser.add_argument("--resume", help="continue an interrupted run (a run folder or last.ckpt)")


def run_cli(args: argparse.Namespace) -> int:
    """Train (:func:`stcmot.train.fit`) and print the run folder; returns 0.

    Raises:
        StcmotError: neither or both of ``--recipe`` and ``--resume``; recipe errors (typos
            fail here, before any work).
    """
    from stcmot import train
    from stcmot.config import TRAINING_PLUGINS, load_recipe

    if not args.recipe and not args.resume:
        raise StcmotError("stcmot fit: give --recipe (a new run) or --resume RUN (continue one)")
    if args.resume and args.recipe:
        raise StcmotError("stcmot fit: --resume continues a run with its own recipe; drop --recipe")
    cfg = (
        load_recipe(args.recipe, args.overrides, plugins=TRAINING_PLUGINS) if args.recipe else None
    )
    run_dir = train.fit(
        cfg,
        resume=args.resume,
        name=args.name,
        init=args.ckpt,
        overrides=args.overrides if args.resume else (),
    )
    from lightning.pytorch.utilities import rank_zero_only

    if rank_zero_only.rank == 0:  # one line for a multi-process fit, not one per process
        print(f"run folder: {run_dir}")
    return 0
