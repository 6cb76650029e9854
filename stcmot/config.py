"""Recipes: load YAML (with ``base:`` inheritance and ``key=value`` overrides), resolve, validate.

A recipe is found by path or by the name of a bundled recipe (``synthetic``, ``visdrone``,
``visdrone.yaml``). Loading merges, in order: the schema defaults (:mod:`stcmot.recipe`), the
``base:`` recipes (recursively, in list order), the file itself, then the command-line
overrides. Interpolations (``${data.num_classes}``, ``${oc.env:STCMOT_DATA,data}``) are resolved
once, and the result is checked against the schema: an unknown key, a wrong type, a missing
required value or a broken rule raises :class:`~stcmot.errors.RecipeError` naming the file, the
line and the key.

This module is a generic engine: it knows YAML, merging and how to check a tree against a schema
of dataclasses (each built, so that its ``__post_init__`` rules run) with two markers,
:class:`Plugin` (a registry spec) and :class:`KwargsOf` (an open mapping checked against a
callable's signature). stcmot's own schema, :class:`stcmot.recipe.Recipe`, is imported by name
on first use.
"""

from __future__ import annotations

import copy
import dataclasses
import inspect
import os
import re
import types
import typing
import weakref
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, Union

from stcmot._io import atomic_write
from stcmot._typecheck import describe as _describe
from stcmot._typecheck import matches, type_name
from stcmot.errors import RecipeError, RegistryError, StcmotError, did_you_mean

__all__ = [
    "MISSING",
    "Plugin",
    "KwargsOf",
    "removed",
    "instantiate",
    "plugin_paths",
    "load_recipe",
    "find_recipe",
    "list_recipes",
    "bundled_recipe_dir",
    "parse_overrides",
    "save_recipe",
    "recipe_to_yaml",
]

_CLI = "command line"
# The plugin kinds a training run builds (the tracker too: fit tracks the validation split).
TRAINING_PLUGINS = ("backbones", "necks", "heads", "samplers", "datasets", "trackers")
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
    if not text.strip():
        raise RecipeError(
            f"the recipe is empty: give a recipe file or a bundled name "
            f"({', '.join(list_recipes()) or 'none'})"
        )
    candidates = [Path(text)] if relative_to is None else [relative_to / text, Path(text)]
    for cand in candidates:
        if cand.is_file():
            return cand
        named = cand.name not in ("", ".", "..")  # a folder name cannot take a suffix
        if (
            named
            and cand.suffix not in (".yaml", ".yml")
            and cand.with_name(cand.name + ".yaml").is_file()
        ):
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
    except UnicodeDecodeError as exc:
        raise RecipeError(
            f"not UTF-8 text ({exc.reason} at byte {exc.start}); save the recipe as UTF-8",
            file=path,
        ) from None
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
            seen: dict[str, int] = {}
            for k, v in n.value:
                key = f"{prefix}{k.value}"
                line = k.start_mark.line + 1
                if k.value in seen:  # PyYAML keeps the last silently
                    raise RecipeError(
                        f"duplicate key {k.value!r} (also on line {seen[k.value]}): the last "
                        "would silently win; keep one",
                        file=path,
                        line=line,
                        field=key,
                    )
                seen[k.value] = line
                lines[key] = line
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

    A plugin spec (a :class:`Plugin` key of the schema) that names a different plugin replaces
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

    return any(fnmatch.fnmatchcase(key, pattern) for pattern in plugin_paths())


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


# -- the schema vocabulary ---------------------------------------------------------------------
MISSING = "???"  # OmegaConf's mandatory-value marker


@dataclasses.dataclass(frozen=True)
class Plugin:
    """Schema marker (``Annotated[str | dict, Plugin("heads")]``): a plugin spec, a registry
    name or ``{name: ..., **kwargs}``, checked by the registry of ``kind``."""

    kind: str


@dataclasses.dataclass(frozen=True)
class KwargsOf:
    """Schema marker (``Annotated[dict, KwargsOf("pkg.mod:Callable")]``): an open mapping
    whose keys must be parameters of a callable, imported by name only when checked.

    Attributes:
        target: ``"module:attribute"`` of the callable (a class: its ``__init__``).
        exclude: parameters the recipe may not set (the library passes them itself).
        construct: also call ``target(**value)`` so that its own checks run (a dataclass's
            ``__post_init__``): an error naming a field is reported at ``section.field``.
        what: how the message names a key that is not a parameter.
        also: values a key accepts besides its annotated type (``{"precision": ("auto",)}``:
            a value the library resolves before the call).
        ruled: keys whose values a rule of the schema checks instead of the annotation (with
            the rule's own message).
    """

    target: str
    exclude: tuple[str, ...] = ()
    construct: bool = False
    what: str = ""
    also: tuple[tuple[str, tuple], ...] = ()
    ruled: tuple[str, ...] = ()

    def resolve(self):
        import importlib

        module, _, attr = self.target.partition(":")
        return getattr(importlib.import_module(module), attr)

    def accepted(self) -> list[str]:
        fn = self.resolve()
        params = inspect.signature(fn.__init__ if isinstance(fn, type) else fn).parameters
        skip = {"self", *self.exclude}
        return [
            k
            for k, p in params.items()
            if k not in skip and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)
        ]


