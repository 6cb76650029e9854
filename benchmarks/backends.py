"""Tracking backends side by side: frames/s of the streaming step, and what each does to tracks.

Usage::

    python benchmarks/backends.py                        # synthetic recipe + DLA-34 at 608x1088
    python benchmarks/backends.py --configs synthetic    # the small one only (seconds)
    python benchmarks/backends.py --ckpt runs/fit/synthetic/checkpoints/best.ckpt \\
        --data data/synthetic-test                       # + tracks of each backend, scored
    python benchmarks/backends.py --device cuda          # on a GPU

**Speed.** The backends are the streaming models ``stcmot track`` can run
(:mod:`stcmot.runtime`): PyTorch eager in fp32, PyTorch with bf16 autocast (and fp16 on a
GPU), with ``--compile`` both again with the backbone ``torch.compile``'d (inductor, weights
frozen; ``stcmot track --compile``), and ONNX Runtime with the graph ``stcmot export``
writes. Each is timed on the whole
streaming step (letterbox, network, decode, undoing the letterbox: what tracking pays per
frame), batch 1, with random weights from the recipe's registry build, on a frame of the
input size. The backends run interleaved, round after round, in one process, so that machine
noise hits them alike; the table gives the median over rounds and the ratio to eager fp32 is
the median of per-round ratios. Every backend runs on the same torch thread count (ONNX
Runtime gets ``torch.get_num_threads()`` intra-op threads).

Configs: ``synthetic`` (the bundled synthetic recipe at its input size) and ``dla34``
(``visdrone``, DLA-34 with ``dcn: false``, which ONNX can export, at 608x1088).

**Tracks.** With ``--ckpt`` and ``--data``, the data set is tracked with each backend (the
checkpoint's recipe, tracker and decode), every result scored with the checkpoint's protocol;
the table gives MOTA / IDF1, their differences to fp32, and how many result files are
identical to fp32's byte for byte.

**Workers.** With ``--workers``, a synthetic set (4 sequences x ``--workers-frames``
frames, default 96, 512x320) is
tracked by the synthetic recipe's network (``--ckpt`` when given, else its untrained export
through ONNX Runtime) in one process on every CPU, over ``--workers`` processes of
``cpus / workers`` threads each (``stcmot track --workers``), and in one process on that
thread count; the table gives the wall time of each (worker start-up and model loading
included) and whether the workers' files equal the one process's at the same threads.

Writes ``--json`` (default ``benchmarks/results/backends/<date>.json``) after each part.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import conditions, fmt_size, median, table, write_json  # noqa: E402

CONFIGS = {
    "synthetic": ("synthetic", [], None),
    "dla34": ("visdrone", ["model.backbone.dcn=false", "model.backbone.weights=null"], (608, 1088)),
}


def backends(device: str, compiled: bool = False) -> list[tuple[str, str, bool]]:
    """(name, precision, compiled) of each PyTorch backend on ``device``, then ONNX Runtime."""
    rows = [("torch fp32", "32", False), ("torch bf16", "bf16", False)]
    if device.startswith("cuda"):
        rows.append(("torch fp16", "16", False))
    if compiled:
        rows += [(f"{n} compiled", p, True) for n, p, _ in list(rows)]
    try:
        import onnx  # noqa: F401
        import onnxruntime  # noqa: F401
    except ImportError:  # a machine without the export extra: the PyTorch rows only
        print("# onnx / onnxruntime not installed: no onnxruntime row", file=sys.stderr)
        return rows
    return rows + [("onnxruntime", "onnx", False)]


def build(config: str, device: str, tmp: Path, compiled: bool = False):
    """The streaming models of one config: ``{name: model}`` and the input size."""
    import torch

    import stcmot
    from stcmot.export import export_onnx
    from stcmot.runtime import OnnxModel, TorchModel

    recipe, overrides, size = CONFIGS[config]
    if size is not None:
        overrides = [*overrides, f"data.input_size=[{size[0]},{size[1]}]"]
    models = {}
    for name, precision, compile in backends(device, compiled):
        torch.manual_seed(0)
        net = stcmot.build_model(recipe, overrides).eval()
        if precision == "onnx":
            path = export_onnx(net, tmp / f"{config}.onnx")
            models[name] = OnnxModel(path, device=device)
        else:
            models[name] = TorchModel(net, device=device, precision=precision, compile=compile)
    return models, net.input_size


def time_config(
    config: str, device: str, rounds: int, frames: int, tmp: Path, compiled: bool = False
) -> list[dict]:
    import numpy as np
    import torch

    models, (h, w) = build(config, device, tmp, compiled)
    rng = np.random.default_rng(0)
    clip = [rng.integers(0, 255, (h, w, 3), dtype=np.uint8) for _ in range(frames)]
    sync = torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)
    compile_seconds = {}
    for name, m in models.items():  # warm-up: allocate, pick kernels, compile, build the state
        m.reset()
        start = time.perf_counter()
        for f in clip[:2]:
            m.step(f)
        compile_seconds[name] = time.perf_counter() - start
    seconds: dict[str, list[float]] = {name: [] for name in models}
    for _ in range(rounds):
        for name, m in models.items():
            m.reset()
            sync()
            start = time.perf_counter()
            for f in clip:
                m.step(f)
            sync()
            seconds[name].append((time.perf_counter() - start) / len(clip))
    base = seconds["torch fp32"]
    rows = []
    for name, m in models.items():
        ratios = [b / s for b, s in zip(base, seconds[name], strict=True)]
        rows.append(
            {
                "config": config,
                "input": fmt_size((h, w)),
                "backend": name,
                "runs": m.describe(),
                "ms_per_frame": 1000 * median(seconds[name]),
                "frames_per_s": 1.0 / median(seconds[name]),
                "vs_eager_fp32": median(ratios),
                "warmup_seconds": compile_seconds[name],
            }
        )
    return rows


def track_with_each(ckpt: str, data: str, device: str, tmp: Path) -> list[dict]:
    """Track ``data`` with every backend; score each; compare files with fp32's."""
    from omegaconf import OmegaConf

    from stcmot.eval import evaluate
    from stcmot.export import export_onnx
    from stcmot.models import load_model
    from stcmot.track import track

    onnx_path = export_onnx(load_model(ckpt, device="cpu"), tmp / "ckpt.onnx")
    protocol = OmegaConf.load(Path(ckpt).parents[1] / "config.yaml").eval.protocol
    rows, reference = [], None
    for name, precision, _ in backends(device):
        out = tmp / name.replace(" ", "-")
        start = time.perf_counter()
        if precision == "onnx":
            track(data, onnx=onnx_path, device=device, out=out, progress=False)
        else:
            track(data, ckpt=ckpt, device=device, precision=precision, out=out, progress=False)
        seconds = time.perf_counter() - start
        files = {p.name: p.read_bytes() for p in sorted(out.glob("*.txt"))}
        if reference is None:
            reference = files
        res = evaluate(data, out, protocol).overall
        same = sum(files.get(k) == v for k, v in reference.items())
        rows.append(
            {
                "backend": name,
                "MOTA": res.mota,
                "IDF1": res.idf1,
                "identical_files": f"{same}/{len(reference)}",
                "seconds": seconds,
            }
        )
    for r in rows:
        r["dMOTA"] = r["MOTA"] - rows[0]["MOTA"]
        r["dIDF1"] = r["IDF1"] - rows[0]["IDF1"]
    return rows


