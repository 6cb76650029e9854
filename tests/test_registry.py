"""The plugin registry: register, build, list, errors, entry-point plugins."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

from stcmot import Registry, RegistryError
from stcmot.plugins import all_registries


@pytest.fixture
def reg(request):
    from stcmot import _registry

    r = Registry(f"things_{request.node.name}")
    yield r
    _registry._REGISTRIES.pop(r.kind)


def test_register_build_and_pass_through(reg):
    @reg.register
    class ConvHead:
        """A head. Second line."""

        def __init__(self, in_channels: int, width: int = 8):
            self.in_channels, self.width = in_channels, width

    @reg.register("made")
    def make(scale: float = 1.0):
        return ("made", scale)

    assert reg.list() == ["conv_head", "made"]
    h = reg.build({"name": "conv_head", "width": 3, "unused": None}, in_channels=5)
    assert (h.in_channels, h.width) == (5, 3)
    assert reg.build("made") == ("made", 1.0)
    assert reg.build({"name": "made", "scale": 2.5}) == ("made", 2.5)
    obj = object()
    assert reg.build(obj) is obj  # built objects pass through
    assert reg.describe("conv_head") == "A head. Second line."
    assert reg.list("con*") == ["conv_head"]


def test_spec_wins_over_extra_kwargs(reg):
    reg.register("f")(lambda in_channels=1: in_channels)
    assert reg.build({"name": "f", "in_channels": 7}, in_channels=3) == 7


def test_unknown_name_suggests_close_matches(reg):
    reg.register("dla34")(lambda: 1)
    reg.register("dla60")(lambda: 2)
    with pytest.raises(RegistryError) as exc:
        reg.get("dla43")
    msg = str(exc.value)
    assert "did you mean 'dla34'" in msg and "registered: dla34, dla60" in msg


def test_unknown_kwarg_is_reported_with_parameters(reg):
    @reg.register("h")
    def h(in_channels: int, dim: int = 128):
        return dim

    with pytest.raises(RegistryError) as exc:
        reg.build({"name": "h", "dimm": 3}, in_channels=2)
    assert exc.value.field == "dimm"
    assert "did you mean 'dim'" in str(exc.value)


def test_duplicate_registration_needs_override(reg):
    reg.register("x")(lambda: 1)
    with pytest.raises(RegistryError, match="already registered"):
        reg.register("x")(lambda: 2)
    reg.register("x", override=True)(lambda: 3)
    assert reg.build("x") == 3


def test_bad_spec_types(reg):
    with pytest.raises(RegistryError, match="'name'"):
        reg.build({"width": 3})
    with pytest.raises(RegistryError):
        Registry(reg.kind)  # one registry per kind


def test_all_kinds_exist_and_builtins_load():
    regs = all_registries()
    assert set(regs) >= {"backbones", "necks", "heads", "trackers", "samplers", "datasets"}
    assert regs["samplers"].list() == ["adjacent", "fixed", "official"]
    assert {"visdrone", "uavdt", "mot"} <= set(regs["datasets"].list())


PLUGIN_PYPROJECT = """
[build-system]
requires = ["setuptools>=61"]
build-backend = "setuptools.build_meta"

[project]
name = "stcmot-demo-plugin"
version = "0.0.1"

[project.entry-points."stcmot.samplers"]
every_other = "stcmot_demo_plugin:EveryOther"
broken = "stcmot_demo_plugin:DoesNotExist"
"""

PLUGIN_MODULE = '''
"""A third-party sampler plugin."""
import numpy as np


class EveryOther:
    """Pairs frame t with t - 2 (a plugin from an installed distribution)."""

    max_gap = 2

    def __init__(self, gap: int = 2):
        self.gap = gap

    def previous(self, frames, num_frames, rng):
        return np.maximum(np.asarray(frames) - self.gap, 1)
'''


def test_entry_point_plugin_from_installed_distribution(tmp_path):
    """Install a real plugin distribution with pip into a folder, then use it in a subprocess."""
    src = tmp_path / "plugin"
    (src / "stcmot_demo_plugin").mkdir(parents=True)
    (src / "pyproject.toml").write_text(PLUGIN_PYPROJECT)
    (src / "stcmot_demo_plugin" / "__init__.py").write_text(PLUGIN_MODULE)
    site = tmp_path / "site"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--quiet",
            "--no-deps",
            "--no-build-isolation",
            "--no-index",
            "--target",
            str(site),
            str(src),
        ],
        check=True,
        capture_output=True,
        text=True,
    )
    assert any(p.name.endswith(".dist-info") for p in site.iterdir())
    script = textwrap.dedent(
        """
        import sys
        import stcmot
        from stcmot import SAMPLERS
        from stcmot.cli import main
        assert "stcmot_demo_plugin" not in sys.modules  # lazy: nothing loaded at import
        s = SAMPLERS.build({"name": "every_other", "gap": 3})
        print("prev", s.previous([1, 5], 10, None).tolist())
        print("names", SAMPLERS.list())
        try:
            SAMPLERS.get("broken")
        except stcmot.RegistryError as e:
            print("broken:", e)
        sys.exit(main(["list", "samplers"]))
        """
    )
    env = {"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin", "HF_HUB_OFFLINE": "1"}
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr
    assert "prev [1, 2]" in out.stdout
    assert "names ['adjacent', 'every_other', 'fixed', 'official']" in out.stdout
    assert "broken: samplers plugin 'broken' failed to load" in out.stdout
    assert "every_other  Pairs frame t with t - 2" in out.stdout


def test_offered_kwargs_go_only_where_accepted(reg):
    reg.register("narrow")(lambda dim=1: ("narrow", dim))
    reg.register("wide")(lambda dim=1, num_classes=0: ("wide", dim, num_classes))
    reg.register("any")(lambda **kw: sorted(kw))
    offer = {"dim": 8, "num_classes": 3}
    assert reg.build("narrow", offer=offer) == ("narrow", 8)
    assert reg.build("wide", offer=offer) == ("wide", 8, 3)
    assert reg.build({"name": "wide", "dim": 2}, offer=offer) == ("wide", 2, 3)
    assert reg.build("any", offer=offer) == ["dim", "num_classes"]


def test_a_value_the_builder_cannot_take_is_one_line(reg):
    import torch

    from stcmot.errors import StcmotError

    @reg.register("conv")
    def conv(width: int = 4):
        return torch.nn.Conv2d(3, width, 3)

    with pytest.raises(
        StcmotError, match=r"cannot build thing.* 'conv' with width=-3: RuntimeError"
    ):
        reg.build({"name": "conv", "width": -3})
    # the network names the recipe key; the cause stays chained for --debug
    from omegaconf import OmegaConf

    from stcmot.config import load_recipe
    from stcmot.models.network import build_network

    recipe = load_recipe(
        "synthetic",
        ["model.backbone={name: tiny}", "model.heads.det={name: centernet, in_channels: -3}"],
    )
    with pytest.raises(StcmotError) as exc:
        build_network(OmegaConf.to_container(recipe.model, resolve=True), (64, 96))
    assert exc.value.field == "model.heads.det" and "negative dimension" in exc.value.message
    assert isinstance(exc.value.__cause__, RuntimeError)
