"""A network composed in Python, described so that a checkpoint can rebuild it exactly.

Each slot's module is described by its registry spec (a module built by ``REGISTRY.build``
remembers it) or by its importable class and constructor arguments (read back from the
module's attributes of the same names, as scikit-learn's ``get_params`` does). The description
is verified when it is made, by rebuilding the network from it and comparing every parameter
and buffer shape, so a network that cannot be described is refused then, in one line, not
when a checkpoint is loaded later.
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Mapping
from typing import Any

from stcmot.errors import StcmotError
from stcmot.slots import SLOTS

__all__ = ["describe_network", "build_described"]

_PLAIN = (str, int, float, bool, type(None))


def _plain(value: Any) -> bool:
    if isinstance(value, _PLAIN):
        return True
    if isinstance(value, (list, tuple)):
        return all(_plain(v) for v in value)
    if isinstance(value, Mapping):
        return all(isinstance(k, str) and _plain(v) for k, v in value.items())
    return False


def _describe_module(slot: str, module: Any) -> dict:
    spec = getattr(module, "_stcmot_spec", None)
    if spec is not None:
        # a weights file is not needed to rebuild: the checkpoint holds the weights
        args = {k: v for k, v in spec["spec"].items() if k not in ("weights", "pretrained")}
        if _plain(args):
            return {"registry": spec["kind"], "spec": args}
    cls = type(module)
    where = f"{cls.__module__}:{cls.__qualname__}"
    if cls.__module__ == "__main__" or "<locals>" in cls.__qualname__:
        raise StcmotError(
            f"the {slot} slot's {cls.__name__} cannot be saved so that it reloads: it is "
            f"defined in {'a function' if '<locals>' in cls.__qualname__ else '__main__'}; "
            "define it in a module or a file of its own (and --import it)",
            field=slot,
        )
    kwargs = {}
    for name, p in inspect.signature(cls.__init__).parameters.items():
        if name == "self" or p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            continue
        if hasattr(module, name) and _plain(getattr(module, name)):
            kwargs[name] = getattr(module, name)
        elif p.default is p.empty:
            raise StcmotError(
                f"the {slot} slot's {cls.__name__} cannot be saved so that it reloads: its "
                f"constructor argument {name!r} is not kept as a plain attribute "
                f"(self.{name}); keep it, or build the module through a registry",
                field=slot,
            )
    return {"class": where, "kwargs": kwargs}


def _build_module(desc: Mapping[str, Any]) -> Any:
    if "registry" in desc:
        from stcmot.plugins import all_registries

        return all_registries()[desc["registry"]].build(dict(desc["spec"]))
    module, _, qualname = desc["class"].partition(":")
    try:
        obj: Any = importlib.import_module(module)
    except ImportError as exc:
        raise StcmotError(
            f"cannot rebuild {desc['class']}: {type(exc).__name__}: {exc} (import its module "
            "first, e.g. with --import)"
        ) from None
    for part in qualname.split("."):
        obj = getattr(obj, part)
    return obj(**dict(desc["kwargs"]))


def build_described(description: Mapping[str, Any]):
    """The :class:`~stcmot.models.network.STCMOTNet` of a :func:`describe_network` result."""
    from stcmot.models.network import STCMOTNet

    slots = {
        slot: None if d is None else _build_module(d) for slot, d in description["slots"].items()
    }
    net = STCMOTNet(
        slots["backbone"],
        slots["det"],
        slots["reid"],
        slots.get("tebm"),
        slots.get("tdrm"),
        input_size=tuple(description["input_size"]),
    )
    net.configure_decode(dict(description.get("decode") or {}))
    return net


def describe_network(net) -> dict:
    """A plain-data description of ``net`` from which :func:`build_described` rebuilds it.

    Raises:
        StcmotError: a slot's module cannot be described (defined in ``__main__`` or a
            function, a constructor argument not kept as an attribute), or the rebuilt network
            has other parameter shapes than ``net``.
    """
    description = {
        "input_size": list(net.input_size),
        "decode": net.decode_settings(),
        "slots": {
            slot: None if getattr(net, slot) is None else _describe_module(slot, getattr(net, slot))
            for slot in SLOTS
        },
    }
    rebuilt = build_described(description)
    want = {k: tuple(v.shape) for k, v in net.state_dict().items()}
    got = {k: tuple(v.shape) for k, v in rebuilt.state_dict().items()}
    if want != got:
        diff = sorted(set(want) ^ set(got)) or [k for k in want if want[k] != got.get(k)]
        raise StcmotError(
            "the network cannot be saved so that it reloads: rebuilt from its slots' "
            f"constructor arguments it differs at {', '.join(diff[:3])}; keep each module's "
            "constructor arguments as attributes of the same names, or build it through a "
            "registry"
        )
    return description
