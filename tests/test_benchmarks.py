"""Smoke tests of benchmarks/{model,data,eval}.py: each runs at its tiniest setting in a
subprocess and prints its tables with the documented columns (docs/benchmarks.md)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
BENCH = REPO / "benchmarks"
TINY_MODEL = [
    "--override",
    "model.backbone={name: tiny}",
    "--override",
    "model.head_conv=16",
    "--sizes",
    "64x96",
    "--repeats",
    "1",
    "--iters",
    "1",
    "--warmup",
    "1",
    "--train-size",
    "64x96",
    "--threads",
    "1",
]


def run(script: str, *args: str, timeout: float = 300) -> str:
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, str(BENCH / script), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=REPO,
        env=env,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    return proc.stdout


def columns(out: str, title: str) -> list[str]:
    """The header cells of the table printed under ``title``."""
    lines = out.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(title))
    return [c.strip() for c in lines[start + 1].strip("|").split("|")]


def rows(out: str, title: str) -> list[list[str]]:
    lines = out.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(title))
    body = []
    for line in lines[start + 3 :]:
        if not line.startswith("|"):
            break
        body.append([c.strip() for c in line.strip("|").split("|")])
    return body


@pytest.mark.parametrize(
    "script",
    [
        "model.py",
        "data.py",
        "eval.py",
        "trackers.py",
        "train_step.py",
        "ablation.py",
        "ablation_probe.py",
        "transient_gap.py",
        "trackers_on_network.py",
        "backends.py",
        "gpu_train.py",
    ],
)
def test_help(script):
    assert "usage:" in run(script, "--help", timeout=60)


def test_data_tiny():
    out = run(
        "data.py",
        "--frame-sizes",
        "320x192",
        "--frames",
        "3",
        "--items",
        "2",
        "--repeats",
        "1",
        "--input-size",
        "96x160",
    )
    title = "## FramePairDataset[i] at 96x160"
    assert columns(out, title) == ["data", "frame WxH", "split", "pairs/s", "ms/pair"]
    assert [r[2] for r in rows(out, title)] == ["train", "val"]
    assert columns(out, "## Stages per pair")[2:] == [
        "decode ms",
        "augment ms",
        "targets ms",
        "tensors ms",
        "sum ms",
    ]
    reduced = "## Reduced-size decode"
    assert "targets identical" in columns(out, reduced)
    assert {r[6] for r in rows(out, reduced)} == {"yes"}  # boxes / r give the same targets


def test_model_tiny():
    out = run("model.py", *TINY_MODEL, "--no-memory")
    title = "## Inference, batch 1"
    assert columns(out, title) == [
        "input",
        "mode",
        "ms/frame",
        "min ms",
        "frames/s",
        "peak mem MB",
        "x two-pass",
        "x fairmot",
    ]
    assert [r[1] for r in rows(out, title)] == ["stream", "two-pass", "fairmot"]
    assert "stream / two-pass =" in out and "TEBM+TDRM overhead over FairMOT" in out
    train = "## Training step"
    assert columns(out, train) == [
        "input",
        "pairs/step",
        "backbone",
        "ms/step",
        "pairs/s",
        "speed vs batched",
    ]
    assert len(rows(out, train)) == 2


@pytest.mark.slow  # three memory subprocesses, the profile and channels-last: about a minute
def test_model_tiny_memory_profile_options():
    out = run("model.py", *TINY_MODEL, "--profile", "--channels-last", "--no-train")
    mem = [float(r[5]) for r in rows(out, "## Inference, batch 1")]
    assert all(m >= 0 for m in mem)
    parts = [r[0] for r in rows(out, "## Profile of one streaming frame at 64x96")]
    assert {"backbone (body + neck)", "TEBM", "TDRM MAX-CSAM", "stream (whole frame)"} <= set(parts)
    assert "channels_last" in {r[2] for r in rows(out, "## Options")}


def test_eval_without_ground_truth_says_so(tmp_path):
    out = run("eval.py", "--gt", str(tmp_path), timeout=60)
    assert "UAVDT ground truth not found" in out


@pytest.mark.integration
def test_eval_tiny(uavdt_root):
    pytest.importorskip("trackeval")
    out = run("eval.py", "--gt", str(uavdt_root), "--sequences", "M0207", "--repeats", "1")
    title = "## End to end from the text files"
    assert columns(out, title) == [
        "evaluator",
        "seconds",
        "k GT boxes/s",
        "x faster than TrackEval",
    ]
    assert len(rows(out, title)) == 3
    counts = rows(out, "## Counts, all sequences")
    assert [r[0] for r in counts][:3] == ["TP / CLR_TP", "FN / CLR_FN", "FP / CLR_FP"]
    assert "semantics agree (TP FN FP MT PT ML IDTP IDFP IDFN): identical" in out


def test_synthetic_goal_script_fits_tracks_and_scores(tmp_path):
    # the README's main job end to end at toy scale: fit, unseen synth test set, track, eval
    out = run(
        "synthetic.py",
        "--root",
        str(tmp_path / "runs"),
        "--test",
        "77:1x4",
        "--test",
        "5:1x3",
        "--track",
        "tracker.track_thresh=0.3",
        "--",
        f"data.train={tmp_path}/data/train",
        f"data.val={tmp_path}/data/val",
        "data.synth={sequences: 2, frames: 4, size: [160, 96], seed: 1, difficulty: 0.3}",
        "data.input_size=[96,160]",
        "data.batch_size=2",
        "model.backbone={name: tiny}",
        "model.head_conv=16",
        "trainer.max_epochs=1",
        "trainer.check_val_every_n_epoch=1",
        "trainer.precision=32",
        "callbacks.progress_bar=none",
    )
    table = out[out.index("| measure") :]
    assert "fit wall time" in table and "min" in table.splitlines()[2]
    assert "unseen test (seed 77, 1 x 4) MOTA / IDF1" in table and "val MOTA / IDF1" in table
    assert "unseen test (seed 5, 1 x 3) MOTA / IDF1" in table
    assert "--no-progress tracker.track_thresh=0.3" in out  # the track override is used
    assert "trainer.precision here: 32" in out and "CPUs; load average" in out


def test_trackers_scaling_without_ground_truth(tmp_path):
    out = run(
        "trackers.py",
        "--root",
        str(tmp_path),
        "--runs",
        "1",
        "--scaling",
        "10,100",
        "--scaling-frames",
        "5",
        "--only",
        "bytetrack iou,sort",
    )
    assert "UAVDT ground truth not found" in out
    title = "## Scaling: ms per update against boxes per frame"
    assert columns(out, title) == ["tracker", "10 boxes: ms/frame", "100 boxes: ms/frame"]
    body = rows(out, title)
    assert [r[0] for r in body] == ["bytetrack iou", "sort"]
    assert all(float(v) > 0 for r in body for v in r[1:])


@pytest.mark.integration
def test_trackers_stream_table(uavdt_root):
    out = run(
        "trackers.py",
        "--root",
        str(uavdt_root),
        "--sequences",
        "M0207",
        "--runs",
        "1",
        "--scaling",
        "",
    )
    title = "## Update throughput and accuracy: UAVDT M0207"
    assert columns(out, title) == [
        "tracker",
        "version",
        "frames/s",
        "boxes/s",
        "x time of fastest",
        "MOTA",
        "IDF1",
        "IDs",
        "FP",
        "FN",
    ]
    body = {r[0]: r for r in rows(out, title)}
    assert {"bytetrack iou", "bytetrack iou low_match_lost", "sort"} <= set(body)
    assert 50 < float(body["bytetrack iou"][5]) <= 100  # MOTA of a real tracker on real GT
    # each peer is either in the table or listed as missing with its install command
    for peer in ("trackers ByteTrack", "sv.ByteTrack", "norfair (IoU)"):
        assert peer in body or f"# {peer}: not" in out


def test_train_step_times_variants_side_by_side(tmp_path):
    out = run(
        "train_step.py",
        "--override",
        f"data.train={tmp_path}/data/train",
        "--override",
        "data.synth={sequences: 2, frames: 3, size: [160, 96], seed: 1}",
        "--override",
        "data.input_size=[64,96]",
        "--override",
        "data.batch_size=2",
        "--override",
        "model.backbone={name: tiny}",
        "--override",
        "model.head_conv=8",
        "--variant",
        "trainer.precision=32-true",
        "--variant",
        "trainer.precision=32-true,model.channels_last=true,model.head_conv=4",
        "--rounds",
        "1",
        "--steps",
        "1",
    )
    title = "## Training step: synthetic"
    assert columns(out, title) == [
        "variant",
        "precision",
        "layout",
        "s/step (median)",
        "s/step (best)",
        "vs first",
    ]
    body = rows(out, title)
    assert [r[:3] for r in body] == [
        ["trainer.precision=32-true", "32-true", "NCHW"],
        ["trainer.precision=32-true,model.channels_last=true,model.head_conv=4", "32-true", "NHWC"],
    ]
    assert float(body[0][5]) == 1.0 and float(body[1][3]) > 0
    assert "2 pairs per step, input [64, 96]" in out


def test_train_step_refuses_data_settings_per_variant():
    # all variants train on one batch: a data.* variant would be timed on the wrong data
    proc = subprocess.run(
        [sys.executable, str(BENCH / "train_step.py"), "--variant", "data.batch_size=2"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=REPO,
    )
    assert proc.returncode != 0
    assert "--variant 'data.batch_size=2': data settings go in --override" in proc.stderr


def test_ablation_statistics():
    """Mean ± sample sd, and the paired difference's Student-t 95 % interval (by hand here)."""
    sys.path.insert(0, str(BENCH))
    import ablation

    assert ablation.mean_sd([10.0, 12.0, 11.0]) == "11.0 ± 1.0"
    assert ablation.mean_sd([7.0]) == "7.0"
    # differences 1, 2, 1 (seed 4 has no baseline: not paired): mean 4/3, sd 1/sqrt(3),
    # t(0.975, 2) = 4.3027 -> half width 4.3027 / 3 = 1.434
    base = {1: 10.0, 2: 12.0, 3: 11.0}
    other = {1: 11.0, 2: 14.0, 3: 12.0, 4: 50.0}
    assert ablation.paired(base, other) == "+1.3 [-0.1, +2.8]"
    assert ablation.paired({1: 10.0}, {1: 9.0, 2: 1.0}) == "-1.0 (n=1)"


