"""``stcmot eval``: arguments and the command (the top-level CLI only composes these)."""

from __future__ import annotations

import argparse
import sys
import warnings

from stcmot.errors import StcmotError
from stcmot.eval.protocols import DUPLICATES, PROTOCOLS

__all__ = ["add_cli_arguments", "run_cli"]


def add_cli_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``stcmot eval`` options."""
    parser.add_argument(
        "--gt",
        required=True,
        help="ground truth in its official layout: VisDrone split folder (annotations/), "
        "UAVDT root (GT/<seq>_gt.txt), MOTChallenge split folder (<seq>/gt/gt.txt)",
    )
    parser.add_argument("--results", required=True, help="folder of <seq>.txt result files")
    parser.add_argument(
        "--protocol",
        choices=PROTOCOLS,
        default="visdrone",
        help="visdrone (Task 4b), uavdt, mot (MOTChallenge), motmetrics (FairMOT-style "
        "compatibility, not official); default %(default)s",
    )
    parser.add_argument("--json", metavar="FILE", help="also write the metrics as JSON here")
    parser.add_argument(
        "--sequences",
        nargs="+",
        metavar="SEQ",
        help="evaluate only these GT sequences (names, space- or comma-separated)",
    )
    parser.add_argument(
        "--hota",
        action="store_true",
        help="also compute HOTA/DetA/AssA with TrackEval (not part of the official toolkits)",
    )
    parser.add_argument(
        "--duplicates",
        choices=DUPLICATES,
        default="error",
        help="a repeated (frame, id) in a result file: error (default) or keep-last (the "
        "VisDrone toolkit's order-dependent behaviour)",
    )
    parser.add_argument(
        "--missing",
        choices=("empty", "error"),
        default="error",
        help="a GT sequence without a result file: stop, naming the file, as the official "
        "toolkits and TrackEval do (default), or score it as empty with a warning",
    )


def run_cli(args: argparse.Namespace) -> int:
    """Evaluate, print the table (warnings on stderr), write ``--json``; returns 0.

    Raises:
        StcmotError: bad paths, malformed files, unknown sequences (one line, from the CLI).
    """
    from stcmot._io import check_output_file, is_json_with
    from stcmot.eval import evaluate

    if args.json:  # before the work: a report that cannot be written is said at once
        check_output_file(
            args.json,
            what="--json",
            replaces=is_json_with("protocol", "overall", "per_sequence"),
            kind="an stcmot eval report",
        )

    sequences = None
    if args.sequences:
        sequences = [s for item in args.sequences for s in item.split(",") if s.strip()]
        sequences = [s.strip() for s in sequences]
        if not sequences:
            raise StcmotError("no sequence names given", field="--sequences")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # collected in result.warnings instead
        result = evaluate(
            args.gt,
            args.results,
            args.protocol,
            sequences=sequences,
            hota=args.hota,
            duplicates=args.duplicates,
            missing=args.missing,
        )
    for message in result.warnings:
        print(f"stcmot eval: warning: {message}", file=sys.stderr)
    sys.stdout.write(result.table())
    note = f"protocol {result.protocol}; {len(result.per_sequence)} sequence(s) in {result.seconds:.1f} s"
    if result.hota:
        note += "; HOTA by TrackEval (not part of the official toolkits)"
    print(note)
    if args.json:
        result.write_json(args.json)
        print(f"wrote {args.json}")
    return 0
