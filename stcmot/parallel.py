"""Tracking many sequences at once: whole sequences split over worker processes or ranks.

Two ways in, one rule (each worker takes whole sequences, starts each from a reset model and
tracker, and writes its result files atomically, so the files equal a single process's and
``--resume`` works as ever):

- ``stcmot track --workers N``: N processes on this machine (``concurrent.futures`` with the
  ``spawn`` start method). Each loads the model once, runs on ``cpus // N`` threads (unless
  ``OMP_NUM_THREADS`` says otherwise) and, with several GPUs, on ``cuda:(k mod count)``; the
  parent shows one progress bar over all frames.
- ``torchrun --nproc_per_node N -m stcmot.cli track ... --out DIR``: torch.distributed's
  launcher (one node or many): rank r takes its share of the sequences (the same balanced
  split on every rank, by frame count), on ``cuda:LOCAL_RANK`` when the device is ``auto``
  and GPUs are there.

:class:`Job` is what a worker needs to rebuild everything (picklable: paths and plain values).
"""

from __future__ import annotations

import os
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from stcmot.errors import StcmotError


@dataclass(frozen=True)
class Job:
    """One tracking run's settings, as plain values a worker process rebuilds it from."""

    source: str | None  # --source (with a model)
    detections: str | None  # --detections (no model)
    model: str | None  # a checkpoint or an ONNX file
    device: str
    precision: str
    tracker: dict
    decode: dict | None  # the recipe's model.decode (with a model)
    categories: list[int] | None
    imports: list[str] = field(default_factory=list)  # user code the plugins come from
    format: str = "visdrone"
    video: bool | str = False
    compile: bool = False
    trust: bool = False  # --trust-checkpoint (a worker process does not inherit the setting)
    bad_frames: str = "error"  # --bad-frames (the parent checked the frames already)
    save_detections: str | None = None  # --save-detections folder


def distributed_rank() -> tuple[int, int, int] | None:
    """``(rank, world_size, local_rank)`` under torchrun (its environment), else None."""
    try:
        world = int(os.environ.get("WORLD_SIZE", "1"))
    except ValueError:
        return None
    if world <= 1 or "RANK" not in os.environ:
        return None
    rank = int(os.environ["RANK"])
    return rank, world, int(os.environ.get("LOCAL_RANK", rank))


def split_balanced(sizes: dict[str, int], parts: int) -> list[list[str]]:
    """Names split into ``parts`` lists of about equal total size: largest first, each to the
    least loaded part (ties: the lower part). Deterministic, so every rank computes the same."""
    loads = [0] * parts
    out: list[list[str]] = [[] for _ in range(parts)]
    for name in sorted(sizes, key=lambda n: (-sizes[n], n)):
        k = min(range(parts), key=lambda i: (loads[i], i))
        out[k].append(name)
        loads[k] += max(1, sizes[name])
    return out


def _sources(job: Job):
    from stcmot.data.sources import detection_sources, model_sources

    if not job.source:
        return detection_sources(job.detections)
    return model_sources(job.source, bad_frames=job.bad_frames, progress=False)


def open_job_model(job: Job, device: Any | None = None):
    """The job's streaming model (None for detection files), decode set from the recipe."""
    if not job.model:
        return None
    from stcmot.checkpoints import trusted
    from stcmot.runtime import open_model

    with trusted(job.trust):
        net = open_model(
            job.model, device=device or job.device, precision=job.precision, compile=job.compile
        )
    if job.decode is not None:
        net.configure_decode(job.decode)
    return net


# -- worker processes --------------------------------------------------------------------------
_STATE: dict[str, Any] = {}


def _worker_init(job: Job, threads: int, devices: list[str], counter, frames_done) -> None:
    import torch

    with counter.get_lock():
        index = counter.value
        counter.value += 1
    torch.set_num_threads(threads)
    if job.imports:
        from stcmot.imports import import_modules

        import_modules(dict.fromkeys(job.imports), what="the recipe's imports")
    device = devices[index % len(devices)] if devices else None
    _STATE.update(
        job=job,
        net=open_job_model(job, device),
        sources={s.name: s for s in _sources(job)},
        frames_done=frames_done,
    )