def test_ablation_tiny_two_jobs_at_a_time(tmp_path):
    """--jobs 2: two runs at once, each on cpus / 2 threads with its own log; both scored."""
    runs, scores = tmp_path / "runs", tmp_path / "scores"
    args = ["--schedule", "tiny", "--arms", "fairmot,tebm", "--seeds", "3", "--jobs", "2"]
    out = run("ablation.py", *args, "--runs", str(runs), "--results", str(scores), timeout=600)
    import json

    for arm in ("fairmot", "tebm"):
        doc = json.loads((scores / "tiny" / f"{arm}-seed3.json").read_text())
        assert doc["jobs"] == 2 and doc["threads"] == max(1, (os.cpu_count() or 1) // 2)
        job_log = (runs / "fit" / f"tiny-{arm}-seed3.log").read_text()
        assert "stcmot.cli fit" in job_log and "stcmot.cli eval" in job_log
        assert f"its output in {runs / 'fit' / f'tiny-{arm}-seed3.log'}" in out
    assert [r[0] for r in rows(out, "## 8-scene (seed 78, 2 x 3 frames): mean ± sd")] == [
        "fairmot",
        "tebm",
    ]


@pytest.mark.skipif(not Path("/proc/self/cmdline").exists(), reason="reads /proc")
def test_ablation_sigterm_stops_every_running_job(tmp_path):
    """A SIGTERM to a --jobs 2 study ends it and both of its running stcmot steps."""
    import signal
    import time

    runs = tmp_path / "runs"
    cmd = [sys.executable, str(BENCH / "ablation.py"), "--schedule", "tiny", "--jobs", "2"]
    cmd += ["--arms", "fairmot,tebm", "--seeds", "7", "--runs", str(runs)]
    cmd += ["--results", str(tmp_path / "scores")]
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env
    )

    def steps() -> list[str]:  # the stcmot processes working on this study's runs
        found = []
        for d in Path("/proc").iterdir():
            try:
                line = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            except OSError:
                continue
            if "stcmot.cli" in line and str(runs) in line:
                found.append(line)
        return found

    try:
        deadline = time.monotonic() + 120
        while len(steps()) < 2 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)
        assert len(steps()) == 2, "both jobs should be running"
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode != 0
    deadline = time.monotonic() + 10
    while steps() and time.monotonic() < deadline:
        time.sleep(0.2)
    assert steps() == []
    # the two fits were killed, not waited for: neither finished, nothing was scored
    assert not list(runs.glob("fit/*/fit-done.json"))
    assert not list((tmp_path / "scores").glob("*/*.json"))