def workers_check(ckpt: str | None, workers: int, tmp: Path, frames: int = 96) -> list[dict]:
    """Wall time of one process on every CPU against ``workers`` processes (whole runs)."""
    import torch
    from omegaconf import OmegaConf

    import stcmot
    from stcmot.export import export_onnx
    from stcmot.synth import SynthConfig, synthesize
    from stcmot.track import track

    data = tmp / "workers-data"
    synthesize(data, SynthConfig(sequences=4, frames=frames, size=(512, 320), seed=9))
    if ckpt:
        model = {"ckpt": ckpt, "precision": "32"}
    else:
        torch.manual_seed(0)
        net = stcmot.build_model("synthetic").eval()
        recipe = stcmot.load_recipe("synthetic", check_trainer=False)
        net.recipe = OmegaConf.to_container(recipe, resolve=True)
        model = {"onnx": export_onnx(net, tmp / "workers.onnx")}
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    each = max(1, cpus // workers)
    runs = {}
    # (processes, threads each): one process on every CPU, the workers, and one process on
    # the workers' thread count (the files the workers must equal: more threads can round
    # some convolutions differently)
    for n, threads in ((1, cpus), (workers, each), (1, each)):
        out = tmp / f"workers-{n}x{threads}"
        before = torch.get_num_threads()
        old_env = os.environ.get("OMP_NUM_THREADS")
        os.environ["OMP_NUM_THREADS"] = str(threads)  # what the spawned workers read
        if n == 1:
            torch.set_num_threads(threads)
        start = time.perf_counter()
        try:
            track(data, out=out, progress=False, workers=n, device="cpu", **model)
        finally:
            torch.set_num_threads(before)
            if old_env is None:
                os.environ.pop("OMP_NUM_THREADS", None)
            else:
                os.environ["OMP_NUM_THREADS"] = old_env
        seconds = time.perf_counter() - start
        files = {p.name: p.read_bytes() for p in sorted(out.glob("*.txt"))}
        runs[(n, threads)] = (seconds, files)
    base = runs[(1, cpus)][0]
    return [
        {
            "processes": n,
            "threads_each": threads,
            "seconds": seconds,
            "frames_per_s": 4 * frames / seconds,
            "speedup": base / seconds,
            "same_files": files == runs[(1, threads)][1] if (1, threads) in runs else None,
        }
        for (n, threads), (seconds, files) in runs.items()
    ]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--configs", default="synthetic,dla34", help="synthetic, dla34 (none: no speed table)"
    )
    parser.add_argument("--device", default="cpu", help="cpu, cuda, cuda:N")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--frames", type=int, default=None, help="frames per round (8; dla34 3)")
    parser.add_argument("--ckpt", help="a trained checkpoint: also compare the tracks")
    parser.add_argument("--data", help="the data set its tracks are scored on (with --ckpt)")
    parser.add_argument(
        "--compile", action="store_true", help="also the torch.compile'd (frozen) backbones"
    )
    parser.add_argument(
        "--workers", type=int, default=0, help="also time N worker processes against one"
    )
    parser.add_argument("--workers-frames", type=int, default=96, help="frames per sequence")
    parser.add_argument("--json", type=Path, help="output (benchmarks/results/backends/...)")
    args = parser.parse_args(argv)
    import torch

    configs = [c.strip() for c in args.configs.split(",") if c.strip() not in ("", "none")]
    unknown = [c for c in configs if c not in CONFIGS]
    if unknown or (args.data and not args.ckpt):
        parser.error(f"unknown config {unknown}" if unknown else "--data needs --ckpt")
    out = (
        args.json
        or Path(__file__).parent / "results" / "backends" / f"{time.strftime('%Y-%m-%d')}.json"
    )
    doc = {
        "conditions": conditions(args.device, torch.get_num_threads()),
        "speed": [],
        "tracks": [],
    }
    print(doc["conditions"])
    with tempfile.TemporaryDirectory() as tmp:
        for config in configs:
            frames = args.frames or (3 if config == "dla34" else 8)
            doc["speed"] += time_config(
                config, args.device, args.rounds, frames, Path(tmp), args.compile
            )
            write_json(out, doc)
        print(
            table(
                ["config", "input", "backend", "ms/frame", "frames/s", "x eager fp32", "warm-up s"],
                [
                    [
                        r["config"],
                        r["input"],
                        r["backend"],
                        r["ms_per_frame"],
                        r["frames_per_s"],
                        r["vs_eager_fp32"],
                        r["warmup_seconds"],
                    ]
                    for r in doc["speed"]
                ],
                title="Streaming step per backend (median of rounds)",
            )
        )
        if args.ckpt and args.data:
            doc["tracks"] = track_with_each(args.ckpt, args.data, args.device, Path(tmp))
            doc["tracks_of"] = {"ckpt": args.ckpt, "data": args.data}
            write_json(out, doc)
            print(
                table(
                    ["backend", "MOTA", "IDF1", "dMOTA", "dIDF1", "files = fp32's", "seconds"],
                    [
                        [
                            r["backend"],
                            r["MOTA"],
                            r["IDF1"],
                            r["dMOTA"],
                            r["dIDF1"],
                            r["identical_files"],
                            r["seconds"],
                        ]
                        for r in doc["tracks"]
                    ],
                    title=f"Tracks of {args.ckpt} on {args.data} per backend",
                )
            )
        if args.workers > 1:
            doc["workers"] = workers_check(args.ckpt, args.workers, Path(tmp), args.workers_frames)
            write_json(out, doc)
            print(
                table(
                    [
                        "processes",
                        "threads each",
                        "seconds",
                        "frames/s",
                        "x one process",
                        "files = 1 process at these threads",
                    ],
                    [
                        [
                            r["processes"],
                            r["threads_each"],
                            r["seconds"],
                            r["frames_per_s"],
                            r["speedup"],
                            r["same_files"],
                        ]
                        for r in doc["workers"]
                    ],
                    title="One process against worker processes (stcmot track --workers)",
                )
            )
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
