"""Run folders get a fresh suffix instead of overwriting."""

import pytest

from stcmot.errors import StcmotError
from stcmot.runs import new_run_dir


def test_fresh_suffix(tmp_path):
    a = new_run_dir(tmp_path, "fit", "visdrone")
    b = new_run_dir(tmp_path, "fit", "visdrone")
    c = new_run_dir(tmp_path, "fit", "visdrone")
    assert [p.name for p in (a, b, c)] == ["visdrone", "visdrone-2", "visdrone-3"]
    assert a.parent == tmp_path / "fit" and all(p.is_dir() for p in (a, b, c))
    assert new_run_dir(tmp_path, "fit", "visdrone", exist_ok=True) == a


def test_bad_name(tmp_path):
    with pytest.raises(StcmotError, match="run name"):
        new_run_dir(tmp_path, "fit", "../escape")


def test_start_run_writes_the_resolved_recipe(tmp_path):
    from stcmot.config import load_recipe
    from stcmot.runs import start_run

    cfg = load_recipe("visdrone-tebm", [f"run.root={tmp_path}", "trainer.max_epochs=2"])
    first = start_run(cfg, "fit")
    second = start_run(cfg, "fit")
    assert (first.name, second.name) == ("visdrone-tebm", "visdrone-tebm-2")
    again = load_recipe(first / "config.yaml")
    assert again == cfg and again.model.heads.tdrm is None
    assert start_run(cfg, "fit", name="mine").name == "mine"
