"""The wheel: recipes and the demo model ship inside it, and a non-editable install finds them
by name."""

from __future__ import annotations

import subprocess
import sys
import zipfile

from conftest import REPO


def test_wheel_ships_recipes_and_works_installed(tmp_path):
    wheels = tmp_path / "wheels"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--quiet",
            "--no-deps",
            "--no-build-isolation",
            "-w",
            str(wheels),
            str(REPO),
        ],
        check=True,
        capture_output=True,
        text=True,
    )
    (wheel,) = wheels.glob("stcmot-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    for recipe in ("synthetic", "visdrone", "visdrone-fairmot", "uavdt", "uavdt-tdrm"):
        assert f"stcmot/recipes/{recipe}.yaml" in names
    assert any(n.endswith("entry_points.txt") for n in names)
    assert "stcmot/assets/demo.safetensors" in names  # stcmot track --ckpt demo

    site = tmp_path / "site"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--quiet",
            "--no-deps",
            "--target",
            str(site),
            str(wheel),
        ],
        check=True,
        capture_output=True,
        text=True,
    )
    work = tmp_path / "elsewhere"
    work.mkdir()
    script = (
        "import stcmot, sys; from stcmot.config import bundled_recipe_dir, load_recipe; "
        "print(stcmot.__file__); print(bundled_recipe_dir()); "
        "print(load_recipe('visdrone.yaml', check_trainer=False).name); "
        "from stcmot.checkpoints import model_file; print(model_file('demo'))"
    )
    out = subprocess.run(
        [sys.executable, "-c", script],
        cwd=work,
        capture_output=True,
        text=True,
        env={"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin"},
    )
    assert out.returncode == 0, out.stderr
    file, recipes, name, demo = out.stdout.split()
    assert file.startswith(str(site)) and recipes == str(site / "stcmot" / "recipes")
    assert name == "visdrone"
    assert demo == str(site / "stcmot" / "assets" / "demo.safetensors")