def test_ablation_a_failed_run_is_one_line_naming_the_run_and_its_output(tmp_path):
    """A run whose fit fails (here: a last.ckpt that is not a checkpoint, so the resume is
    refused) ends the study with exit 1 and one line: which run, which step, where to read."""
    runs = tmp_path / "runs"
    bad = runs / "fit" / "tiny-fairmot-seed1" / "checkpoints" / "last.ckpt"
    bad.parent.mkdir(parents=True)
    bad.write_bytes(b"not a checkpoint")
    for jobs, where in (("1", "above"), ("2", f"{runs / 'fit' / 'tiny-fairmot-seed1.log'}")):
        proc = subprocess.run(
            [sys.executable, str(BENCH / "ablation.py"), "--schedule", "tiny", "--arms", "fairmot",
             "--seeds", "1", "--jobs", jobs, "--runs", str(runs), "--results", str(tmp_path / "s")],
            capture_output=True, text=True, timeout=300,
        )  # fmt: skip
        assert proc.returncode == 1, proc.stderr[-2000:]
        errors = [line for line in proc.stderr.splitlines() if line.startswith("ablation.py")]
        assert errors == [
            "ablation.py: error: fairmot seed 1: stcmot fit --resume ... exited 2; its output: "
            + where
        ], proc.stderr[-2000:]
        assert "Traceback" not in proc.stderr
        # the step's own one-line error is where the line says
        said = proc.stderr if jobs == "1" else Path(where).read_text()
        assert "cannot read checkpoint: truncated, corrupt or not a torch file" in said


