"""Many sequences at once: `stcmot track --workers N` and torchrun ranks write the files one
process writes, and resume as one process does (stcmot.parallel)."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from stcmot import load_sequences
from stcmot.cli import main
from stcmot.parallel import split_balanced
from stcmot.synth import SynthConfig, synthesize


def _files(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.glob("*.txt"))}


@pytest.fixture(scope="module")
def data(tmp_path_factory, peaked_onnx):
    """Four short sequences, their noisy detection files, and an exported model
    (``peaked_onnx``: many arbitrary boxes, which any numeric difference would move)."""
    root = tmp_path_factory.mktemp("par")
    synthesize(root / "data", SynthConfig(sequences=4, frames=8, size=(192, 128), seed=21))
    dets = root / "dets"
    dets.mkdir()
    rng = np.random.default_rng(1)
    for s in load_sequences(root / "data"):
        a = s.annotations
        n = len(a)
        rows = np.column_stack(
            [a.frame, -np.ones(n), a.boxes + rng.normal(0, 0.5, (n, 4)), rng.uniform(0.5, 1, n)]
        )
        np.savetxt(dets / f"{s.name}.txt", rows, fmt="%.3f", delimiter=",")
    (root / "m.onnx").symlink_to(peaked_onnx)
    return root


def test_split_is_balanced_and_the_same_on_every_rank():
    sizes = {"a": 100, "b": 60, "c": 50, "d": 40, "e": 10}
    parts = split_balanced(sizes, 2)
    assert sorted(sum(parts, [])) == sorted(sizes)
    loads = [sum(sizes[n] for n in p) for p in parts]
    assert max(loads) - min(loads) <= max(sizes.values())
    assert split_balanced(dict(reversed(sizes.items())), 2) == parts  # order of input: none
    assert split_balanced(sizes, 7)[5:] == [[], []]


@pytest.mark.parametrize("kind", ["detections", "onnx"])
def test_workers_write_the_files_of_one_process(data, tmp_path, capsys, monkeypatch, kind):
    """Two worker processes of one thread each, against one process of one thread: the same
    files, byte for byte (a process on more threads can round convolutions otherwise)."""
    args = (
        ["--detections", str(data / "dets")]
        if kind == "detections"
        else ["--onnx", str(data / "m.onnx"), "--source", str(data / "data")]
    )
    common = ["track", *args, "--no-progress"]
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        assert main([*common, "--out", str(tmp_path / "one")]) == 0
    finally:
        torch.set_num_threads(threads)
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    capsys.readouterr()
    assert main([*common, "--workers", "2", "--out", str(tmp_path / "two")]) == 0
    err = capsys.readouterr().err
    assert "tracking 4 sequence(s) over 2 workers" in err
    one = _files(tmp_path / "one")
    assert len(one) == 4 and all(one.values())
    assert _files(tmp_path / "two") == one
    # resume: two files lost and one half-written file left by a killed run are redone
    (tmp_path / "two" / "synth_0001.txt").unlink()
    (tmp_path / "two" / "synth_0003.txt").unlink()
    (tmp_path / "two" / ".synth_0003.txt.x1.tmp").write_text("half")
    assert main([*common, "--workers", "2", "--resume", "--out", str(tmp_path / "two")]) == 0
    err = capsys.readouterr().err
    assert "synth_0000: done already, skipped" in err and "tracking 2 sequence(s)" in err
    assert _files(tmp_path / "two") == one and not list((tmp_path / "two").glob(".*"))


def test_a_worker_error_is_one_line(data, tmp_path, capsys):
    broken = tmp_path / "data"
    synthesize(broken, SynthConfig(sequences=2, frames=4, size=(192, 128), seed=3))
    frame = sorted((broken / "sequences" / "synth_0001").glob("*.jpg"))[2]
    frame.write_bytes(b"not a jpeg")
    code = main(
        ["track", "--onnx", str(data / "m.onnx"), "--source", str(broken), "--workers", "2"]
        + ["--no-progress", "--out", str(tmp_path / "out")]
    )
    err = capsys.readouterr().err
    assert code == 2
    (line,) = [x for x in err.splitlines() if x.startswith("stcmot: error:")]
    assert frame.name in line and "Traceback" not in err


def test_torchrun_ranks_share_the_sequences(data, tmp_path):
    """``torchrun --nproc-per-node 2 -m stcmot.cli track ...``: each rank tracks its share into
    one folder; together the files equal one process's."""
    assert main(["track", "--detections", str(data / "dets"), "--out", str(tmp_path / "one")]) == 0
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc-per-node", "2"]
    cmd += ["-m", "stcmot.cli", "track", "--detections", str(data / "dets")]
    cmd += ["--no-progress", "--out", str(tmp_path / "ranks")]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "rank 0 of 2" in proc.stderr and "rank 1 of 2" in proc.stderr
    assert _files(tmp_path / "ranks") == _files(tmp_path / "one")
    # under torchrun every rank must write to one named folder
    cmd = [c for c in cmd if c not in ("--out", str(tmp_path / "ranks"))]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode != 0 and "give --out" in proc.stderr
