"""Recipes: load YAML (with ``base:`` inheritance and ``key=value`` overrides), resolve, validate.

A recipe is found by path or by the name of a bundled recipe (``synthetic``, ``visdrone``,
``visdrone.yaml``). Loading merges, in order: the schema defaults (:mod:`stcmot._schema`), the
``base:`` recipes (recursively, in list order), the file itself, then the command-line
overrides. Interpolations (``${data.num_classes}``, ``${oc.env:STCMOT_DATA,data}``) are resolved
once, and the result is checked against the schema: an unknown key, a wrong type or a missing
required value raises :class:`~stcmot.errors.RecipeError` naming the file, the line and the key.
"""

from __future__ import annotations

import copy
import dataclasses
import inspect
import os
import re
import types
import typing
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, Literal, Union

from stcmot import _schema
from stcmot._io import atomic_write
from stcmot.errors import RecipeError, RegistryError, did_you_mean

__all__ = [
    "load_recipe",
    "find_recipe",
    "list_recipes",
    "bundled_recipe_dir",
    "parse_overrides",
    "save_recipe",
    "recipe_to_yaml",
]

_CLI = "command line"
# The plugin kinds a training run builds (the tracker is checked when tracking).
TRAINING_PLUGINS = ("backbones", "necks", "heads", "samplers", "datasets")
_UNIONS = (Union, types.UnionType)
_KEY_RE = re.compile(r"^[A-Za-z_][\w-]*(\.[A-Za-z_0-9][\w-]*)*$")


# -- finding recipes ---------------------------------------------------------------------------
def bundled_recipe_dir() -> Path:
    """The folder of bundled recipes: ``stcmot/recipes`` in a wheel, ``recipes/`` in a checkout."""
    here = Path(__file__).resolve().parent
    packaged = here / "recipes"
    if packaged.is_dir():
        return packaged
    return here.parent / "recipes"


def list_recipes(pattern: str = "*") -> list[str]:
    """Names of the bundled recipes matching an fnmatch pattern."""
    import fnmatch

    root = bundled_recipe_dir()
    names = sorted(p.stem for p in root.glob("*.yaml")) if root.is_dir() else []
    return [n for n in names if fnmatch.fnmatchcase(n, pattern)]


def find_recipe(spec: str | os.PathLike, relative_to: Path | None = None) -> Path:
    """Resolve a recipe argument to a file.

    Order: an existing file (relative to ``relative_to`` when given, else the working directory),
    then a bundled recipe of that name (``visdrone`` or ``visdrone.yaml``).
    """
    text = str(spec)
    candidates = [Path(text)] if relative_to is None else [relative_to / text, Path(text)]
    for cand in candidates:
        if cand.is_file():
            return cand
        if cand.suffix not in (".yaml", ".yml") and cand.with_name(cand.name + ".yaml").is_file():
            return cand.with_name(cand.name + ".yaml")
    stem = Path(text).name
    for suffix in ("", ".yaml"):
        bundled = bundled_recipe_dir() / f"{stem}{suffix}"
        if bundled.is_file() and bundled.suffix == ".yaml" and (Path(text).parent == Path(".")):
            return bundled
    names = list_recipes()
    hint = did_you_mean(Path(stem).stem, names, cutoff=0.5, quote=False)
    raise RecipeError(
        f"recipe {text!r} not found: no such file, and no bundled recipe of that name{hint} "
        f"(bundled: {', '.join(names) or 'none'})"
    )


# -- reading YAML with line numbers ----------------------------------------------------------
def _loader():
    """PyYAML's safe loader, reading YAML 1.2 floats too (``5e-4``, ``1E5``: strings in YAML 1.1)."""
    import yaml

    class Loader(yaml.SafeLoader):
        pass

    float_re = re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.X,
    )
    Loader.add_implicit_resolver("tag:yaml.org,2002:float", float_re, list("-+0123456789."))
    return Loader


