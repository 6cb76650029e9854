"""``stcmot track``: run a tracker over videos, image folders, data sets or detection files.

:func:`track` is the whole command (its recipe policy in :func:`tracking_recipe`); the CLI
only parses arguments for it. :func:`track_and_evaluate` tracks and scores in memory (the
validation tracking during fit). Every frame of a sequence is stepped, from frame 1 to its
last frame, including frames with no detections (the tracker ages its tracks); one result
file per sequence is written atomically, so an interrupted run never leaves a half file and
``--resume`` can skip the sequences that are done.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from pathlib import Path

from stcmot.data.sources import (
    Source,
    detection_sources,
    model_sources,
)
from stcmot.devices import is_onnx_path
from stcmot.errors import StcmotError
from stcmot.loop import (  # noqa: F401 (the loop's names, public here since the beginning)
    SequenceResult,
    _is_generator,
    build_tracker,
    categories_of,
    run_tracking,
    track_source,
)


def track_and_evaluate(
    net,
    gt_root,
    tracker_spec,
    protocol: str,
    *,
    categories,
    sequences=None,
    share=None,
    bad_frames: str = "error",
):
    """Track a data set with a network and score it, in memory (no result files); returns the
    evaluator's ``EvalResult``, the numbers ``stcmot track`` then ``stcmot eval`` give.

    Args:
        net: the streaming network (in eval mode).
        gt_root: the data set root (images and GT).
        tracker_spec: the tracker's recipe section (``{"name": ..., ...}``).
        protocol: the evaluation protocol (``visdrone``, ``uavdt``, ``mot``, ``motmetrics``).
        categories: class index -> data set category (:func:`categories_of`).
        sequences: only these sequences (all when None).
        share: ``(rank, world_size)`` of an initialised ``torch.distributed`` group: this
            process tracks its share of the sequences (a balanced split by frame count), the
            results of all ranks are gathered, and every rank returns the same scores.
        bad_frames: ``skip``: the frames are checked first and bad ones tracked through
            without detections (``data.bad_frames``); ``error``: a bad frame stops it.
    """
    from stcmot.data import load_sequences
    from stcmot.eval import evaluate

    seqs = load_sequences(gt_root, sequences=sequences, bad_frames=bad_frames)
    mine = seqs
    if share is not None and share[1] > 1:
        from stcmot.parallel import split_balanced

        names = split_balanced({s.name: s.num_frames for s in seqs}, share[1])[share[0]]
        mine = [s for s in seqs if s.name in names]
    tracker = build_tracker(tracker_spec)
    results = {}
    sources = [Source.from_sequence(seq, gt_root, bad_frames=bad_frames) for seq in mine]
    if bad_frames == "skip":
        from stcmot.data.sources import check_sources

        # the fit's setup said it already: no line here
        sources = check_sources(sources, bad_frames="skip", progress=False, quiet=True)
    for src in sources:
        res = track_source(src, tracker, net, categories=categories, progress=False)
        results[src.name] = res.as_results()
    if share is not None and share[1] > 1:
        import torch.distributed as dist

        gathered: list = [None] * share[1]
        dist.all_gather_object(gathered, results)
        results = {k: v for part in gathered for k, v in part.items()}
    return evaluate(gt_root, results, protocol, sequences=[s.name for s in seqs])


# -- the tracking policy (what ``stcmot track`` runs) ------------------------------------------
# detections only: nothing to train, the schema's defaults with an IoU tracker
DETECTIONS_RECIPE = {
    "name": "detections",
    "data": {"train": "unused"},
    "tracker": {"name": "bytetrack", "mode": "iou"},
}
# a network composed in Python carries no recipe: the default tracker (ByteTrack with ReID)
COMPOSED_RECIPE = {"name": "composed", "data": {"train": "unused"}}


def _check_out(out: Path, sources, *, resume: bool, overwrite: bool, what="--out") -> None:
    """Before any work: ``out`` is (or can be) a writable folder, and no result file there
    would be replaced unless asked (``resume`` skips them, ``overwrite`` replaces them)."""
    from stcmot._io import check_output_dir

    check_output_dir(out, what=what)
    if resume or overwrite:
        return
    existing = [s.name for s in sources if (out / f"{s.name}.txt").exists()]
    if existing:
        shown = ", ".join(f"{n}.txt" for n in existing[:3]) + (" ..." if len(existing) > 3 else "")
        raise StcmotError(
            f"{len(existing)} result file(s) exist already ({shown}): pass --resume to keep "
            f"them and track the rest, --overwrite to replace them, or another {what}",
            file=out,
        )


# the recipe sections a tracking run reads (the rest configure training)
TRACKING_SECTIONS = ("tracker", "run", "name", "imports")


def _refuse_unused_overrides(overrides: Sequence[str], with_model: bool) -> None:
    """An override that tracking would not use is refused, not silently ignored: the
    checkpoint (or ONNX file) fixes the network, and the device and precision are options."""
    for o in overrides:
        key = o.split("=", 1)[0].strip()
        top = key.split(".", 1)[0]
        if top in TRACKING_SECTIONS:
            continue
        if with_model and (key == "model.decode" or key.startswith("model.decode.")):
            continue
        if top == "trainer":
            why = (
                "tracking does not train: choose where and how the network runs with --device "
                "and --precision"
            )
        elif with_model and top == "model":
            from stcmot.models.decode import DecodeOptions

            why = (
                "the checkpoint fixes the network; when tracking only model.decode.* "
                f"({', '.join(DecodeOptions.DECODE_KEYS)}) can be overridden"
            )
        elif top == "model":
            why = "tracking detection files uses no network"
        else:
            used = ["tracker.*", "run.*", "name", "imports"] + (
                ["model.decode.*"] if with_model else []
            )
            why = f"tracking does not use this setting (it uses {', '.join(used)})"
        raise StcmotError(f"{key}: {why}")


def tracking_recipe(
    net=None,
    recipe: str | os.PathLike | dict | None = None,
    overrides: Sequence[str] = (),
    *,
    tracker: str | None = None,
):
    """The recipe a tracking run uses, loaded and checked.

    The base is ``recipe`` when given, else the network's own (the checkpoint's), else
    :data:`DETECTIONS_RECIPE`. Overrides tracking would not use are refused: ``trainer.*``
    (the device and precision are options), ``model.*`` other than ``model.decode.*`` (the
    checkpoint fixes the architecture), ``data.*``, ``optim.*`` and the other training
    sections. The recipe's ``model.decode`` is applied to the network.

    Args:
        net: the streaming model (:func:`stcmot.runtime.open_model`, or a network), or None
            for detection files.
        recipe: a bundled recipe name, a YAML path or a mapping.
        overrides: ``key=value`` recipe or tracker overrides.
        tracker: a tracker name replacing the recipe's tracker (its defaults).

    Returns:
        The resolved ``omegaconf.DictConfig``.

    Raises:
        StcmotError: an override tracking does not use; RecipeError for bad keys.
    """
    from stcmot.config import load_recipe

    if recipe:
        base = recipe
    elif net is not None:
        base = dict(net.recipe) if getattr(net, "recipe", None) else COMPOSED_RECIPE
    else:
        base = DETECTIONS_RECIPE
    overrides = list(overrides)
    _refuse_unused_overrides(overrides, net is not None)
    if tracker:
        overrides.insert(0, f"tracker={{name: {tracker}}}")
    cfg = load_recipe(base, overrides, plugins=("trackers",), check_trainer=False)
    if net is not None:
        from omegaconf import OmegaConf

        model = OmegaConf.to_container(cfg, resolve=True)["model"]
        net.configure_decode(model.get("decode") or {})
    return cfg


def track(
    source: str | os.PathLike | None = None,
    *,
    detections: str | os.PathLike | None = None,
    ckpt: str | os.PathLike | None = None,
    recipe: str | os.PathLike | dict | None = None,
    overrides: Sequence[str] = (),
    tracker: str | None = None,
    out: str | os.PathLike | None = None,
    name: str | None = None,
    format: str = "visdrone",
    video: bool | str = False,
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    onnx: str | os.PathLike | None = None,
    device: str = "auto",
    precision: str = "auto",
    workers: int = 1,
    compile: bool = False,
    trust: bool = False,
    bad_frames: str = "error",
    save_detections: str | os.PathLike | None = None,
) -> Path | None:
    """Track videos, image folders or data sets with a trained model, or detection files with
    a tracker alone, and write ``<seq>.txt`` per sequence: what ``stcmot track`` runs.

    The inputs are checked first (cheap, and the usual mistakes), then the model is loaded
    and the recipe built (:func:`tracking_recipe`).

    Args:
        source: a video file, an image folder or a data set root (needs ``ckpt``), or a live
            source: a camera index (``"0"``) or a stream URL (``rtsp://``, ``http://``, ...),
            tracked as frames arrive and written as it goes (:mod:`stcmot.live`).
        detections: a MOTChallenge ``det.txt`` file or a folder of them (no model needed).
        ckpt: the trained checkpoint (a ``.onnx`` file here is read as ``onnx``).
        recipe: the recipe (default: the checkpoint's or the ONNX file's own; for detections,
            an IoU tracker).
        overrides: ``key=value`` recipe or tracker overrides (``model.decode.*`` only, with a
            checkpoint).
        tracker: a tracker name (default: the recipe's).
        out: the results folder (default: ``<run.root>/track/<name>/results``, made once the
            first sequence is tracked).
        name: the run name when ``out`` is None (default: the recipe's).
        format: the result file format, ``visdrone`` or ``mot``.
        video: also write ``<seq>.mp4``, ``<seq>_strip.png`` and ``<seq>_embeddings.png``;
            True or ``"auto"`` picks the video codec (H.264, else VP9, which browsers play,
            else MPEG-4 Part 2), or name one of :data:`stcmot.render.VIDEO_CODECS`.
        resume: skip sequences whose result file exists in ``out``.
        overwrite: replace result files that exist in ``out`` (without it, or ``resume``, an
            existing one is an error before any work: results are never replaced silently).
        progress: show a progress bar per sequence.
        onnx: an ONNX file from ``stcmot export``, run with ONNX Runtime instead of a
            checkpoint (its metadata holds the recipe).
        device: where the network runs: ``auto`` (CUDA when available, else the CPU),
            ``cpu``, ``cuda``, ``cuda:N``.
        precision: ``auto`` (what the device computes natively: bf16 on a GPU or a CPU with
            native bf16, else fp32), ``32``, ``bf16`` or ``16``; an ONNX graph runs in fp32.
        compile: ``torch.compile`` the backbone (PyTorch only; the first frame pays the
            compilation, :class:`stcmot.runtime.TorchModel`).
        bad_frames: every frame of an image folder or data set is checked before tracking
            (:func:`stcmot.data.sources.model_sources`): ``error`` refuses a bad one (missing,
            empty, cut off, undecodable, another size) in one line; ``skip`` tracks through
            bad frames without detections and counts them.
        trust: load a checkpoint that needs full unpickling (it runs any code the file
            carries; :func:`stcmot.checkpoints.trusted`).
        save_detections: also write the model's detections before tracking to this folder,
            ``<seq>.txt`` per sequence (VisDrone layout, id -1), which ``detections`` reads
            back: other trackers on the same boxes without running the model again.
        workers: track the sequences over this many processes (:mod:`stcmot.parallel`; the
            files equal one process's). Under ``torchrun`` each rank takes its share instead
            (``out`` is then required).

    Returns:
        The results folder, or None when nothing was tracked.

    Raises:
        StcmotError: neither or both of ``source`` and ``detections``, ``source`` without
            ``ckpt``, missing inputs, a ``model.*`` override, bad recipe keys.
    """
    from stcmot.checkpoints import trusted

    with trusted(trust):
        return _track(  # by keyword: twenty arguments cannot be given in the wrong order
            source=source, detections=detections, ckpt=ckpt, recipe=recipe, overrides=overrides,
            tracker=tracker, out=out, name=name, format=format, video=video, resume=resume,
            overwrite=overwrite, progress=progress, onnx=onnx, device=device, precision=precision,
            workers=workers, compile=compile, bad_frames=bad_frames,
            save_detections=save_detections,
        )  # fmt: skip


def _track(
    *, source, detections, ckpt, recipe, overrides, tracker, out, name, format, video, resume,
    overwrite, progress, onnx, device, precision, workers, compile, bad_frames, save_detections,
) -> Path | None:  # fmt: skip
    from stcmot.checkpoints import is_trusted
    from stcmot.parallel import check_workers, distributed_rank

    check_workers(workers)
    from stcmot.data.io import check_policy

    try:
        check_policy(bad_frames)
    except StcmotError as exc:
        raise StcmotError(exc.message, field="--bad-frames") from None
    if bool(source) == bool(detections):
        raise StcmotError(
            "stcmot track: give --source (a video, image folder or data set, with --ckpt) or --detections"
        )
    if ckpt and onnx:
        raise StcmotError("stcmot track: give --ckpt or --onnx, not both")
    model = onnx or ckpt
    if source and not model:
        raise StcmotError(
            "stcmot track: --source needs a trained model (--ckpt or --onnx); without one use "
            "--detections"
        )
    if detections and model:
        raise StcmotError(
            "stcmot track: --detections are tracked without a model; drop --ckpt/--onnx, or "
            "track the images with --source"
        )
    if save_detections is not None and not source:
        raise StcmotError(
            "stcmot track: --save-detections writes a model's detections: track --source with "
            "--ckpt or --onnx"
        )
    _refuse_unused_overrides(overrides, bool(model))  # before the model is loaded
    if video:  # a codec this OpenCV cannot write fails now, not after the tracking
        from stcmot.render import check_video_codec

        video = check_video_codec("auto" if video is True else str(video))
    rank = distributed_rank()
    if rank is not None and out is None:
        raise StcmotError(
            "stcmot track under torchrun: give --out (one results folder all ranks write to)"
        )
    from stcmot.live import check_live_options, is_live_source, live_name

    live = bool(source) and is_live_source(source)
    if live:  # a camera index or a stream URL: tracked as it arrives (stcmot.live)
        check_live_options(workers=workers, video=video, resume=resume, model=model)
        if save_detections is not None:
            raise StcmotError("--save-detections is for files and folders, not a live source")
        if rank is not None:
            raise StcmotError("a live source is one stream: track it without torchrun")
        sources = [Source(live_name(source), 0, None)]
    else:
        sources = (
            model_sources(source, bad_frames=bad_frames, progress=progress)
            if source
            else detection_sources(detections)
        )
    if rank is not None:  # torchrun: this rank's share of the sequences, in this process
        from stcmot.parallel import split_balanced

        share = split_balanced({s.name: s.num_frames for s in sources}, rank[1])[rank[0]]
        sources = [s for s in sources if s.name in share]
        print(f"stcmot: rank {rank[0]} of {rank[1]}: {len(sources)} sequence(s)", file=sys.stderr)
    net = None
    if model:
        from stcmot.runtime import open_model, resolve_device, resolve_inference_precision

        if onnx and not is_onnx_path(onnx):
            raise StcmotError("--onnx: expected an .onnx file from stcmot export", file=onnx)
        if workers > 1:  # the workers load it where they run; here only its recipe is read
            resolve_inference_precision(precision, resolve_device(device))
            net = open_model(
                model, device="cpu", precision="32" if not is_onnx_path(model) else "auto"
            )
        else:
            if rank is not None and str(device).lower() == "auto":
                import torch

                if torch.cuda.is_available():  # torchrun: one GPU per local rank
                    device = f"cuda:{rank[2] % torch.cuda.device_count()}"
            net = open_model(model, device=device, precision=precision, compile=compile)
        if net.recipe is None and not recipe and net.backend == "onnx":
            raise StcmotError(
                "this ONNX file has no stcmot metadata (exported by an older version): pass "
                "the recipe it was trained with (--recipe), or export it again",
                file=model,
            )
    elif device != "auto" or precision != "auto":
        raise StcmotError(
            "stcmot track: --device and --precision are for a model; --detections need none"
        )
    cfg = tracking_recipe(net, recipe, overrides, tracker=tracker)
    if out is None and resume:  # resume the newest run of this name, not a new folder
        from stcmot.runs import latest_run_dir

        run_name = name or cfg.run.name or cfg.name
        last = latest_run_dir(cfg.run.root, "track", run_name)
        if last is None or not (last / "results").is_dir():
            raise StcmotError(
                f"--resume: no earlier track run named {run_name!r} under "
                f"{Path(cfg.run.root) / 'track'}; pass --out with the results folder to resume"
            )
        out = last / "results"
        print(f"stcmot: resuming {out}", file=sys.stderr)
    if out is not None:  # before any tracking: a place to write, and nothing replaced unasked
        _check_out(Path(out), sources, resume=resume, overwrite=overwrite)
    if save_detections is not None:
        if out is not None and Path(save_detections).resolve() == Path(out).resolve():
            raise StcmotError(
                "--save-detections: give a folder of its own (the results in --out have the "
                "same file names)",
                file=save_detections,
            )
        _check_out(
            Path(save_detections),
            sources,
            resume=resume,
            overwrite=overwrite,
            what="--save-detections",
        )
    from omegaconf import OmegaConf

    from stcmot.runs import start_run

    made: list[Path] = []

    def make_folder() -> Path:  # the run folder is made once the first sequence is tracked
        made.append(Path(out) if out else start_run(cfg, "track", name) / "results")
        return made[0]

    resolved = OmegaConf.to_container(cfg, resolve=True)
    categories = categories_of(resolved) if net is not None else None
    if live:
        from stcmot.live import track_live

        folder = Path(out) if out else make_folder()
        track_live(
            source,
            build_tracker(resolved["tracker"]),
            net,
            folder / f"{sources[0].name}.txt",
            categories=categories,
            fmt=format,
            progress=progress,
        )
        return folder
    if workers > 1:
        return _track_in_workers(
            sources,
            workers,
            out=out,
            make_folder=make_folder,
            made=made,
            resume=resume,
            progress=progress,
            job_args=dict(
                source=None if source is None else str(source),
                detections=None if detections is None else str(detections),
                model=None if model is None else str(model),
                device=str(device),
                precision=str(precision),
                tracker=resolved["tracker"],
                decode=resolved["model"].get("decode") if net is not None else None,
                categories=None if categories is None else [int(c) for c in categories],
                imports=list(resolved.get("imports") or []),
                format=format,
                video=video,
                compile=compile,
                trust=is_trusted(),
                bad_frames=bad_frames,
                save_detections=None if save_detections is None else str(save_detections),
            ),
        )
    run_tracking(
        sources,
        resolved["tracker"],
        Path(out) if out else make_folder,
        net=net,
        categories=categories,
        fmt=format,
        resume=resume,
        progress=progress,
        video=video,
        save_detections=save_detections,
    )
    if out:
        return Path(out)
    return made[0] if made else None


def _track_in_workers(sources, workers, *, out, make_folder, made, resume, progress, job_args):
    """:func:`track`'s ``workers > 1`` path: the sequences still to do, over the workers."""
    from stcmot.parallel import Job, track_in_workers

    todo = []
    for src in sources:
        target = None if out is None else Path(out) / f"{src.name}.txt"
        if resume and target is not None and target.is_file():
            print(f"{src.name}: done already, skipped ({target})", file=sys.stderr)
        else:
            todo.append(src)
    if not todo:
        return Path(out) if out else None
    folder = Path(out) if out else make_folder()
    folder.mkdir(parents=True, exist_ok=True)
    for src in todo:  # what a killed run left half-written
        for stale in folder.glob(f".{src.name}.txt.*.tmp"):
            stale.unlink(missing_ok=True)
    sizes = {s.name: max(1, int(s.num_frames)) for s in todo}
    print(f"stcmot: tracking {len(todo)} sequence(s) over {workers} workers", file=sys.stderr)
    track_in_workers(Job(**job_args), list(sizes), sizes, folder, workers, progress)
    return folder
