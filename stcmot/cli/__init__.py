"""The ``stcmot`` command line: ``stcmot <verb> [options] [key=value ...]``.

Every verb is one module with ``add_cli_arguments(parser)`` and ``run_cli(args)`` (the exit
code), listed in :data:`VERBS`: ``stcmot.cli.fit``, ``.validate`` (validate, test), ``.track``,
``.export``, ``.listing``, ``.print_recipe``, ``.version`` here, ``stcmot.eval.cli`` and the
synthetic generator's in their packages. This module composes them and holds the error model.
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

# verb -> (the module that owns it, its help line); each module defines
# add_cli_arguments(parser) and run_cli(args) -> exit code
VERBS = {
    "fit": ("stcmot.cli.fit", "train a model from a recipe"),
    "validate": ("stcmot.cli.validate", "run the validation loop of a recipe on a checkpoint"),
    "test": ("stcmot.cli.validate", "run the test loop of a recipe on a checkpoint"),
    "track": ("stcmot.cli.track", "track objects in videos, image folders or data sets"),
    "eval": ("stcmot.eval.cli", "score tracking results with the official protocols"),
    "export": ("stcmot.cli.export", "export a trained network (ONNX)"),
    "synth": (
        "stcmot.synth",
        "write a synthetic UAV data set (JPEG frames + VisDrone annotations)",
    ),
    "list": ("stcmot.cli.listing", "list registered plugins or bundled recipes"),
    "print-recipe": ("stcmot.cli.print_recipe", "print a recipe resolved and validated"),
    "curves": ("stcmot.cli.curves", "plot a fit run's training curves (PNG; needs .[plot])"),
    "version": ("stcmot.cli.version", "print versions"),
}
_DESCRIBED = ("fit", "validate", "test")  # their --help repeats the help line
# the verbs that build plugins: --import MODULE_OR_FILE (repeatable) imports your code first
IMPORTING = ("fit", "validate", "test", "track", "export", "list", "print-recipe")
# verbs that open checkpoint or weights files (--trust-checkpoint)
READS_CHECKPOINTS = ("fit", "validate", "test", "track", "export")


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors that raise instead of exiting."""

    def error(self, message: str):  # noqa: D401 - argparse API
        raise StcmotError(f"{self.prog}: {message} (see {self.prog} --help)")


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--debug", action="store_true", help="show tracebacks for errors")


def _verb_module(verb: str):
    import importlib

    return importlib.import_module(VERBS[verb][0])


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every verb."""
    parser = _Parser(prog="stcmot", description="STCMOT multiple object tracking for UAV video.")
    _add_common(parser)
    sub = parser.add_subparsers(dest="verb", metavar="<verb>", parser_class=_Parser)
    for verb, (_, text) in VERBS.items():
        p = sub.add_parser(verb, help=text, description=text if verb in _DESCRIBED else None)
        _add_common(p)
        if verb in IMPORTING:
            p.add_argument(
                "--import",
                dest="imports",
                action="append",
                default=[],
                metavar="MODULE_OR_FILE",
                help="import a module or a .py file first (its plugins can then be named; "
                "repeatable; stored in the run's recipe)",
            )
        if verb in READS_CHECKPOINTS:
            p.add_argument(
                "--trust-checkpoint",
                action="store_true",
                help="load checkpoint and weights files that need full unpickling (it runs "
                "any code they carry: only files you trust)",
            )
        _verb_module(verb).add_cli_arguments(p)
    return parser


def _parse(parser: argparse.ArgumentParser, argv: list[str]) -> argparse.Namespace:
    """Parse ``argv``; ``key=value`` overrides may stand anywhere after the verb.

    argparse gives a ``nargs="*"`` positional only its first run of words: in ``stcmot fit
    a=1 --name x b=2`` the ``b=2`` is left over. Left-over words that are not options join the
    verb's overrides, in the order given (a later one wins); anything else is an error."""
    args, extra = parser.parse_known_args(argv)
    if not extra:
        return args
    if hasattr(args, "overrides") and not any(e.startswith("-") for e in extra):
        args.overrides = [*(args.overrides or []), *extra]
        return args
    prog = f"stcmot {args.verb}" if getattr(args, "verb", None) else "stcmot"
    raise StcmotError(f"{prog}: unrecognized arguments: {' '.join(extra)} (see {prog} --help)")


