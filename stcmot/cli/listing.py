"""``stcmot list``: the registered plugins of each kind and the bundled recipes."""

from __future__ import annotations

import argparse
import sys

__all__ = ["KINDS", "add_cli_arguments", "run_cli"]

KINDS = ("backbones", "necks", "heads", "trackers", "samplers", "datasets", "recipes")


def add_cli_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``stcmot list`` arguments."""
    parser.add_argument("kind", nargs="?", choices=KINDS, help="what to list (default: a summary)")
    parser.add_argument("pattern", nargs="?", default="*", help="fnmatch pattern, e.g. 'dla*'")


def run_cli(args: argparse.Namespace) -> int:
    """Print a summary, the recipes, or one kind's plugins with a line each; returns 0, or 1
    when the pattern matches no plugin."""
    from stcmot.config import bundled_recipe_dir, list_recipes
    from stcmot.plugins import all_registries

    regs = all_registries()
    if args.kind is None:
        for kind, reg in regs.items():
            names = reg.list()
            print(f"{kind:<10} {len(names):>3}  {', '.join(names)}")
        print(f"{'recipes':<10} {len(list_recipes()):>3}  {', '.join(list_recipes())}")
        return 0
    if args.kind == "recipes":
        for name in list_recipes(args.pattern):
            first = (bundled_recipe_dir() / f"{name}.yaml").read_text().splitlines()[:1]
            text = first[0].lstrip("# ").strip() if first and first[0].startswith("#") else ""
            print(f"{name:<20} {text}")
        return 0
    reg = regs[args.kind]
    names = reg.list(args.pattern)
    if not names:
        print(f"no {args.kind} match {args.pattern!r}", file=sys.stderr)
        return 1
    width = max(len(n) for n in names)
    for name in names:
        print(f"{name:<{width}}  {reg.describe(name)}")
    return 0
