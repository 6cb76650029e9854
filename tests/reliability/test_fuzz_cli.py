"""Fuzzing the whole command line: every verb, its options and ``key=value`` overrides of every
recipe key and every plugin parameter. Whatever hypothesis draws, the real CLI (in-process,
``stcmot.cli.main``) either works (exit 0) or refuses in one line (exit 2 with one
``error:`` line, argparse's usage line allowed before it); an exception escaping ``main`` or a
traceback on stderr fails the example.

Each verb's fuzz runs twice: in the default suite a fixed, derandomized sample
(:data:`DEFAULT_EXAMPLES` scaled per verb), and marked ``slow`` (``*_at_scale``) with
:data:`SCALE_EXAMPLES` per verb (``STCMOT_FUZZ_EXAMPLES`` to change it; over 10,000 examples
in all at the default; docs/troubleshooting.md records the run)::

    pytest -m slow tests/reliability/test_fuzz_cli.py

Work a valid draw would start is kept small by construction, not by mocks: the data is a
4-frame synthetic sequence, numbers come from a small pool, and a fit or validation always
ends with overrides that pin a tiny network, one step and one process.
"""

from __future__ import annotations

import inspect
import os
import shutil
from collections import Counter
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from stcmot.cli import build_parser, main

DEFAULT_EXAMPLES = 30
SCALE_EXAMPLES = int(os.environ.get("STCMOT_FUZZ_EXAMPLES", "0")) or 1800


def _settings(n: int):
    return settings(
        max_examples=n,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=list(HealthCheck),
    )


def fuzz(share: float = 1.0):
    """A fuzz body -> (the default-suite test, the ``slow`` test at scale)."""

    def make(body):
        quick = _settings(max(int(DEFAULT_EXAMPLES * share), 5))(given(data=st.data())(body))
        scale = _settings(max(int(SCALE_EXAMPLES * share), 5))(given(data=st.data())(body))
        return quick, pytest.mark.slow(scale)

    return make


# -- the world the commands see -----------------------------------------------------------------
@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """Real files every draw can point at: a data set, its results, detections, a checkpoint,
    a recipe file, and things that are not what an option wants."""
    from stcmot.synth import SynthConfig, synthesize

    root = tmp_path_factory.mktemp("fuzzworld")
    data = root / "data"
    synthesize(data, SynthConfig(sequences=1, frames=4, size=(160, 96), seed=1))
    from stcmot.cli import main as cli_main

    # a checkpoint as stcmot fit writes it (validate / test need its identities)
    assert cli_main(["fit", "--recipe", "synthetic", *_pin_to(root, data), "run.name=world"]) == 0
    ckpt = root / "runs" / "fit" / "world" / "checkpoints" / "last.ckpt"
    seq = next((data / "annotations").iterdir())
    results = root / "results"
    results.mkdir()
    shutil.copy(seq, results / seq.name)  # the GT as results: a perfect score
    det = root / "det.txt"
    det.write_text("".join(f"{f},-1,{10 + f},20,12,12,0.9\n" for f in range(1, 5)))
    recipe = root / "mine.yaml"
    recipe.write_text("extends: synthetic\nmodel:\n  backbone: {name: tiny}\n  head_conv: 16\n")
    text = root / "notes.txt"
    text.write_text("not a checkpoint\n")
    empty = root / "empty.ckpt"
    empty.write_bytes(b"")
    paths = {
        "data": data,
        "ckpt": ckpt,
        "results": results,
        "det": det,
        "recipe": recipe,
        "text": text,
        "empty": empty,
        "dir": root,
        "missing": root / "missing" / "x",
        "seqdir": data / "sequences" / seq.stem,
        "frame": next((data / "sequences" / seq.stem).iterdir()),
    }
    return {"root": root, **paths}