def removed(**keys: tuple[str, Any]):
    """Class decorator for a schema dataclass: keys that no longer exist, each as ``(message
    naming the replacement, the value older saved recipes carry)``. A recipe that sets one to
    another value is refused with the message; the old value (a ``config.yaml`` or checkpoint
    written before the key went) is dropped, so old runs still load."""

    def mark(cls):
        cls.__removed_keys__ = {**getattr(cls, "__removed_keys__", {}), **keys}
        return cls

    return mark


def _default_schema():
    """The schema a recipe is checked against: ``stcmot.recipe.Recipe`` (imported on first
    use, by name, so that this engine knows no section of its own)."""
    import importlib

    return importlib.import_module(DEFAULT_SCHEMA.partition(":")[0]).Recipe


DEFAULT_SCHEMA = "stcmot.recipe:Recipe"


def _unwrap(tp: Any) -> tuple[Any, tuple]:
    if typing.get_origin(tp) is typing.Annotated:
        base, *meta = typing.get_args(tp)
        return base, tuple(meta)
    return tp, ()


def _marker(meta: tuple, kind: type):
    return next((m for m in meta if isinstance(m, kind)), None)


def _hints(cls: type) -> dict[str, Any]:
    import sys

    module = sys.modules.get(cls.__module__)
    return typing.get_type_hints(cls, vars(module) if module else None, include_extras=True)


def plugin_paths(schema: type | None = None) -> dict[str, str]:
    """Dotted key pattern -> registry kind of every plugin spec in the schema
    (``{"model.backbone": "backbones", "model.heads.*": "heads", ...}``)."""
    out: dict[str, str] = {}

    def walk(tp: Any, key: str) -> None:
        base, meta = _unwrap(tp)
        plugin = _marker(meta, Plugin)
        if plugin is not None:
            out[key] = plugin.kind
            return
        origin = typing.get_origin(base)
        if origin in _UNIONS:
            for arg in typing.get_args(base):
                walk(arg, key)
        elif origin is dict:
            walk(typing.get_args(base)[1], f"{key}.*")
        elif dataclasses.is_dataclass(base):
            for name, sub in _hints(base).items():
                walk(sub, f"{key}.{name}".lstrip("."))

    walk(schema or _default_schema(), "")
    return out


def _type_name(tp: Any) -> str:
    """The schema's own markers and sections, then the plain types (:mod:`stcmot._typecheck`)."""
    tp, meta = _unwrap(tp)
    if _marker(meta, Plugin):
        return "a plugin name or {name: ..., ...}"
    if typing.get_origin(tp) in _UNIONS:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        names = " or ".join(_type_name(a) for a in args)
        return names + (" or null" if len(args) < len(typing.get_args(tp)) else "")
    if dataclasses.is_dataclass(tp):
        return "a section (mapping)"
    return type_name(tp)


def _matches(value: Any, tp: Any) -> bool:
    """Shallow type test of the schema's markers and sections (their fields are walked by the
    caller); plain types by :func:`stcmot._typecheck.matches`."""
    tp, meta = _unwrap(tp)
    if _marker(meta, Plugin):
        if value is None:
            return typing.get_origin(tp) in _UNIONS and type(None) in typing.get_args(tp)
        return isinstance(value, str) or (
            isinstance(value, dict) and isinstance(value.get("name"), str)
        )
    if typing.get_origin(tp) in _UNIONS:
        return any(_matches(value, a) for a in typing.get_args(tp))
    if dataclasses.is_dataclass(tp):
        return isinstance(value, dict)
    return matches(value, tp)


