"""Recipes: bundled recipes, inheritance, interpolation, overrides, validation messages."""

from __future__ import annotations

import pytest

from stcmot.config import find_recipe, list_recipes, load_recipe, parse_overrides, save_recipe
from stcmot.errors import RecipeError

BUNDLED = {
    "synthetic",
    "visdrone",
    "visdrone-fairmot",
    "visdrone-tebm",
    "visdrone-tdrm",
    "uavdt",
    "uavdt-fairmot",
    "uavdt-tebm",
    "uavdt-tdrm",
}


def test_bundled_recipes_all_load():
    assert BUNDLED <= set(list_recipes())
    for name in BUNDLED:
        cfg = load_recipe(name)
        assert cfg.name == name
        assert cfg.model.num_classes == cfg.data.num_classes == len(cfg.data.classes)


def test_paper_hyper_parameters():
    for name in ("visdrone", "uavdt"):
        cfg = load_recipe(name)
        assert cfg.optim.name == "adam" and cfg.optim.lr == pytest.approx(7e-5)
        assert list(cfg.optim.lr_steps) == [20] and cfg.optim.lr_gamma == pytest.approx(0.1)
        assert cfg.trainer.max_epochs == 30
        assert cfg.data.batch_size == 16
        assert list(cfg.data.input_size) == [608, 1088]
        assert cfg.data.sampler.name == "adjacent" and cfg.data.sampler.max_gap == 3
    uavdt = load_recipe("uavdt")
    assert uavdt.data.num_classes == 1 and uavdt.model.num_classes == 1
    assert len(uavdt.data.train_sequences) == 30 and len(uavdt.data.test_sequences) == 20
    assert not set(uavdt.data.train_sequences) & set(uavdt.data.test_sequences)


def test_ablation_overlays_table_ii():
    heads = {
        n: {k for k, v in load_recipe(n).model.heads.items() if v is not None} for n in BUNDLED
    }
    for ds in ("visdrone", "uavdt"):
        assert heads[f"{ds}-fairmot"] == {"det", "reid"}
        assert heads[f"{ds}-tebm"] == {"det", "reid", "tebm"}
        assert heads[f"{ds}-tdrm"] == {"det", "reid", "tdrm"}
        assert heads[ds] == {"det", "reid", "tebm", "tdrm"}


def test_overrides_and_interpolation():
    cfg = load_recipe(
        "visdrone", ["trainer.max_epochs=2", "data.classes=[1,4,5,6,9]", "data.num_classes=5"]
    )
    assert cfg.trainer.max_epochs == 2
    assert cfg.model.num_classes == 5  # ${data.num_classes}
    cfg = load_recipe("visdrone", ["tracker=sort"])
    assert cfg.tracker == "sort"


def test_env_var_data_root(monkeypatch, tmp_path):
    monkeypatch.setenv("STCMOT_DATA", str(tmp_path))
    cfg = load_recipe("visdrone")
    assert cfg.data.train == f"{tmp_path}/VisDrone2019-MOT-train"
    monkeypatch.delenv("STCMOT_DATA")
    assert load_recipe("visdrone").data.train == "data/VisDrone2019-MOT-train"


def test_plugin_spec_with_new_name_replaces_old_kwargs():
    cfg = load_recipe("visdrone", ["data.sampler={name: fixed, gap: 2}"])
    assert dict(cfg.data.sampler) == {"name": "fixed", "gap": 2}


def test_recipe_by_path_and_base_chain(tmp_path, monkeypatch):
    (tmp_path / "mine.yaml").write_text("base: visdrone\nname: mine\ndata:\n  batch_size: 2\n")
    (tmp_path / "child.yaml").write_text("base: mine.yaml\noptim:\n  lr: 1.0e-3\n")
    cfg = load_recipe(tmp_path / "child.yaml")
    assert (cfg.name, cfg.data.batch_size, cfg.optim.lr) == ("mine", 2, 1e-3)
    assert cfg.trainer.max_epochs == 30  # from visdrone two levels down
    # a bare name resolves to the bundled recipe unless such a file is in the working directory
    monkeypatch.chdir(tmp_path)
    assert find_recipe("visdrone.yaml").parent.name == "recipes"
    (tmp_path / "visdrone.yaml").write_text("base: uavdt\n")
    assert find_recipe("visdrone.yaml").resolve() == (tmp_path / "visdrone.yaml").resolve()
    assert find_recipe("visdrone").resolve() == (tmp_path / "visdrone.yaml").resolve()


