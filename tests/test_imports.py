"""Your own code from the CLI and recipes: --import / ``imports:``, recorded in the run and the
checkpoint, imported again by ``stcmot track --ckpt`` and ``load_model`` in a fresh process."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from stcmot import StcmotError, load_recipe
from stcmot.errors import RecipeError
from stcmot.imports import import_modules

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "custom_tebm.py"


TINY = [
    "data.synth={sequences: 2, frames: 4, size: [160, 96], seed: 2}",
    "data.input_size=[64,96]",
    "data.batch_size=2",
    "data.max_objects=32",
    "model.backbone={name: tiny}",
    "model.head_conv=16",
    "trainer.max_steps=3",
    "trainer.limit_val_batches=1",
    "trainer.check_val_every_n_epoch=1",
    "callbacks.progress_bar=none",
]


def _stcmot(*args, cwd):
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
    return subprocess.run(
        [sys.executable, "-m", "stcmot.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=600,
    )


def test_fit_with_an_imported_head_then_track_its_checkpoint_in_a_fresh_process(tmp_path):
    user = tmp_path / "mine"
    user.mkdir()
    shutil.copy(EXAMPLE, user / "custom_tebm.py")
    data = [f"data.train={tmp_path}/data/train", f"data.val={tmp_path}/data/val"]
    fit = _stcmot(
        "fit",
        "--import",
        "mine/custom_tebm.py",
        "--recipe",
        "synthetic",
        "model.heads.tebm={name: gated_tebm}",
        *TINY,
        *data,
        f"run.root={tmp_path}/runs",
        cwd=tmp_path,
    )
    assert fit.returncode == 0, fit.stderr[-3000:]
    run = tmp_path / "runs" / "fit" / "synthetic"
    config = (run / "config.yaml").read_text()
    assert str(user / "custom_tebm.py") in config  # recorded as an absolute path
    out = tmp_path / "results"
    track = _stcmot(
        "track",
        "--ckpt",
        str(run / "checkpoints" / "last.ckpt"),
        "--source",
        f"{tmp_path}/data/val",
        "--out",
        str(out),
        "--no-progress",
        cwd=REPO,
    )
    assert track.returncode == 0, track.stderr[-3000:]
    assert sorted(p.name for p in out.glob("*.txt"))  # one result file per sequence
    # the code is gone: one line naming it, exit 2, no traceback
    (user / "custom_tebm.py").unlink()
    again = _stcmot(
        "track",
        "--ckpt",
        str(run / "checkpoints" / "last.ckpt"),
        "--source",
        f"{tmp_path}/data/val",
        "--out",
        str(tmp_path / "results2"),
        "--no-progress",
        cwd=REPO,
    )
    lines = [line for line in again.stderr.splitlines() if line.startswith("stcmot: error")]
    assert again.returncode == 2 and len(lines) == 1 and "Traceback" not in again.stderr
    assert "custom_tebm.py" in lines[0] and "no such file" in lines[0]


def test_a_recipe_imports_files_relative_to_itself(tmp_path):
    (tmp_path / "plugins.py").write_text(
        "from stcmot import SAMPLERS\n"
        "@SAMPLERS.register('recipe_relative_test')\n"
        "class Sampler:\n"
        "    def previous(self, frames, num_frames, rng):\n"
        "        return frames\n"
    )
    recipe = tmp_path / "mine.yaml"
    recipe.write_text(
        "base: synthetic\nimports: [plugins.py]\ndata:\n  sampler: recipe_relative_test\n"
    )
    cfg = load_recipe(recipe, plugins=("samplers",))
    assert str(tmp_path / "plugins.py") in cfg.imports
    # a second load imports nothing again (the registration would clash)
    assert load_recipe(recipe, plugins=("samplers",)).data.sampler == "recipe_relative_test"


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("no_such_module_xyz", "ModuleNotFoundError: No module named 'no_such_module_xyz'"),
        ("./missing_file.py", "no such file"),
    ],
)
def test_an_import_that_fails_is_one_line_naming_it(tmp_path, spec, message):
    with pytest.raises(StcmotError, match=message) as info:
        import_modules([spec], tmp_path)
    assert spec in str(info.value) and "\n" not in str(info.value)
    recipe = tmp_path / "mine.yaml"
    recipe.write_text(f"base: synthetic\nimports: ['{spec}']\n")
    with pytest.raises(RecipeError) as info:
        load_recipe(recipe)
    assert info.value.field == "imports" and info.value.line == 2


def test_an_import_that_raises_is_one_line_at_the_cli(tmp_path, capsys):
    from stcmot.cli import main

    bad = tmp_path / "broken.py"
    bad.write_text("raise ValueError('deliberately broken')\n")
    code = main(["list", "--import", str(bad), "heads"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert err[0].startswith("stcmot: error: cannot import") and "deliberately broken" in err[0]


def test_list_shows_an_imported_plugin(tmp_path, capsys):
    from stcmot.cli import main

    assert main(["list", "--import", str(EXAMPLE), "heads"]) == 0
    assert "gated_tebm" in capsys.readouterr().out