def _read_yaml(path: Path) -> tuple[dict, dict[str, int]]:
    """The file's mapping and the 1-based line of every dotted key in it."""
    import yaml

    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise RecipeError(f"cannot read recipe: {exc.strerror or exc}", file=path) from None
    try:
        node = yaml.compose(text, Loader=_loader())
        data = yaml.load(text, Loader=_loader())
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = None if mark is None else mark.line + 1
        raise RecipeError(f"invalid YAML: {exc.problem or exc}", file=path, line=line) from None
    except yaml.YAMLError as exc:
        raise RecipeError(f"invalid YAML: {exc}", file=path) from None
    if data is None:
        return {}, {}
    if not isinstance(data, dict):
        raise RecipeError(
            f"a recipe must be a mapping of sections, got {type(data).__name__}", file=path
        )
    lines: dict[str, int] = {}

    def walk(n, prefix: str) -> None:
        if isinstance(n, yaml.MappingNode):
            for k, v in n.value:
                key = f"{prefix}{k.value}"
                lines[key] = k.start_mark.line + 1
                walk(v, key + ".")

    walk(node, "")
    return data, lines


# -- overrides ---------------------------------------------------------------------------------
def parse_overrides(overrides: Iterable[str]) -> list[tuple[str, Any, str]]:
    """``["a.b=1", ...]`` to ``[(key, value, text), ...]``; values are parsed as YAML."""
    import yaml

    out = []
    for text in overrides:
        key, sep, raw = text.partition("=")
        key = key.strip()
        if not sep or not _KEY_RE.match(key):
            raise RecipeError(
                f"bad override {text!r}: expected key=value with a dotted key, e.g. trainer.max_epochs=2",
                file=_CLI,
            )
        try:
            value = yaml.load(raw, Loader=_loader()) if raw.strip() else None
        except yaml.YAMLError:
            value = raw  # not YAML: keep the text as a string
        out.append((key, value, text))
    return out


def _set_dotted(tree: dict, key: str, value: Any, text: str) -> None:
    node = tree
    parts = key.split(".")
    for i, part in enumerate(parts[:-1]):
        nxt = node.get(part)
        if nxt is None:
            nxt = node[part] = {}
        if not isinstance(nxt, dict):
            raise RecipeError(
                f"override {text!r}: {'.'.join(parts[: i + 1])} is a {type(nxt).__name__}, not a section",
                file=_CLI,
                field=key,
            )
        node = nxt
    node[parts[-1]] = value


# -- merging -----------------------------------------------------------------------------------
def _merge(base: Any, over: Any, key: str = "") -> Any:
    """Deep-merge mappings (``over`` wins); lists and scalars are replaced.

    A plugin spec (the keys in ``_schema.PLUGIN_SPECS``) that names a different plugin replaces
    the base spec instead of merging into it, so the old plugin's kwargs do not leak into the
    new one.
    """
    if isinstance(base, dict) and isinstance(over, dict):
        if _is_spec_key(key) and base.get("name") != over.get("name", base.get("name")):
            return copy.deepcopy(over)
        out = dict(base)
        for k, v in over.items():
            sub = f"{key}.{k}" if key else str(k)
            out[k] = _merge(base[k], v, sub) if k in base else copy.deepcopy(v)
        return out
    return copy.deepcopy(over)


def _is_spec_key(key: str) -> bool:
    import fnmatch

    return any(fnmatch.fnmatchcase(key, pattern) for pattern in _schema.PLUGIN_SPECS)


class _Loaded:
    """A merged tree plus where each dotted key was last set."""

    def __init__(self) -> None:
        self.tree: dict = {}
        self.origins: dict[str, tuple[str, int | None]] = {}
        self.files: list[Path] = []

    def add(self, data: dict, source: str, lines: Mapping[str, int]) -> None:
        self.tree = _merge(self.tree, data)
        for key, value in _dotted_items(data):
            self.set(key, (source, lines.get(key)), replaces=not isinstance(value, dict))

    def set(self, key: str, origin: tuple[str, int | None], replaces: bool = True) -> None:
        """``key`` was set by ``origin``; a value that ``replaces`` (not a mapping, which
        merges) also replaces what earlier sources set below ``key``."""
        if replaces and key in self.origins:
            stale = [k for k in self.origins if k.startswith(key + ".")]
            for k in stale:
                del self.origins[k]
        self.origins[key] = origin

    def where(self, key: str) -> tuple[str | None, int | None]:
        parts = key.split(".")
        for i in range(len(parts), 0, -1):
            got = self.origins.get(".".join(parts[:i]))
            if got and got[0] == "defaults" and self.files:
                # a value no file sets (a required one): the user's recipe should set it
                return (str(self.files[-1]), None)
            if got:
                return got
        return (str(self.files[-1]) if self.files else None, None)


def _dotted_items(data: Any, prefix: str = "") -> Iterable[tuple[str, Any]]:
    if isinstance(data, dict):
        for k, v in data.items():
            key = f"{prefix}{k}"
            yield key, v
            yield from _dotted_items(v, key + ".")


