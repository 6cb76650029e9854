"""Synthetic UAV video in the VisDrone2019-MOT layout (``stcmot synth``), deterministic from a seed.

A procedural world (textured ground, roads with lane markings, buildings, trees, an elevated
road, crowded ignored regions) is viewed through a moving drone camera; small vehicles drive
along the lanes and pedestrians wander. See ``docs/synthetic.md``.

Layout written under ``out``::

    sequences/synth_0000/0000001.jpg ...
    annotations/synth_0000.txt          frame,id,left,top,w,h,score,category,truncation,occlusion
    synth.json                          the config and per-sequence facts (night, look-alikes)
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import shutil
import sys
import tempfile
import time
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from stcmot.errors import StcmotError

if TYPE_CHECKING:
    from stcmot.synth.render import SynthSequence

__all__ = [
    "SynthConfig",
    "synthesize",
    "ensure_synthesized",
    "check_owned",
    "read_marker",
    "generate_sequence",
    "sequence_name",
    "add_cli_arguments",
    "run_cli",
]

_GOLDEN = 0.6180339887498949
_NAME = re.compile(r"synth_\d{4,}")
_TMP = ".synth-tmp"
_LOCK = ".synth-lock"  # ensure_synthesized's inter-process lock, inside the data set root
MIN_SIZE = 64  # px, smallest frame width or height
# Raised whenever the same config draws different pixels or annotations, so that a cached data
# set written by an older generator is written again (2: vans and seated people drawn apart
# from cars and pedestrians).
GENERATOR_VERSION = 2


@dataclass
class SynthConfig:
    """What to generate. Knobs left at None are derived from ``difficulty``.

    Attributes:
        sequences: number of sequences (``synth_0000`` ...).
        frames: frames per sequence.
        size: ``(width, height)`` of the frames in pixels (at least 64 x 64). Training input
            sizes must be multiples of 32; other frame sizes are letterboxed.
        seed: the seed; sequence i depends only on (seed, i, the other fields), so more
            sequences with the same seed start with the same ones.
        density: scales the number of objects (about 30 per 640x384 frame at 1.0).
        difficulty: 0..1, scales blur probability, occluders, night share, camera speed and
            look-alikes.
        night_fraction: share of night sequences (None: ``0.5 * difficulty``).
        jpeg_quality: JPEG quality 1..100.
        blur_probability: share of frames with motion blur (None: ``0.3 * difficulty``).
        camera_speed: peak pan speed in image pixels per frame (None: ``0.6 + 4 * difficulty``).
        lookalike_fraction: share of objects that copy the look of a nearby object of their
            class (None: ``0.25 * difficulty``).
        ignored_regions: ignored (crowded) regions per world (None: 0 to 2, from difficulty).
        transient_fraction: share of frames degraded for that frame alone while the frame
            before is clean (not degraded, not motion-blurred): a long blur burst, an exposure
            dip (dark and noisy) or a haze band passing over part of the view, one of the
            three at random. The annotations are unchanged, so frame t-1 carries what frame t
            lost: the case the paper's temporal heads are for. 0 (default): none, and the
            other frames are the same for any value (its own random stream).
    """

    sequences: int = 4
    frames: int = 60
    size: tuple[int, int] = (640, 384)
    seed: int = 0
    density: float = 1.0
    difficulty: float = 0.5
    night_fraction: float | None = None
    jpeg_quality: int = 90
    blur_probability: float | None = None
    camera_speed: float | None = None
    lookalike_fraction: float | None = None
    ignored_regions: int | None = None
    transient_fraction: float = 0.0

    def __post_init__(self) -> None:
        self.size = tuple(int(v) for v in self.size)  # type: ignore[assignment]
        checks = [
            ("sequences", self.sequences >= 1, "at least 1"),
            ("frames", self.frames >= 1, "at least 1"),
            (
                "size",
                len(self.size) == 2 and min(self.size) >= MIN_SIZE,
                f"(width, height), both >= {MIN_SIZE}",
            ),
            ("seed", self.seed >= 0, "a non-negative integer"),
            ("density", self.density >= 0, ">= 0"),
            ("difficulty", 0 <= self.difficulty <= 1, "in 0..1"),
            (
                "night_fraction",
                self.night_fraction is None or 0 <= self.night_fraction <= 1,
                "in 0..1",
            ),
            ("jpeg_quality", 1 <= self.jpeg_quality <= 100, "in 1..100"),
            (
                "blur_probability",
                self.blur_probability is None or 0 <= self.blur_probability <= 1,
                "in 0..1",
            ),
            ("camera_speed", self.camera_speed is None or self.camera_speed >= 0, ">= 0"),
            (
                "lookalike_fraction",
                self.lookalike_fraction is None or 0 <= self.lookalike_fraction <= 1,
                "in 0..1",
            ),
            ("ignored_regions", self.ignored_regions is None or self.ignored_regions >= 0, ">= 0"),
            (
                "transient_fraction",
                isinstance(self.transient_fraction, (int, float))
                and 0 <= self.transient_fraction <= 1,
                "a number in 0..1 (0: none)",
            ),
        ]
        for name, ok, expected in checks:
            if not ok:
                raise StcmotError(f"got {getattr(self, name)!r}, expected {expected}", field=name)

    def night_share(self) -> float:
        return 0.5 * self.difficulty if self.night_fraction is None else self.night_fraction

    def is_night(self, index: int) -> bool:
        """Whether sequence ``index`` is a night sequence.

        A golden-ratio sequence with a seeded offset: about ``night_share()`` of any prefix
        of sequences, and independent of the number of sequences.
        """
        share = self.night_share()
        if share >= 1:
            return True
        offset = np.random.default_rng(
            np.random.SeedSequence(self.seed, spawn_key=(2**31,))
        ).random()
        return bool((offset + index * _GOLDEN) % 1.0 < share)


def sequence_name(index: int) -> str:
    return f"synth_{index:04d}"


def generate_sequence(config: SynthConfig, index: int) -> SynthSequence:
    """Sequence ``index`` of ``config`` in memory: annotations now, frames via ``.render(f)``."""
    from stcmot.synth.render import build_sequence

    d = config.difficulty
    return build_sequence(
        sequence_name(index),
        np.random.SeedSequence(config.seed, spawn_key=(index,)),
        size=config.size,
        frames=config.frames,
        density=config.density,
        difficulty=d,
        night=config.is_night(index),
        blur_probability=0.3 * d if config.blur_probability is None else config.blur_probability,
        camera_speed=config.camera_speed,
        lookalike_fraction=0.25 * d
        if config.lookalike_fraction is None
        else config.lookalike_fraction,
        ignored_regions=config.ignored_regions,
        transient_fraction=config.transient_fraction,
    )


def synthesize(
    out_dir: str | os.PathLike,
    config: SynthConfig | None = None,
    *,
    progress: bool | str = False,
) -> list[Path]:
    """Write ``config.sequences`` sequences under ``out_dir`` in the VisDrone2019-MOT layout.

    Each sequence's frames are written into ``out_dir/.synth-tmp`` and the folder is renamed
    into ``sequences/`` when complete; its annotation file is written (atomically) after that,
    and an older annotation file of the same name is deleted first. So a killed run leaves
    either a complete sequence, or a sequence folder without annotations (which readers
    reject), never a partial one with annotations. ``synth.json`` is written first (marked
    incomplete) and again at the end with the per-sequence facts: it is the mark that the
    folder is the generator's. Existing ``synth_NNNN`` outputs with the same names are
    replaced; nothing else under ``out_dir`` is touched.

    Args:
        out_dir: the data set root (created if missing): missing, empty, or holding a
            data set this generator wrote (its ``synth.json``).
        config: what to generate (defaults: :class:`SynthConfig`).
        progress: ``True``: one line per sequence on stderr; ``"bar"``: a progress bar on
            stderr (one line when stderr is not a terminal).

    Returns:
        The sequence image folders, ``out_dir/sequences/synth_0000`` ...

    Raises:
        StcmotError: ``out_dir`` holds files the generator did not write (:func:`check_owned`).
    """
    import cv2

    from stcmot._io import names_path
    from stcmot.data.writers import write_visdrone

    config = config or SynthConfig()
    out = Path(out_dir)
    check_owned(out)
    seq_root, ann_root, tmp_root = out / "sequences", out / "annotations", out / _TMP
    out.mkdir(parents=True, exist_ok=True)
    # the marker first: a run killed from here on leaves a folder that is recognisably ours
    _write_marker(out, config, None)
    for p in (seq_root, ann_root, tmp_root):
        p.mkdir(parents=True, exist_ok=True)
    params = [int(cv2.IMWRITE_JPEG_QUALITY), int(config.jpeg_quality)]
    paths, facts = [], []
    bar = None
    if progress == "bar":
        from tqdm import tqdm

        bar = tqdm(
            total=config.sequences,
            desc=f"stcmot: writing {out}",
            unit="seq",
            file=sys.stderr,
            disable=None,
            leave=False,
        )
    for i in range(config.sequences):
        start = time.perf_counter()
        seq = generate_sequence(config, i)
        tmp = Path(tempfile.mkdtemp(prefix=f"{seq.name}.", dir=tmp_root))
        final = seq_root / seq.name
        try:
            for f in range(1, seq.num_frames + 1):
                ok, buf = cv2.imencode(".jpg", seq.render(f), params)
                if not ok:
                    raise RuntimeError(f"JPEG encoding failed for {seq.name} frame {f}")
                with names_path(final / f"{f:07d}.jpg"):  # where it was going, not the temp
                    (tmp / f"{f:07d}.jpg").write_bytes(buf.tobytes())
            (ann_root / f"{seq.name}.txt").unlink(missing_ok=True)
            if final.exists():
                old = Path(tempfile.mkdtemp(prefix=f"{seq.name}.old.", dir=tmp_root))
                os.replace(final, old / seq.name)
                shutil.rmtree(old)
            os.replace(tmp, final)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            with contextlib.suppress(OSError):
                tmp_root.rmdir()  # when empty: nothing of this run is left behind
            raise
        write_visdrone(ann_root / f"{seq.name}.txt", seq.annotations)
        paths.append(final)
        objects = seq.annotations.category > 0
        facts.append(
            {
                "name": seq.name,
                "frames": seq.num_frames,
                "night": seq.night,
                "boxes": int(objects.sum()),
                "tracks": int(np.unique(seq.annotations.track_id[objects]).size),
                "blurred_frames": (np.flatnonzero(seq.blurred) + 1).tolist(),
                "transient_frames": (np.flatnonzero(seq.transient >= 0) + 1).tolist(),
                "lookalike_ids": seq.lookalikes.tolist(),
            }
        )
        if bar is not None:
            bar.update(1)
        elif progress:
            print(
                f"{seq.name}: {seq.num_frames} frames, {facts[-1]['boxes']} boxes, "
                f"{facts[-1]['tracks']} tracks{', night' if seq.night else ''} "
                f"({time.perf_counter() - start:.1f} s)",
                file=sys.stderr,
            )
    if bar is not None:
        bar.close()
    _write_marker(out, config, facts)
    try:
        tmp_root.rmdir()
    except OSError:
        pass  # left-overs of another, killed run
    return paths


# ----------------------------------------------------------------------------- command line


def add_cli_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``stcmot synth`` options."""
    d = SynthConfig()
    parser.add_argument(
        "--out", required=True, help="data set root to write (VisDrone2019-MOT layout)"
    )
    parser.add_argument(
        "--sequences",
        type=int,
        default=d.sequences,
        help=f"number of sequences (default {d.sequences})",
    )
    parser.add_argument(
        "--frames", type=int, default=d.frames, help=f"frames per sequence (default {d.frames})"
    )
    parser.add_argument(
        "--size",
        default=f"{d.size[0]}x{d.size[1]}",
        help="frame size in pixels, width x height as image sizes are written (WxH, both >= 64; default %(default)s); the recipes' data.synth.size is [width, height] too",
    )
    parser.add_argument("--seed", type=int, default=d.seed, help=f"random seed (default {d.seed})")
    parser.add_argument(
        "--density",
        type=float,
        default=d.density,
        help="object density; 1.0 is about 30 objects per 640x384 frame",
    )
    parser.add_argument(
        "--difficulty",
        type=float,
        default=d.difficulty,
        help="0..1: blur, occlusion, night share, camera speed, look-alikes (default %(default)s)",
    )
    parser.add_argument(
        "--night-fraction",
        type=float,
        default=None,
        help="share of night sequences (default 0.5 * difficulty)",
    )
    parser.add_argument(
        "--transient-fraction",
        type=float,
        default=d.transient_fraction,
        help="share of frames degraded for that frame alone (blur burst, exposure dip or haze "
        "band) after a clean one; annotations unchanged (default %(default)s)",
    )
    parser.add_argument(
        "--quality",
        type=int,
        default=d.jpeg_quality,
        help=f"JPEG quality 1..100 (default {d.jpeg_quality})",
    )
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace a previous synthetic data set in --out (deletes only its synth_* outputs)",
    )


