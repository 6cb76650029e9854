"""Checkpoints and result files are written to a temporary name and renamed into place: a
process killed (SIGKILL) in the middle of a write never leaves a corrupt ``last.ckpt`` or a half
``<seq>.txt`` under the final name.

A subprocess imports torch and Lightning once, then for every round forks a writer that saves a
4 MiB checkpoint with the checkpoint IO ``stcmot fit`` uses and writes a 20,000-row result file
with the writer ``stcmot track`` uses, over and over, each iteration with its own content. The
test SIGKILLs the writer at a random moment and checks what is left on disk.
"""

from __future__ import annotations

import contextlib
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from stcmot.eval.results import read_results

ROWS = 20_000
ROUNDS = 6

WRITER = r"""
import os, sys
from pathlib import Path

import numpy as np
import torch

from stcmot.callbacks import AtomicCheckpointIO
from stcmot.eval.results import write_results

torch.set_num_threads(1)
out = Path(sys.argv[1])
rows = int(sys.argv[2])
io = AtomicCheckpointIO()  # Lightning was imported with the module, once
print("ready", flush=True)
for line in sys.stdin:  # one line per round: the round number
    pid = os.fork()
    if pid == 0:  # the writer: runs until it is killed
        i = int(line) * 100_000
        frames = np.arange(1, rows + 1)
        while True:
            i += 1
            state = {f"layer{k}.weight": torch.full((256, 1024), float(i)) for k in range(4)}
            io.save_checkpoint({"iteration": i, "state_dict": state}, out / "last.ckpt")
            boxes = np.stack([frames % 97, np.full(rows, i % 89), frames % 13 + 1, np.ones(rows)], 1)
            write_results(out / "seq.txt", frames, np.full(rows, i), boxes, np.full(rows, 0.5),
                          np.full(rows, 4), format="visdrone")
    print(pid, flush=True)
    os.waitpid(pid, 0)
    print("reaped", flush=True)
"""


def _check_checkpoint(path: Path) -> int | None:
    """None when absent; else it must load and be one iteration's full content."""
    if not path.exists():
        return None
    ckpt = torch.load(path, weights_only=True)
    i = ckpt["iteration"]
    assert sorted(ckpt["state_dict"]) == [f"layer{k}.weight" for k in range(4)]
    for t in ckpt["state_dict"].values():
        assert t.shape == (256, 1024) and bool((t == float(i)).all()), (i, t.unique())
    return i


def _check_results(path: Path) -> int | None:
    """None when absent; else it must parse fully: every row of one iteration."""
    if not path.exists():
        return None
    assert path.read_bytes().endswith(b"\n")
    res = read_results(path, "visdrone")
    assert len(res) == ROWS
    i = int(res.track_id[0])
    frames = np.arange(1, ROWS + 1)
    np.testing.assert_array_equal(res.track_id, np.full(ROWS, i))
    np.testing.assert_array_equal(res.frame, frames)
    np.testing.assert_array_equal(res.lines, frames)
    want = np.stack([frames % 97, np.full(ROWS, i % 89), frames % 13 + 1, np.ones(ROWS)], 1)
    np.testing.assert_array_equal(res.boxes, want)
    np.testing.assert_array_equal(res.category, np.full(ROWS, 4))
    return i


def _round_of(path: Path) -> int | None:
    """The round that wrote the result file now at ``path`` (from its first row's id)."""
    try:
        with path.open() as fh:
            return int(fh.readline().split(",")[1]) // 100_000
    except FileNotFoundError:
        return None


def _only_hidden_temporaries(folder: Path) -> list[str]:
    """Every file but the two final ones is a hidden ``.<final name>.*.tmp`` temporary."""
    names = sorted(p.name for p in folder.iterdir())
    temps = [n for n in names if n not in ("last.ckpt", "seq.txt")]
    for n in temps:
        assert n.startswith((".last.ckpt.", ".seq.txt.")) and n.endswith(".tmp"), names
    return temps


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")
def test_kill_during_writes_leaves_old_or_new_file_never_a_partial_one(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    proc = subprocess.Popen(
        [sys.executable, "-c", WRITER, str(out), str(ROWS)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    watchdog = threading.Timer(120, proc.kill)  # never hang the suite
    watchdog.start()
    rng = random.Random(20240607)
    seen = []
    pid = None  # the live writer
    try:
        assert proc.stdout.readline() == "ready\n", proc.stderr.read()
        for r in range(ROUNDS):
            proc.stdin.write(f"{r}\n")
            proc.stdin.flush()
            pid = int(proc.stdout.readline())
            if r == ROUNDS - 1:  # the last round: a result file of this round is in place first
                deadline = time.monotonic() + 60
                while _round_of(out / "seq.txt") != r:
                    assert time.monotonic() < deadline, "the writer never finished a result file"
                    time.sleep(0.01)
            time.sleep(rng.uniform(0.05, 0.4))
            os.kill(pid, signal.SIGKILL)
            assert proc.stdout.readline() == "reaped\n"
            pid = None
            ckpt, res = _check_checkpoint(out / "last.ckpt"), _check_results(out / "seq.txt")
            _only_hidden_temporaries(out)
            seen.append((ckpt, res))
    finally:
        watchdog.cancel()
        if pid is not None:  # not reaped: the test failed mid-round
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        proc.kill()
        proc.wait()
    # the last round killed the writer after it had written both files: both are there, whole
    assert seen[-1][0] is not None and seen[-1][1] is not None, seen
    assert seen[-1][0] // 100_000 == seen[-1][1] // 100_000 == ROUNDS - 1, seen
