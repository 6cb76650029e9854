"""The numbers of a report (:class:`Metrics`: summable counts, rates derived from them) and their
terminal table and JSON forms.

Rates are recomputed from summed counts, never averaged (the toolkits' ``evaluateBenchmark``):
combining sequences or classes is ``sum(metrics)``.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, fields, replace

from stcmot._io import atomic_write

__all__ = ["Metrics", "COUNT_KEYS", "RATE_KEYS", "format_table", "write_json"]

# JSON keys, in order. Counts are integers; rates are percent (None where undefined).
COUNT_KEYS = (
    "TP",
    "FN",
    "FP",
    "IDSW",
    "MT",
    "PT",
    "ML",
    "FM",
    "IDTP",
    "IDFP",
    "IDFN",
    "GT",
    "PRED",
    "GT_TRACKS",
)
RATE_KEYS = ("MOTA", "MOTP", "IDF1", "IDP", "IDR", "Precision", "Recall")
HOTA_KEYS = ("HOTA", "DetA", "AssA")


def _pct(num: float, den: float) -> float | None:
    return None if den == 0 else 100.0 * num / den


@dataclass(frozen=True)
class Metrics:
    """Counts of one unit or of a sum of units, with the rates the paper reports.

    Attributes:
        tp, fn, fp, idsw, mt, pt, ml, fm: CLEAR counts (``idsw``: identity switches).
        idtp, idfp, idfn: identity counts.
        num_gt: GT boxes (``tp + fn``); num_pred: predicted boxes counted by IDF1.
        num_gt_tracks: GT trajectories (may exceed ``mt + pt + ml``, the devkit quirk).
        sum_iou: summed IoU of the CLEAR matches (MOTP = sum_iou / tp).
        hota, deta, assa: TrackEval's HOTA, DetA and AssA in percent (not part of the
            official toolkits), None when not computed.
    """

    tp: int = 0
    fn: int = 0
    fp: int = 0
    idsw: int = 0
    mt: int = 0
    pt: int = 0
    ml: int = 0
    fm: int = 0
    idtp: int = 0
    idfp: int = 0
    idfn: int = 0
    num_gt: int = 0
    num_pred: int = 0
    num_gt_tracks: int = 0
    sum_iou: float = 0.0
    hota: float | None = None
    deta: float | None = None
    assa: float | None = None

    def __add__(self, other: Metrics) -> Metrics:
        if not isinstance(other, Metrics):
            return NotImplemented
        summed = {
            f.name: getattr(self, f.name) + getattr(other, f.name)
            for f in fields(self)
            if f.name not in HOTA_FIELDS
        }
        return Metrics(**summed)  # HOTA does not sum; the evaluator recombines it

    def __radd__(self, other) -> Metrics:  # sum() starts with the int 0
        if isinstance(other, int) and other == 0:
            return self
        return self.__add__(other)

    def with_hota(self, hota: float | None, deta: float | None, assa: float | None) -> Metrics:
        return replace(self, hota=hota, deta=deta, assa=assa)

    @property
    def mota(self) -> float | None:
        """1 - (FN + FP + IDSW) / GT, percent."""
        if self.num_gt == 0:
            return None
        return 100.0 * (1.0 - (self.fn + self.fp + self.idsw) / self.num_gt)

    @property
    def motp(self) -> float | None:
        """Mean IoU of the matches, percent (the devkit's (1 - mean(1 - IoU)) * 100)."""
        return _pct(self.sum_iou, self.tp)

    @property
    def idf1(self) -> float | None:
        return _pct(2 * self.idtp, self.num_gt + self.num_pred)

    @property
    def idp(self) -> float | None:
        return _pct(self.idtp, self.idtp + self.idfp)

    @property
    def idr(self) -> float | None:
        return _pct(self.idtp, self.idtp + self.idfn)

    @property
    def precision(self) -> float | None:
        return _pct(self.tp, self.tp + self.fp)

    @property
    def recall(self) -> float | None:
        return _pct(self.tp, self.num_gt)

    def to_dict(self) -> dict[str, int | float | None]:
        """The JSON record: counts (:data:`COUNT_KEYS`), rates in percent, HOTA if computed."""
        counts = (
            self.tp,
            self.fn,
            self.fp,
            self.idsw,
            self.mt,
            self.pt,
            self.ml,
            self.fm,
            self.idtp,
            self.idfp,
            self.idfn,
            self.num_gt,
            self.num_pred,
            self.num_gt_tracks,
        )
        rates = (self.mota, self.motp, self.idf1, self.idp, self.idr, self.precision, self.recall)
        out: dict[str, int | float | None] = {
            k: int(v) for k, v in zip(COUNT_KEYS, counts, strict=True)
        }
        out.update(zip(RATE_KEYS, rates, strict=True))
        if self.hota is not None:
            out.update(zip(HOTA_KEYS, (self.hota, self.deta, self.assa), strict=True))
        return out


HOTA_FIELDS = ("hota", "deta", "assa")

# Terminal table: the paper's columns first (IDF1, MOTA, MT, ML, FP, FN, IDS), then the rest.
_COLUMNS = (
    ("IDF1", "idf1", "rate"),
    ("MOTA", "mota", "rate"),
    ("MT", "mt", "int"),
    ("ML", "ml", "int"),
    ("FP", "fp", "int"),
    ("FN", "fn", "int"),
    ("IDS", "idsw", "int"),
    ("MOTP", "motp", "rate"),
    ("PT", "pt", "int"),
    ("FM", "fm", "int"),
    ("IDP", "idp", "rate"),
    ("IDR", "idr", "rate"),
    ("Prcn", "precision", "rate"),
    ("Rcll", "recall", "rate"),
    ("GT", "num_gt", "int"),
)


def _cell(value, kind: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return f"{value:.1f}" if kind == "rate" else str(int(value))


def format_table(sections: list[tuple[str, dict[str, Metrics]]], *, hota: bool = False) -> str:
    """A fixed-width text table with one block per section (``per sequence``, ``per class``,
    ``overall``), one row per entry; rates with one decimal, percent."""
    cols = list(_COLUMNS) + ([("HOTA", "hota", "rate")] if hota else [])
    names = [name for _, rows in sections for name in rows] + ["name"]
    width = max(len(n) for n in names) + 2
    header = "".ljust(width) + " ".join(f"{c[0]:>8}" for c in cols)
    lines = []
    for title, rows in sections:
        if not rows:
            continue
        lines.append(f"{title}:")
        lines.append(header)
        for name, m in rows.items():
            cells = " ".join(f"{_cell(getattr(m, attr), kind):>8}" for _, attr, kind in cols)
            lines.append(f"{name.ljust(width)}{cells}")
        lines.append("")
    return "\n".join(lines).rstrip() + "\n"


def write_json(path: str | os.PathLike, document: dict) -> None:
    """Write a report document as indented JSON, atomically."""
    with atomic_write(path, "w", encoding="utf-8", newline="\n") as fh:
        json.dump(document, fh, indent=2, allow_nan=False)
        fh.write("\n")
