"""The README's Python blocks run as written (the second at a tiny size: a few literal sizes
replaced, each replacement checked to be there). Its shell blocks run in
tests/test_documented_commands.py."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from stcmot.synth import SynthConfig, synthesize

README = Path(__file__).resolve().parents[1] / "README.md"


def _blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(encoding="utf-8"), flags=re.S)


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    """A folder with the README's paths: data/synthetic/train (the model is the bundled demo)."""
    root = tmp_path_factory.mktemp("readme")
    synthesize(
        root / "data/synthetic/train", SynthConfig(sequences=1, frames=4, size=(160, 96), seed=4)
    )
    return root


def test_the_first_python_block_runs(workdir, monkeypatch, capsys):
    monkeypatch.chdir(workdir)
    exec(compile(_blocks()[0], "README.md", "exec"), {})
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("synth_0000 4 (160, 96)")


def test_the_recipe_free_block_runs_at_a_tiny_size(workdir, monkeypatch):
    code = _blocks()[1]
    for old, new in [
        ('"timm:regnetx_002"', '"tiny"'),
        (
            "L.Trainer(max_epochs=12,",
            "L.Trainer(max_steps=1, logger=False, enable_checkpointing=False,",
        ),
        ("input_size=(320, 512), batch_size=2", "input_size=(64, 96), batch_size=2"),
        ("                input_size=(320, 512))", "                input_size=(64, 96))"),
    ]:
        assert old in code, old
        code = code.replace(old, new)
    monkeypatch.chdir(workdir)
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    assert namespace["module"].trainer.global_step == 1
