"""The CLI in-process (``main([...])``) and once as the installed console script."""

from __future__ import annotations

import shutil
import subprocess
import sys

import pytest
import yaml

from stcmot.cli import main


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_print_recipe_resolved(capsys):
    code, out, err = run(capsys, "print-recipe", "visdrone", "trainer.max_epochs=2")
    assert code == 0, err
    cfg = yaml.safe_load(out)
    assert cfg["trainer"]["max_epochs"] == 2
    assert cfg["model"]["num_classes"] == 10  # interpolation resolved
    assert "${" not in out


def test_overrides_may_follow_options(capsys):
    # a later override wins; one after an option still counts
    code, out, err = run(
        capsys, "print-recipe", "visdrone", "trainer.max_epochs=5", "--import", "math",
        "trainer.max_epochs=2", "data.batch_size=3",
    )  # fmt: skip
    assert code == 0, err
    cfg = yaml.safe_load(out)
    assert cfg["trainer"]["max_epochs"] == 2 and cfg["data"]["batch_size"] == 3
    code, out, err = run(capsys, "print-recipe", "visdrone", "a=1", "--bogus", "b=2")
    assert code == 2 and out == "" and err.count("\n") == 1
    assert "stcmot print-recipe: unrecognized arguments: --bogus b=2" in err
    code, _, err = run(capsys, "version", "x=1")  # a verb without overrides
    assert code == 2 and "stcmot version: unrecognized arguments: x=1" in err


def test_typo_fails_with_one_line_and_exit_2(capsys, tmp_path):
    code, out, err = run(capsys, "print-recipe", "visdrone", "trainer.max_epoch=2")
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("stcmot: error: ")
    assert "trainer.max_epoch" in err and "max_epochs" in err
    bad = tmp_path / "bad.yaml"
    bad.write_text("base: visdrone\ndata:\n  batchsize: 3\n")
    code, out, err = run(capsys, "print-recipe", str(bad))
    assert code == 2 and f"{bad}:3: data.batchsize: unknown key" in err
    assert "Traceback" not in err


def test_bad_arguments_are_one_line(capsys):
    code, _, err = run(capsys, "list", "gizmos")
    assert code == 2 and err.count("\n") == 1 and "invalid choice" in err
    code, _, err = run(capsys, "frobnicate")
    assert code == 2 and err.count("\n") == 1
    code, _, err = run(capsys, "fit")
    assert code == 2 and "--recipe" in err and "--resume" in err
    code, _, err = run(capsys, "validate", "--recipe", "visdrone")
    assert code == 2 and "--ckpt" in err


def test_debug_shows_the_traceback(capsys):
    from stcmot.errors import RecipeError

    with pytest.raises(RecipeError):
        main(["print-recipe", "visdrone", "data.batchsize=2", "--debug"])


def test_list(capsys):
    code, out, _ = run(capsys, "list")
    assert code == 0
    kinds = {line.split()[0] for line in out.splitlines()}
    assert kinds >= {"backbones", "necks", "heads", "trackers", "samplers", "datasets", "recipes"}
    code, out, _ = run(capsys, "list", "samplers")
    assert [line.split()[0] for line in out.splitlines()] == ["adjacent", "fixed", "official"]
    code, out, _ = run(capsys, "list", "samplers", "adj*")
    assert out.split()[0] == "adjacent" and "fixed" not in out
    code, out, _ = run(capsys, "list", "recipes", "visdrone*")
    assert {line.split()[0] for line in out.splitlines()} == {
        "visdrone",
        "visdrone-fairmot",
        "visdrone-tebm",
        "visdrone-tdrm",
    }
    code, out, _ = run(capsys, "list", "datasets")
    assert {"mot", "uavdt", "visdrone"} <= {line.split()[0] for line in out.splitlines()}
    code, _, err = run(capsys, "list", "samplers", "zzz*")
    assert code == 1 and "no samplers match" in err


def test_export_errors_are_one_line(capsys, tmp_path):
    code, _, err = run(
        capsys, "export", "--ckpt", str(tmp_path / "none.ckpt"), "--out", str(tmp_path / "m.onnx")
    )
    assert code == 2 and "checkpoint not found" in err and err.count("\n") == 1
    code, _, err = run(capsys, "export", "--ckpt", "c", "--out", "o", "--input-size", "608by1088")
    assert code == 2 and "--input-size" in err


def test_fit_checks_the_recipe_first(capsys):
    code, _, err = run(capsys, "fit", "--recipe", "synthetic", "optim.lrr=1")
    assert code == 2 and "optim.lrr: unknown key" in err


def test_version(capsys):
    import torch

    import stcmot
    from stcmot._hardware import cpu_has_native_bf16

    code, out, _ = run(capsys, "version")
    assert code == 0 and out.splitlines()[0] == f"stcmot {stcmot.__version__}"
    # what trainer.precision=auto becomes here (no GPU in the tests' machines)
    if not torch.cuda.is_available():
        auto = "bf16-mixed" if cpu_has_native_bf16() else "32-true"
        assert out.splitlines()[-1].endswith(f"trainer.precision auto -> {auto}")


def test_console_script_installed():
    exe = shutil.which("stcmot")
    if exe is None:
        pytest.skip("stcmot console script not on PATH")
    out = subprocess.run(
        [exe, "print-recipe", "uavdt", "data.num_classes=2"], capture_output=True, text=True
    )
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1 and "num_classes" in out.stderr


def test_import_is_light():
    code = (
        "import sys, stcmot; stcmot.load_sequences; "
        "bad = [m for m in ('torch', 'cv2', 'lightning', 'motmetrics', 'omegaconf') if m in sys.modules]; "
        "print(bad)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_every_verb_is_one_module_with_its_arguments_and_its_run():
    import argparse
    import importlib

    from stcmot.cli import VERBS

    for verb, (module, _) in VERBS.items():
        mod = importlib.import_module(module)
        assert callable(mod.add_cli_arguments) and callable(mod.run_cli), verb
        mod.add_cli_arguments(argparse.ArgumentParser())  # adds to any parser
