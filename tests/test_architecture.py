"""The package's shape: its import graph (no cycle, no reaching into another package's private
module, a recipe engine that knows neither Lightning nor the loss), and recipes whose every key
reaches a constructor argument (an unknown or dead key anywhere is refused at file:line:field)."""

from __future__ import annotations

import ast
import dataclasses
import inspect
import types
import typing
from pathlib import Path

import pytest

import stcmot
from stcmot.config import KwargsOf, Plugin, _hints, _unwrap, list_recipes, load_recipe
from stcmot.errors import RecipeError
from stcmot.plugins import all_registries
from stcmot.recipe import Recipe

PACKAGE = Path(stcmot.__file__).resolve().parent


def _modules() -> dict[str, Path]:
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _resolve(name: str) -> str | None:
    """The stcmot module an import of ``name`` loads (a name inside a module: that module)."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _imports(module: str) -> set[str]:
    """Every stcmot module that ``module`` imports, at the top or inside a function."""
    path = MODULES[module]
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found |= {_resolve(a.name) for a in node.names if a.name.startswith("stcmot")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            if not name.startswith("stcmot"):
                continue
            for alias in node.names:  # `from stcmot.data import io` imports a module
                full = f"{name}.{alias.name}"
                found.add(full if full in MODULES else _resolve(name))
    found.discard(None)
    found.discard(module)
    return found


GRAPH = {m: _imports(m) for m in MODULES}


def test_the_import_graph_has_no_cycle():
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    cycles = []

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for n in sorted(GRAPH[m]):
            if state.get(n) == 1:
                cycles.append(" -> ".join([*path[path.index(n) :], n]))
            elif n not in state:
                visit(n, [*path, n])
        state[m] = 2

    for m in sorted(GRAPH):
        if m not in state:
            visit(m, [m])
    assert not cycles, "import cycles:\n" + "\n".join(cycles)


def _private_owner(module: str) -> str | None:
    """``a.b._m`` (or ``a.b._m.x``) is private to package ``a.b``; None for public modules."""
    parts = module.split(".")
    for i, part in enumerate(parts):
        if part.startswith("_") and not part.startswith("__"):
            return ".".join(parts[:i])
    return None


def test_no_module_imports_another_package_s_private_module():
    bad = []
    for m, imported in GRAPH.items():
        for n in imported:
            owner = _private_owner(n)
            if owner is not None and not (m == owner or m.startswith(owner + ".")):
                bad.append(f"{m} imports {n} (private to {owner})")
    assert not bad, "\n".join(sorted(bad))


def test_the_recipe_engine_knows_neither_lightning_nor_the_loss():
    tree = ast.parse(MODULES["stcmot.config"].read_text(encoding="utf-8"))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    assert not {n for n in names if n.split(".")[0] in ("lightning", "pytorch_lightning", "torch")}
    assert not {n for n in names if n.startswith(("stcmot.losses", "stcmot.recipe", "stcmot.lit"))}


# -- every recipe key reaches a constructor argument --------------------------------------------


def _parameters(fn) -> set[str]:
    sig = inspect.signature(fn.__init__ if isinstance(fn, type) else fn)
    return {k for k, p in sig.parameters.items() if k != "self"}


def _plugin_target(kind: str, spec) -> object:
    name = spec if isinstance(spec, str) else spec["name"]
    return all_registries()[kind].get(name)


def _reach(value, tp, key: str, out: list[tuple[str, str]]) -> None:
    """Record ``(key, "Class.argument")`` for every leaf key of ``value`` under type ``tp``."""
    base, meta = _unwrap(tp)
    plugin = next((m for m in meta if isinstance(m, Plugin)), None)
    kwargs = next((m for m in meta if isinstance(m, KwargsOf)), None)
    origin = typing.get_origin(base)
    if plugin is not None:
        if isinstance(value, dict):
            target = _plugin_target(plugin.kind, value)
            params = _parameters(target)
            for k in value:
                if k == "name":
                    out.append((f"{key}.name", f"{plugin.kind} registry"))
                    continue
                assert k in params or any(
                    p.kind is p.VAR_KEYWORD
                    for p in inspect.signature(
                        target.__init__ if isinstance(target, type) else target
                    ).parameters.values()
                ), f"{key}.{k} is not an argument of {target}"
                out.append((f"{key}.{k}", f"{getattr(target, '__name__', target)}.{k}"))
        else:  # a name, or null: an empty slot
            out.append((key, f"{plugin.kind} registry"))
        return
    if kwargs is not None:
        params = set(kwargs.accepted())
        out.append((key, kwargs.target.split(":")[-1]))
        for k in value or {}:
            assert k in params, f"{key}.{k} is not an argument of {kwargs.target}"
            out.append((f"{key}.{k}", f"{kwargs.target.split(':')[-1]}.{k}"))
        return
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(base) if a is not type(None)]
        sections = [a for a in args if dataclasses.is_dataclass(_unwrap(a)[0])]
        if isinstance(value, dict) and sections:
            _reach(value, sections[0], key, out)
            return
        out.append((key, "value"))
        return
    if dataclasses.is_dataclass(base):
        hints = _hints(base)
        fields = {f.name for f in dataclasses.fields(base)}
        for k, v in value.items():
            assert k in hints and k in fields, f"{key}.{k} is not a field of {base.__name__}"
            sub = f"{key}.{k}".lstrip(".")
            if isinstance(v, dict) or dataclasses.is_dataclass(_unwrap(hints[k])[0]):
                _reach(v, hints[k], sub, out)
            else:
                out.append((sub, f"{base.__name__}.{k}"))
        return
    if origin is dict and isinstance(value, dict):
        sub_tp = typing.get_args(base)[1]
        for k, v in value.items():
            _reach(v, sub_tp, f"{key}.{k}", out)
        return
    out.append((key, "value"))


@pytest.mark.parametrize("name", list_recipes())
def test_every_key_of_every_bundled_recipe_reaches_a_constructor_argument(name):
    from omegaconf import OmegaConf

    resolved = OmegaConf.to_container(load_recipe(name, plugins=None), resolve=True)
    reached: list[tuple[str, str]] = []
    _reach(resolved, Recipe, "", reached)
    keys = {k for k, _ in reached}
    # every leaf of the resolved tree was reached
    leaves = set()

    def walk(node, prefix):
        if isinstance(node, dict) and node:
            for k, v in node.items():
                walk(v, f"{prefix}.{k}".lstrip("."))
        else:
            leaves.add(prefix)

    walk(resolved, "")
    assert leaves <= keys | {k.rpartition(".")[0] for k in keys}, sorted(leaves - keys)
    # and what a section's class receives is a field of the class that the library builds
    assert ("data.augment.antialias", "AugmentConfig.antialias") in reached
    assert ("model.decode.top_k", "DecodeConfig.top_k") in reached
    assert ("optim.lr", "OptimConfig.lr") in reached


SECTIONS = [
    "name: x\nbogus: 1\n",
    "data:\n  bogus: 1\n",
    "data:\n  augment:\n    bogus: 1\n",
    "data:\n  synth:\n    sequences: 2\n    bogus: 1\n",
    "data:\n  sampler: {name: adjacent, bogus: 1}\n",
    "model:\n  bogus: 1\n",
    "model:\n  decode:\n    bogus: 1\n",
    "model:\n  loss:\n    bogus: 1\n",
    "model:\n  backbone: {name: tiny, bogus: 1}\n",
    "model:\n  heads:\n    tebm: {name: tebm, bogus: 1}\n",
    "optim:\n  bogus: 1\n",
    "trainer:\n  bogus: 1\n",
    "callbacks:\n  checkpoint:\n    bogus: 1\n",
    "eval:\n  bogus: 1\n",
    "run:\n  bogus: 1\n",
    "tracker: {name: bytetrack, bogus: 1}\n",
]


@pytest.mark.parametrize("body", SECTIONS, ids=lambda b: b.split(":")[0] + "." + b.split()[-3])
def test_an_unknown_key_anywhere_is_refused_at_file_line_field(tmp_path, body):
    path = tmp_path / "mine.yaml"
    path.write_text("base: synthetic\n" + body)
    with pytest.raises(RecipeError) as info:
        load_recipe(path, plugins=None)
    err = info.value
    line = 1 + next(i for i, text in enumerate(body.splitlines(), 1) if "bogus" in text)
    assert err.file == str(path) and err.line == line, err.one_line()
    assert err.field is not None and err.field.endswith("bogus"), err.one_line()


@pytest.mark.parametrize(
    ("body", "field", "replacement"),
    [
        ("model:\n  neck: upsample\n", "model.neck", "model.backbone.neck"),
        ("eval:\n  classes: [1, 4]\n", "eval.classes", "each protocol fixes its classes"),
        ("eval:\n  iou_threshold: 0.7\n", "eval.iou_threshold", "fix the IoU threshold at 0.5"),
    ],
)
def test_a_dead_key_is_refused_naming_its_replacement(tmp_path, body, field, replacement):
    path = tmp_path / "mine.yaml"
    path.write_text("base: synthetic\n" + body)
    with pytest.raises(RecipeError) as info:
        load_recipe(path)
    assert info.value.field == field and info.value.line == 3 and replacement in str(info.value)


def test_a_saved_recipe_with_the_old_values_of_dead_keys_still_loads(tmp_path):
    """config.yaml and checkpoints written before the keys went carry them at their old
    defaults: those are dropped, so old runs resume and old checkpoints track."""
    from stcmot.config import recipe_to_yaml

    text = recipe_to_yaml(load_recipe("synthetic"))
    text = text.replace("model:\n", "model:\n  neck: null\n", 1)
    text = text.replace("eval:\n", "eval:\n  classes: null\n  iou_threshold: 0.5\n", 1)
    path = tmp_path / "config.yaml"
    path.write_text(text)
    cfg = load_recipe(path)
    assert "neck" not in cfg.model and "classes" not in cfg.eval