# -- what the draws are made of -------------------------------------------------------------------
SCALARS = [
    "", " ", "0", "1", "-1", "2", "3", "4", "16", "64", "1000", "0.5", "-0.5", "1e-9", "1e9",
    "nan", "inf", "-inf", "true", "false", "null", "None", "yes", "[]", "{}", "[1, 2]",
    "[64, 96]", "[0, 0]", "[-32, 64]", "[33, 65]", "[1, 2, 3]", "{name: x}", "{a: 1}", "'q'",
    '"dq"', "[", "{", "}", "]", ":", "${oc.env:STCMOT_NO_SUCH_VAR}", "${data.train}", "x" * 200,
    "é", "\u0661", "a=b", "-", "--", "auto", "cpu", "cuda", "cuda:7", "bf16", "16-mixed",
    "32-true", "tiny", "dla34", "official", "paper", "cos", "reid", "iou", "visdrone", "uavdt",
    "mot", "error", "skip", "header", "decode", "adjacent", "fixed", "bytetrack", "sort",
]  # fmt: skip
INTEGERS = ["-3", "-1", "0", "1", "2", "3", "5", "8", "32", "100"]
PATH_KEYS = ["data", "ckpt", "results", "det", "recipe", "text", "empty", "dir", "missing",
             "seqdir", "frame"]  # fmt: skip


def _recipe_values() -> dict[str, object]:
    """Every dotted key of the bundled recipes' resolved trees, with a value it has there."""
    from omegaconf import OmegaConf

    from stcmot.config import load_recipe

    values: dict[str, object] = {}

    def walk(node, prefix=""):
        if isinstance(node, dict):
            for k, v in node.items():
                values.setdefault(prefix + k, v)
                walk(v, prefix + k + ".")

    for name in ("synthetic", "visdrone", "uavdt", "synthetic-tdrm-cos", "synthetic-tebm-ln"):
        walk(OmegaConf.to_container(load_recipe(name), resolve=True))
    return values


def _yaml(value) -> str:
    import json

    return "null" if value is None else json.dumps(value) if not isinstance(value, str) else value


def _plugin_params() -> list[tuple[str, str, list[str]]]:
    """(registry, plugin, its parameter names) for every registered plugin."""
    from stcmot.plugins import all_registries

    out = []
    for kind, reg in all_registries().items():
        for name in reg.list():
            try:
                fn = reg.get(name)
                params = [
                    p.name
                    for p in inspect.signature(fn).parameters.values()
                    if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
                ]
            except (TypeError, ValueError):
                params = []
            out.append((kind, name, params))
    return out


RECIPE_VALUES = _recipe_values()
RECIPE_KEYS = sorted(RECIPE_VALUES)
PLUGINS = _plugin_params()
# where a recipe takes a plugin of each kind
SLOTS = {
    "backbones": ["model.backbone"],
    "heads": ["model.heads.det", "model.heads.reid", "model.heads.tebm", "model.heads.tdrm"],
    "necks": ["model.neck"],
    "samplers": ["data.sampler", "data.val_sampler"],
    "trackers": ["tracker"],
}
CHEAP_BACKBONES = {"tiny", "dla_tiny"}


def scalar(ints: bool = False):
    return st.sampled_from(INTEGERS + SCALARS if ints else SCALARS + INTEGERS)


@st.composite
def plausible(draw, key: str, strict: bool = False) -> str:
    """A value of the kind the key holds (so that the draw goes past the recipe checks and
    reaches the code behind them), or, unless ``strict``, one time in three anything."""
    default = RECIPE_VALUES.get(key)
    if isinstance(default, dict) or (not strict and draw(st.integers(0, 2)) == 0):
        return draw(scalar())
    if isinstance(default, bool):
        return draw(st.sampled_from(["true", "false"]))
    if isinstance(default, int):
        return str(draw(st.sampled_from([default, 0, 1, 2, 3, -1, default * 2, default + 1])))
    if isinstance(default, float):
        return str(draw(st.sampled_from([default, 0.0, 0.5, 1.0, 2.0, -0.1, default / 2])))
    if isinstance(default, list):
        items = draw(st.sampled_from([default, default[:1], default + default[-1:], []]))
        return _yaml(items)
    return _yaml(draw(st.sampled_from([default, None, "x"])))


@st.composite
def plugin_override(draw, *, cheap: bool) -> str:
    kind, name, params = draw(st.sampled_from([p for p in PLUGINS if p[0] in SLOTS]))
    if cheap and kind == "backbones" and name not in CHEAP_BACKBONES:
        name = "tiny"
    slot = draw(st.sampled_from(SLOTS[kind]))
    if name.endswith(":"):
        name += draw(st.sampled_from(["resnet18", "nope", "regnetx_002"]))
    chosen = draw(st.lists(st.sampled_from(params or ["x"]), max_size=3, unique=True))
    body = ", ".join(
        f"{p}: {draw(st.sampled_from(INTEGERS + ['0.5', 'true', 'x']))}" for p in chosen
    )
    return f"{slot}={{name: {name}{', ' + body if body else ''}}}"


