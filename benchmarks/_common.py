"""Small helpers shared by the benchmark scripts: sizes, medians, machine line, tables."""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import statistics
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path


def parse_size(text: str) -> tuple[int, int]:
    """``"608x1088"`` -> ``(608, 1088)`` (height x width, as the recipes write input sizes)."""
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected HxW, e.g. 608x1088, got {text!r}") from None
    if h <= 0 or w <= 0:
        raise argparse.ArgumentTypeError(f"sizes must be positive, got {text!r}")
    return h, w


def parse_sizes(text: str) -> list[tuple[int, int]]:
    """``"160x288,320x576"`` -> ``[(160, 288), (320, 576)]``."""
    return [parse_size(t) for t in text.split(",") if t.strip()]


def fmt_size(hw: tuple[int, int]) -> str:
    return f"{hw[0]}x{hw[1]}"


def median(values: Sequence[float]) -> float:
    return float(statistics.median(values))


def timed(
    fn: Callable[[], object], iters: int = 1, sync: Callable[[], None] | None = None
) -> float:
    """Seconds per call of ``fn``, averaged over ``iters`` back-to-back calls."""
    if sync is not None:
        sync()
    start = time.perf_counter()
    for _ in range(iters):
        fn()
    if sync is not None:
        sync()
    return (time.perf_counter() - start) / iters


def cpu_model() -> str:
    """The CPU model name from /proc/cpuinfo (``lscpu``'s "Model name")."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def load_average() -> str:
    try:
        return " ".join(f"{v:.2f}" for v in os.getloadavg())
    except OSError:
        return "n/a"


def conditions(device: str = "cpu", threads: int | None = None) -> str:
    """One line on where the numbers were taken (print it above every table)."""
    parts = [time.strftime("%Y-%m-%d"), f"{cpu_model()}, {os.cpu_count()} CPUs"]
    if threads is not None:
        parts.append(f"{threads} torch thread(s)")
    if device.startswith("cuda"):
        import torch

        parts.append(f"GPU {torch.cuda.get_device_name(torch.device(device))}")
    parts.append(f"load average {load_average()}")
    return "# " + "; ".join(parts)


def table(headers: Sequence[str], rows: Sequence[Sequence[object]], title: str = "") -> str:
    """A Markdown table (pipes), columns padded so that it also reads in a terminal."""
    cells = [[str(h) for h in headers]] + [[_cell(v) for v in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    lines = [f"\n{title}"] if title else []
    for n, r in enumerate(cells):
        lines.append("| " + " | ".join(v.rjust(w) for v, w in zip(r, widths, strict=True)) + " |")
        if n == 0:
            lines.append("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    return "\n".join(lines)


def _cell(v: object) -> str:
    if isinstance(v, float):
        if v != v:  # NaN
            return "-"
        if abs(v) >= 100:
            return f"{v:.0f}"
        if abs(v) >= 10:
            return f"{v:.1f}"
        return f"{v:.2f}"
    return "-" if v is None else str(v)


def verdict(ok: bool | None) -> str:
    return "n/a" if ok is None else ("MET" if ok else "NOT MET")


def metric_rows(run: Path) -> list[dict[str, str]]:
    """Every row a fit run logged (its CSV logs ``logs/version_*/metrics.csv``, in order)."""
    rows: list[dict[str, str]] = []
    for path in sorted(Path(run).glob("logs/version_*/metrics.csv")):
        with open(path, newline="") as fh:
            rows += list(csv.DictReader(fh))
    return rows


def last_validation(run: Path) -> dict[str, float]:
    """The last ``val/*`` row a fit run logged (its CSV logs, every version), as floats."""
    rows = [r for r in metric_rows(run) if r.get("val/f1")]
    if not rows:
        return {}
    last = rows[-1]
    return {k: float(v) for k, v in last.items() if k.startswith("val/") and v not in ("", None)}


def write_json(path: Path, document: dict, *, allow_nan: bool = False) -> None:
    """Write ``document`` to ``path`` atomically (a temp file beside it, then a rename).
    ``allow_nan``: NaN for a number not measured (Python's JSON reads it back)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(document, fh, indent=1, sort_keys=True, allow_nan=allow_nan)
            fh.write("\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