class _Build:
    """One walk of a resolved recipe tree against the schema: checks every key and value, then
    constructs each section's class (its ``__post_init__`` holds its rules)."""

    def __init__(self, loaded: _Loaded | None, signatures: bool) -> None:
        self.loaded = loaded
        self.signatures = signatures

    def fail(self, message: str, key: str) -> typing.NoReturn:
        file, line = self.loaded.where(key) if self.loaded else (None, None)
        raise RecipeError(message, file=file, line=line, field=key or None)

    def __call__(self, value: Any, tp: Any, key: str) -> Any:
        if isinstance(value, str) and value == MISSING:
            self.fail(f"missing required value (expected {_type_name(tp)})", key)
        base, meta = _unwrap(tp)
        if not _matches(value, tp):
            self.fail(f"expected {_type_name(tp)}, got {_describe(value)}", key)
        if _marker(meta, Plugin) is not None or value is None:
            return copy.deepcopy(value)
        kwargs = _marker(meta, KwargsOf)
        if kwargs is not None:
            return self.kwargs(value, kwargs, key)
        origin = typing.get_origin(base)
        if origin in _UNIONS:  # the first member the value matches
            arg = next(a for a in typing.get_args(base) if _matches(value, a))
            return self(value, arg, key)
        if dataclasses.is_dataclass(base):
            return self.section(value, base, key)
        if origin is dict:
            sub = typing.get_args(base)[1] if typing.get_args(base) else Any
            return {k: self(v, sub, f"{key}.{k}") for k, v in value.items()}
        if origin is tuple:
            args = typing.get_args(base)
            if len(args) == 2 and args[1] is Ellipsis:
                args = (args[0],) * len(value)
            return tuple(self(v, a, key) for v, a in zip(value, args, strict=True))
        if origin is list:
            (arg,) = typing.get_args(base)
            return [self(v, arg, key) for v in value]
        if base is float and isinstance(value, int):
            return float(value)
        return copy.deepcopy(value)

    def section(self, value: dict, cls: type, key: str) -> Any:
        hints = {k: t for k, t in _hints(cls).items() if not k.startswith("_")}
        gone = getattr(cls, "__removed_keys__", {})
        for k in [k for k in value if k in gone]:
            message, carried = gone[k]
            if value[k] != carried:
                self.fail(message, f"{key}.{k}".lstrip("."))
            del value[k]  # the value an older saved recipe carries: no effect, dropped
        for k in value:
            where = f"{key}.{k}".lstrip(".")
            if k not in hints:
                hint = did_you_mean(str(k), list(hints), cutoff=0.6)
                self.fail(f"unknown key{hint} (valid keys: {', '.join(hints)})", where)
        fields = {f.name: f for f in dataclasses.fields(cls)}
        args = {}
        for k, sub_tp in hints.items():
            where = f"{key}.{k}".lstrip(".")
            if k in value:
                args[k] = self(value[k], sub_tp, where)
            elif k in fields and (
                fields[k].default is dataclasses.MISSING
                and fields[k].default_factory is dataclasses.MISSING
            ):
                self.fail(f"missing required value (expected {_type_name(sub_tp)})", where)
        return self.construct(cls, args, key)

    def construct(self, cls: Any, args: dict, key: str) -> Any:
        try:
            return cls(**args)
        except StcmotError as exc:  # a rule of the class, naming its field (or not)
            where = key if exc.field is None else f"{key}.{exc.field}".lstrip(".")
            self.fail(exc.message, where)
        except (TypeError, ValueError) as exc:
            self.fail(f"invalid value: {' '.join(str(exc).split())}", key)

    def kwargs(self, value: dict, marker: KwargsOf, key: str) -> dict:
        if self.signatures:
            from stcmot._typecheck import describe, matches, parameter_types, type_name

            accepted = marker.accepted()
            for k in value:
                if k not in accepted:
                    hint = did_you_mean(str(k), accepted, cutoff=0.6)
                    what = marker.what or f"not an argument of {marker.target.split(':')[-1]}"
                    self.fail(f"{what}{hint}", f"{key}.{k}")
            types_ = parameter_types(marker.resolve())
            also = dict(marker.also)
            for k, v in value.items():
                tp = types_.get(k)
                if k in marker.ruled or v in also.get(k, ()):
                    continue
                if v is not None and tp is not None and not matches(v, tp):
                    self.fail(f"expected {type_name(tp)}, got {describe(v)}", f"{key}.{k}")
            if marker.construct:
                self.construct(marker.resolve(), dict(value), key)
        return copy.deepcopy(value)


def instantiate(cls: type, value: Mapping, key: str = "") -> Any:
    """A schema section's object (``DataConfig``, ``OptimConfig``, ...) from a mapping of a
    resolved recipe (a DictConfig or dict): the same checks as :func:`load_recipe`, without
    file and line. ``key`` names the section in the messages (``"data"``)."""
    if type(value).__module__.startswith("omegaconf"):
        from omegaconf import OmegaConf

        value = OmegaConf.to_container(value, resolve=True)
    return _Build(None, signatures=False)(dict(value), cls, key)


