"""Why does a temporal head help or not? Inference-time interventions on the ablation's
trained checkpoints, and what the heads compute on the unseen test sets.

For every trained run of ``benchmarks/ablation.py``, the run's ``last.ckpt`` tracks the fixed
test sets once as trained and, for the arms with a TEBM or a TDRM, once under each intervention
that removes one part of the temporal machinery, all else equal (same weights, same tracker,
same frames):

    no temporal      every frame is its own previous frame (TEBM and TDRM see no frame t-1,
                     as on the first frame of a video)
    descriptor off   TEBM's channel descriptor W_s = 0, so ID-hat_t = psi(ID_t)  (TEBM only)
    correlation off  TDRM's correlation branch M-hat = 0, so the refinement sees only FM_t
                     (TDRM only)
    tdrm bypassed    the plain heatmap of FM_t (the head frame t-1 uses) instead of TDRM's
                     refinement (TDRM only)

Besides the tracking scores, every pass measures the embeddings and the detections themselves:
``ReID-NN`` is the share of ground-truth objects (seen in two consecutive frames) whose nearest
previous-frame object by cosine, embeddings read at the GT box centres, is itself (free of
detection errors); ``AP50`` is the detections' COCO AP at IoU 0.5 over every score threshold
(free of the tracker's thresholds).

The paired difference (intervention - as trained, same checkpoint) says how much the trained
network relies on that part; over the seeds it gets a mean and a 95 % t interval like the
ablation table. A part whose removal changes nothing has learned to be ignored.

While it tracks as trained it records what the heads compute, per frame:

- TEBM: the descriptor W_s (its mean magnitude, how much it varies from frame to frame and from
  channel to channel), the boost ``||ID_t * W_s|| / ||ID_t||``, and for the official variant
  the descriptor BatchNorm's normalised input z at inference (running statistics) against the
  same input normalised as in training with the recipe's batch of 2 (batch statistics over 2
  samples are exactly +-1 whenever the two differ, so in training W_s is gamma * sign + beta).
- TDRM: how many of the K picks of frame t-1 score above the detection threshold (the rest are
  background), the share of MAX-CSAM's channel and spatial gates that are saturated (sigmoid
  below 0.01 or above 0.99), and how much the correlation branch moves the refinement's
  output (``||psi([M-hat, FM]) - psi([0, FM])|| / ||psi([M-hat, FM])||``).

Usage::

    python benchmarks/ablation_probe.py --runs /work/abl-runs            # every trained run
    python benchmarks/ablation_probe.py --runs /work/abl-runs --arms tebm --seeds 1
    python benchmarks/ablation_probe.py --report                         # only the tables

One JSON per run goes to ``<results>/<schedule>/probe/<arm>-seed<N>.json`` (a run whose JSON
exists is skipped). docs/ablation.md reads the tables.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import ablation  # noqa: E402
from _common import conditions, cpu_model, table  # noqa: E402

PROBED_ARMS = tuple(ablation.ARMS)  # fairmot: as trained only (ReID-NN, AP50)
SCORES = ("MOTA", "IDF1", "HOTA", "DetA", "AssA", "IDSW", "Recall", "Precision")
DELTAS = ("MOTA", "IDF1", "HOTA", "DetA", "AssA", "IDSW", "ReID-NN", "AP50")
SATURATED_LOGIT = math.log(99.0)  # |logit| above this: sigmoid < 0.01 or > 0.99


INTERVENTIONS = ("as trained", "no temporal", "descriptor off", "correlation off", "tdrm bypassed")


def interventions_of(net) -> list[str]:
    """The interventions that apply to ``net``, in :data:`INTERVENTIONS` order."""
    applies = {
        "as trained": True,
        "no temporal": net.tebm is not None or net.tdrm is not None,
        "descriptor off": net.tebm is not None and net.tebm.W is not None,
        "correlation off": net.tdrm is not None,
        "tdrm bypassed": net.tdrm is not None,
    }
    return [name for name in INTERVENTIONS if applies[name]]


class SelfPaired:
    """A streaming network whose every frame is its own previous frame (no temporal input)."""

    def __init__(self, net) -> None:
        self.net = net

    def reset(self) -> None:
        self.net.reset()

    def step(self, image):
        self.net.reset()  # the first frame of a video pairs with itself (official)
        return self.net.step(image)


@contextlib.contextmanager
def intervention(net, name: str):
    """Yield the streaming network to track with under intervention ``name``; hooks are removed
    on exit, so ``net`` is as trained again afterwards."""
    import torch

    handles = []
    target = net
    if name == "no temporal":
        target = SelfPaired(net)
    elif name == "descriptor off":
        handles.append(net.tebm.W.register_forward_hook(lambda m, i, out: torch.zeros_like(out)))
    elif name == "correlation off":
        handles.append(net.tdrm.conv.register_forward_hook(lambda m, i, out: torch.zeros_like(out)))
    elif name == "tdrm bypassed":

        def plain_head(module, args, out):
            fm = args[3]  # (prev_hm, prev_id, cur_id, cur_fm)
            return net.det.heatmap(fm) if module.outputs_heatmap else fm

        handles.append(net.tdrm.register_forward_hook(plain_head))
    elif name != "as trained":
        raise ValueError(f"unknown intervention {name!r}")
    try:
        yield target
    finally:
        for h in handles:
            h.remove()


class HeadRecorder:
    """Forward hooks that record what TEBM and TDRM compute, per streamed frame."""

    def __init__(self, net, score_threshold: float) -> None:
        self.net = net
        self.threshold = score_threshold
        self.rows: dict[str, list] = {}
        self._w_s = None
        self._quiet = False
        self._handles = []

    def _add(self, key: str, value) -> None:
        if self._quiet:
            return
        self.rows.setdefault(key, []).append(value)

    def __enter__(self) -> HeadRecorder:
        net = self.net
        if net.tebm is not None and net.tebm.W is not None:  # not the psi-only control
            self._handles.append(net.tebm.W[0].register_forward_hook(self._tebm_conv))
            self._handles.append(net.tebm.W.register_forward_hook(self._tebm_descriptor))
            self._handles.append(net.tebm.register_forward_hook(self._tebm_out))
        if net.tdrm is not None:
            self._handles.append(net.tdrm.register_forward_pre_hook(self._tdrm_picks))
            saan = net.tdrm.SAAN
            self._handles.append(saan.register_forward_pre_hook(self._correlation))
            self._handles.append(saan.c_attention.register_forward_hook(self._gate("channel")))
            self._handles.append(saan.s_attention.register_forward_hook(self._gate("spatial")))
            self._handles.append(net.tdrm.c_attention.register_forward_pre_hook(self._tdrm_psi))
        return self

    def __exit__(self, *exc) -> None:
        for h in self._handles:
            h.remove()

    # -- TEBM
    def _tebm_conv(self, module, args, out) -> None:
        self._add("tebm_x", out.detach().reshape(-1).double().cpu())  # (D,) descriptor input

    def _tebm_descriptor(self, module, args, out) -> None:
        if self._quiet:
            return
        self._w_s = out.detach()
        self._add("tebm_w_s", out.detach().reshape(-1).double().cpu())  # (D,)

    def _tebm_out(self, module, args, out) -> None:
        import torch

        prev, cur = args
        self._add("tebm_boost", float((cur * self._w_s).norm() / cur.norm().clamp_min(1e-12)))
        # how far the embeddings move (cosine distance per map position, as the tracker compares
        # L2-normalised embeddings) without the descriptor, and with frame t as its own t-1
        self._quiet = True  # the alternatives' own W calls are not recorded
        try:
            with torch.inference_mode():
                no_descriptor = module.psi(cur)
                self_paired = module.forward(cur, cur)
        finally:
            self._quiet = False
        self._add("tebm_descriptor_cos", _cosine_distance(out, no_descriptor))
        self._add("tebm_temporal_cos", _cosine_distance(out, self_paired))

    # -- TDRM
    def _tdrm_picks(self, module, args) -> None:
        from stcmot.ops import pick_up

        prev_hm, prev_id = args[0], args[1]
        picks = pick_up(prev_hm, prev_id, module.top_k, two_stage=module.variant == "official")
        self._add("tdrm_picks_above", float((picks.scores >= self.threshold).sum()))
        self._add("tdrm_pick_score", float(picks.scores.mean()))

    def _correlation(self, module, args) -> None:
        m = args[0]  # (B, K, H, W) the picks' correlation with ID-hat_t (dot; cosine repair: x T)
        self._add("tdrm_m_channel_max", float(m.amax(dim=1).mean()))  # what the spatial gate sees
        self._add("tdrm_m_abs", float(m.abs().mean()))

    def _gate(self, which: str):
        def hook(module, args, out) -> None:  # out: the gate's logits, before the sigmoid
            saturated = (out.abs() > SATURATED_LOGIT).float().mean()
            self._add(f"tdrm_{which}_saturated", float(saturated))
            self._add(f"tdrm_{which}_open", float(out.sigmoid().mean()))

        return hook

    def _tdrm_psi(self, module, args) -> None:
        import torch

        fused = args[0]
        tdrm = self.net.tdrm
        with torch.inference_mode():  # .forward: not through this hook again
            full = module.forward(fused)
            blank = fused.clone()
            if tdrm.variant == "official":  # [M-hat, FM_t]
                blank[:, : tdrm.compress] = 0
            else:  # [FM_t, M-hat]
                blank[:, tdrm.in_channels :] = 0
            without = module.forward(blank)
        self._add("tdrm_mhat_effect", float((full - without).norm() / full.norm().clamp_min(1e-12)))

    def summary(self) -> dict:
        """Per-run statistics of what was recorded (plain floats)."""
        import torch

        out: dict[str, float] = {}
        for key in (
            "tebm_boost",
            "tebm_descriptor_cos",
            "tebm_temporal_cos",
            "tdrm_picks_above",
            "tdrm_pick_score",
            "tdrm_mhat_effect",
            "tdrm_m_channel_max",
            "tdrm_m_abs",
        ):
            if key in self.rows:
                out[key] = statistics.fmean(self.rows[key])
        for which in ("channel", "spatial"):
            for key in (f"tdrm_{which}_saturated", f"tdrm_{which}_open"):
                if key in self.rows:
                    out[key] = statistics.fmean(self.rows[key])
        if self.net.tdrm is not None:  # > 0 lets a large correlation open the spatial gate
            out["tdrm_spatial_kernel_sum"] = float(
                self.net.tdrm.SAAN.s_attention.weight.detach().sum()
            )
            bias = self.net.tdrm.SAAN.s_attention.bias  # the gate_bias repair
            if bias is not None:
                out["tdrm_spatial_bias"] = float(bias.detach().sum())
            log_t = getattr(self.net.tdrm, "log_temperature", None)  # the cosine repair
            if log_t is not None:
                out["tdrm_temperature"] = float(log_t.detach().exp())
        if "tebm_w_s" in self.rows:
            w = torch.stack(self.rows["tebm_w_s"])  # (N, D)
            out["tebm_ws_abs"] = float(w.abs().mean())
            out["tebm_ws_frame_sd"] = float(w.std(dim=0).mean()) if len(w) > 1 else 0.0
            out["tebm_ws_channel_sd"] = float(w.mean(dim=0).std())
            norm = self.net.tebm.W[1]
            if isinstance(norm, torch.nn.BatchNorm2d) and norm.running_var is not None:
                x = torch.stack(self.rows["tebm_x"])  # (N, D)
                mean = norm.running_mean.double().cpu()
                var = norm.running_var.double().cpu()
                z = (x - mean) / torch.sqrt(var + norm.eps)
                out["tebm_z_infer_abs"] = float(z.abs().mean())
                out["tebm_gamma_abs"] = float(norm.weight.detach().abs().mean())
                out["tebm_beta_abs"] = float(norm.bias.detach().abs().mean())
                if len(x) > 1:  # consecutive frames as the training's batch of two
                    a, b = x[:-1], x[1:]
                    half = (a - b) / 2
                    z_train = half / torch.sqrt(half * half + norm.eps)
                    out["tebm_z_train_abs"] = float(z_train.abs().mean())
        return out


def _cosine_distance(a, b) -> float:
    """Mean over map positions of 1 - cos(a, b) over the channels of (B, D, H, W) maps."""
    from torch.nn import functional as F

    return float((1 - F.cosine_similarity(a, b, dim=1)).mean())


class GroundTruthProbe:
    """A streaming network that also scores its embeddings and detections on one sequence's
    ground truth, frame by frame.

    - ReID: it samples the embedding map the decode reads (TEBM's output, else the ReID
      head's) at each GT box centre and asks, for every object also present in the previous
      frame, whether its nearest previous-frame object (cosine) is itself: the frame-to-frame
      re-identification the tracker's appearance cost relies on, free of detection errors.
    - Detection: it keeps each frame's detections (the best :data:`MAP_DETECTIONS` by score)
      and GT boxes, with classes as data set categories, for a COCO AP at IoU 0.5 over every
      score threshold (:func:`stcmot.metrics.mean_average_precision`), which no tracker
      threshold biases. Ignored regions are not removed (the comparison is paired: the same GT
      for every pass).
    """

    def __init__(self, target, net, seq, categories) -> None:
        self.target, self.net, self.seq = target, net, seq
        self.categories = categories
        self.hits = self.total = 0
        self.preds: list[dict] = []
        self.targets: list[dict] = []
        self._map = None
        self._prev = None  # (ids, embeddings) of the previous frame
        self._frame = 0

    def reset(self) -> None:
        self.target.reset()
        self._prev, self._frame = None, 0

    def _capture(self, module, args, out) -> None:
        self._map = out

    def step(self, image):
        import numpy as np
        import torch
        from torch.nn import functional as F

        from stcmot.data.letterbox import letterbox_matrix

        module = self.net.tebm if self.net.tebm is not None else self.net.reid
        handle = module.register_forward_hook(self._capture)
        try:
            dets = self.target.step(image)
        finally:
            handle.remove()
        self._frame += 1
        ann = self.seq.annotations
        rows = ann.frame == self._frame
        ids, boxes = ann.track_id[rows], ann.boxes[rows].astype(np.float64)
        idmap = self._map[0]  # (D, h, w)
        h, w = image.shape[:2]
        in_h, in_w = self.net.input_size
        m = letterbox_matrix((w, h), (in_w, in_h))
        cx = (boxes[:, 0] + boxes[:, 2] / 2) * m[0, 0] + m[0, 2]
        cy = (boxes[:, 1] + boxes[:, 3] / 2) * m[1, 1] + m[1, 2]
        ix = np.clip((cx * idmap.shape[2] / in_w).astype(np.int64), 0, idmap.shape[2] - 1)
        iy = np.clip((cy * idmap.shape[1] / in_h).astype(np.int64), 0, idmap.shape[1] - 1)
        emb = F.normalize(idmap[:, torch.from_numpy(iy), torch.from_numpy(ix)].T.float(), dim=1)
        if self._prev is not None and len(ids) and len(self._prev[0]) > 1:
            prev_ids, prev_emb = self._prev
            nearest = (emb @ prev_emb.T).argmax(dim=1).numpy()  # (n,)
            both = np.isin(ids, prev_ids)  # objects seen in both frames
            self.hits += int((prev_ids[nearest] == ids)[both].sum())
            self.total += int(both.sum())
        self._prev = (ids, emb)
        from stcmot.metrics import MAP_DETECTIONS

        best = np.argsort(-dets.scores, kind="stable")[:MAP_DETECTIONS]
        self.preds.append(
            {
                "boxes": torch.from_numpy(dets.boxes[best]).float(),
                "scores": torch.from_numpy(dets.scores[best]).float(),
                "labels": torch.from_numpy(self.categories[dets.classes[best]]).long(),
            }
        )
        xyxy = np.column_stack([boxes[:, :2], boxes[:, :2] + boxes[:, 2:]])
        self.targets.append(
            {
                "boxes": torch.from_numpy(xyxy.reshape(-1, 4)).float(),
                "labels": torch.from_numpy(ann.category[rows].astype(np.int64)),
            }
        )
        return dets


def probe_run(ckpt: Path, tests: dict[str, Path], hota: bool, log=sys.stderr) -> dict:
    """Track every test set with ``ckpt`` under each intervention; returns scores and stats."""
    from omegaconf import OmegaConf

    from stcmot.data import load_sequences
    from stcmot.data.sources import Source
    from stcmot.eval import evaluate
    from stcmot.metrics import mean_average_precision
    from stcmot.models import load_model
    from stcmot.track import build_tracker, categories_of, track_source, tracking_recipe

    net = load_model(ckpt)
    cfg = OmegaConf.to_container(tracking_recipe(net), resolve=True)
    categories = categories_of(cfg)
    doc: dict = {"interventions": {}, "stats": {}}
    for name in interventions_of(net):
        scores = {}
        for test, gt in tests.items():
            start = time.perf_counter()
            seqs = load_sequences(gt)
            tracker = build_tracker(cfg["tracker"])
            results, hits, total = {}, 0, 0
            ap = mean_average_precision()
            with intervention(net, name) as target:
                recorder = HeadRecorder(net, net.score_threshold) if name == "as trained" else None
                with recorder or contextlib.nullcontext():
                    for seq in seqs:
                        reid = GroundTruthProbe(target, net, seq, categories)
                        src = Source(seq.name, seq.num_frames, seq.read_frame, path=Path(gt))
                        res = track_source(
                            src, tracker, reid, categories=categories, progress=False
                        )
                        results[seq.name] = res.as_results()
                        hits, total = hits + reid.hits, total + reid.total
                        ap.update(reid.preds, reid.targets)
            result = evaluate(gt, results, "visdrone", sequences=[s.name for s in seqs], hota=hota)
            overall = result.overall.to_dict()
            scores[test] = {k: overall[k] for k in SCORES if k in overall}
            scores[test]["ReID-NN"] = 100.0 * hits / max(total, 1)
            scores[test]["AP50"] = 100.0 * float(ap.compute()["map_50"])
            if recorder is not None:
                doc["stats"][test] = recorder.summary()
            print(
                f"#   {name:16s} {test:10s} MOTA {overall['MOTA']:5.1f} IDF1 "
                f"{overall['IDF1']:5.1f} ReID-NN {scores[test]['ReID-NN']:5.1f} "
                f"AP50 {scores[test]['AP50']:5.1f} "
                f"({time.perf_counter() - start:.0f} s)",
                file=log,
                flush=True,
            )
        doc["interventions"][name] = scores
    return doc


# -- the report -------------------------------------------------------------------------------
STAT_ROWS = (
    ("tebm_ws_abs", "TEBM mean |W_s|"),
    ("tebm_ws_frame_sd", "TEBM W_s sd over frames (mean over channels)"),
    ("tebm_ws_channel_sd", "TEBM W_s sd over channels"),
    ("tebm_boost", "TEBM boost ||ID_t W_s|| / ||ID_t|| (the share of W_s, either placement)"),
    ("tebm_descriptor_cos", "TEBM embedding 1 - cos to descriptor off"),
    ("tebm_temporal_cos", "TEBM embedding 1 - cos to no temporal"),
    ("tebm_z_infer_abs", "TEBM BN mean |z|, inference (running stats)"),
    ("tebm_z_train_abs", "TEBM BN mean |z|, training batch of 2"),
    ("tebm_gamma_abs", "TEBM BN mean |gamma|"),
    ("tebm_beta_abs", "TEBM BN mean |beta|"),
    ("tdrm_picks_above", "TDRM picks of K above the score threshold"),
    ("tdrm_pick_score", "TDRM mean pick score"),
    ("tdrm_m_abs", "TDRM correlation M mean |value|"),
    ("tdrm_m_channel_max", "TDRM correlation M channel max, mean over positions"),
    ("tdrm_channel_saturated", "TDRM channel gates saturated (share)"),
    ("tdrm_channel_open", "TDRM channel gate mean (sigmoid)"),
    ("tdrm_spatial_saturated", "TDRM spatial gates saturated (share)"),
    ("tdrm_spatial_open", "TDRM spatial gate mean (sigmoid)"),
    ("tdrm_spatial_kernel_sum", "TDRM spatial gate 7x7 kernel sum"),
    ("tdrm_spatial_bias", "TDRM spatial gate bias (gate_bias repair)"),
    ("tdrm_temperature", "TDRM cosine correlation temperature (repair)"),
    ("tdrm_mhat_effect", "TDRM ||psi([M-hat,FM]) - psi([0,FM])|| / ||psi||"),
)


def report(docs: list[dict]) -> str:
    if not docs:
        return "no probed runs yet"
    by_arm: dict[str, dict[int, dict]] = {}
    for d in docs:
        by_arm.setdefault(d["arm"], {})[d["seed"]] = d
    arms = [a for a in PROBED_ARMS if a in by_arm]
    known = [t.name for t in ablation.STANDARD_TESTS]
    tests = sorted(
        dict.fromkeys(t for d in docs for t in d["tests"]),
        key=lambda t: known.index(t) if t in known else len(known),
    )
    commits = sorted({d["commit"][:10] + ("+dirty" if d.get("dirty") else "") for d in docs})
    lines = [f"# probe code commit(s): {', '.join(commits)}", *_summary(by_arm, arms, tests)]
    for test in tests:
        rows = []
        for arm in arms:
            runs = by_arm[arm]
            names = [
                n for n in INTERVENTIONS if any(n in d["interventions"] for d in runs.values())
            ]
            base = {s: d["interventions"]["as trained"].get(test, {}) for s, d in runs.items()}
            for name in names:
                other = {s: d["interventions"].get(name, {}).get(test, {}) for s, d in runs.items()}
                if name == "as trained":
                    cells = [
                        ablation.mean_sd([v.get(m) for v in other.values() if v]) for m in DELTAS
                    ]
                else:
                    cells = [
                        ablation.paired(
                            {s: v.get(m) for s, v in base.items() if v},
                            {s: v.get(m) for s, v in other.items() if v},
                        )
                        for m in DELTAS
                    ]
                rows.append([arm, len(runs), name, *cells])
        lines.append(
            table(
                ["arm", "seeds", "intervention", *DELTAS],
                rows,
                f"## {test}: as trained (mean ± sd), and each intervention's paired difference "
                "to it (mean [95 % CI] over seeds)",
            )
        )
        stat_rows = []
        for key, label in STAT_ROWS:
            cells = []
            for arm in arms:
                values = [d["stats"].get(test, {}).get(key) for d in by_arm[arm].values()]
                cells.append(_stat([v for v in values if v is not None]))
            if any(c != "-" for c in cells):
                stat_rows.append([label, *cells])
        if stat_rows:
            lines.append(
                table(["as trained", *arms], stat_rows, f"## {test}: what the heads compute")
            )
    return "\n".join(lines)


def _summary(by_arm: dict, arms: list[str], tests: list[str]) -> list[str]:
    """The question in two tables, one row per arm with a temporal head: how much the tracking
    loses when frame t-1 is taken away (frame t as its own t-1, paired over the seeds), and
    whether the heads' parts are alive (TEBM: how far frame t-1 moves the embedding; TDRM: the
    share of MAX-CSAM's gates that are saturated)."""
    temporal = [
        a for a in arms if any("no temporal" in d["interventions"] for d in by_arm[a].values())
    ]
    if not temporal:
        return []
    rows = []
    for arm in temporal:
        runs = by_arm[arm]
        cells = []
        for test in tests:
            base = {s: d["interventions"]["as trained"].get(test, {}) for s, d in runs.items()}
            off = {
                s: d["interventions"].get("no temporal", {}).get(test, {}) for s, d in runs.items()
            }
            pairs = [
                ablation.paired(
                    {s: v.get(m) for s, v in base.items() if v},
                    {s: v.get(m) for s, v in off.items() if v},
                )
                for m in ("MOTA", "IDF1")
            ]
            scored = sum(bool(v) for v in off.values())
            cells.append(f"{pairs[0]} / {pairs[1]}" if scored else "-")
        rows.append([arm, len(runs), *cells])
    out = [
        table(
            ["arm", "seeds", *tests],
            rows,
            "## Does frame t-1 reach the result? 'no temporal' (frame t as its own t-1) minus as "
            "trained, ΔMOTA / ΔIDF1 (mean [95 % CI] over seeds)",
        )
    ]
    keys = (
        ("tebm_temporal_cos", "TEBM embedding 1 - cos to no temporal"),
        ("tebm_ws_abs", "TEBM mean |W_s|"),
        ("tdrm_spatial_saturated", "TDRM spatial gates saturated (share)"),
        ("tdrm_channel_saturated", "TDRM channel gates saturated (share)"),
        ("tdrm_mhat_effect", "TDRM correlation's share of the refinement"),
    )
    first = tests[0]
    rows = []
    for arm in temporal:
        cells = []
        for key, _ in keys:
            values = [d["stats"].get(first, {}).get(key) for d in by_arm[arm].values()]
            cells.append(_stat([v for v in values if v is not None]))
        rows.append([arm, *cells])
    out.append(
        table(["arm", *(label for _, label in keys)], rows, f"## Are the heads alive? ({first})")
    )
    return out


def _stat(values: list[float]) -> str:
    """Mean (± sd over seeds) to 3 significant digits: the statistics span orders of magnitude."""
    if not values:
        return "-"
    m = statistics.fmean(values)
    if len(values) < 2:
        return f"{m:.3g}"
    return f"{m:.3g} ± {statistics.stdev(values):.2g}"


def load_probes(folder: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted(folder.glob("*-seed*.json"))]


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog="Interventions: no temporal, descriptor off (TEBM), correlation off and tdrm "
        "bypassed (TDRM). Arms: " + ", ".join(PROBED_ARMS) + ".",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--arms",
        type=ablation._names,
        default=list(PROBED_ARMS),
        help="comma-separated, probed and reported (every arm of ablation.py; fairmot: as "
        "trained only)",
    )
    ablation.add_study_options(
        p, "results root: JSONs go to <results>/<schedule>/probe/ (benchmarks/results/ablation)"
    )
    p.add_argument(
        "--tests",
        default="8-scene,night,look-alike",
        help="comma-separated test sets of the schedule (8-scene,night,look-alike)",
    )
    p.add_argument("--report", action="store_true", help="only print the tables of probed runs")
    return p.parse_args(argv)


