"""Bad frames found before work starts, and the policy for them (``data.bad_frames``,
``stcmot track --bad-frames``).

A *bad frame* is a frame number 1..N of a sequence whose image is missing (a hole in the
numbering, or a frame its annotations reach past the last image), empty, cut off, not an
image, or of another size than the sequence's first frame. :func:`find_bad_frames` checks every
frame file's header and end (a few KiB read per frame, no decode; ``decode=True`` decodes
too), so that a corrupt frame stops a run in seconds instead of whenever the sampler first
reaches it. The policy then either refuses the data set in one line (``error``, the default)
or leaves the frames out and says how many (``skip``): training never samples them as frame t
or t-1, tracking steps the tracker through them without detections.
"""

from __future__ import annotations

import os
import sys
from collections import Counter
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from stcmot.errors import DataError

__all__ = [
    "BAD_FRAME_POLICIES",
    "CHECK_MODES",
    "BadFrame",
    "find_bad_frames",
    "bad_frames_error",
    "skipped_line",
    "write_bad_frames",
]

BAD_FRAME_POLICIES = ("error", "skip")
CHECK_MODES = ("header", "decode", "off")
PROGRESS_FROM = 2000  # frames: a progress bar from this many on
_THREADS = 8  # the check is I/O: a few threads hide a network disk's latency


@dataclass(frozen=True)
class BadFrame:
    """One frame that cannot be used: where it is and why."""

    sequence: str
    frame: int
    path: Path
    reason: str

    def line(self) -> str:
        return f"{self.path}: sequence {self.sequence} frame {self.frame}: {self.reason}"

    @property
    def kind(self) -> str:
        """A short class of the reason (``missing``, ``truncated``, ``size``, ``unreadable``)."""
        r = self.reason
        if "missing" in r:
            return "missing"
        if "truncated" in r or "empty" in r:
            return "truncated"
        if "first frame is" in r:
            return "wrong size"
        return "unreadable"


def find_bad_frames(
    sequences: Iterable, *, decode: bool = False, progress: bool = True
) -> list[BadFrame]:
    """Check every frame file of ``sequences`` (objects with ``name``, ``frame_paths`` and
    ``image_size`` (w, h), as :class:`~stcmot.data.sequence.Sequence`); returns the bad ones in
    sequence and frame order.

    Args:
        decode: also decode every image (what a data loader does; many times slower than the
            header and end check, for data whose files are whole but damaged inside).
        progress: a progress bar on stderr when there are :data:`PROGRESS_FROM` frames or more.
    """
    from stcmot.data.io import check_image_file

    jobs = [
        (seq.name, f, path, seq.image_size)
        for seq in sequences
        for f, path in enumerate(seq.frame_paths, start=1)
    ]
    if not jobs:
        return []

    def one(job) -> str | None:
        return check_image_file(job[2], job[3], decode=decode)

    bar = None
    if progress and len(jobs) >= PROGRESS_FROM:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(jobs), desc="checking frames", unit="frame", file=sys.stderr)
    bad: list[BadFrame] = []
    threads = min(_THREADS, (os.cpu_count() or 1) * 4)
    with ThreadPoolExecutor(max_workers=threads) as pool:
        for job, reason in zip(jobs, pool.map(one, jobs, chunksize=64), strict=True):
            if reason is not None:
                bad.append(BadFrame(job[0], job[1], Path(job[2]), reason))
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    return bad


def bad_frames_error(bad: list[BadFrame], *, field: str | None, hint: str) -> DataError:
    """One line for a refused data set: the first bad frame, how many more, how to go on."""
    first = bad[0]
    more = f"; {len(bad) - 1} more bad frame(s)" if len(bad) > 1 else ""
    return DataError(
        f"sequence {first.sequence} frame {first.frame}: {first.reason}{more}; {hint}",
        file=first.path,
        field=field,
    )


def skipped_line(bad: list[BadFrame]) -> str:
    """``3 bad frames skipped in 2 sequences (2 missing, 1 truncated)``."""
    kinds = Counter(b.kind for b in bad)
    detail = ", ".join(f"{n} {k}" for k, n in sorted(kinds.items()))
    seqs = len({b.path.parent for b in bad})  # a sequence's folder: two splits' synth_0000 are two
    return (
        f"{len(bad)} bad frame{'s' if len(bad) != 1 else ''} skipped in {seqs} "
        f"sequence{'s' if seqs != 1 else ''} ({detail})"
    )


def write_bad_frames(path: str | os.PathLike, bad: list[BadFrame]) -> Path:
    """The list, one ``file: sequence S frame F: reason`` line per frame (atomically)."""
    from stcmot._io import atomic_write

    path = Path(path)
    with atomic_write(path) as fh:
        fh.write("".join(b.line() + "\n" for b in bad))
    return path
