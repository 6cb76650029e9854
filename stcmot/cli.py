"""The ``stcmot`` command line: ``stcmot <verb> [options] [key=value ...]``.

Every verb is callable in-process as ``stcmot.cli.main([...])``, which returns the exit code.
User errors (:class:`~stcmot.errors.StcmotError`, bad arguments) print one line on stderr and
return 2; ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
import warnings
from collections.abc import Sequence

from stcmot.errors import StcmotError

KINDS = ("backbones", "necks", "heads", "trackers", "samplers", "datasets", "recipes")


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors that raise instead of exiting."""

    def error(self, message: str):  # noqa: D401 - argparse API
        raise StcmotError(f"{self.prog}: {message} (see {self.prog} --help)")


def _add_recipe(p: argparse.ArgumentParser, required: bool = True) -> None:
    p.add_argument("--recipe", "-r", required=required, help="bundled recipe name or YAML path")
    p.add_argument(
        "overrides",
        nargs="*",
        metavar="key=value",
        help="recipe overrides, e.g. trainer.max_epochs=2",
    )


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--debug", action="store_true", help="show tracebacks for errors")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every verb."""
    parser = _Parser(prog="stcmot", description="STCMOT multiple object tracking for UAV video.")
    _add_common(parser)
    sub = parser.add_subparsers(dest="verb", metavar="<verb>", parser_class=_Parser)

    for verb, text in (
        ("fit", "train a model from a recipe"),
        ("validate", "run the validation loop of a recipe on a checkpoint"),
        ("test", "run the test loop of a recipe on a checkpoint"),
    ):
        p = sub.add_parser(verb, help=text, description=text)
        _add_recipe(p, required=verb != "fit")
        _add_common(p)
        p.add_argument(
            "--ckpt",
            required=verb != "fit",
            help="fit: stcmot checkpoint whose weights start the training; validate/test: the checkpoint to evaluate",
        )
        p.add_argument("--name", help="run name (default: the recipe's name)")
        if verb == "fit":
            p.add_argument(
                "--resume", help="continue an interrupted run (a run folder or last.ckpt)"
            )

    p = sub.add_parser("track", help="track objects in videos, image folders or data sets")
    _add_common(p)
    p.add_argument("--recipe", "-r", help="recipe (defaults to the checkpoint's own)")
    p.add_argument("overrides", nargs="*", metavar="key=value", help="recipe/tracker overrides")
    p.add_argument("--ckpt", "--checkpoint", dest="ckpt", help="trained checkpoint")
    p.add_argument("--source", help="video file, image folder or data set root")
    p.add_argument("--detections", help="MOTChallenge det.txt file or folder (no model needed)")
    p.add_argument("--tracker", help="tracker name (default: the recipe's)")
    p.add_argument("--out", help="folder for <seq>.txt results (default: a new run folder)")
    p.add_argument("--format", choices=("visdrone", "mot"), default="visdrone")
    p.add_argument(
        "--video",
        action="store_true",
        help="also write <seq>.mp4 (boxes, ids, trails), <seq>_strip.png and <seq>_embeddings.png",
    )
    p.add_argument(
        "--resume", action="store_true", help="skip sequences whose results are complete"
    )
    p.add_argument("--name", help="run name when --out is not given (default: the recipe's)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")

    p = sub.add_parser("eval", help="score tracking results with the official protocols")
    _add_common(p)
    from stcmot.eval import cli as eval_cli

    eval_cli.add_cli_arguments(p)

    p = sub.add_parser("export", help="export a trained network (ONNX)")
    _add_common(p)
    p.add_argument("--ckpt", required=True, help="trained checkpoint")
    p.add_argument("--out", required=True, help="output file")
    p.add_argument("--format", choices=("onnx",), default="onnx")
    p.add_argument("--input-size", help="HxW, e.g. 608x1088")

    p = sub.add_parser(
        "synth", help="write a synthetic UAV data set (JPEG frames + VisDrone annotations)"
    )
    _add_common(p)
    from stcmot.data import synth

    synth.add_cli_arguments(p)

    p = sub.add_parser("list", help="list registered plugins or bundled recipes")
    _add_common(p)
    p.add_argument("kind", nargs="?", choices=KINDS, help="what to list (default: a summary)")
    p.add_argument("pattern", nargs="?", default="*", help="fnmatch pattern, e.g. 'dla*'")

    p = sub.add_parser("print-recipe", help="print a recipe resolved and validated")
    _add_common(p)
    p.add_argument("recipe", help="bundled recipe name or YAML path")
    p.add_argument("overrides", nargs="*", metavar="key=value")

    p = sub.add_parser("version", help="print versions")
    _add_common(p)
    return parser