def _error(recipe, overrides=()) -> RecipeError:
    with pytest.raises(RecipeError) as exc:
        load_recipe(recipe, overrides)
    return exc.value


def test_unknown_key_in_file_names_file_line_and_key(tmp_path):
    path = tmp_path / "typo.yaml"
    path.write_text("base: visdrone\ndata:\n  batch_size: 2\n  agument:\n    flip: 0.1\n")
    err = _error(path)
    assert (err.file, err.line, err.field) == (str(path), 4, "data.agument")
    assert "did you mean 'augment'" in err.one_line()
    assert "\n" not in err.one_line()


def test_wrong_type_names_expected_type(tmp_path):
    path = tmp_path / "t.yaml"
    path.write_text("base: visdrone\noptim:\n  lr: fast\n")
    err = _error(path)
    assert (err.line, err.field) == (3, "optim.lr")
    assert "expected float, got str 'fast'" in err.message
    err = _error("visdrone", ["data.batch_size=abc"])
    assert err.file.startswith("command line") and "expected int" in err.message


def test_missing_required_value(tmp_path):
    path = tmp_path / "m.yaml"
    path.write_text("data:\n  train: ???\n")
    err = _error(path)
    assert err.field == "data.train" and "missing required value" in err.message


def test_trainer_keys_are_lightning_arguments():
    err = _error("visdrone", ["trainer.max_epoch=2"])
    assert err.field == "trainer.max_epoch" and "did you mean 'max_epochs'" in err.message


def test_base_errors(tmp_path):
    (tmp_path / "a.yaml").write_text("base: b.yaml\n")
    (tmp_path / "b.yaml").write_text("base: a.yaml\n")
    assert "cycle" in _error(tmp_path / "a.yaml").message
    (tmp_path / "c.yaml").write_text("data:\n  batch_size: 2\nbase: nothere.yaml\n")
    err = _error(tmp_path / "c.yaml")
    assert err.line == 3 and "not found" in err.message


def test_bad_override_syntax_and_bad_yaml(tmp_path):
    assert "key=value" in _error("visdrone", ["trainer.max_epochs"]).message
    assert "key=value" in _error("visdrone", ["=3"]).message
    (tmp_path / "bad.yaml").write_text("data: [1\n")
    assert "invalid YAML" in _error(tmp_path / "bad.yaml").message
    assert parse_overrides(["a.b=[1, 2]", "c=null", "d=x y"]) == [
        ("a.b", [1, 2], "a.b=[1, 2]"),
        ("c", None, "c=null"),
        ("d", "x y", "d=x y"),
    ]


def test_semantic_checks():
    assert "multiples of 32" in _error("visdrone", ["data.input_size=[600,1088]"]).message
    assert "num_classes" in _error("visdrone", ["data.num_classes=3"]).message
    err = _error("visdrone", ["data.augment.crop=[640,320]"])
    assert err.field == "data.augment.crop" and "at most data.input_size [608, 1088]" in err.message
    assert "multiples of 32" in _error("visdrone", ["data.augment.crop=[100,320]"]).message


def test_unknown_recipe_lists_close_matches():
    err = _error("visdrne")
    assert "did you mean visdrone" in err.message


def test_plugin_check_names_the_key():
    with pytest.raises(RecipeError) as exc:
        load_recipe("visdrone", ["data.sampler.max_gapp=2"], plugins=["samplers"])
    assert (
        exc.value.field == "data.sampler.max_gapp" and "did you mean 'max_gap'" in exc.value.message
    )
    with pytest.raises(RecipeError) as exc:
        load_recipe("visdrone", ["data.sampler=adjacnt"], plugins=["samplers"])
    assert "did you mean 'adjacent'" in exc.value.message


def test_saved_recipe_reloads_identically(tmp_path):
    cfg = load_recipe("uavdt-tebm", ["trainer.max_epochs=3"])
    out = save_recipe(cfg, tmp_path / "run" / "config.yaml")
    again = load_recipe(out)
    assert again == cfg


def test_yaml_1_2_floats(tmp_path):
    """``5e-4`` is a string in YAML 1.1 (PyYAML); recipes read it as the float users mean."""
    (tmp_path / "f.yaml").write_text("base: visdrone\noptim:\n  lr: 5e-4\n")
    assert load_recipe(tmp_path / "f.yaml").optim.lr == pytest.approx(5e-4)
    assert load_recipe("visdrone", ["optim.lr=1e-3"]).optim.lr == pytest.approx(1e-3)
