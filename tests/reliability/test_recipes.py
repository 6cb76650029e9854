"""Bad recipes: every mistake is one ``stcmot: error:`` line naming the file, line and key, and
``stcmot fit`` stops before it writes anything."""

from __future__ import annotations

from pathlib import Path

import pytest

from stcmot.config import load_recipe
from stcmot.errors import RecipeError

from ._helpers import TINY_FIT, cli, cli_subprocess, nothing_left, user_error

BASE = "base: synthetic\nname: mine\ndata:\n  batch_size: 2\n"


def _fit(capsys, tmp_path: Path, recipe: str, *overrides: str):
    """``stcmot fit`` from ``tmp_path`` (so a stray ``runs/`` would land there)."""
    code, _, err = cli(capsys, "fit", "--recipe", recipe, f"run.root={tmp_path}/runs", *overrides)
    nothing_left(tmp_path, "runs", "data")
    return code, err


@pytest.fixture
def recipes(tmp_path, monkeypatch) -> Path:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "base.yaml").write_text(BASE)
    return tmp_path


def _write(folder: Path, name: str, text: str) -> str:
    (folder / name).write_text(text)
    return name


def test_unknown_key_names_file_line_key_and_close_match(recipes, capsys):
    name = _write(recipes, "mine.yaml", "base: base\ndata:\n  agument: {}\n")
    code, err = _fit(capsys, recipes, name)
    user_error(
        code, err, "mine.yaml:3: data.agument: unknown key; did you mean 'augment'?", "valid keys:"
    )


def test_wrong_type(recipes, capsys):
    name = _write(recipes, "mine.yaml", "base: base\ndata:\n  batch_size: two\n")
    code, err = _fit(capsys, recipes, name)
    user_error(code, err, "mine.yaml:3: data.batch_size: expected int, got str 'two'")


def test_wrong_type_in_a_nested_section(recipes, capsys):
    name = _write(recipes, "mine.yaml", "base: base\ndata:\n  augment:\n    flip: [0.5]\n")
    code, err = _fit(capsys, recipes, name)
    user_error(code, err, "mine.yaml:4: data.augment.flip: expected float, got list [0.5]")


def test_missing_required_value(recipes, capsys):
    name = _write(recipes, "mine.yaml", "name: mine\n")  # no data.train
    code, err = _fit(capsys, recipes, name)
    user_error(code, err, "data.train: missing required value (expected str)")


def test_missing_required_value_names_the_recipe(recipes):
    _write(recipes, "mine.yaml", "name: mine\n")
    with pytest.raises(RecipeError) as exc:
        load_recipe("mine.yaml")
    assert exc.value.file == "mine.yaml" and exc.value.field == "data.train"


@pytest.mark.parametrize(
    "files",
    [
        {"a.yaml": "base: a\n"},  # itself
        {"a.yaml": "base: b\n", "b.yaml": "base: a.yaml\n"},
        {"a.yaml": "base: [base, b]\n", "b.yaml": "base: c\n", "c.yaml": "base: b\n"},
    ],
    ids=["self", "two-files", "three-files"],
)
def test_base_cycle(recipes, capsys, files):
    for name, text in files.items():
        _write(recipes, name, text)
    code, err = _fit(capsys, recipes, "a.yaml")
    line = user_error(code, err, ": base: cycle in base recipes: ", " -> ")
    last = sorted(files)[-1] if len(files) > 1 else "a.yaml"
    assert line.startswith(f"stcmot: error: {recipes / last}:1: base:"), line


def test_missing_base_file(recipes, capsys):
    name = _write(recipes, "mine.yaml", "name: mine\nbase: nothere.yaml\n")
    code, err = _fit(capsys, recipes, name)
    user_error(
        code, err, "mine.yaml:2: base: recipe 'nothere.yaml' not found", "(bundled: synthetic"
    )


def test_missing_recipe_file_suggests_bundled_names(recipes, capsys):
    code, err = _fit(capsys, recipes, "synthtic")
    user_error(code, err, "recipe 'synthtic' not found", "did you mean synthetic?")


def test_invalid_yaml_names_the_line(recipes, capsys):
    name = _write(recipes, "mine.yaml", "base: base\ndata:\n  batch_size: [1, 2\n")
    code, err = _fit(capsys, recipes, name)
    user_error(code, err, "mine.yaml:4: invalid YAML:")


@pytest.mark.parametrize(
    "override", ["data.batch_size", "data..batch_size=2", "=2", "data.batch size=2", "1data=2"]
)
def test_bad_override_syntax(recipes, capsys, override):
    code, err = _fit(capsys, recipes, "base.yaml", override)
    user_error(
        code, err, f"command line: bad override {override!r}: expected key=value with a dotted key"
    )


def test_override_of_a_wrong_type_names_the_override(recipes, capsys):
    code, err = _fit(capsys, recipes, "base.yaml", "data.batch_size=[1")
    user_error(code, err, "command line (data.batch_size=[1): data.batch_size: expected int")


def test_override_below_a_scalar_names_the_override(recipes, capsys):
    code, err = _fit(capsys, recipes, "base.yaml", "data.batch_size.x=1")
    user_error(code, err, "command line (data.batch_size.x=1): data.batch_size")