def _dotted_keys(data: Any, prefix: str = "") -> Iterable[str]:
    if isinstance(data, dict):
        for k, v in data.items():
            key = f"{prefix}{k}"
            yield key
            yield from _dotted_keys(v, key + ".")


def _load_file(
    path: Path, loaded: _Loaded, stack: tuple[Path, ...], base_line: int | None = None
) -> None:
    real = path.resolve()
    if real in stack:
        cycle = " -> ".join(str(p) for p in (*stack, real))
        raise RecipeError(
            f"cycle in base recipes: {cycle}", file=stack[-1], line=base_line, field="base"
        )
    data, lines = _read_yaml(path)
    bases = data.pop("base", None)
    if bases is not None:
        if isinstance(bases, str):
            bases = [bases]
        if not isinstance(bases, list) or not all(isinstance(b, str) for b in bases):
            raise RecipeError(
                "base: expected a recipe name or a list of names",
                file=path,
                line=lines.get("base"),
                field="base",
            )
        for b in bases:
            try:
                base_path = find_recipe(b, relative_to=path.parent)
            except RecipeError as exc:
                raise RecipeError(
                    exc.message, file=path, line=lines.get("base"), field="base"
                ) from None
            _load_file(base_path, loaded, (*stack, real), lines.get("base"))
    loaded.files.append(path)
    loaded.add(data, str(path), lines)


# -- validation --------------------------------------------------------------------------------
def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if tp is _schema.Spec:
        return "a plugin name or {name: ..., ...}"
    if tp is dict or origin is dict:
        return "a mapping"
    if origin in _UNIONS:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        names = " or ".join(_type_name(a) for a in args)
        return names + (" or null" if len(args) < len(typing.get_args(tp)) else "")
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    if origin in (list, Sequence):
        (arg,) = typing.get_args(tp) or (Any,)
        return f"a list of {_type_name(arg)}"
    if dataclasses.is_dataclass(tp):
        return "a section (mapping)"
    return getattr(tp, "__name__", str(tp))


def _matches(value: Any, tp: Any) -> bool:
    """Shallow type test (lists and sections are walked by the caller)."""
    origin = typing.get_origin(tp)
    if tp is Any:
        return True
    if origin in _UNIONS:
        return any(_matches(value, a) for a in typing.get_args(tp))
    if tp is type(None):
        return value is None
    if origin is Literal:
        return value in typing.get_args(tp)
    if tp is _schema.Spec:
        return isinstance(value, str) or (
            isinstance(value, dict) and isinstance(value.get("name"), str)
        )
    if tp is dict or origin is dict or dataclasses.is_dataclass(tp):
        return isinstance(value, dict)
    if origin is list:
        (arg,) = typing.get_args(tp)
        return isinstance(value, list) and all(_matches(v, arg) for v in value)
    if tp is bool:
        return isinstance(value, bool)
    if tp is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if tp is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if tp is str:
        return isinstance(value, str)
    return isinstance(value, tp)


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls, vars(_schema))


def _validate(value: Any, tp: Any, key: str, loaded: _Loaded) -> None:
    def fail(message: str, at: str = key) -> None:
        file, line = loaded.where(at)
        raise RecipeError(message, file=file, line=line, field=at or None)

    if isinstance(value, str) and value == _schema.MISSING:
        fail(f"missing required value (expected {_type_name(tp)})")
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            fail(f"expected {_type_name(tp)}, got {_describe(value)}")
        hints = _hints(tp)
        for k in value:
            if k not in hints:
                hint = did_you_mean(str(k), list(hints), cutoff=0.6)
                fail(
                    f"unknown key{hint} (valid keys: {', '.join(hints)})", f"{key}.{k}".lstrip(".")
                )
        for k, sub_tp in hints.items():
            _validate(value.get(k), sub_tp, f"{key}.{k}".lstrip("."), loaded)
        return
    if not _matches(value, tp):
        fail(f"expected {_type_name(tp)}, got {_describe(value)}")


def _describe(value: Any) -> str:
    if value is None:
        return "null"
    text = repr(value)
    if len(text) > 40:
        text = text[:37] + "..."
    return f"{type(value).__name__} {text}"