def trained_runs(args, runs: Path, out_dir: Path, done: str):
    """Each (arm, seed, out JSON, last.ckpt) of ``args.arms`` x ``args.seeds`` that is trained
    and has no JSON in ``out_dir`` yet; the others are named on stderr (``done``: the word for
    a run whose JSON exists). Shared with benchmarks/transient_gap.py."""
    for seed in args.seeds:
        for arm in args.arms:
            out = out_dir / f"{arm}-seed{seed}.json"
            run_dir = runs / "fit" / f"{args.schedule}-{arm}-seed{seed}"
            ckpt = run_dir / "checkpoints" / "last.ckpt"
            if out.is_file():
                print(f"# {arm} seed {seed}: {done} ({out}), skipped", file=sys.stderr)
            elif not (run_dir / "fit-done.json").is_file() or not ckpt.is_file():
                print(f"# {arm} seed {seed}: not trained yet ({run_dir})", file=sys.stderr)
            else:
                print(f"# {arm} seed {seed}: {ckpt}", file=sys.stderr, flush=True)
                yield arm, seed, out, ckpt


def run_header(arm: str, seed: int, schedule: str, code: dict) -> dict:
    """The fields every per-run JSON of the probe and the transient gap opens with."""
    import torch

    return {
        "arm": arm,
        "seed": seed,
        "schedule": schedule,
        **code,
        "machine": f"{cpu_model()}, {os.cpu_count()} CPUs",
        "threads": torch.get_num_threads(),
        "date": time.strftime("%Y-%m-%d %H:%M"),
    }


