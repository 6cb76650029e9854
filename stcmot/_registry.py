"""One small registry class; each plugin kind owns one instance (``BACKBONES``, ``HEADS``, ...)."""

from __future__ import annotations

import fnmatch
import functools
import importlib
import inspect
import re
from collections.abc import Callable, Mapping
from importlib import metadata
from typing import Any

from stcmot.errors import RegistryError, StcmotError, did_you_mean

__all__ = ["Registry", "ENTRY_POINT_PREFIX", "registries"]

ENTRY_POINT_PREFIX = "stcmot."
_REGISTRIES: dict[str, Registry] = {}


def _snake(name: str) -> str:
    return re.sub(r"(?<=[a-z0-9])(?=[A-Z])", "_", name).lower()


def registries() -> dict[str, Registry]:
    """The registries created so far, by kind (``stcmot.plugins.all_registries`` imports every
    plugin package first; this module imports none, so the packages can import it)."""
    return dict(sorted(_REGISTRIES.items()))


class Registry:
    """Names to builders (classes or functions) for one kind of plugin.

    Built-in plugins register with the :meth:`register` decorator; third-party packages declare
    an entry point in the group ``stcmot.<kind>`` (for example
    ``[project.entry-points."stcmot.heads"] myhead = "pkg.mod:MyHead"``), loaded lazily the first
    time a name is missing or the registry is listed, so a broken plugin cannot break
    ``import stcmot``.

    Args:
        kind: plural name of the kind (``backbones``); also the entry-point group suffix.
        contract: one line saying what a builder must accept and return (shown by ``list``).
        builtins: modules holding the built-in plugins, imported on the first lookup (so that
            ``import stcmot`` stays light and a registry is complete whenever it is used).
        cheap: its plugins are cheap to build (no weights, no network): a recipe check builds
            them once, so that their constructors' own rules run with the recipe.
    """

    def __init__(
        self,
        kind: str,
        contract: str = "",
        builtins: tuple[str, ...] = (),
        *,
        cheap: bool = False,
    ) -> None:
        if kind in _REGISTRIES:
            raise RegistryError(f"a registry for {kind!r} already exists")
        self.kind = kind
        self.contract = contract
        self.cheap = cheap
        self._entries: dict[str, Callable[..., Any]] = {}
        self._builtins = tuple(builtins)
        self._entry_points_loaded = False
        self._plugin_errors: dict[str, str] = {}
        _REGISTRIES[kind] = self

    # -- registration -------------------------------------------------------------------------
    def register(
        self,
        obj: Callable[..., Any] | str | None = None,
        *,
        name: str | None = None,
        override: bool = False,
    ):
        """Register a class or builder function, as ``@REG.register`` or ``@REG.register("name")``.

        The name defaults to the snake-cased class or function name. Registering a taken name
        raises :class:`RegistryError` unless ``override=True``.
        """
        if isinstance(obj, str):
            name, obj = obj, None

        def deco(fn: Callable[..., Any]) -> Callable[..., Any]:
            key = name or _snake(fn.__name__)
            if key in self._entries and not override and self._entries[key] is not fn:
                raise RegistryError(
                    f"{self.kind} {key!r} is already registered (by {_qualname(self._entries[key])}); "
                    "pass override=True to replace it"
                )
            self._entries[key] = fn
            return fn

        return deco if obj is None else deco(obj)

    # -- lookup -------------------------------------------------------------------------------
    def _load_builtins(self) -> None:
        while self._builtins:
            module, self._builtins = self._builtins[0], self._builtins[1:]
            importlib.import_module(module)

    def _load_entry_points(self) -> None:
        self._load_builtins()
        if self._entry_points_loaded:
            return
        self._entry_points_loaded = True
        for ep in metadata.entry_points(group=ENTRY_POINT_PREFIX + self.kind):
            if ep.name in self._entries:
                continue
            try:
                self._entries[ep.name] = ep.load()
            except Exception as exc:  # a broken plugin is reported, never fatal
                self._plugin_errors[ep.name] = f"{type(exc).__name__}: {exc}"

    def __contains__(self, name: str) -> bool:
        self._load_builtins()
        if name not in self._entries:
            self._load_entry_points()
        return name in self._entries

    def get(self, name: str) -> Callable[..., Any]:
        """The builder registered as ``name``; unknown names raise with close matches.

        A name ``prefix:rest`` (``timm:resnet18``) with a builder registered as ``prefix:``
        returns that builder with ``rest`` bound as its first argument.
        """
        if name in self:
            return self._entries[name]
        prefix, colon, rest = name.partition(":")
        if colon and rest and f"{prefix}:" in self:
            return functools.partial(self._entries[f"{prefix}:"], rest)
        if name in self._plugin_errors:
            raise RegistryError(
                f"{self.kind} plugin {name!r} failed to load: {self._plugin_errors[name]}"
            )
        hint = did_you_mean(name, list(self._entries), cutoff=0.5)
        known = ", ".join(sorted(self._entries)) or "none"
        raise RegistryError(f"unknown {self.singular} {name!r}{hint} (registered: {known})")

    @property
    def singular(self) -> str:
        return self.kind[:-1] if self.kind.endswith("s") else self.kind

    def list(self, pattern: str = "*") -> list[str]:
        """Registered names matching an fnmatch pattern (``'dla*'``), sorted."""
        self._load_entry_points()
        return sorted(n for n in self._entries if fnmatch.fnmatchcase(n, pattern))

    def describe(self, name: str) -> str:
        """First line of the builder's docstring."""
        doc = inspect.getdoc(self.get(name)) or ""
        return doc.splitlines()[0] if doc else ""

    # -- building -----------------------------------------------------------------------------
    @staticmethod
    def split_spec(spec: str | Mapping[str, Any]) -> tuple[str, dict[str, Any]]:
        """``"name"`` or ``{name: ..., **kwargs}`` to ``(name, kwargs)``; None kwargs dropped."""
        if isinstance(spec, str):
            return spec, {}
        if isinstance(spec, Mapping):
            kwargs = {str(k): v for k, v in spec.items()}
            name = kwargs.pop("name", None)
            if not isinstance(name, str):
                raise RegistryError(f"a plugin spec needs a string 'name' key, got {dict(spec)!r}")
            return name, {k: v for k, v in kwargs.items() if v is not None}
        raise RegistryError(
            f"a plugin spec is a name or a mapping with 'name', got {type(spec).__name__}"
        )

    def check(self, spec: str | Mapping[str, Any], **extra: Any) -> None:
        """Validate a spec without building it: the name exists and the kwargs are accepted."""
        name, kwargs = self.split_spec(spec)
        fn = self.get(name)
        kwargs.update(extra)
        try:
            sig = inspect.signature(fn)
        except (TypeError, ValueError):
            return
        params = sig.parameters
        if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
            return
        accepted = [k for k, p in params.items() if p.kind is not inspect.Parameter.VAR_POSITIONAL]
        for key in kwargs:
            if key not in accepted:
                hint = did_you_mean(key, accepted, cutoff=0.5)
                raise RegistryError(
                    f"{self.singular} {name!r} has no parameter {key!r}{hint} "
                    f"(parameters: {', '.join(accepted) or 'none'})",
                    field=key,
                )
        from stcmot._typecheck import describe, matches, parameter_types, type_name

        types_ = parameter_types(fn)
        for key, value in kwargs.items():
            tp = types_.get(key)
            if value is not None and tp is not None and not matches(value, tp):
                raise RegistryError(
                    f"{self.singular} {name!r}: expected {type_name(tp)}, got {describe(value)}",
                    field=key,
                )

    def build(self, spec: Any, *, offer: Mapping[str, Any] | None = None, **extra: Any) -> Any:
        """Build from a name, a ``{name: ..., **kwargs}`` mapping, or pass a built object through.

        Args:
            spec: the plugin spec, or an already-built object (returned unchanged).
            offer: keyword arguments passed only if the builder accepts them (the network
                offers ``in_channels``, ``num_classes``, ``dim`` to every head; a researcher's
                head takes what it needs).
            **extra: keyword arguments always passed (an error if not accepted).

        The spec's own kwargs win over ``offer`` and ``extra``. An OmegaConf node is converted
        to a plain container.
        """
        if _is_omegaconf(spec):
            from omegaconf import OmegaConf

            spec = OmegaConf.to_container(spec, resolve=True)
        if not isinstance(spec, (str, Mapping)):
            return spec  # an already-built object
        name, kwargs = self.split_spec(spec)
        fn = self.get(name)
        given = {k: v for k, v in extra.items() if v is not None}
        if offer:
            accepted = _accepted(fn)
            given.update(
                {
                    k: v
                    for k, v in offer.items()
                    if v is not None and (accepted is None or k in accepted)
                }
            )
        self.check(spec, **given)
        args = {**given, **kwargs}
        try:
            built = fn(**args)
        except StcmotError:
            raise
        except _BUILD_ERRORS as exc:  # a value the builder cannot take (a negative width, ...)
            shown = ", ".join(f"{k}={v!r}" for k, v in kwargs.items())
            raise StcmotError(
                f"cannot build {self.singular} {name!r}{f' with {shown}' if shown else ''}: "
                f"{type(exc).__name__}: {_first_line(exc)}"
            ) from exc
        try:  # what it was built from: a checkpoint of a Python-composed network records it
            built._stcmot_spec = {"kind": self.kind, "spec": {"name": name, **args}}
        except (AttributeError, TypeError):  # an object without attributes: nothing recorded
            pass
        return built

    def __repr__(self) -> str:
        return f"Registry({self.kind!r}, {len(self._entries)} entries)"


# what a builder raises for a value it cannot take; anything else is a bug, not the user's
_BUILD_ERRORS = (ValueError, TypeError, RuntimeError, ZeroDivisionError, OverflowError)


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else "(no message)"


def _accepted(fn: Any) -> set[str] | None:
    """Keyword names a builder accepts; None when it takes ``**kwargs`` or has no signature."""
    try:
        params = inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return None
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return None
    return {k for k, p in params.items() if p.kind is not inspect.Parameter.VAR_POSITIONAL}


def _is_omegaconf(obj: Any) -> bool:
    mod = type(obj).__module__
    return mod.startswith("omegaconf")


def _qualname(fn: Any) -> str:
    return f"{getattr(fn, '__module__', '?')}.{getattr(fn, '__qualname__', repr(fn))}"