def _check_semantics(tree: dict, loaded: _Loaded) -> None:
    """Cross-field rules the types cannot say."""

    def fail(message: str, key: str) -> None:
        file, line = loaded.where(key)
        raise RecipeError(message, file=file, line=line, field=key)

    data = tree["data"]
    size = data["input_size"]
    if len(size) != 2 or any(s <= 0 or s % 32 for s in size):
        fail(
            f"expected [height, width], both positive multiples of 32, got {size}",
            "data.input_size",
        )
    crop = data["augment"]["crop"]
    if crop is not None and (
        len(crop) != 2
        or any(s <= 0 or s % 32 for s in crop)
        or any(c > s for c, s in zip(crop, size, strict=True))
    ):
        fail(
            f"expected [height, width], positive multiples of 32 and at most data.input_size "
            f"{list(size)}, got {list(crop)}",
            "data.augment.crop",
        )
    if len(data["classes"]) != data["num_classes"]:
        fail(
            f"data.classes lists {len(data['classes'])} classes but data.num_classes is {data['num_classes']}",
            "data.num_classes",
        )
    for key in ("batch_size", "max_objects"):
        if data[key] < 1:
            fail(f"expected a positive integer, got {data[key]}", f"data.{key}")
    for key in ("num_workers", "min_radius"):
        if data[key] < 0:
            fail(f"expected an integer >= 0, got {data[key]}", f"data.{key}")
    if not 0 < data["min_overlap"] < 1:
        fail(
            f"expected an IoU strictly between 0 and 1, got {data['min_overlap']}",
            "data.min_overlap",
        )
    if tree["optim"]["lr"] <= 0:
        fail(f"expected a positive learning rate, got {tree['optim']['lr']}", "optim.lr")
    decay = tree["optim"]["ema_decay"]
    if decay is not None and not 0 < decay < 1:
        fail(
            f"expected a decay strictly between 0 and 1 (or null: off), got {decay}",
            "optim.ema_decay",
        )
    weights = (tree["model"].get("loss") or {}).get("hm_class_weights")
    if weights is not None and weights != "balanced":
        n = data["num_classes"]
        if not (
            isinstance(weights, list)
            and len(weights) == n
            and all(
                isinstance(w, (int, float)) and not isinstance(w, bool) and 0 < w < float("inf")
                for w in weights
            )
        ):
            fail(
                f"expected 'balanced' or a list of {n} positive numbers (one per class), "
                f"got {weights}",
                "model.loss.hm_class_weights",
            )


def _refuse_unknown(
    keys: Iterable[Any],
    accepted: list[str],
    prefix: str,
    what: str,
    loaded: _Loaded,
    suffix: str = "",
) -> None:
    """A :class:`RecipeError` at the first of ``keys`` not in ``accepted``: its file and line,
    ``what``, the closest accepted names, then ``suffix``."""
    for k in keys:
        if k not in accepted:
            hint = did_you_mean(str(k), accepted, cutoff=0.6)
            file, line = loaded.where(f"{prefix}.{k}")
            raise RecipeError(f"{what}{hint}{suffix}", file=file, line=line, field=f"{prefix}.{k}")


def _check_trainer(tree: dict, loaded: _Loaded) -> None:
    """Every ``trainer`` key must be a ``lightning.Trainer`` argument."""
    try:
        from lightning import Trainer
    except ImportError:  # pragma: no cover - lightning is a hard dependency
        return
    accepted = [k for k in inspect.signature(Trainer.__init__).parameters if k != "self"]
    _refuse_unknown(
        tree["trainer"], accepted, "trainer", "not a lightning.Trainer argument", loaded
    )


def _check_loss(tree: dict, loaded: _Loaded) -> None:
    """Every ``model.loss`` key must be a :class:`~stcmot.losses.STCMOTLoss` argument."""
    from stcmot.losses import STCMOTLoss

    params = inspect.signature(STCMOTLoss.__init__).parameters
    accepted = [k for k in params if k not in ("self", "num_ids", "dim")]
    _refuse_unknown(
        tree["model"].get("loss") or {},
        accepted,
        "model.loss",
        "not a loss setting",
        loaded,
        suffix=f" (settings: {', '.join(accepted)})",
    )


def _plugin_values(tree: dict) -> Iterable[tuple[str, Any, str]]:
    for pattern, kind in _schema.PLUGIN_SPECS.items():
        head, _, tail = pattern.partition(".*")
        node: Any = tree
        for part in head.split("."):
            node = node.get(part) if isinstance(node, dict) else None
        if tail == "" and pattern.endswith(".*"):
            for k, v in (node or {}).items():
                if v is not None:
                    yield f"{head}.{k}", v, kind
        elif node is not None:
            yield head, node, kind