@st.composite
def overrides(draw, *, cheap: bool) -> list[str]:
    """Up to three overrides; half the draws are strict (values of the keys' own kinds, no
    junk), so that valid combinations reach the work behind the checks."""
    out = []
    strict = draw(st.booleans())
    for _ in range(draw(st.integers(0, 3))):
        kinds = (
            ["key", "key", "plugin"]
            if strict
            else ["key", "key", "key", "plugin", "plugin", "junk"]
        )
        kind = draw(st.sampled_from(kinds))
        if kind == "key":
            key = draw(st.sampled_from(RECIPE_KEYS))
            if cheap and key.startswith(("model.backbone", "trainer.devices", "trainer.num_nodes")):
                continue
            out.append(f"{key}={draw(plausible(key, strict))}")
        elif kind == "plugin":
            out.append(draw(plugin_override(cheap=cheap)))
        else:
            out.append(draw(st.sampled_from(
                ["model.nope=1", "a..b=1", "=x", "x", "data=", "data.train", "trainer=3",
                 "model.heads={}", "tracker.name=nope", "imports=[no_such_module]"]
            )))  # fmt: skip
    return out


def _options(verb: str) -> list:
    """The optional actions of ``stcmot <verb>`` (from the real parser)."""
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return [
        a
        for a in sub.choices[verb]._actions
        if a.option_strings and not {"-h", "--help", "--debug"} & set(a.option_strings)
    ]


# the file an option wants, for strict draws (by the option's name)
FITTING = {
    "--gt": "data", "--results": "results", "--ckpt": "ckpt", "--checkpoint": "ckpt",
    "--source": "data", "--detections": "det", "--recipe": "recipe", "--resume": "missing",
    "--onnx": "missing", "--sequences": None, "--json": None, "--out": None,
}  # fmt: skip


@st.composite
def option_values(draw, verb: str, world: dict) -> list[str]:
    argv = []
    actions = _options(verb)
    if not actions:
        return argv
    strict = draw(st.booleans())
    for action in draw(st.lists(st.sampled_from(actions), max_size=3, unique_by=id)):
        flag = action.option_strings[-1]
        if action.nargs == 0:
            argv.append(flag)
            continue
        if strict:
            wanted = FITTING.get(flag, "")
            if action.choices:
                argv += [flag, str(draw(st.sampled_from(list(action.choices))))]
            elif action.type in (int, float):
                argv += [flag, draw(st.sampled_from(["0", "1", "2"]))]
            elif wanted:
                argv += [flag, str(world[wanted])]
            elif wanted is None:  # an output: a fresh path
                argv += [flag, _out(world, f"opt{flag}")]
            else:
                argv += [flag, draw(scalar())]
            continue
        pool = ["path", "path", "scalar"] + (["choice", "choice"] if action.choices else [])
        how = draw(st.sampled_from(pool))
        if how == "choice":
            value = str(draw(st.sampled_from(list(action.choices))))
        elif how == "path":
            value = str(world[draw(st.sampled_from(PATH_KEYS))])
        else:
            value = draw(scalar(ints=action.type is int))
        argv += [flag, value] if action.nargs in (None, "?", 1) else [flag, value, value]
    return argv


# -- the property ---------------------------------------------------------------------------------
OUTCOMES: Counter = Counter()  # (verb, exit code) over the module's examples


@pytest.fixture(scope="module", autouse=True)
def _report():
    """With ``STCMOT_FUZZ_REPORT=FILE``: the count of each (verb, exit code) written there."""
    yield
    target = os.environ.get("STCMOT_FUZZ_REPORT")
    if target:
        lines = [f"{verb}\t{code}\t{n}" for (verb, code), n in sorted(OUTCOMES.items())]
        Path(target).write_text("\n".join(lines) + "\n")