def _parse_size(text: str) -> tuple[int, int]:
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", str(text))
    if not m:
        raise StcmotError(
            f"expected width x height (WxH) such as 640x384, got {text!r}", field="--size"
        )
    size = (int(m.group(1)), int(m.group(2)))
    if min(size) < MIN_SIZE:
        raise StcmotError(
            f"both sides must be at least {MIN_SIZE} pixels, got {text!r}", field="--size"
        )
    return size


_OPTION = {"jpeg_quality": "--quality", "night_fraction": "--night-fraction"}


MARKER = "synth.json"  # the generator's mark on a folder it owns (written first and last)


def _write_marker(out: Path, config: SynthConfig, facts: list | None) -> None:
    from stcmot._io import atomic_write

    body = {
        "generator": "stcmot.synth",
        "version": GENERATOR_VERSION,
        "complete": facts is not None,
        "config": asdict(config),
        "sequences": facts or [],
    }
    with atomic_write(out / MARKER, "w") as fh:
        json.dump(body, fh, indent=1)
        fh.write("\n")


def read_marker(out: str | os.PathLike) -> dict | None:
    """The generator's ``synth.json`` of ``out`` (its config, version, whether the writing
    finished), or None when the folder has none, or one the generator did not write."""
    try:
        facts = json.loads((Path(out) / MARKER).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(facts, dict) or not isinstance(facts.get("config"), dict):
        return None
    if facts.get("generator", "stcmot.synth") != "stcmot.synth":
        return None
    facts.setdefault("version", 1)
    facts.setdefault("complete", True)  # before the first-and-last marker: written last
    facts["config"].setdefault("transient_fraction", 0.0)  # written before the option existed
    return facts


def _in_flight(name: str) -> bool:
    """The generator's own working files: its lock, its temporary folder, and its marker
    while another process writes it."""
    from stcmot._io import is_atomic_temp

    return name in (_LOCK, _TMP) or is_atomic_temp(name, MARKER)


def _has_content(out: Path) -> bool:
    # a folder another process has just begun (its marker not yet in place) is not someone
    # else's data: the check before the lock must not refuse it
    return out.is_dir() and any(not _in_flight(p.name) for p in out.iterdir())


def check_owned(out: str | os.PathLike, *, what: str | None = None) -> None:
    """Refuse, in one line, to write into ``out`` unless it is missing, empty, or a data set
    this generator wrote (its :data:`MARKER`): a folder of someone's own data (a VisDrone copy
    whose sequences happen to be named ``synth_*`` included) is never rewritten.

    Args:
        what: the option or recipe key that named the folder (for the message).
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise StcmotError("exists and is not a folder", file=out, field=what)
    if not _has_content(out) or read_marker(out) is not None:
        return
    raise StcmotError(
        f"holds files stcmot synth did not write (no {MARKER} of its own), so it is never "
        "written into: choose an empty or new folder for a synthetic data set"
        + (
            ", or set data.synth=null to train on the data that is there"
            if what and what.startswith("data.")
            else ", or delete the folder's contents yourself"
        ),
        file=out,
        field=what,
    )


def _remove_previous(out: Path) -> None:
    """Delete what an earlier ``stcmot synth`` wrote in ``out`` (its synth_* names only).

    Its marker stays, marked incomplete first: a kill half-way leaves a folder that is still
    recognisably the generator's, and that is never taken for a finished data set.
    """
    facts = read_marker(out)
    if facts is not None and facts["complete"]:
        from stcmot._io import atomic_write

        with atomic_write(out / MARKER, "w") as fh:
            json.dump({**facts, "complete": False}, fh, indent=1)
            fh.write("\n")
    for p in sorted((out / "sequences").glob("synth_*")):
        if p.is_dir() and _NAME.fullmatch(p.name):
            shutil.rmtree(p)
    for p in sorted((out / "annotations").glob("synth_*.txt")):
        if _NAME.fullmatch(p.stem):
            p.unlink()
    shutil.rmtree(out / _TMP, ignore_errors=True)


def ensure_synthesized(
    out_dir: str | os.PathLike,
    config: SynthConfig,
    *,
    progress: bool | str = False,
    create: bool = True,
    what: str | None = None,
) -> bool:
    """Write the data set unless ``out_dir`` already holds exactly this one (a cache).

    * ``out_dir`` missing: generated when ``create`` (the caller asked for synthetic data
      there), else refused in one line.
    * ``out_dir`` empty: generated.
    * its ``synth.json`` says this generator version finished writing it with the same
      config: kept (nothing is read or written).
    * a synthetic data set of another config, an older generator or whose writing was killed
      (its ``synth.json``, written first, marked incomplete): its ``synth_*`` outputs are
      deleted and it is generated again, with a :class:`~stcmot.errors.DataWarning`.
    * anything else (someone's own data, whatever its names): refused in one line, never
      written into (:func:`check_owned`).

    Processes that ensure the same folder at once (parallel fits of one recipe) take turns
    under a file lock (``out_dir/.synth-lock``): the first writes the data set, the others wait
    and then find it written.

    Args:
        progress: say so on stderr when it writes (``"bar"``: with a progress bar).
        create: a missing ``out_dir`` may be created (False: refused, naming ``what``).
        what: the recipe key or option that named the folder (for the messages).

    Returns:
        True when the data set was (re)generated.

    Raises:
        StcmotError: ``out_dir`` is missing and not ``create``, or holds other data.
    """
    from stcmot._io import exclusive_lock

    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise StcmotError("exists and is not a folder", file=out, field=what)
    if not out.exists() and not create:
        key = what or "the folder"
        raise StcmotError(
            f"does not exist; the recipe's data.synth writes a synthetic data set only where "
            f"the recipe puts it: to train on your data, fix {key} (and set data.synth=null); "
            f"for a synthetic data set here, pass data.synth on the command line too or run "
            f"stcmot synth --out {out} first",
            file=out,
            field=what,
        )
    check_owned(out, what=what)

    def waiting() -> None:
        if progress:
            print(
                f"stcmot: waiting for another process that is writing {out}",
                file=sys.stderr,
                flush=True,
            )

    if out.is_dir() and not os.access(out, os.W_OK):  # read-only data: nobody writes it
        return _ensure_locked(out, config, progress)
    with exclusive_lock(out / _LOCK, on_wait=waiting):
        return _ensure_locked(out, config, progress)


def _ensure_locked(out: Path, config: SynthConfig, progress: bool | str) -> bool:
    wanted = json.loads(json.dumps(asdict(config)))
    if _has_content(out):
        check_owned(out)  # another process may have written there while this one waited
        facts = read_marker(out)
        written, version = facts["config"], facts["version"]
        if written == wanted and version == GENERATOR_VERSION and facts["complete"]:
            return False
        from stcmot.errors import DataWarning

        why = (
            "is incomplete (its writing was interrupted)"
            if not facts["complete"]
            else "was written with other data.synth settings"
            if written != wanted
            else f"was written by an older generator (version {version}, now {GENERATOR_VERSION})"
        )
        warnings.warn(
            f"{out}: the synthetic data set {why}: generating it again", DataWarning, stacklevel=3
        )
        _remove_previous(out)
    if progress:
        print(
            f"stcmot: writing the synthetic data set {out} ({config.sequences} "
            f"sequence{'s' if config.sequences != 1 else ''} of {config.frames} frames, "
            f"{config.size[0]}x{config.size[1]}; kept for later runs)",
            file=sys.stderr,
            flush=True,
        )
    synthesize(out, config, progress=progress)
    return True


def run_cli(args: argparse.Namespace) -> int:
    """Run ``stcmot synth``; returns the exit code. Bad options raise :class:`StcmotError`."""
    from stcmot._io import check_output_dir

    size = _parse_size(args.size)
    check_output_dir(args.out, what="--out")
    try:
        config = SynthConfig(
            sequences=args.sequences,
            frames=args.frames,
            size=size,
            seed=args.seed,
            density=args.density,
            difficulty=args.difficulty,
            night_fraction=args.night_fraction,
            jpeg_quality=args.quality,
            transient_fraction=args.transient_fraction,
        )
    except StcmotError as err:  # name the option, not the config field
        name = err.field or ""
        raise StcmotError(
            err.message, field=_OPTION.get(name, "--" + name.replace("_", "-"))
        ) from None
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise StcmotError("exists and is not a folder", field="--out", file=out)
    if out.is_dir() and any(out.iterdir()):
        check_owned(out, what="--out")  # --overwrite or not: never someone else's data
        if not args.overwrite:
            raise StcmotError(
                "the folder exists and is not empty; pass --overwrite to replace a previous synthetic data set",
                field="--out",
                file=out,
            )
        _remove_previous(out)
    start = time.perf_counter()
    paths = synthesize(out, config, progress=True)
    print(
        f"wrote {len(paths)} sequences x {config.frames} frames to {out} in {time.perf_counter() - start:.1f} s"
    )
    return 0