def check_plugins(
    tree: dict, kinds: Iterable[str] | None = None, loaded: _Loaded | None = None
) -> None:
    """Check every plugin spec in the recipe against its registry (names and kwargs)."""
    from stcmot.plugins import all_registries

    regs = all_registries()
    wanted = set(regs) if kinds is None else set(kinds)
    for key, spec, kind in _plugin_values(tree):
        if kind not in wanted:
            continue
        try:
            regs[kind].check(spec)
        except RegistryError as exc:
            file, line = (
                loaded.where(f"{key}.name" if exc.field is None else f"{key}.{exc.field}")
                if loaded
                else (None, None)
            )
            field = key if exc.field is None else f"{key}.{exc.field}"
            raise RecipeError(exc.message, file=file, line=line, field=field) from None


# -- the public loader ----------------------------------------------------------------------------
def load_recipe(
    recipe: str | os.PathLike | Mapping,
    overrides: Iterable[str] = (),
    *,
    plugins: Iterable[str] | None = (),
    check_trainer: bool = True,
):
    """Load, merge, resolve and validate a recipe.

    Args:
        recipe: a path, a bundled recipe name, or a mapping (already-loaded recipe content).
        overrides: ``key=value`` strings applied last (values parsed as YAML).
        plugins: registry kinds whose specs to check (``None`` = all kinds; ``()`` = none).
        check_trainer: check ``trainer`` keys against ``lightning.Trainer`` (imports Lightning).

    Returns:
        An ``omegaconf.DictConfig`` (struct mode: reading an unknown key raises), resolved.

    Raises:
        RecipeError: naming the file, line and key of the first problem.
    """
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    loaded = _Loaded()
    loaded.add(dataclasses.asdict(_schema.Recipe()), "defaults", {})
    if isinstance(recipe, Mapping) or type(recipe).__module__.startswith("omegaconf"):
        data = (
            OmegaConf.to_container(recipe)
            if not isinstance(recipe, dict)
            else copy.deepcopy(recipe)
        )
        data.pop("base", None)
        loaded.add(data, "<recipe mapping>", {})
        default_name = str(data.get("name", "recipe"))
    else:
        path = find_recipe(recipe)
        _load_file(path, loaded, ())
        default_name = path.stem
    if loaded.tree.get("name") in (None, _schema.MISSING):
        loaded.tree["name"] = default_name
    over_tree: dict = {}
    for key, value, text in parse_overrides(overrides):
        _set_dotted(over_tree, key, value, text)
        loaded.set(key, (f"{_CLI} ({text})", None), replaces=not isinstance(value, dict))
        parts, node = key.split("."), loaded.tree
        for i, part in enumerate(parts[:-1]):  # the override turns a value into a section
            node = node.get(part) if isinstance(node, dict) else None
            if node is not None and not isinstance(node, dict):
                loaded.origins[".".join(parts[: i + 1])] = (f"{_CLI} ({text})", None)
                break
        for sub in _dotted_keys(value, key + "."):
            loaded.origins[sub] = (f"{_CLI} ({text})", None)
    loaded.tree = _merge(loaded.tree, over_tree)

    try:
        resolved = OmegaConf.to_container(OmegaConf.create(loaded.tree), resolve=True)
    except OmegaConfBaseException as exc:
        key = str(getattr(exc, "full_key", "") or "")
        file, line = loaded.where(key) if key else (None, None)
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise RecipeError(
            f"cannot resolve interpolation: {msg}", file=file, line=line, field=key or None
        ) from None
    _validate(resolved, _schema.Recipe, "", loaded)
    _check_semantics(resolved, loaded)
    if check_trainer:
        _check_trainer(resolved, loaded)
        _check_loss(resolved, loaded)
    if plugins is None or list(plugins):
        check_plugins(resolved, plugins, loaded)
    cfg = OmegaConf.create(resolved)
    OmegaConf.set_struct(cfg, True)
    return cfg


def recipe_to_yaml(cfg) -> str:
    """The recipe as YAML text (resolved)."""
    from omegaconf import OmegaConf

    return OmegaConf.to_yaml(cfg, resolve=True)


def save_recipe(cfg, path: str | os.PathLike) -> Path:
    """Write the resolved recipe to ``path`` atomically."""
    path = Path(path)
    with atomic_write(path, "w") as fh:
        fh.write(recipe_to_yaml(cfg))
    return path