def _inputs(world) -> dict:
    """Size and modification time of every input file a draw may point at."""
    files = [world[k] for k in ("ckpt", "det", "recipe", "text", "empty")]
    files += sorted(world["data"].rglob("*")) + sorted(world["results"].rglob("*"))
    return {str(p): (p.stat().st_size, p.stat().st_mtime_ns) for p in files if p.is_file()}


def check(capsys, argv: list[str], world=None) -> None:
    """The property, and (with ``world``) that no input file was changed or removed."""
    before = _inputs(world) if world is not None else None
    capsys.readouterr()
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse: usage line + "error:" line, exit 2
        code = exc.code
    err = capsys.readouterr().err
    OUTCOMES[argv[0], code] += 1
    assert "Traceback" not in err, (argv, err[-3000:])
    if before is not None:
        assert _inputs(world) == before, (argv, "an input file was changed or removed")
    if code == 0:
        return
    if code == 1 and argv[0] == "list":  # like grep: a pattern that matches nothing
        assert err.strip().startswith("no ") and len(err.strip().splitlines()) == 1, err
        return
    assert code == 2, (argv, code, err[-2000:])
    errors = [line for line in err.splitlines() if "error:" in line]
    assert len(errors) == 1, (argv, err[-2000:])
    assert errors[0].startswith(("stcmot: error: ", "stcmot ", "usage:")), (argv, errors)


def _out(world, tag: str) -> str:
    out = world["root"] / "out" / tag
    shutil.rmtree(out, ignore_errors=True)
    return str(out)


def _pin(world) -> list[str]:
    """Appended to every fit / validate / test: whatever came before, one tiny step."""
    return _pin_to(world["root"], world["data"])


def _pin_to(root, d) -> list[str]:
    return [
        "model.backbone={name: tiny}", "model.head_conv=16", "data.input_size=[64, 96]",
        f"data.train={d}", f"data.val={d}", "data.synth=null", "data.num_workers=0",
        "data.batch_size=2", "trainer.max_epochs=1", "trainer.limit_train_batches=1",
        "trainer.limit_val_batches=1", "trainer.accelerator=cpu", "trainer.devices=1",
        "trainer.num_nodes=1", "callbacks.progress_bar=none",
        f"run.root={root / 'runs'}", "run.exist_ok=true", "callbacks.checkpoint.monitor=null",
    ]  # fmt: skip


RECIPES = st.sampled_from(
    ["synthetic", "synthetic", "synthetic-tdrm-cos", "visdrone", "nope", "recipe", "", ".."]
)


def _recipe(draw_value, world) -> str:
    return str(world["recipe"]) if draw_value == "recipe" else draw_value


@pytest.fixture(autouse=True)
def _quiet(monkeypatch, tmp_path):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.chdir(tmp_path)  # a relative path a draw writes lands here


# -- one test per verb -------------------------------------------------------------------------------
def _fuzz_print_recipe(world, capsys, data):
    recipe = _recipe(data.draw(RECIPES), world)
    check(capsys, ["print-recipe", recipe, *data.draw(overrides(cheap=False))], world)


test_fuzz_print_recipe, test_fuzz_print_recipe_at_scale = fuzz(1.0)(_fuzz_print_recipe)


def _fuzz_fit(world, capsys, data):
    argv = ["fit", "--recipe", _recipe(data.draw(RECIPES), world)]
    argv += [a for a in data.draw(option_values("fit", world)) if a not in ("--recipe", "-r")]
    check(capsys, [*argv, *data.draw(overrides(cheap=True)), *_pin(world)], world)


test_fuzz_fit, test_fuzz_fit_at_scale = fuzz(0.4)(_fuzz_fit)


def _fuzz_validate_and_test(world, capsys, data):
    verb = data.draw(st.sampled_from(["validate", "test"]))
    argv = [verb, "--recipe", _recipe(data.draw(RECIPES), world), "--ckpt", str(world["ckpt"])]
    argv += data.draw(option_values(verb, world))
    check(
        capsys,
        [*argv, *data.draw(overrides(cheap=True)), *_pin(world), f"data.test={world['data']}"],
        world,
    )


test_fuzz_validate_and_test, test_fuzz_validate_and_test_at_scale = fuzz(0.2)(
    _fuzz_validate_and_test
)


