"""The evaluation pipeline, :func:`evaluate`: GT and results in, metrics per unit, sequence,
class and overall out.

One straight line: the GT (a folder read with :func:`stcmot.load_sequences`, or loaded
sequences) and the results (a folder of ``<seq>.txt`` files read by :mod:`.results`, or
:class:`~stcmot.eval.results.Results` in memory), preprocessed into evaluation units
(:mod:`.protocols`), every unit scored with the devkit CLEAR matcher (:mod:`.clear`) and the
global identity assignment (:mod:`.identity`), optionally HOTA by TrackEval (:mod:`.hota`),
then counts summed per sequence, per class and overall (:mod:`.report`). See
docs/evaluation.md.
"""

from __future__ import annotations

import difflib
import os
import time
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from stcmot.errors import DataError, DataWarning, StcmotError
from stcmot.eval.clear import clear_mot, matching_pairs
from stcmot.eval.identity import identity
from stcmot.eval.protocols import (
    DUPLICATES,
    PROTOCOLS,
    Stream,
    mot_streams,
    motmetrics_counts,
    motmetrics_streams,
    uavdt_streams,
    visdrone_streams,
)
from stcmot.eval.report import Metrics, format_table, write_json
from stcmot.eval.results import VISDRONE_CATEGORIES, Results, read_results

if TYPE_CHECKING:
    from stcmot.data.sequence import Sequence

__all__ = ["MISSING", "EvalResult", "evaluate", "score_stream"]

_GT_FORMAT = {"visdrone": "visdrone", "uavdt": "uavdt", "mot": "mot", "motmetrics": None}
_STREAMS = {
    "visdrone": visdrone_streams,
    "uavdt": uavdt_streams,
    "mot": mot_streams,
    "motmetrics": motmetrics_streams,
}
MISSING = ("empty", "error")


@dataclass(frozen=True)
class EvalResult:
    """What :func:`evaluate` returns.

    Attributes:
        protocol: the protocol used.
        overall: counts summed over every unit, with the rates recomputed from them.
        per_sequence: sequence name -> metrics summed over its classes.
        per_class: class name -> metrics summed over the sequences (only classes with GT).
        per_unit: (sequence, class) -> metrics of that unit.
        warnings: the warnings raised while evaluating (also issued with :mod:`warnings`).
        hota: whether HOTA/DetA/AssA were computed (TrackEval; not official).
        seconds: wall time of the evaluation.
    """

    protocol: str
    overall: Metrics
    per_sequence: dict[str, Metrics]
    per_class: dict[str, Metrics]
    per_unit: dict[tuple[str, str], Metrics]
    warnings: tuple[str, ...] = ()
    hota: bool = False
    seconds: float = 0.0

    def to_dict(self) -> dict:
        """``{"protocol", "overall", "per_sequence", "per_class", "warnings"}`` (JSON-ready)."""
        return {
            "protocol": self.protocol,
            "overall": self.overall.to_dict(),
            "per_sequence": {k: m.to_dict() for k, m in self.per_sequence.items()},
            "per_class": {k: m.to_dict() for k, m in self.per_class.items()},
            "warnings": list(self.warnings),
        }

    def write_json(self, path: str | os.PathLike) -> None:
        """Write :meth:`to_dict` as JSON, atomically."""
        write_json(path, self.to_dict())

    def table(self) -> str:
        """The terminal table: per sequence, per class (when several), overall."""
        sections = [("per sequence", self.per_sequence)]
        if len(self.per_class) > 1:
            sections.append(("per class", self.per_class))
        sections.append(("overall", {"OVERALL": self.overall}))
        return format_table(sections, hota=self.hota)


def score_stream(stream: Stream) -> Metrics:
    """Devkit CLEAR and identity counts of one unit (no HOTA)."""
    pairs = matching_pairs(stream.gt_frame, stream.gt_box, stream.hyp_frame, stream.hyp_box)
    c = clear_mot(
        stream.gt_frame,
        stream.gt_id,
        stream.gt_box,
        stream.hyp_frame,
        stream.hyp_id,
        stream.hyp_box,
        pairs=pairs,
    )
    ih = stream.identity_hypotheses()
    i = identity(
        stream.gt_frame,
        stream.gt_id,
        stream.gt_box,
        *ih,
        num_pred=stream.num_pred,
        pairs=pairs if stream.id_hyp is None else None,
    )
    return Metrics(
        tp=c.tp,
        fn=c.fn,
        fp=c.fp,
        idsw=c.idsw,
        mt=c.mt,
        pt=c.pt,
        ml=c.ml,
        fm=c.fm,
        idtp=i.idtp,
        idfp=i.idfp,
        idfn=i.idfn,
        num_gt=len(stream.gt_frame),
        num_pred=i.idtp + i.idfp,
        num_gt_tracks=c.num_gt_tracks,
        sum_iou=c.sum_iou,
    )