def _show_warning(default, message, category, filename, lineno, file=None, line=None):
    """stcmot's own warnings as one ``stcmot: warning: ...`` line; others as Python shows them."""
    if not category.__module__.startswith("stcmot"):
        return default(message, category, filename, lineno, file, line)
    text = " ".join(str(message).split())
    stream = sys.stderr if file is None else file
    tq = sys.modules.get("tqdm")
    if tq is not None and getattr(tq.tqdm, "_instances", None):  # a progress bar is drawn
        tq.tqdm.write(f"stcmot: warning: {text}", file=stream)  # on its own line, above it
    else:
        print(f"stcmot: warning: {text}", file=stream)


def _passive_openmp() -> None:
    """Let OpenMP's idle threads sleep rather than spin (``OMP_WAIT_POLICY=PASSIVE``) unless the
    user chose a policy: on a machine shared with another process, spinning threads take the
    core the work needs (measured in docs/benchmarks.md). Only effective before torch is
    imported (the CLI's own process)."""
    if "torch" not in sys.modules:
        os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


class _PipeSafe:
    """stdout that a closed pipe (``stcmot eval ... | head -1``) cannot break: after the first
    ``BrokenPipeError`` its writes go nowhere, so the verb finishes and writes its files; the
    CLI then ends quietly, as ``git`` and ``ls`` do."""

    def __init__(self, stream) -> None:
        self._stream = stream
        self.broken = False

    def write(self, text: str) -> int:
        if not self.broken:
            try:
                return self._stream.write(text)
            except BrokenPipeError:
                self._close()
        return len(text)

    def flush(self) -> None:
        if not self.broken:
            try:
                self._stream.flush()
            except BrokenPipeError:
                self._close()

    def _close(self) -> None:
        self.broken = True
        try:  # the interpreter's last flush at exit goes to /dev/null, not to a closed pipe
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, self._stream.fileno())
        except (OSError, ValueError, AttributeError):
            pass

    def __getattr__(self, name: str):
        return getattr(self._stream, name)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code (0 ok, 2 user error, 130 interrupted)."""
    _passive_openmp()
    stdout = sys.stdout
    safe = sys.stdout = _PipeSafe(stdout)
    try:
        with warnings.catch_warnings():
            warnings.showwarning = functools.partial(_show_warning, warnings.showwarning)
            return _main(argv)
    finally:
        sys.stdout = stdout
        if safe.broken:
            sys.stdout.flush = lambda: None  # type: ignore[method-assign]


def _main(argv: Sequence[str] | None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    try:
        parser = build_parser()
        if not argv:
            parser.print_help()
            return 0
        args = _parse(parser, argv)
        if args.verb is None:
            parser.print_help()
            return 0
        if getattr(args, "imports", None):
            from stcmot.imports import import_modules

            import_modules(args.imports, what="--import")
        if getattr(args, "trust_checkpoint", False):
            from stcmot.checkpoints import trusted

            with trusted():
                return int(_verb_module(args.verb).run_cli(args) or 0)
        return int(_verb_module(args.verb).run_cli(args) or 0)
    except StcmotError as exc:
        if debug:
            raise
        print(f"stcmot: error: {exc.one_line()}", file=sys.stderr)
        return 2
    except OSError as exc:  # disk full, read-only file system, permission denied, ...
        if debug or isinstance(exc, BrokenPipeError):
            raise
        where = exc.filename if exc.filename is not None else "(no path)"
        cause = exc.strerror or type(exc).__name__
        print(f"stcmot: error: {where}: {' '.join(str(cause).split())}", file=sys.stderr)
        return 2
    except UnicodeDecodeError as exc:  # a text file in a legacy encoding
        if debug:
            raise
        print(
            f"stcmot: error: a file is not UTF-8 text ({exc.reason} at byte {exc.start}); "
            "save it as UTF-8",
            file=sys.stderr,
        )
        return 2
    except KeyboardInterrupt:
        print("stcmot: interrupted", file=sys.stderr)
        return 130