def _worker_track(name: str, folder: str) -> tuple[str, int, int, float, str, str | None]:
    """Track one sequence into ``folder``; returns (name, frames, tracks, seconds, what ran,
    why there are no tracks when there are none)."""
    import numpy as np

    from stcmot.loop import no_tracks_reason, run_tracking

    job: Job = _STATE["job"]
    done = _STATE["frames_done"]

    def tick() -> None:
        with done.get_lock():
            done.value += 1

    (res,) = run_tracking(
        [_STATE["sources"][name]],
        job.tracker,
        Path(folder),
        net=_STATE["net"],
        categories=None if job.categories is None else np.asarray(job.categories),
        fmt=job.format,
        progress=False,
        video=job.video,
        on_frame=tick,
        quiet=True,
        save_detections=job.save_detections,
    )
    net = _STATE["net"]
    how = f" ({net.describe()})" if hasattr(net, "describe") else ""
    if res.skipped:
        n = len(res.skipped)
        how = f"{how}, {n} bad frame{'s' if n != 1 else ''} skipped"
    why = no_tracks_reason(res, with_model=net is not None)
    return name, res.num_frames, len(np.unique(res.ids)), res.seconds, how, why


def _cuda_devices(job: Job) -> list[str]:
    """The devices workers take in turn: every visible GPU for ``auto`` / ``cuda``."""
    if not job.model or str(job.device).lower() not in ("auto", "cuda", "gpu"):
        return []
    import torch

    if not torch.cuda.is_available():
        return []
    return [f"cuda:{i}" for i in range(torch.cuda.device_count())]


def track_in_workers(
    job: Job, names: list[str], sizes: dict[str, int], folder: Path, workers: int, progress: bool
) -> None:
    """Track the sequences ``names`` over ``workers`` processes into ``folder``.

    Raises:
        StcmotError: what a worker raised for a user mistake (the first one), after the other
            workers have finished their current sequence.
    """
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = mp.get_context("spawn")
    counter, frames_done = ctx.Value("i", 0), ctx.Value("q", 0)
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    threads = int(os.environ.get("OMP_NUM_THREADS") or max(1, (cpus or 1) // workers))
    bar = _bar(sum(sizes[n] for n in names), progress)
    stop = threading.Event()
    watcher = threading.Thread(target=_watch, args=(bar, frames_done, stop), daemon=True)
    watcher.start()
    # largest first, so that the last sequence to finish is a short one
    order = sorted(names, key=lambda n: (-sizes[n], n))
    try:
        with ProcessPoolExecutor(
            max_workers=min(workers, len(order)),
            mp_context=ctx,
            initializer=_worker_init,
            initargs=(job, threads, _cuda_devices(job), counter, frames_done),
        ) as pool:
            futures = [pool.submit(_worker_track, n, str(folder)) for n in order]
            try:
                for fut in as_completed(futures):
                    name, frames, tracks, seconds, how, why = fut.result()
                    fps = frames / seconds if seconds > 0 else float("inf")
                    _print(
                        bar,
                        f"{name}: {frames} frames, {tracks} tracks, {fps:.1f} frames/s{how} "
                        f"-> {folder / (name + '.txt')}",
                    )
                    if why:
                        _print(bar, f"stcmot: note: {name}: {why}")
            except BaseException:
                for f in futures:
                    f.cancel()
                raise
    finally:
        stop.set()
        watcher.join()
        if bar is not None:
            bar.n = frames_done.value
            bar.close()


def _bar(total: int, enabled: bool):
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        return None
    return tqdm(total=total, desc="tracking", unit="frame", file=sys.stderr)


def _watch(bar, frames_done, stop: threading.Event) -> None:
    while not stop.wait(0.2):
        if bar is not None:
            bar.update(frames_done.value - bar.n)


def _print(bar, line: str) -> None:
    if bar is not None:
        bar.write(line, file=sys.stderr)
    else:
        print(line, file=sys.stderr)


def check_workers(workers: int) -> int:
    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise StcmotError(f"--workers {workers}: expected a positive number of processes")
    return workers
