"""Model throughput: streaming step vs the authors' two-pass forward vs the FairMOT baseline.

Usage::

    python benchmarks/model.py                          # quick CPU run (synthetic recipe)
    python benchmarks/model.py --recipe visdrone --full # DLA-34 (dcn off on CPU) at 608x1088 too
    python benchmarks/model.py --device cuda --full     # on a GPU (608x1088 by default there)
    python benchmarks/model.py --profile                # per-part cost of one streaming frame
    python benchmarks/model.py --channels-last --compile

What is timed, per input size, with random weights from the recipe's registry build
(``stcmot.build_model``), batch 1, ``inference_mode``, decode included in every mode:

- ``stream``: what ``STCMOTNet.step`` does per frame: one backbone pass, the plain hm / id of
  this frame kept as the next frame's state, the current heads with TEBM and TDRM, decode.
- ``two-pass``: what the authors' tracker does per frame: the full two-frame ``forward``
  (backbone on frames t-1 and t, in one batched call), decode.
- ``fairmot``: the same recipe with ``model.heads.tebm=null model.heads.tdrm=null`` (Table II
  row 1), one backbone pass and the four heads per frame, decode.

The modes run interleaved, round after round, in one process, so that machine noise hits them
alike; the table gives the median over rounds and the ratios are medians of per-round ratios.
Peak memory: on CPU the growth of ``ru_maxrss`` in a fresh subprocess per (mode, size), from
after the model and inputs are built to after the timed calls; on a GPU
``torch.cuda.max_memory_allocated`` above what was allocated before the call.

Training: one optimiser step (forward, the real ``STCMOTLoss`` on random targets, backward,
Adam) on a batch of frame pairs, with the batched two-frame backbone (``STCMOTNet.forward``)
against two separate backbone calls (t-1, then t) feeding the same heads.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import resource
import subprocess
import sys
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import (  # noqa: E402
    conditions,
    fmt_size,
    median,
    parse_size,
    parse_sizes,
    table,
    timed,
    verdict,
)

MODES = ("stream", "two-pass", "fairmot")
QUICK_SIZES = "160x288,320x576"
FULL_SIZE = (608, 1088)
STREAM_GOAL = 0.55  # streaming per-frame cost at most 0.55x the two-pass cost
OVERHEAD_GOAL = 0.15  # TEBM + TDRM add at most 15 % over the FairMOT baseline at 608x1088


# -- building --------------------------------------------------------------------------------
def recipe_overrides(args) -> list[str]:
    """The recipe overrides of this run: ``--override`` plus ``dcn=false`` for DLA on request."""
    from stcmot.config import TRAINING_PLUGINS, load_recipe

    overrides = list(args.override)
    cfg = load_recipe(args.recipe, overrides, plugins=TRAINING_PLUGINS, check_trainer=False)
    backbone = cfg.model.backbone
    name = backbone if isinstance(backbone, str) else backbone.get("name", "")
    if str(name).startswith("dla") and not args.dcn:
        overrides.append("model.backbone.dcn=false")  # torchvision's deform_conv2d is slow on CPU
    return overrides


def build_nets(args, device):
    """(STCMOT network, FairMOT network with the same backbone and shared weights), in eval."""
    import torch

    from stcmot import build_model

    overrides = recipe_overrides(args)
    torch.manual_seed(0)
    net = build_model(args.recipe, overrides)
    base = build_model(args.recipe, [*overrides, "model.heads.tebm=null", "model.heads.tdrm=null"])
    base.load_state_dict(net.state_dict(), strict=False)  # same backbone and head weights
    return net.to(device).eval(), base.to(device).eval(), overrides


def describe(net) -> str:
    bb = type(net.backbone).__name__
    body = getattr(net.backbone, "body", None)
    if body is not None:
        bb += f"({type(body).__name__})"
    if hasattr(net.backbone, "dcn"):
        bb += f", dcn={net.backbone.dcn}"
    n = sum(p.numel() for p in net.parameters()) / 1e6
    temporal = ", ".join(
        f"{k}={getattr(net, k).variant}" for k in ("tebm", "tdrm") if getattr(net, k) is not None
    )
    return f"{bb}, {n:.2f} M parameters, {temporal or 'no temporal heads'}"


# -- the three per-frame modes ---------------------------------------------------------------
def decode_outputs(net, cur):
    from stcmot.models.decode import decode

    return decode(cur["hm"], cur["wh"], cur["reg"], cur["id"], top_k=net.top_k)


def make_modes(net, base, frames):
    """Callables, one per mode, each processing the next frame of ``frames`` (alternating)."""
    state = {"prev": None, "i": 0}

    def next_frame():
        state["i"] += 1
        return frames[state["i"] % len(frames)]

    def stream():
        # STCMOTNet.step without the numpy letterbox and the CPU copy of the detections
        fm = net.backbone(next_frame())
        plain = net.previous_outputs(fm)
        cur = net.current_outputs(fm, plain if state["prev"] is None else state["prev"], plain)
        state["prev"] = plain
        return decode_outputs(net, cur)

    def two_pass():
        i = state["i"]
        state["i"] += 1
        _, cur = net(frames[i % len(frames)], frames[(i + 1) % len(frames)])
        return decode_outputs(net, cur)

    def fairmot():
        fm = base.backbone(next_frame())
        return decode_outputs(base, base.current_outputs(fm, {}))

    return {"stream": stream, "two-pass": two_pass, "fairmot": fairmot}


def random_frames(hw, device, n=2, channels_last=False):
    import torch

    g = torch.Generator().manual_seed(1)
    out = [torch.rand(1, 3, *hw, generator=g).to(device) for _ in range(n)]
    if channels_last:
        out = [x.contiguous(memory_format=torch.channels_last) for x in out]
    return out


def sync_of(device):
    import torch

    return torch.cuda.synchronize if str(device).startswith("cuda") else None


def interleaved(fns: dict, rounds: int, iters: int, warmup: int, sync) -> dict[str, list[float]]:
    """Seconds per call of each callable: ``warmup`` calls each, then ``rounds`` rounds in which
    every callable runs ``iters`` calls back to back."""
    for fn in fns.values():
        for _ in range(warmup):
            fn()
    out = {k: [] for k in fns}
    for _ in range(rounds):
        for k, fn in fns.items():
            out[k].append(timed(fn, iters, sync))
    return out


def ratio(a: list[float], b: list[float]) -> float:
    """Median of per-round ratios a / b."""
    return median([x / y for x, y in zip(a, b, strict=True)])


# -- peak memory -----------------------------------------------------------------------------
def _rss_peak_mb(reset: bool = False) -> float:
    """Peak resident set size of this process in MiB (Linux ``VmHWM``); ``reset`` first sets the
    high-water mark back to the current RSS (``/proc/self/clear_refs``, Linux >= 4.0), so that
    the build's own peak does not hide the inference's."""
    if reset:
        try:
            with open("/proc/self/clear_refs", "w") as fh:
                fh.write("5")
        except OSError:
            pass
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux


def child_memory(args) -> None:
    """Subprocess body: one (mode, size), prints ``CHILD {json}`` with the peak RSS growth."""
    import gc

    import torch

    torch.set_num_threads(args.threads or torch.get_num_threads())
    net, base, _ = build_nets(args, "cpu")
    hw = args.sizes[0]
    frames = random_frames(hw, "cpu")
    fn = make_modes(net, base, frames)[args.child]
    gc.collect()
    before = _rss_peak_mb(reset=True)
    with torch.inference_mode():
        for _ in range(3):
            fn()
    after = _rss_peak_mb()
    print("CHILD " + json.dumps({"before_mb": before, "growth_mb": after - before}))


def peak_memory_cpu(args, mode, hw) -> float | None:
    cmd = [
        sys.executable,
        str(Path(__file__).resolve()),
        "--child",
        mode,
        "--recipe",
        args.recipe,
        "--sizes",
        fmt_size(hw),
        "--threads",
        str(args.threads or 0),
    ]
    for o in args.override:
        cmd += ["--override", o]
    if args.dcn:
        cmd.append("--dcn")
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    for line in proc.stdout.splitlines():
        if line.startswith("CHILD "):
            return json.loads(line[6:])["growth_mb"]
    print(f"  (memory subprocess for {mode} {fmt_size(hw)} failed: {proc.stderr[-300:]})")
    return None


def peak_memory_cuda(fn, device) -> float:
    import torch

    torch.cuda.synchronize()
    torch.cuda.reset_peak_memory_stats(device)
    before = torch.cuda.memory_allocated(device)
    fn()
    torch.cuda.synchronize()
    return (torch.cuda.max_memory_allocated(device) - before) / 2**20


# -- inference table -------------------------------------------------------------------------
def inference(args, net, base, device) -> list[dict]:
    import torch

    sync = sync_of(device)
    results = []
    for hw in args.sizes:
        frames = random_frames(hw, device)
        fns = make_modes(net, base, frames)
        fns = {k: fns[k] for k in args.modes}
        with torch.inference_mode():
            times = interleaved(fns, args.repeats, args.iters, args.warmup, sync)
            mem = {}
            for k in fns:
                if args.no_memory:
                    mem[k] = None
                elif str(device).startswith("cuda"):
                    mem[k] = peak_memory_cuda(fns[k], device)
                else:
                    mem[k] = peak_memory_cpu(args, k, hw)
        results.append({"size": hw, "times": times, "memory": mem})
    return results


def print_inference(args, results) -> None:
    rows = []
    for r in results:
        t = r["times"]
        for k in t:
            ms = 1000 * median(t[k])
            rel_two = ratio(t[k], t["two-pass"]) if "two-pass" in t else None
            rel_base = ratio(t[k], t["fairmot"]) if "fairmot" in t else None
            rows.append(
                [
                    fmt_size(r["size"]),
                    k,
                    ms,
                    1000 * min(t[k]),
                    1000 / ms,
                    r["memory"][k],
                    rel_two,
                    rel_base,
                ]
            )
    headers = [
        "input",
        "mode",
        "ms/frame",
        "min ms",
        "frames/s",
        "peak mem MB",
        "x two-pass",
        "x fairmot",
    ]
    print(table(headers, rows, "## Inference, batch 1 (median over rounds)"))
    print("\nGoals:")
    for r in results:
        t = r["times"]
        size = fmt_size(r["size"])
        if "stream" in t and "two-pass" in t:
            v = ratio(t["stream"], t["two-pass"])
            print(
                f"- {size}: stream / two-pass = {v:.3f} (goal <= {STREAM_GOAL}): "
                f"{verdict(v <= STREAM_GOAL)}"
            )
        if "stream" in t and "fairmot" in t:
            v = ratio(t["stream"], t["fairmot"]) - 1
            full = tuple(r["size"]) == FULL_SIZE
            tag = verdict(v <= OVERHEAD_GOAL) if full else "(goal applies at 608x1088)"
            print(
                f"- {size}: TEBM+TDRM overhead over FairMOT = {100 * v:+.1f} % "
                f"(goal <= {100 * OVERHEAD_GOAL:.0f} % at 608x1088): {tag}"
            )


# -- per-part profile of one streaming frame -------------------------------------------------
def frame_parts(net, x) -> dict:
    """Callables for the parts of one streaming frame, each on its real (precomputed) inputs."""
    import torch

    from stcmot.ops import correlate, pick_up

    fm = net.backbone(x)
    prev = {k: v.clone() for k, v in net.previous_outputs(fm).items()}  # frame t-1's state
    cur_id = net.reid(fm)
    boosted = net.tebm(prev["id"], cur_id) if net.tebm is not None else cur_id
    cur = {"hm": prev["hm"], "wh": net.det.wh(fm), "reg": net.det.reg(fm), "id": boosted}
    parts = {
        "backbone (body + neck)": lambda: net.backbone(x),
        "hm head, plain (state for t+1)": lambda: net.det.heatmap(fm),
        "id head, plain (state for t+1)": lambda: net.reid(fm),
        "wh + reg heads": lambda: (net.det.wh(fm), net.det.reg(fm)),
        "decode (NMS, top-K, gather)": lambda: decode_outputs(net, cur),
    }
    if net.tebm is not None:
        parts["TEBM"] = lambda: net.tebm(prev["id"], cur_id)
    tdrm = net.tdrm
    if tdrm is not None:
        picks = pick_up(prev["hm"], prev["id"], tdrm.top_k)
        m = correlate(picks.embeddings, boosted, transpose=tdrm.variant == "paper")
        m_hat = tdrm.conv(tdrm.SAAN(m))
        fused = torch.cat((m_hat, fm) if tdrm.variant == "official" else (fm, m_hat), dim=1)
        refined = tdrm.c_attention(fused)
        parts["TDRM pick-up (NMS + top-K + gather)"] = lambda: pick_up(
            prev["hm"], prev["id"], tdrm.top_k
        )
        parts["TDRM correlation (one bmm)"] = lambda: correlate(
            picks.embeddings, boosted, transpose=tdrm.variant == "paper"
        )
        parts["TDRM MAX-CSAM"] = lambda: tdrm.SAAN(m)
        parts["TDRM 1x1 K->32 + concat + psi"] = lambda: tdrm.c_attention(
            torch.cat((tdrm.conv(m), fm), dim=1)
        )
        if not tdrm.outputs_heatmap:
            parts["hm head on the TDRM map"] = lambda: net.det.heatmap(refined)
    return parts


def profile(args, net, base, device) -> None:
    """Median time of each part of a streaming frame, next to the whole frame of both nets."""
    import torch

    sync = sync_of(device)
    for hw in args.sizes:
        x = random_frames(hw, device, n=1)[0]
        with torch.inference_mode():
            parts = frame_parts(net, x)
            fns = make_modes(net, base, [x, x])
            parts["stream (whole frame)"] = fns["stream"]
            parts["fairmot (whole frame)"] = fns["fairmot"]
            times = interleaved(parts, args.repeats, args.iters, args.warmup, sync)
        total = median(times["stream (whole frame)"])
        base_ms = median(times["fairmot (whole frame)"])
        rows = [
            [k, 1000 * median(v), 100 * median(v) / total, 100 * median(v) / base_ms]
            for k, v in times.items()
        ]
        print(
            table(
                ["part", "ms", "% of stream", "% of fairmot"],
                rows,
                f"## Profile of one streaming frame at {fmt_size(hw)} (parts timed alone)",
            )
        )


# -- channels-last and torch.compile ---------------------------------------------------------
def options(args, net, base, device) -> None:
    import torch

    sync = sync_of(device)
    rows = []
    hw = args.sizes[0] if args.option_size is None else args.option_size
    with torch.inference_mode():
        if args.channels_last:
            net_cl = copy.deepcopy(net).to(memory_format=torch.channels_last)
            base_cl = copy.deepcopy(base).to(memory_format=torch.channels_last)
            eager = make_modes(net, base, random_frames(hw, device))
            cl = make_modes(net_cl, base_cl, random_frames(hw, device, channels_last=True))
            for k in ("stream", "fairmot"):
                t = interleaved(
                    {"eager": eager[k], "cl": cl[k]}, args.repeats, args.iters, args.warmup, sync
                )
                rows.append(
                    [
                        fmt_size(hw),
                        k,
                        "channels_last",
                        1000 * median(t["eager"]),
                        1000 * median(t["cl"]),
                        ratio(t["eager"], t["cl"]),
                        "-",
                    ]
                )
    if args.compile:
        rows += compile_rows(args, net, hw, device, sync)
    if rows:
        print(
            table(
                ["input", "mode", "option", "eager ms", "option ms", "speed-up", "first call s"],
                rows,
                "## Options (same process, interleaved with eager)",
            )
        )
        print("(speed-up > 1: the option is faster; a 'first call' is the compile time)")


def compile_rows(args, net, hw, device, sync) -> list[list]:
    """torch.compile of the streaming frame function (backbone + heads + TEBM + TDRM)."""
    import time

    import torch

    def frame(x, prev_hm, prev_id):
        fm = net.backbone(x)
        plain = net.previous_outputs(fm)
        cur = net.current_outputs(fm, {"hm": prev_hm, "id": prev_id}, plain)
        return plain["hm"], plain["id"], cur["hm"], cur["wh"], cur["reg"], cur["id"]

    x = random_frames(hw, device, n=1)[0]
    with torch.inference_mode():
        fm = net.backbone(x)
        prev_hm, prev_id = net.det.heatmap(fm), net.reid(fm)
    rows = []
    variants = [("compile", False), ("compile+freezing", True)]
    for label, freezing in variants:
        import torch._inductor.config as inductor_config

        torch._dynamo.reset()
        inductor_config.freezing = freezing
        compiled = torch.compile(frame)
        try:
            with torch.no_grad():
                start = time.perf_counter()
                compiled(x, prev_hm, prev_id)
                if sync:
                    sync()
                first = time.perf_counter() - start
                t = interleaved(
                    {
                        "eager": lambda: frame(x, prev_hm, prev_id),
                        "c": lambda c=compiled: c(x, prev_hm, prev_id),
                    },
                    args.repeats,
                    args.iters,
                    args.warmup,
                    sync,
                )
                ref, got = frame(x, prev_hm, prev_id), compiled(x, prev_hm, prev_id)
                err = max(float((a - b).abs().max()) for a, b in zip(ref, got, strict=True))
            rows.append(
                [
                    fmt_size(hw),
                    "stream (no decode)",
                    f"{label} (max abs diff {err:.1e})",
                    1000 * median(t["eager"]),
                    1000 * median(t["c"]),
                    ratio(t["eager"], t["c"]),
                    first,
                ]
            )
        except Exception as exc:  # report compile failures instead of crashing the benchmark
            msg = f"{type(exc).__name__}: {str(exc).splitlines()[0][:80]}"
            rows.append([fmt_size(hw), "stream", f"{label} FAILED ({msg})", "-", "-", "-", "-"])
        finally:
            inductor_config.freezing = False
    return rows


# -- training step ---------------------------------------------------------------------------
def random_batch(hw, batch, num_classes, device, seed=0):
    """A batch of frame pairs with random boxes and their real CenterNet targets."""
    import numpy as np
    import torch

    from stcmot.data.targets import build_targets

    rng = np.random.default_rng(seed)
    h, w = hw

    def frame():
        n = 30
        xy = rng.uniform(0, 1, (n, 2)) * [w - 40, h - 40]
        wh = rng.uniform(8, 40, (n, 2))
        boxes = np.concatenate([xy, xy + wh], axis=1)
        t = build_targets(
            boxes,
            rng.integers(0, num_classes, n),
            rng.integers(0, 20, n),
            num_classes=num_classes,
            input_size=hw,
            max_objects=64,
        )
        d = {k: torch.from_numpy(np.ascontiguousarray(getattr(t, k))) for k in ("hm", "wh")}
        d.update({k: torch.from_numpy(getattr(t, k)) for k in ("reg", "ind", "mask", "ids")})
        d["cls"] = torch.from_numpy(t.cls)
        d["ignore"] = torch.from_numpy(t.ignore)
        return d

    def frames():
        items = [frame() for _ in range(batch)]
        out = {k: torch.stack([it[k] for it in items]).to(device) for k in items[0]}
        out["image"] = torch.rand(batch, 3, h, w, generator=torch.Generator().manual_seed(seed))
        out["image"] = out["image"].to(device)
        return out

    return {"prev": frames(), "cur": frames()}


def training(args, net, device) -> None:
    import torch

    from stcmot.losses import STCMOTLoss

    sync = sync_of(device)
    net = copy.deepcopy(net).train()
    num_classes, dim = int(net.det.num_classes), int(net.reid.dim)
    loss_fn = STCMOTLoss([20] * num_classes, dim).to(device)
    opt = torch.optim.Adam([*net.parameters(), *loss_fn.parameters()], lr=1e-5)
    hw, b = args.train_size, args.train_batch
    batch = random_batch(hw, b, num_classes, device)

    def separate(prev_images, cur_images):
        fm_prev = net.backbone(prev_images)
        fm_cur = net.backbone(cur_images)
        prev = net.previous_outputs(fm_prev)
        return prev, net.current_outputs(fm_cur, prev)

    def step(forward):
        def run():
            opt.zero_grad(set_to_none=True)
            prev_out, cur_out = forward(batch["prev"]["image"], batch["cur"]["image"])
            loss, _ = loss_fn(prev_out, cur_out, batch)
            loss.backward()
            opt.step()

        return run

    fns = {
        "batched (one backbone call, 2B images)": step(net),
        "separate (two calls)": step(separate),
    }
    t = interleaved(fns, args.repeats, 1, args.warmup, sync)
    rows = []
    ref = t["batched (one backbone call, 2B images)"]
    for k, v in t.items():
        rows.append([fmt_size(hw), b, k, 1000 * median(v), b / median(v), ratio(ref, v)])
    print(
        table(
            ["input", "pairs/step", "backbone", "ms/step", "pairs/s", "speed vs batched"],
            rows,
            "## Training step (forward + STCMOTLoss + backward + Adam), train mode",
        )
    )
    print("(speed vs batched < 1: slower than the batched backbone; BatchNorm statistics differ")
    print(" between the two: the batched call normalises over both frames together)")


# -- main ------------------------------------------------------------------------------------
def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--recipe", default="synthetic", help="bundled recipe or path (synthetic)")
    p.add_argument(
        "--override", action="append", default=[], help="recipe override KEY=VALUE (repeatable)"
    )
    p.add_argument("--dcn", action="store_true", help="keep DLA's deformable convs (slow on CPU)")
    p.add_argument("--device", default="cpu", help="cpu or cuda[:N]")
    p.add_argument("--sizes", type=parse_sizes, default=None, help=f"HxW list ({QUICK_SIZES})")
    p.add_argument("--full", action="store_true", help="add 608x1088 to the sizes")
    p.add_argument("--modes", default=",".join(MODES), help="subset of stream,two-pass,fairmot")
    p.add_argument("--repeats", type=int, default=5, help="timed rounds per mode (5)")
    p.add_argument("--iters", type=int, default=2, help="calls per round (2)")
    p.add_argument("--warmup", type=int, default=2, help="untimed calls per mode first (2)")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads (torch default)")
    p.add_argument("--no-memory", action="store_true", help="skip the peak-memory subprocesses")
    p.add_argument("--profile", action="store_true", help="per-part cost of a streaming frame")
    p.add_argument("--channels-last", action="store_true", help="measure channels_last")
    p.add_argument("--compile", action="store_true", help="measure torch.compile (minutes on CPU)")
    p.add_argument("--option-size", type=parse_size, default=None, help="size for the options")
    p.add_argument("--no-train", action="store_true", help="skip the training-step table")
    p.add_argument("--train-size", type=parse_size, default=(160, 288), help="HxW (160x288)")
    p.add_argument("--train-batch", type=int, default=2, help="pairs per step (2)")
    p.add_argument("--child", choices=MODES, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    cuda = args.device.startswith("cuda")
    if args.sizes is None:
        args.sizes = [FULL_SIZE] if cuda else parse_sizes(QUICK_SIZES)
    if args.full and FULL_SIZE not in args.sizes:
        args.sizes.append(FULL_SIZE)
    args.modes = [m for m in args.modes.split(",") if m]
    bad = set(args.modes) - set(MODES)
    if bad:
        p.error(f"unknown modes {sorted(bad)}; choose from {', '.join(MODES)}")
    if args.threads == 0:
        args.threads = None
    return args


def main(argv=None) -> None:
    args = parse_args(argv)
    if args.child:
        child_memory(args)
        return
    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        sys.exit("CUDA is not available on this machine; run with --device cpu")
    net, base, overrides = build_nets(args, device)
    print(conditions(args.device, torch.get_num_threads()))
    print(f"# torch {torch.__version__}; recipe {args.recipe} {' '.join(overrides)}")
    print(f"# network: {describe(net)}")
    print(
        f"# {args.repeats} rounds x {args.iters} calls per mode after {args.warmup} warm-up calls"
    )
    print_inference(args, inference(args, net, base, device))
    if args.profile:
        profile(args, net, base, device)
    if args.channels_last or args.compile:
        options(args, net, base, device)
    if not args.no_train:
        training(args, net, device)


if __name__ == "__main__":
    main()