def _plugin_values(tree: dict, paths: Mapping[str, str]) -> Iterable[tuple[str, Any, str]]:
    for pattern, kind in paths.items():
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
    for key, spec, kind in _plugin_values(tree, plugin_paths()):
        if kind not in wanted:
            continue
        try:
            regs[kind].check(spec)
            if regs[kind].cheap:  # its constructor's own rules run with the recipe too
                try:
                    regs[kind].build(spec)
                except (TypeError, ValueError) as exc:
                    raise RegistryError(f"invalid value: {' '.join(str(exc).split())}") from None
        except StcmotError as exc:
            file, line = (
                loaded.where(f"{key}.name" if exc.field is None else f"{key}.{exc.field}")
                if loaded
                else (None, None)
            )
            field = key if exc.field is None else f"{key}.{exc.field}"
            raise RecipeError(exc.message, file=file, line=line, field=field) from None


def _defaults(schema: type) -> dict:
    """The schema's defaults as a plain tree (required values are ``MISSING``)."""
    out = {}
    for f in dataclasses.fields(schema):
        if f.name.startswith("_"):
            continue
        if f.default is not dataclasses.MISSING:
            value = f.default
        elif f.default_factory is not dataclasses.MISSING:
            value = f.default_factory()
        else:
            value = MISSING
        out[f.name] = _plain(value)
    return out


def _plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return _defaults_of(value)
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    if isinstance(value, list):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


def _defaults_of(obj: Any) -> dict:
    return {
        f.name: _plain(getattr(obj, f.name))
        for f in dataclasses.fields(obj)
        if not f.name.startswith("_")
    }


def _import_recipe_modules(tree: dict, loaded: _Loaded) -> None:
    """Import the recipe's ``imports`` (relative files against the recipe's folder), then
    record in it everything the process imported (stcmot.imports), files as absolute paths."""
    from stcmot.imports import import_modules, imported

    specs = tree.get("imports")
    if specs is None:
        specs = []
    if not isinstance(specs, list) or not all(isinstance(s, str) for s in specs):
        return  # the schema check names the type error
    file, line = loaded.where("imports")
    base = None
    if file and not file.startswith(_CLI) and file not in ("defaults", "<recipe mapping>"):
        base = Path(file).parent
    try:
        done = import_modules(specs, base, what=f"{file}:{line}" if line else "imports")
    except StcmotError as exc:
        raise RecipeError(exc.message, file=file, line=line, field="imports") from None
    tree["imports"] = list(dict.fromkeys([*done, *imported()]))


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
        check_trainer: check the keys of open sections against the signatures they are passed
            to (``trainer`` against ``lightning.Trainer``, ``model.loss`` against the loss:
            imports them), and construct the classes those sections name.

    Returns:
        An ``omegaconf.DictConfig`` (struct mode: reading an unknown key raises), resolved.

    Raises:
        RecipeError: naming the file, line and key of the first problem.
    """
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    schema = _default_schema()
    loaded = _Loaded()
    loaded.add(_defaults(schema), "defaults", {})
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
    if loaded.tree.get("name") in (None, MISSING):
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
    _import_recipe_modules(resolved, loaded)
    _Build(loaded, signatures=check_trainer)(resolved, schema, "")
    if plugins is None or list(plugins):
        check_plugins(resolved, plugins, loaded)
    cfg = OmegaConf.create(resolved)
    OmegaConf.set_struct(cfg, True)
    _remember_command_line(
        cfg, (k for k, (source, _) in loaded.origins.items() if source.startswith(_CLI))
    )
    return cfg


# per loaded recipe (by identity, while it lives): the dotted keys the overrides set
_COMMAND_LINE: dict[int, tuple[weakref.ref, frozenset[str]]] = {}


def _remember_command_line(cfg, keys: Iterable[str]) -> None:
    ident = id(cfg)
    _COMMAND_LINE[ident] = (
        weakref.ref(cfg, lambda _ref, i=ident: _COMMAND_LINE.pop(i, None)),
        frozenset(keys),
    )


def command_line_keys(cfg) -> frozenset[str]:
    """The dotted keys of a recipe from :func:`load_recipe` that its ``overrides`` set
    (``data.train``, ``data.synth``, ``data.synth.seed``, ...); empty for any other config.

    What a recipe file chose and what the user changed on top of it are then told apart:
    ``data.synth`` from the file writes a synthetic data set only where the file puts it.
    """
    entry = _COMMAND_LINE.get(id(cfg))
    if entry is None or entry[0]() is not cfg:
        return frozenset()
    return entry[1]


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
