"""Scoring tracking results with the official protocols: VisDrone Task 4b, UAVDT, MOTChallenge.

Public entry point: :func:`evaluate` (:mod:`.pipeline`), on result files or on results in
memory. The pieces: :mod:`.results` (``<seq>.txt`` files), :mod:`.protocols` (evaluation
units), :mod:`.clear` and :mod:`.identity` (the devkit counts), :mod:`.hota` (TrackEval),
:mod:`.report` (sums and tables), :mod:`.cli` (``stcmot eval``). See docs/evaluation.md.
"""

from stcmot.eval.clear import ClearCounts
from stcmot.eval.identity import IdentityCounts
from stcmot.eval.pipeline import EvalResult, evaluate, score_stream
from stcmot.eval.protocols import PROTOCOLS, Stream
from stcmot.eval.report import Metrics
from stcmot.eval.results import Results, read_results, write_results

__all__ = [
    "PROTOCOLS",
    "EvalResult",
    "Metrics",
    "Results",
    "Stream",
    "ClearCounts",
    "IdentityCounts",
    "evaluate",
    "score_stream",
    "read_results",
    "write_results",
]
