"""``stcmot print-recipe``: a recipe resolved and validated, as YAML."""

from __future__ import annotations

import argparse
import sys

__all__ = ["add_cli_arguments", "run_cli"]


def add_cli_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``stcmot print-recipe`` arguments."""
    parser.add_argument("recipe", help="bundled recipe name or YAML path")
    parser.add_argument("overrides", nargs="*", metavar="key=value")


def run_cli(args: argparse.Namespace) -> int:
    """Print the recipe (every plugin spec checked too); returns 0."""
    from stcmot.config import load_recipe, recipe_to_yaml

    cfg = load_recipe(args.recipe, args.overrides, plugins=None)
    sys.stdout.write(recipe_to_yaml(cfg))
    return 0