def test_ablation_refuses_bad_jobs():
    proc = subprocess.run(
        [sys.executable, str(BENCH / "ablation.py"), "--jobs", "0"], capture_output=True, text=True
    )
    assert proc.returncode == 2 and "expected a positive integer, got '0'" in proc.stderr


def test_ablation_report_small_objects_are_the_pedestrian_class():
    """The small-object tables read the per-class (pedestrian) scores, not the overall ones."""
    sys.path.insert(0, str(BENCH))
    import ablation

    def doc(arm, seed, overall, pedestrian):
        scores = {m: overall for m in ("MOTA", "IDF1", "HOTA", "IDSW", *ablation.DIAGNOSTICS)}
        ped = {m: pedestrian for m in ("MOTA", "IDF1", "HOTA", "IDSW")}
        return {
            "arm": arm,
            "seed": seed,
            "commit": "0" * 40,
            "machine": "m",
            "precision": "32-true",
            "schedule": "main",
            "fit_minutes": 1.0,
            "tests": {"8-scene": {"set": "s", "overall": scores, "per_class": {"pedestrian": ped}}},
        }

    docs = [doc("fairmot", 1, 50.0, 40.0), doc("fairmot", 2, 52.0, 42.0)]
    docs += [doc("tebm", 1, 50.0, 45.0), doc("tebm", 2, 52.0, 48.0)]  # pedestrian +5, +6
    out = ablation.report(docs, ["fairmot", "tebm"])
    small = rows(out, "## 8-scene, small objects (pedestrian): paired difference")
    assert small[0][0] == "tebm" and small[0][1].startswith("+5.5 [")
    assert rows(out, "## 8-scene: paired difference")[0][1] == "+0.0 [+0.0, +0.0]"
    # the opening summary: one row per arm, one column per set, the same paired difference
    assert rows(out, "## Every set: ΔMOTA to fairmot") == [["tebm", "2", "+0.0 [+0.0, +0.0]"]]
    # --baseline: every other arm paired with the one named
    docs += [doc("fairmot-b4", 1, 40.0, 30.0), doc("fairmot-b4", 2, 44.0, 30.0)]
    out = ablation.report(docs, ["fairmot", "tebm", "fairmot-b4"], baseline="fairmot-b4")
    assert "## 8-scene: paired difference to fairmot-b4" in out
    paired = {r[0]: r[1] for r in rows(out, "## 8-scene: paired difference")}
    assert paired == {"fairmot": "+9.0 [-3.7, +21.7]", "tebm": "+9.0 [-3.7, +21.7]"}
    summary = {r[0]: r[2] for r in rows(out, "## Every set: ΔHOTA to fairmot-b4")}
    assert summary == paired