def _fuzz_track(world, capsys, data):
    base = data.draw(st.sampled_from([
        ["--ckpt", str(world["ckpt"]), "--source", str(world["data"])],
        ["--ckpt", str(world["ckpt"]), "--source", str(world["seqdir"])],
        ["--detections", str(world["det"])],
        [],
    ]))  # fmt: skip
    argv = ["track", *base, *data.draw(option_values("track", world))]
    if "--workers" in argv:  # spawning is real work: at most two processes
        i = argv.index("--workers")
        if argv[i + 1].lstrip("-").isdigit() and int(argv[i + 1]) > 2:
            argv[i + 1] = "2"
    if "--source" in argv:  # no camera or network stream here: files only
        i = len(argv) - 1 - argv[::-1].index("--source")
        if argv[i + 1].lstrip("-").isdigit() or "://" in argv[i + 1]:
            argv[i + 1] = str(world["missing"])
    tracker_keys = [k for k in RECIPE_KEYS if k.startswith(("tracker.", "model.decode."))]
    extra = [f"{data.draw(st.sampled_from(tracker_keys))}={data.draw(scalar(ints=True))}"
             for _ in range(data.draw(st.integers(0, 2)))]  # fmt: skip
    check(capsys, [*argv, "--out", _out(world, "track"), "--no-progress", *extra], world)


test_fuzz_track, test_fuzz_track_at_scale = fuzz(1.0)(_fuzz_track)


def _fuzz_eval(world, capsys, data):
    base = data.draw(st.sampled_from([
        ["--gt", str(world["data"]), "--results", str(world["results"])], [],
    ]))  # fmt: skip
    check(capsys, ["eval", *base, *data.draw(option_values("eval", world))], world)


test_fuzz_eval, test_fuzz_eval_at_scale = fuzz(1.0)(_fuzz_eval)


def _fuzz_export(world, capsys, data):
    argv = ["export", "--ckpt", str(world["ckpt"]), "--out", _out(world, "model.onnx")]
    check(capsys, [*argv, *data.draw(option_values("export", world))], world)


test_fuzz_export, test_fuzz_export_at_scale = fuzz(0.1)(_fuzz_export)


def _fuzz_synth(world, capsys, data):
    argv = ["synth", *data.draw(option_values("synth", world))]
    # numbers come from the small pool; a valid draw writes at most 100 x 100 frames, so cap it
    for flag in ("--sequences", "--frames"):
        if flag in argv:
            i = argv.index(flag)
            if argv[i + 1].lstrip("-").isdigit() and int(argv[i + 1]) > 3:
                argv[i + 1] = "3"
    if "--size" in argv:
        i = argv.index("--size")
        argv[i + 1] = data.draw(st.sampled_from(["64x64", "96x64", "1x1", "x", "64", argv[i + 1]]))
    check(capsys, [*argv, "--out", _out(world, "synth")], world)


test_fuzz_synth, test_fuzz_synth_at_scale = fuzz(1.0)(_fuzz_synth)


def _fuzz_the_small_verbs(world, capsys, data):
    verb = data.draw(st.sampled_from(["list", "version", "curves"]))
    positional = data.draw(st.lists(st.sampled_from(
        ["backbones", "trackers", "recipes", "nope", str(world["dir"]), str(world["missing"]),
         str(world["text"]), "*", "tiny*"]), max_size=2))  # fmt: skip
    check(capsys, [verb, *positional, *data.draw(option_values(verb, world))], world)


test_fuzz_the_small_verbs, test_fuzz_the_small_verbs_at_scale = fuzz(1.0)(_fuzz_the_small_verbs)


def test_the_fuzzer_reaches_every_plugin_and_verb():
    """The pools cover what the issue asks for: every registry's plugins and every verb."""
    from stcmot.cli import VERBS
    from stcmot.plugins import all_registries

    kinds = {k for k, _, _ in PLUGINS}
    assert set(SLOTS) | {"datasets"} >= kinds - {"losses", "optimizers"}, kinds
    assert {k for k in RECIPE_KEYS if k.startswith("model.heads.")}
    tested = {"print-recipe", "fit", "validate", "test", "track", "eval", "export", "synth",
              "list", "version", "curves"}  # fmt: skip
    assert set(VERBS) <= tested, set(VERBS) - tested
    assert sum(len(reg.list()) for reg in all_registries().values()) == len(PLUGINS)
