"""Running the real CLI in-process and checking the one-line user-error contract."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from stcmot.cli import main

# a fit of a tiny network on a few frames: one epoch of two steps (append data roots, run.root)
TINY_FIT = [
    "data.input_size=[64,96]",
    "data.batch_size=2",
    "data.num_workers=0",
    "data.max_objects=64",
    "model.backbone={name: tiny}",
    "model.head_conv=16",
    "trainer.max_epochs=1",
    "trainer.limit_train_batches=2",
    "trainer.limit_val_batches=1",
    "callbacks.progress_bar=none",
    "callbacks.checkpoint.monitor=null",
]


def cli(capsys, *argv) -> tuple[int, str, list[str]]:
    """``stcmot.cli.main(argv)``: exit code, stdout, stderr lines."""
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err.splitlines()


def cli_subprocess(*argv, cwd: Path) -> tuple[int, str, list[str]]:
    """The CLI in a fresh interpreter: stderr as the user sees it, C libraries' output included."""
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.run(
        [sys.executable, "-m", "stcmot.cli", *map(str, argv)],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    return proc.returncode, proc.stdout, proc.stderr.splitlines()


def user_error(code: int, err: list[str], *parts: str) -> str:
    """Exit code 2 and exactly one stderr line ``stcmot: error: ...`` holding every part."""
    assert code == 2, (code, err)
    assert len(err) == 1, err
    line = err[0]
    assert line.startswith("stcmot: error: "), line
    for part in parts:
        assert part in line, (part, line)
    return line


def nothing_left(folder: Path, *names: str) -> None:
    """None of ``names`` exists under ``folder``, and no temporary file is left there."""
    for name in names:
        assert not (folder / name).exists(), f"{name} left behind"
    leftovers = [p for p in folder.rglob("*.tmp")]
    assert not leftovers, leftovers