def test_ablation_tiny(tmp_path):
    """Two arms x two seeds at the tiny schedule: trains, tracks, scores, writes one JSON per
    run, prints mean ± sd and paired intervals; a second call skips what is scored, and a run
    whose score and fit marker are gone is resumed from its last.ckpt (fit --resume)."""
    runs, scores = tmp_path / "runs", tmp_path / "scores"
    args = ["--schedule", "tiny", "--arms", "fairmot,stcmot", "--seeds", "1,2"]
    args += ["--runs", str(runs), "--results", str(scores)]
    out = run("ablation.py", *args, timeout=600)
    written = sorted(p.name for p in (scores / "tiny").glob("*.json"))
    assert written == [f"{a}-seed{s}.json" for a in ("fairmot", "stcmot") for s in (1, 2)]
    import json

    doc = json.loads((scores / "tiny" / "stcmot-seed2.json").read_text())
    assert doc["arm"] == "stcmot" and doc["seed"] == 2 and doc["precision"] == "32-true"
    assert set(doc["tests"]) == {"8-scene", "night", "transient"} and len(doc["commit"]) == 40
    assert doc["tests"]["8-scene"]["overall"]["GT"] > 0
    title = "## 8-scene (seed 78, 2 x 3 frames): mean ± sd"
    assert columns(out, title) == ["arm", "seeds", "MOTA", "IDF1", "HOTA", "IDSW"]
    assert [r[:2] for r in rows(out, title)] == [["fairmot", "2"], ["stcmot", "2"]]
    paired = rows(out, "## 8-scene: paired difference to fairmot")
    assert [r[0] for r in paired] == ["stcmot"] and all("[" in c for c in paired[0][1:])
    assert columns(out, "## 8-scene, detection vs association: mean ± sd")[2:] == [
        "DetA",
        "AssA",
        "Recall",
        "Precision",
    ]
    # the seed of each run reached the training: the two fairmot seeds' weights differ
    import torch

    w = [
        torch.load(
            runs / "fit" / f"tiny-fairmot-seed{s}" / "checkpoints" / "last.ckpt",
            map_location="cpu",
            weights_only=False,
        )["state_dict"]
        for s in (1, 2)
    ]
    assert any(not torch.equal(w[0][k], w[1][k]) for k in w[0] if w[0][k].is_floating_point())

    again = run("ablation.py", *args, timeout=300)
    assert again.count("skipped") == 4 and "stcmot.cli fit" not in again
    # a run scored before a test set existed is scored on it from its checkpoint, not retrained
    path = scores / "tiny" / "stcmot-seed1.json"
    before = json.loads(path.read_text())
    older = {**before, "tests": {k: v for k, v in before["tests"].items() if k != "transient"}}
    path.write_text(json.dumps(older))
    later = run("ablation.py", *args, timeout=300)
    assert "stcmot seed 1: scored on transient" in later and "stcmot.cli fit" not in later
    after = json.loads(path.read_text())
    assert after["tests"] == before["tests"] and "transient" in after["scored_later"]
    (scores / "tiny" / "fairmot-seed2.json").unlink()
    (runs / "fit" / "tiny-fairmot-seed2" / "fit-done.json").unlink()
    resumed = run("ablation.py", *args, timeout=300)
    assert "fit --resume" in resumed and resumed.count("skipped") == 3
    assert json.loads((scores / "tiny" / "fairmot-seed2.json").read_text())["resumed"] is True

    # the probe: each run's checkpoint as trained (the same scores as the study's CLI track +
    # eval, here in memory) and under each intervention of its heads
    probe_args = ["--schedule", "tiny", "--runs", str(runs), "--results", str(scores)]
    out = run("ablation_probe.py", *probe_args, "--seeds", "1", "--tests", "8-scene", timeout=300)
    full = json.loads((scores / "tiny" / "probe" / "stcmot-seed1.json").read_text())
    assert set(full["interventions"]) == {
        "as trained",
        "no temporal",
        "descriptor off",
        "correlation off",
        "tdrm bypassed",
    }
    fair = json.loads((scores / "tiny" / "probe" / "fairmot-seed1.json").read_text())
    assert list(fair["interventions"]) == ["as trained"]
    for arm, probed in (("stcmot", full), ("fairmot", fair)):
        study = json.loads((scores / "tiny" / f"{arm}-seed1.json").read_text())
        cli = study["tests"]["8-scene"]["overall"]
        mem = probed["interventions"]["as trained"]["8-scene"]
        assert {k: mem[k] for k in ("MOTA", "IDF1", "IDSW")} == {
            k: cli[k] for k in ("MOTA", "IDF1", "IDSW")
        }
        assert 0 <= mem["ReID-NN"] <= 100 and 0 <= mem["AP50"] <= 100
    assert set(full["stats"]["8-scene"]) >= {"tebm_ws_abs", "tebm_z_train_abs", "tdrm_mhat_effect"}
    body = rows(out, "## 8-scene: as trained")
    assert [(r[0], r[2]) for r in body] == [("fairmot", "as trained")] + [
        ("stcmot", name)
        for name in (
            "as trained",
            "no temporal",
            "descriptor off",
            "correlation off",
            "tdrm bypassed",
        )
    ]
    assert "## 8-scene: what the heads compute" in out
    # the summary: one row per arm with a temporal head, its no-temporal difference from
    # the per-set table above
    reach = rows(out, "## Does frame t-1 reach the result?")
    no_temporal = next(r for r in body if r[2] == "no temporal")
    assert [r[:2] for r in reach] == [["stcmot", "1"]]
    assert reach[0][2] == f"{no_temporal[3]} / {no_temporal[4]}"
    alive = rows(out, "## Are the heads alive? (8-scene)")
    assert alive[0][0] == "stcmot" and all(c != "-" for c in alive[0][1:])

    # the transient gap: AP50 per frame group on the transient set and its clean twin
    out = run("transient_gap.py", *probe_args, "--seeds", "1", timeout=300)
    gap = {
        arm: json.loads((scores / "tiny" / "transient-gap" / f"{arm}-seed1.json").read_text())
        for arm in ("fairmot", "stcmot")
    }
    assert gap["fairmot"]["frames"] == {"degraded": 1, "after": 1, "other": 1}  # frames 2, 3, 1
    assert list(gap["fairmot"]["passes"]) == ["as trained"]
    assert list(gap["stcmot"]["passes"]) == ["as trained", "no temporal"]
    twin = (runs / "testsets" / "test-transient-clean" / "synth.json").read_text()
    assert json.loads(twin)["sequences"][0]["transient_frames"] == []
    # outside the degraded frame the twin's frames are the transient set's: a network that
    # reads frame t alone detects them alike, and frame 1 (its own t-1) alike for any network
    fair = gap["fairmot"]["passes"]["as trained"]
    assert fair["transient"]["other"] == fair["clean"]["other"]
    assert fair["transient"]["after"] == fair["clean"]["after"]
    full = gap["stcmot"]["passes"]
    assert full["as trained"]["transient"]["other"] == full["as trained"]["clean"]["other"]
    costs = rows(out, "## AP50 by frame group")
    assert [r[:2] for r in costs] == [["fairmot", "1"], ["stcmot", "1"]]
    assert costs[0][10] == "0.0"  # fairmot's cost on the other frames
    assert [r[0] for r in rows(out, "## The cost against fairmot")] == ["stcmot"]
    assert [r[0] for r in rows(out, "## What frame t-1 buys")] == ["stcmot"]


