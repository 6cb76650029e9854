"""Value checks from annotations: does a recipe value fit a constructor parameter's type?

Used by the recipe engine (schema fields, ``KwargsOf`` sections) and by the registries (plugin
keyword arguments), so that ``tracker.track_thresh=abc`` is refused with the key's file and
line before anything is built. Conservative: a type it does not understand (a module, a
protocol, a forward reference it cannot resolve) accepts any value.
"""

from __future__ import annotations

import collections.abc as cabc
import functools
import inspect
import numbers
import os
import sys
import types
import typing
from typing import Any, Literal, Union

__all__ = ["parameter_types", "matches", "type_name", "describe"]

_UNIONS = (Union, types.UnionType)


@functools.lru_cache(maxsize=512)
def parameter_types(fn: Any) -> dict[str, Any]:
    """Parameter name -> resolved annotation of a callable (a class: its constructor; a
    replaced ``__signature__`` is honoured). Unresolvable annotations are left out."""
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return {}
    target = fn.__init__ if isinstance(fn, type) else fn
    try:
        hints = typing.get_type_hints(target, include_extras=True)
    except Exception:  # noqa: BLE001 - a forward reference that does not resolve
        hints = {}
    module = sys.modules.get(getattr(fn, "__module__", ""), None)
    scope = {**vars(typing), **(vars(module) if module else {})}
    out = {}
    for name, p in sig.parameters.items():
        ann = hints.get(name, p.annotation)
        if ann is inspect.Parameter.empty:
            continue
        if isinstance(ann, str):
            try:
                ann = eval(ann, scope)  # noqa: S307 - an annotation of the library or a plugin
            except Exception:  # noqa: BLE001
                continue
        out[name] = ann
    return out


def matches(value: Any, tp: Any) -> bool:
    """Whether ``value`` (a recipe value: YAML scalars, lists, mappings) fits ``tp``."""
    origin = typing.get_origin(tp)
    if origin is typing.Annotated:
        return matches(value, typing.get_args(tp)[0])
    if tp is Any or tp is object:
        return True
    if origin in _UNIONS:
        return any(matches(value, a) for a in typing.get_args(tp))
    if tp is type(None) or tp is None:
        return value is None
    if origin is Literal:
        return value in typing.get_args(tp)
    if tp is bool:
        return isinstance(value, bool)
    if tp is int:  # numpy integers too (a Python caller's values)
        return isinstance(value, numbers.Integral) and not isinstance(value, bool)
    if tp is float:
        return isinstance(value, numbers.Real) and not isinstance(value, bool)
    if tp is str:
        return isinstance(value, str)
    if tp is os.PathLike or origin is os.PathLike:
        return isinstance(value, (str, os.PathLike))
    if origin in (list, cabc.Sequence) or tp in (list, cabc.Sequence):
        if not isinstance(value, (list, tuple)) or isinstance(value, str):
            return False
        args = typing.get_args(tp)
        return not args or all(matches(v, args[0]) for v in value)
    if origin is tuple or tp is tuple:
        if not isinstance(value, (list, tuple)):
            return False
        args = typing.get_args(tp)
        if not args:
            return True
        if len(args) == 2 and args[1] is Ellipsis:
            return all(matches(v, args[0]) for v in value)
        return len(value) == len(args) and all(
            matches(v, a) for v, a in zip(value, args, strict=True)
        )
    if origin in (dict, cabc.Mapping) or tp in (dict, cabc.Mapping):
        return isinstance(value, cabc.Mapping)
    return True  # a class or protocol: not a recipe type, any value is the plugin's to check


def type_name(tp: Any) -> str:
    """``int``, ``float or null``, ``one of 'a', 'b'``, ``a list of int``, ..."""
    origin = typing.get_origin(tp)
    if origin is typing.Annotated:
        return type_name(typing.get_args(tp)[0])
    if origin in _UNIONS:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        names = " or ".join(type_name(a) for a in args)
        return names + (" or null" if len(args) < len(typing.get_args(tp)) else "")
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    if origin in (list, cabc.Sequence, tuple):
        args = [a for a in typing.get_args(tp) if a is not Ellipsis]
        return f"a list of {type_name(args[0])}" if args else "a list"
    if origin in (dict, cabc.Mapping):
        return "a mapping"
    return getattr(tp, "__name__", str(tp))


def describe(value: Any) -> str:
    """A value as an error message quotes it (shortened)."""
    if value is None:
        return "null"
    text = repr(value)
    if len(text) > 40:
        text = text[:37] + "..."
    return f"{type(value).__name__} {text}"