def main(argv=None) -> int:
    args = parse_args(argv)
    schedule = ablation.SCHEDULES[args.schedule]
    out_dir = args.results / args.schedule / "probe"
    if not args.report:
        import torch

        wanted = [t.strip() for t in args.tests.split(",") if t.strip()]
        known = {t.name: t for t in schedule.tests}
        unknown = [t for t in wanted if t not in known]
        if unknown:
            print(
                f"ablation_probe.py: unknown test set(s) {', '.join(unknown)} for schedule "
                f"{args.schedule}; choose from {', '.join(known)}",
                file=sys.stderr,
            )
            return 2
        runs = args.runs.resolve()
        hota = ablation._has_trackeval()
        code = ablation._code_commit()
        torch.set_grad_enabled(False)
        for arm, seed, out, ckpt in trained_runs(args, runs, out_dir, "probed"):
            tests = {}
            for name in wanted:
                gt = runs / "testsets" / f"test-{name}"
                if gt.is_dir():
                    tests[name] = gt
            if not tests:
                print(f"# no test sets under {runs / 'testsets'}", file=sys.stderr)
                return 2
            doc = probe_run(ckpt, tests, hota)
            ablation.write_json(
                out,
                {
                    **run_header(arm, seed, args.schedule, code),
                    "tests": {n: known[n].describe() for n in tests},
                    **doc,
                },
            )
            print(f"# {arm} seed {seed}: wrote {out}", file=sys.stderr, flush=True)
    print(conditions())
    print(report([d for d in load_probes(out_dir) if d["arm"] in args.arms]))  # --arms too
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