def test_backends_tiny(tmp_path):
    out = run(
        "backends.py",
        "--configs",
        "synthetic",
        "--rounds",
        "1",
        "--frames",
        "1",
        "--workers",
        "2",
        "--workers-frames",
        "6",
        "--json",
        str(tmp_path / "b.json"),
    )
    title = "Streaming step per backend"
    assert columns(out, title) == [
        "config",
        "input",
        "backend",
        "ms/frame",
        "frames/s",
        "x eager fp32",
        "warm-up s",
    ]
    assert [r[2] for r in rows(out, title)] == ["torch fp32", "torch bf16", "onnxruntime"]
    title = "One process against worker processes"
    assert [r[:2] for r in rows(out, title)] == [["1", "2"], ["2", "1"], ["1", "1"]]
    assert [r[-1] for r in rows(out, title)] == ["True", "True", "True"]
    assert (tmp_path / "b.json").is_file()


def test_gpu_train_tiny_on_the_cpu(tmp_path):
    """The GPU training check's plumbing: real fits of a few steps in two precisions."""
    out = run(
        "gpu_train.py",
        "--accelerator",
        "cpu",
        "--recipe",
        "synthetic",
        "--size",
        "64x96",
        "--override",
        "model.backbone={name: tiny}",
        "--override",
        "model.head_conv=16",
        "--override",
        "data.max_objects=64",
        "--steps",
        "12",
        "--batch",
        "2",
        "--precisions",
        "32-true,bf16-mixed",
        "--json",
        str(tmp_path / "t.json"),
    )
    title = "12 training steps of synthetic at 64x96, batch 2"
    body = rows(out, title)
    assert [r[0] for r in body] == ["32-true", "bf16-mixed"]
    assert all(r[-2] in ("MET", "NOT MET") for r in body)
    doc = __import__("json").loads((tmp_path / "t.json").read_text())
    assert [r["steps"] for r in doc["rows"]] == [12, 12]
    assert all(r["hm_first10"] > 0 and r["pairs_per_s"] > 0 for r in doc["rows"])


def test_frame_check_benchmark_finds_the_cut_frame_in_each_mode():
    out = run("frame_check.py", "--frames", "20", "--size", "128x96", "--repeat", "1")
    lines = out.splitlines()
    modes = [line.split()[0] for line in lines if line.startswith(("header", "decode"))]
    assert modes == ["header", "decode"], out
    assert "cheaper than decoding" in out
