"""Writers for annotation files in the benchmark formats (atomic: temp file, then rename)."""

from __future__ import annotations

import io
import os

import numpy as np

from stcmot._io import atomic_write
from stcmot.data.sequence import Annotations


def _fmt_number(values: np.ndarray) -> np.ndarray:
    """Integers without a decimal point, other values with up to 2 decimals (as the toolkits)."""
    v = np.asarray(values, dtype=np.float64)
    out = np.char.mod("%.2f", v)
    out = np.char.rstrip(np.char.rstrip(out, "0"), ".")
    return np.where(out == "-0", "0", out)


def visdrone_lines(ann: Annotations) -> str:
    """VisDrone-MOT text, ten columns: frame,id,left,top,w,h,score,category,truncation,occlusion."""
    if len(ann) == 0:
        return ""
    cols = [
        ann.frame.astype(np.int64).astype(str),
        ann.track_id.astype(str),
        _fmt_number(ann.boxes[:, 0]),
        _fmt_number(ann.boxes[:, 1]),
        _fmt_number(ann.boxes[:, 2]),
        _fmt_number(ann.boxes[:, 3]),
        _fmt_number(ann.score),
        ann.category.astype(np.int64).astype(str),
        ann.truncation.astype(np.int64).astype(str),
        _fmt_number(ann.occlusion),
    ]
    buf = io.StringIO()
    rows = np.stack(cols, axis=1)
    buf.write("\n".join(",".join(r) for r in rows.tolist()))
    buf.write("\n")
    return buf.getvalue()


def write_visdrone(path: str | os.PathLike, ann: Annotations) -> None:
    """Write VisDrone-MOT annotations (object rows and ignored regions merged by the caller)."""
    with atomic_write(path, "w", newline="\n") as fh:
        fh.write(visdrone_lines(ann))