@pytest.mark.parametrize(
    ("text", "where", "message"),
    [
        (
            "base: base\nmodel:\n  backbone: {name: dla35}\n",
            "mine.yaml:3: model.backbone",
            "unknown backbone 'dla35'; did you mean 'dla34'?",
        ),
        (
            "base: base\ndata:\n  sampler: adjacnt\n",
            "mine.yaml:3: data.sampler",
            "unknown sampler 'adjacnt'; did you mean 'adjacent'?",
        ),
        (
            "base: base\ndata:\n  sampler: {name: adjacent, max_gapp: 2}\n",
            "mine.yaml:3: data.sampler.max_gapp",
            "sampler 'adjacent' has no parameter 'max_gapp'; did you mean 'max_gap'",
        ),
        (
            "base: base\ndata:\n  format: visdron\n",
            "mine.yaml:3: data.format",
            "did you mean 'visdrone'?",
        ),
    ],
    ids=["backbone", "sampler", "plugin-parameter", "dataset-format"],
)
def test_unknown_registry_name_in_a_file(recipes, capsys, text, where, message):
    name = _write(recipes, "mine.yaml", text)
    code, err = _fit(capsys, recipes, name)
    user_error(code, err, where, message)


def test_unknown_registry_name_in_an_override(recipes, capsys):
    code, err = _fit(capsys, recipes, "base.yaml", "model.backbone=dla35")
    user_error(
        code,
        err,
        "command line (model.backbone=dla35): model.backbone: unknown backbone 'dla35'; "
        "did you mean 'dla34'? (registered: ",
    )


def test_unknown_tracker_name(recipes, capsys, tmp_path):
    dets = tmp_path / "dets"
    dets.mkdir()
    (dets / "seq.txt").write_text("1,-1,10,10,20,20,0.9\n")
    code, _, err = cli(
        capsys, "track", "--detections", dets, "--tracker", "bytetrak", "--out", tmp_path / "o"
    )
    user_error(code, err, "unknown tracker 'bytetrak'; did you mean 'bytetrack'?")
    nothing_left(tmp_path, "o", "runs")


def test_unknown_tracker_name_override_names_the_override(recipes, capsys):
    code, _, err = cli(capsys, "print-recipe", "base.yaml", "tracker.name=bytetrak")
    user_error(code, err, "command line (tracker.name=bytetrak): tracker")


@pytest.mark.parametrize(
    ("tracker", "line", "where", "message"),
    [
        (
            "  name: bytetrack\n  output_box: centre\n",
            4,
            "tracker.output_box",
            "output_box must be",
        ),
        ("  name: ocsort\n  max_age: 30\n  delta_t: 0\n", 5, "tracker.delta_t", "delta_t must be"),
        ("  name: botsort\n  feature_momentum: 2\n", 4, "tracker.feature_momentum", "in [0, 1]"),
        ("  name: sort\n  cmc: sift\n", 4, "tracker.cmc", "cmc must be one of"),
        (
            "  name: bytetrack\n  mode: iou\n  gating_threshold: 9\n",
            5,
            "tracker.gating_threshold",
            "mode='iou' has no parameter gating_threshold",
        ),
    ],
)
def test_tracker_value_errors_name_their_line(recipes, capsys, tracker, line, where, message):
    """A tracker's own rules (its constructor's) point at the value that breaks them."""
    name = _write(recipes, "mine.yaml", f"base: base\ntracker:\n{tracker}")
    code, _, err = cli(capsys, "print-recipe", name)
    user_error(code, err, f"mine.yaml:{line}: {where}: ", message)


@pytest.mark.parametrize("name", ["", " ", ".", "..", "/"])
def test_an_empty_or_folder_recipe_name_is_one_line(capsys, name):
    code, _, err = cli(capsys, "print-recipe", name)
    user_error(code, err, "recipe")
    assert "bundled" in err[0] or "bundled name" in err[0]


SMALL_FIT = ["data.synth=null", "data.val=null", *TINY_FIT]


@pytest.mark.parametrize(
    "override, part",
    [
        ("trainer.strategy=nope", "invalid strategy name"),
        ("trainer.accelerator=tpu", "torch_xla"),  # the package is not installed
    ],
)
def test_settings_lightning_refuses_are_one_line_and_leave_no_run(
    visdrone, tmp_path, capsys, override, part
):
    # found by the CLI fuzz: the types pass the recipe check, Lightning refuses the value
    # (a fresh interpreter: Lightning's logger keeps the stderr of the first in-process test)
    args = ["fit", "--recipe", "synthetic", f"data.train={visdrone}", *SMALL_FIT]
    code, _, err = cli_subprocess(*args, f"run.root={tmp_path}/runs", override, cwd=tmp_path)
    user_error(code, err, "trainer: Lightning refused these settings", part)
    assert not list((tmp_path / "runs").rglob("config.yaml"))


def test_trainer_precision_null_is_lightnings_default(visdrone, tmp_path, capsys):
    args = ["fit", "--recipe", "synthetic", f"data.train={visdrone}", *SMALL_FIT]
    code, _, err = cli(capsys, *args, f"run.root={tmp_path}/runs", "trainer.precision=null")
    assert code == 0, err
