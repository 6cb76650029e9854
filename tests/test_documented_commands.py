"""Every documented command sequence runs as written, in the order a reader follows it: the
README's shell blocks, then docs/research.md's, in one working folder (a clean checkout's
``examples/`` beside it), each command after the ones before it.

The only changes to the text: a training run trains two steps of the tiny test network (its
data, paths, names and everything else as written; a command that sets one of those keys
keeps its own value), and the composed-network example takes 2 steps instead of 200. Install
and test commands (``pip``, ``pytest``) are not run here; the benchmark scripts have their own
tests.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from stcmot.cli import main

REPO = Path(__file__).resolve().parents[1]
DOCS = ["README.md", "docs/research.md"]  # the reader's order
FIT_EXTRA = {
    "trainer.max_steps": "2",
    "model.backbone": "{name: tiny}",
    "model.head_conv": "16",
    "trainer.limit_val_batches": "2",
    "callbacks.progress_bar": "none",
}
REPLACE = {"python examples/compose_network.py": [("--steps 200", "--steps 2")]}
NOT_RUN = ("pip ", "pytest", "python benchmarks/", "python docs/", "nice ")


def documented_commands() -> list[tuple[str, str]]:
    """(doc, command) for every command line of the docs' ```bash blocks, in order."""
    found = []
    for doc in DOCS:
        text = (REPO / doc).read_text(encoding="utf-8")
        for block in re.findall(r"```bash\n(.*?)```", text, flags=re.S):
            for line in block.replace("\\\n", " ").splitlines():
                words = shlex.split(line, comments=True)
                if words:
                    found.append((doc, shlex.join(words)))
    return found


def _as_tested(command: str) -> list[str]:
    for prefix, pairs in REPLACE.items():
        if command.startswith(prefix):
            for old, new in pairs:
                assert old in command, (command, old)  # the doc still says what is replaced
                command = command.replace(old, new)
    words = shlex.split(command)
    if words[:2] == ["stcmot", "fit"]:
        given = {w.split("=", 1)[0] for w in words if "=" in w and not w.startswith("-")}
        words += [f"{k}={v}" for k, v in FIT_EXTRA.items() if k not in given]
    return words


def test_the_docs_have_the_sequences_this_test_runs():
    commands = [c for _, c in documented_commands()]
    assert any(c.startswith("stcmot track --ckpt demo") for c in commands)
    assert any(c.startswith("stcmot fit --recipe synthetic") for c in commands)
    assert sum(c.startswith("stcmot fit --import") for c in commands) == 2
    assert any("--save-detections" in c for c in commands)


def test_every_documented_command_sequence_runs_as_written(tmp_path, monkeypatch, capsys):
    (tmp_path / "examples").symlink_to(REPO / "examples")
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("STCMOT_DATA", raising=False)  # the docs' paths: ./data
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    ran = 0
    for doc, command in documented_commands():
        if command.startswith(NOT_RUN):
            continue
        words = _as_tested(command)
        if words[0] == "stcmot":
            code = main(words[1:])
            err = capsys.readouterr().err
            assert code == 0, f"{doc}: {command}\n{err[-3000:]}"
        else:
            assert words[0] == "python", f"{doc}: a command this test does not know: {command}"
            env = {**os.environ, "OMP_NUM_THREADS": "1"}
            out = subprocess.run(
                [sys.executable, *words[1:]],
                capture_output=True,
                text=True,
                cwd=tmp_path,
                env=env,
                timeout=600,
            )
            assert out.returncode == 0, f"{doc}: {command}\n{out.stderr[-3000:]}"
        ran += 1
    assert ran >= 10
    # what the sequences promise, there at the end
    for path in (
        "results/demo",
        "runs/fit/synthetic/checkpoints/last.ckpt",
        "runs/fit/custom-tebm/checkpoints/last.ckpt",
        "runs/fit/custom-backbone/checkpoints/last.ckpt",
        "results/iou-linker",
        "composed.ckpt",
    ):
        assert (tmp_path / path).exists(), path
    assert not (tmp_path / "runs/fit/synthetic-2").exists()  # no run took another's name
    assert list((tmp_path / "results/demo").glob("*.mp4"))


@pytest.mark.parametrize("command", ["stcmot fit --recipe synthetic --name x a=1"])
def test_a_fit_is_shortened_only_where_it_does_not_say_otherwise(command):
    words = _as_tested(command + " trainer.max_steps=5")
    assert words.count("trainer.max_steps=5") == 1 and "trainer.max_steps=2" not in words
    assert "model.backbone={name: tiny}" in words