def _score_motmetrics(stream: Stream) -> Metrics:
    r = motmetrics_counts(stream)
    return Metrics(
        tp=int(r["num_detections"]),
        fn=int(r["num_misses"]),
        fp=int(r["num_false_positives"]),
        idsw=int(r["num_switches"]),
        mt=int(r["mostly_tracked"]),
        pt=int(r["partially_tracked"]),
        ml=int(r["mostly_lost"]),
        fm=int(r["num_fragmentations"]),
        idtp=int(round(r["idtp"])),
        idfp=int(round(r["idfp"])),
        idfn=int(round(r["idfn"])),
        num_gt=int(r["num_objects"]),
        num_pred=int(r["num_predictions"]),
        num_gt_tracks=int(r["num_unique_objects"]),
        sum_iou=float(r["sum_iou"]),
    )


# rows past a sequence's last frame: up to this many (or this share of the rows) are junk the
# toolkits ignore (golden case S9); more are results of another sequence
PAST_END_ROWS, PAST_END_SHARE = 10, 0.05


def _check_last_frame(seq: Sequence, res: Results, gt_root: Path | None) -> None:
    """Results with many rows past the sequence's last frame (its image count when its images
    are there, else its last annotated frame) are not this sequence's: results of another
    data set with the same sequence names, or of another frame rate. Refused in one line
    instead of being scored; a few such rows are junk the toolkits ignore (with a warning)."""
    if not len(res.frame):
        return
    last, source = seq.num_frames, "its last annotated frame"
    folder = None if gt_root is None else gt_root / "sequences" / seq.name
    if folder is not None and folder.is_dir():
        from stcmot.data.io import IMAGE_SUFFIXES

        count = sum(1 for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if count:
            last, source = max(last, count), f"{count} images"
    past = res.frame > last
    n = int(past.sum())
    if last and n > max(PAST_END_ROWS, PAST_END_SHARE * len(res.frame)):
        row = int(np.argmax(res.frame))
        line = int(res.lines[row]) if len(res.lines) and res.lines[row] else None
        raise DataError(
            f"{n} of {len(res.frame)} result rows are past sequence {seq.name}'s last frame "
            f"{last} ({source}; they run to frame {int(res.frame.max())}): results of another "
            "data set or frame rate? (nothing was scored)",
            file=res.path,
            line=line,
        )


def _first_image_size(folder: Path) -> tuple[int, int] | None:
    from stcmot.data.io import IMAGE_SUFFIXES, read_image_size

    if not folder.is_dir():
        return None
    images = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    return read_image_size(images[0]) if images else None


def evaluate(
    gt: str | os.PathLike | Iterable[Sequence],
    results: str | os.PathLike | Mapping[str, Results],
    protocol: str = "visdrone",
    *,
    sequences: Iterable[str] | None = None,
    hota: bool = False,
    duplicates: str = "error",
    missing: str = "empty",
    image_sizes: dict[str, tuple[int, int]] | None = None,
    gt_format: str | None = None,
) -> EvalResult:
    """Score tracking results against a benchmark's ground truth.

    Args:
        gt: the GT in its official layout: VisDrone ``<split>/annotations/<seq>.txt``
            (``sequences/`` optional, used only for image sizes), UAVDT ``<root>/GT/`` with
            ``<seq>_gt.txt`` and ``<seq>_gt_ignore.txt``, MOTChallenge ``<split>/<seq>/gt/gt.txt``;
            or sequences already loaded (:func:`stcmot.load_sequences`; scored as given, so
            load them as a folder is read here: ``require_images=False``, and
            ``whole=False`` for UAVDT).
        results: a folder of ``<seq>.txt`` files (VisDrone format for VisDrone GT, MOT format,
            6+ columns, otherwise), or a mapping sequence name -> :class:`Results` (what a
            tracker produced in memory; VisDrone GT needs the category of every row).
        protocol: ``visdrone`` (Task 4b), ``uavdt``, ``mot`` or ``motmetrics`` (compatibility
            with FairMOT/ByteTrack-style evaluators; not official).
        sequences: only these GT sequences (all when None).
        hota: also compute HOTA, DetA, AssA with TrackEval (not part of the toolkits).
        duplicates: ``error`` (default) rejects a repeated (frame, id) (per category for
            VisDrone); ``keep-last`` reproduces the VisDrone toolkit's order-dependent
            handling (``visdrone`` and ``mot``; UAVDT always rejects, as its toolkit does).
        missing: a GT sequence without results is ``empty`` (zero predictions, with a
            warning) or an ``error`` (what the toolkits do).
        image_sizes: ``{seq: (W, H)}`` for the VisDrone ignore mask; else the sequence's own,
            else read from the first image of ``sequences/<seq>/`` of a GT folder; unknown
            sizes leave the mask unclipped.
        gt_format: the reader of a GT folder (``visdrone``, ``uavdt``, ``mot``); the
            protocol's own by default, detected from the layout for ``motmetrics``.

    Returns:
        The metrics per unit, sequence, class and overall.

    Raises:
        StcmotError: an unknown protocol or option, a missing results folder.
        DataError: unreadable GT, malformed result lines (file:line) or rows, duplicates,
            missing results with ``missing='error'``, an unknown sequence name.
    """
    started = time.perf_counter()
    if protocol not in PROTOCOLS:
        raise StcmotError(f"unknown protocol {protocol!r} (expected {', '.join(PROTOCOLS)})")
    if duplicates not in DUPLICATES:
        raise StcmotError(
            f"unknown duplicates mode {duplicates!r} (expected {', '.join(DUPLICATES)})"
        )
    if missing not in MISSING:
        raise StcmotError(f"unknown missing mode {missing!r} (expected {', '.join(MISSING)})")
    if protocol == "uavdt" and duplicates != "error":
        raise StcmotError(
            "the UAVDT toolkit rejects duplicate (frame, id) rows; use duplicates='error'"
        )
    in_memory = isinstance(results, Mapping)
    results_dir = None if in_memory else Path(results)
    if results_dir is not None and not results_dir.is_dir():
        raise StcmotError(
            "results folder not found (expected a folder of <seq>.txt)", file=results_dir
        )

    notes: list[str] = []

    def warn(message: str, depth: int = 0) -> None:  # depth: helpers between evaluate and here
        notes.append(message)
        warnings.warn(message, UserWarning, stacklevel=3 + depth)

    gt_root = None
    if isinstance(gt, (str, os.PathLike)):
        gt_root = Path(gt)
        seqs = _load_gt(gt_root, protocol, gt_format, sequences, warn)
    else:
        if gt_format is not None:
            raise StcmotError("gt_format chooses the reader of a GT folder, not loaded sequences")
        seqs = _select(list(gt), sequences)

    names = {s.name for s in seqs}
    if sequences is None:
        given = (
            results
            if in_memory
            else [p.stem for p in results_dir.glob("*.txt") if not p.name.startswith(".")]
        )
        extra = sorted(name for name in given if name not in names)
        if extra:
            shown = ", ".join(extra[:5]) + (" ..." if len(extra) > 5 else "")
            where = "results" if in_memory else str(results_dir)
            warn(f"{where}: {len(extra)} result file(s) match no GT sequence: {shown}")

    per_unit: dict[tuple[str, str], Metrics] = {}
    hota_units: dict[tuple[str, str], dict] = {}
    unknown_size = []
    for seq in seqs:
        fmt = "visdrone" if seq.format == "visdrone" else "mot"
        if in_memory:
            res = _in_memory(results, seq.name, fmt, missing, warn)
        else:
            res = _read(results_dir / f"{seq.name}.txt", seq.name, fmt, missing, warn)
        _check_last_frame(seq, res, gt_root)
        kwargs: dict = {"warn": warn, "duplicates": duplicates}
        if protocol == "visdrone":
            size = (image_sizes or {}).get(seq.name) or seq.image_size
            if size is None and gt_root is not None:
                size = _first_image_size(gt_root / "sequences" / seq.name)
            if size is None and len(seq.ignore):
                unknown_size.append(seq.name)
            kwargs["image_size"] = size
        streams = _STREAMS[protocol](seq, res, **kwargs)
        if not streams:
            warn(f"sequence {seq.name} has no GT of the evaluated classes; skipped")
        for stream in streams:
            key = (stream.sequence, stream.category)
            scorer = _score_motmetrics if protocol == "motmetrics" else score_stream
            per_unit[key] = scorer(stream)
            if hota:
                from stcmot.eval import hota as hota_mod

                hota_units[key] = hota_mod.hota_unit(stream)
    if unknown_size:
        shown = ", ".join(unknown_size[:5]) + (" ..." if len(unknown_size) > 5 else "")
        warn(
            f"image size unknown for {len(unknown_size)} sequence(s) ({shown}): the ignore "
            "mask is not clipped at the image border (the toolkit reads the first image; "
            "pass image_sizes= or provide sequences/<seq>/)"
        )

    def total(keys: list[tuple[str, str]]) -> Metrics:
        m = sum((per_unit[k] for k in keys), Metrics())
        if hota:
            from stcmot.eval import hota as hota_mod

            m = m.with_hota(*hota_mod.summary(hota_mod.combine([hota_units[k] for k in keys])))
        return m

    units = list(per_unit)
    seq_names = list(dict.fromkeys(k[0] for k in units))
    cls_names = list(dict.fromkeys(k[1] for k in sorted(units, key=_class_order)))
    result = EvalResult(
        protocol=protocol,
        overall=total(units),
        per_sequence={s: total([k for k in units if k[0] == s]) for s in seq_names},
        per_class={c: total([k for k in units if k[1] == c]) for c in cls_names},
        per_unit={k: total([k]) for k in units},
        warnings=tuple(notes),
        hota=hota,
        seconds=time.perf_counter() - started,
    )
    return result


def _load_gt(root: Path, protocol: str, gt_format, sequences, warn) -> list[Sequence]:
    """The GT sequences of a folder, read without images; the readers' DataWarnings (an empty
    GT file) go to the report too."""
    from stcmot.data import load_sequences

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", DataWarning)
        fmt = gt_format if gt_format is not None else _GT_FORMAT[protocol]
        # the UAVDT protocol scores _gt.txt against _gt_ignore.txt: the DET file is not needed
        options = {"whole": False} if protocol == "uavdt" and fmt == "uavdt" else {}
        seqs = load_sequences(
            root,
            fmt,
            sequences=None if sequences is None else list(sequences),
            require_images=False,
            **options,
        )
    for w in caught:
        if issubclass(w.category, DataWarning):
            warn(str(w.message), depth=1)
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    if not seqs:  # nothing to score is not a score
        raise StcmotError(
            f"no ground-truth sequences in this {fmt or 'data set'} root: nothing to score",
            file=root,
        )
    return seqs


def _select(seqs: list[Sequence], requested: Iterable[str] | None) -> list[Sequence]:
    """Loaded sequences by name (all when None), sorted by name as the readers sort them."""
    by_name = {s.name: s for s in seqs}
    if requested is None:
        return sorted(seqs, key=lambda s: s.name)
    available = sorted(by_name)
    for name in dict.fromkeys(requested):
        if name not in by_name:
            close = difflib.get_close_matches(str(name), available, n=3, cutoff=0.6)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            raise DataError(
                f"unknown sequence {name!r}{hint} (the GT has {len(available)}: "
                f"{', '.join(available[:10]) + (' ...' if len(available) > 10 else '')})",
                field="sequences",
            )
    return [by_name[n] for n in sorted(dict.fromkeys(requested))]


def _read(path: Path, name: str, fmt: str, missing: str, warn) -> Results:
    """The results of one sequence from its ``<seq>.txt`` file."""
    if not path.is_file():
        if missing == "error":
            raise DataError(f"no result file for sequence {name}", file=path)
        warn(f"{path}: no result file for sequence {name}; scored as empty", depth=1)
        return Results.empty(path)
    res = read_results(path, fmt, on_warning=warn)
    if len(res) == 0:
        warn(f"{path}: empty result file; scored as zero predictions", depth=1)
    return res


def _in_memory(results: Mapping[str, Results], name: str, fmt: str, missing: str, warn):
    """The results of one sequence from the mapping, checked as :func:`read_results` checks a
    file's rows."""
    res = results.get(name)
    if res is None:
        if missing == "error":
            raise DataError(f"no results for sequence {name}")
        warn(f"no results for sequence {name}; scored as empty", depth=1)
        return Results.empty()
    if not isinstance(res, Results):
        raise StcmotError(
            f"results[{name!r}] is a {type(res).__name__}; expected stcmot.eval.Results "
            "(Results.from_arrays)"
        )
    bad = None
    if not np.isfinite(res.boxes).all():
        bad = "boxes must be finite"
    elif (res.boxes[:, 2:] < 0).any():
        bad = "boxes must have width, height >= 0"
    elif (res.frame < 1).any():
        bad = "frame numbers start at 1"
    elif fmt == "visdrone" and not np.isin(res.category, VISDRONE_CATEGORIES).all():
        bad = "VisDrone GT needs the VisDrone category (0..11) of every row"
    if bad:
        raise DataError(f"results of sequence {name}: {bad}")
    if len(res) == 0:
        warn(f"sequence {name}: empty results; scored as zero predictions", depth=1)
    return res


def _class_order(key: tuple[str, str]) -> int:
    from stcmot.eval.protocols import VISDRONE_CLASSES

    names = list(VISDRONE_CLASSES.values())
    return names.index(key[1]) if key[1] in names else len(names)
