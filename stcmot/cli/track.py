"""``stcmot track``: arguments only; the policy and the run are :func:`stcmot.track.track`."""

from __future__ import annotations

import argparse

__all__ = ["add_cli_arguments", "run_cli"]


def add_cli_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``stcmot track`` options."""
    parser.add_argument("--recipe", "-r", help="recipe (defaults to the checkpoint's own)")
    parser.add_argument(
        "overrides", nargs="*", metavar="key=value", help="recipe/tracker overrides"
    )
    parser.add_argument(
        "--ckpt",
        "--checkpoint",
        dest="ckpt",
        help="trained checkpoint (last.ckpt, a .safetensors model file) or demo: the model "
        "shipped with stcmot",
    )
    parser.add_argument(
        "--onnx", help="ONNX file from stcmot export, run with ONNX Runtime (instead of --ckpt)"
    )
    parser.add_argument(
        "--device",
        default="auto",
        help="where the network runs: auto (CUDA when available, else cpu), cpu, cuda, cuda:N",
    )
    parser.add_argument(
        "--precision",
        default="auto",
        choices=("auto", "32", "bf16", "16"),
        help="inference precision (auto: what the device computes natively; ONNX: 32)",
    )
    parser.add_argument(
        "--compile",
        action="store_true",
        help="torch.compile the backbone (PyTorch; the first frame pays the compilation)",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=1,
        help="track the sequences over N processes (files equal one process's)",
    )
    parser.add_argument(
        "--source",
        help="video file, image folder or data set root; or live: a camera index (0) or a "
        "stream URL (rtsp://, http://, ...)",
    )
    parser.add_argument(
        "--detections", help="MOTChallenge det.txt file or folder (no model needed)"
    )
    parser.add_argument(
        "--bad-frames",
        default="error",
        choices=("error", "skip"),
        help="a frame of a folder or data set that is missing, cut off or undecodable (all "
        "are checked before tracking): error refuses it, skip tracks through it without "
        "detections",
    )
    parser.add_argument("--tracker", help="tracker name (default: the recipe's)")
    parser.add_argument("--out", help="folder for <seq>.txt results (default: a new run folder)")
    parser.add_argument("--format", choices=("visdrone", "mot"), default="visdrone")
    parser.add_argument(
        "--video",
        action="store_true",
        help="also write <seq>.mp4 (boxes, ids, trails), <seq>_strip.png and <seq>_embeddings.png",
    )
    parser.add_argument(
        "--video-codec",
        choices=("auto", "h264", "vp9", "mp4v"),
        help="the video's codec (implies --video): auto (default) takes H.264, else VP9 (both "
        "play in browsers), else mp4v (MPEG-4 Part 2: fastest to write, not for browsers)",
    )
    parser.add_argument(
        "--save-detections",
        metavar="FOLDER",
        help="also write the model's detections before tracking, <seq>.txt per sequence, "
        "which --detections reads back (other trackers on the same boxes, no model)",
    )
    parser.add_argument(
        "--resume", action="store_true", help="skip sequences whose results are complete"
    )
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace result files that exist in --out (default: refuse before any work)",
    )
    parser.add_argument("--name", help="run name when --out is not given (default: the recipe's)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run_cli(args: argparse.Namespace) -> int:
    """Track (:func:`stcmot.track.track`) and print the results folder; returns 0."""
    from stcmot import track

    folder = track.track(
        args.source,
        detections=args.detections,
        ckpt=args.ckpt,
        onnx=args.onnx,
        device=args.device,
        precision=args.precision,
        workers=args.workers,
        compile=args.compile,
        recipe=args.recipe,
        overrides=args.overrides,
        tracker=args.tracker,
        out=args.out,
        name=args.name,
        format=args.format,
        video=args.video_codec or args.video,
        resume=args.resume,
        overwrite=args.overwrite,
        progress=not args.no_progress,
        bad_frames=args.bad_frames,
        save_detections=args.save_detections,
    )
    print(f"results: {args.out or (folder or 'nothing tracked')}")
    return 0