# -- verbs -------------------------------------------------------------------------------------
def cmd_fit(args) -> int:
    from stcmot import train
    from stcmot.config import TRAINING_PLUGINS, load_recipe

    if args.verb == "fit":
        if not args.recipe and not args.resume:
            raise StcmotError(
                "stcmot fit: give --recipe (a new run) or --resume RUN (continue one)"
            )
        if args.resume and args.recipe:
            raise StcmotError(
                "stcmot fit: --resume continues a run with its own recipe; drop --recipe"
            )
        # typos fail here, before any work
        cfg = (
            load_recipe(args.recipe, args.overrides, plugins=TRAINING_PLUGINS)
            if args.recipe
            else None
        )
        run_dir = train.fit(
            cfg,
            resume=args.resume,
            name=args.name,
            init=args.ckpt,
            overrides=args.overrides if args.resume else (),
        )
    else:
        cfg = load_recipe(args.recipe, args.overrides, plugins=TRAINING_PLUGINS)
        run_dir = train.evaluate(cfg, args.verb, args.ckpt, name=args.name)
    print(f"run folder: {run_dir}")
    return 0


def cmd_track(args) -> int:
    from stcmot import track

    folder = track.track(
        args.source,
        detections=args.detections,
        ckpt=args.ckpt,
        recipe=args.recipe,
        overrides=args.overrides,
        tracker=args.tracker,
        out=args.out,
        name=args.name,
        format=args.format,
        video=args.video,
        resume=args.resume,
        progress=not args.no_progress,
    )
    print(f"results: {args.out or (folder or 'nothing tracked')}")
    return 0


def cmd_eval(args) -> int:
    from stcmot.eval import cli as eval_cli

    return eval_cli.run_cli(args)


def cmd_export(args) -> int:
    import re

    from stcmot.export import export_onnx, verify_onnx
    from stcmot.models import load_model

    size = None
    if args.input_size:
        m = re.fullmatch(r"(\d+)x(\d+)", args.input_size)
        if not m:
            raise StcmotError(
                f"--input-size: expected HxW such as 608x1088, got {args.input_size!r}"
            )
        size = (int(m.group(1)), int(m.group(2)))
    net = load_model(args.ckpt)
    path = export_onnx(net, args.out, input_size=size)
    diff = verify_onnx(net, path, input_size=size)
    note = (
        "" if diff is None else f"; onnxruntime matches PyTorch to {diff:.2e} (max abs difference)"
    )
    print(f"wrote {path}{note}")
    return 0


def cmd_synth(args) -> int:
    from stcmot.data import synth

    return synth.run_cli(args)


def cmd_list(args) -> int:
    from stcmot._registry import all_registries
    from stcmot.config import bundled_recipe_dir, list_recipes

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


def cmd_print_recipe(args) -> int:
    from stcmot.config import load_recipe, recipe_to_yaml

    cfg = load_recipe(args.recipe, args.overrides, plugins=None)  # every plugin spec checked too
    sys.stdout.write(recipe_to_yaml(cfg))
    return 0


def cmd_version(args) -> int:
    import platform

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


_VERBS = {
    "fit": cmd_fit,
    "validate": cmd_fit,
    "test": cmd_fit,
    "track": cmd_track,
    "eval": cmd_eval,
    "export": cmd_export,
    "synth": cmd_synth,
    "list": cmd_list,
    "print-recipe": cmd_print_recipe,
    "version": cmd_version,
}


def _show_warning(default, message, category, filename, lineno, file=None, line=None):
    """stcmot's own warnings as one ``stcmot: warning: ...`` line; others as Python shows them."""
    if not category.__module__.startswith("stcmot"):
        return default(message, category, filename, lineno, file, line)
    text = " ".join(str(message).split())
    print(f"stcmot: warning: {text}", file=sys.stderr if file is None else file)


def _passive_openmp() -> None:
    """Let OpenMP's idle threads sleep rather than spin (``OMP_WAIT_POLICY=PASSIVE``) unless the
    user chose a policy. On a 2-core machine with another process on one core, the spinning
    threads took the core the work needed: a training step of the ``synthetic`` recipe ran in
    4.2 s instead of 8.8 to 13.1 s (on a quiet machine sleeping costs 5 %: 2.51 s against
    2.38 s). Only effective before torch is imported (the CLI's own process)."""
    if "torch" not in sys.modules:
        os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code (0 ok, 2 user error, 130 interrupted)."""
    _passive_openmp()
    with warnings.catch_warnings():
        warnings.showwarning = functools.partial(_show_warning, warnings.showwarning)
        return _main(argv)


def _main(argv: Sequence[str] | None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    try:
        parser = build_parser()
        if not argv:
            parser.print_help()
            return 0
        args = parser.parse_args(argv)
        if args.verb is None:
            parser.print_help()
            return 0
        return int(_VERBS[args.verb](args) or 0)
    except StcmotError as exc:
        if debug:
            raise
        print(f"stcmot: error: {exc.one_line()}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("stcmot: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
