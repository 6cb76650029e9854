"""Checkpoint files, all in one place: read them, load what matches, report the rest.

* any weights file (:func:`read_checkpoint`: a state dict, a ``{"state_dict": ...}`` or
  ``{"model": ...}`` wrapper, a torch or Lightning file) and its loading into a module with a
  key report (:func:`load_state_dict_report`, :class:`LoadReport`); backbone weights
  (:func:`load_weights_file`, ``model.backbone.weights``);
* whole-network weights (:func:`load_network_weights`): stcmot's own checkpoints or the
  authors' STCMOT / FairMOT / CenterNet files, by their state-dict names
  (:data:`OFFICIAL_PREFIXES`);
* ``stcmot fit`` training checkpoints (:func:`read_training_checkpoint`: the recipe,
  identities and weights inside) and the network's part of their state dict
  (:func:`network_state`, the ``net.`` prefix stripped).

Nothing here touches the network: stcmot never downloads weights. A checkpoint is a file the
user names.

**Loading never runs code from a file unless the user says they trust it.** Every torch file is
read with ``torch.load(weights_only=True)`` (:func:`safe_load`), which unpickles tensors and
plain containers only; stcmot's own checkpoints are exactly that. A file whose pickle needs
anything else (a class, a function: what a code payload is made of, and also what old
training scripts stored, such as argparse namespaces) is refused in one line naming what it
holds, unless loading is trusted: ``--trust-checkpoint`` on the CLI, ``trust=True`` in the API,
or the :func:`trusted` context around any loading code.
"""

from __future__ import annotations

import contextlib
import logging
import os
import pickle
import re
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import torch
from torch import nn

from stcmot.errors import StcmotError

__all__ = [
    "LoadReport",
    "load_state_dict_report",
    "read_checkpoint",
    "load_weights_file",
    "OFFICIAL_PREFIXES",
    "load_network_weights",
    "read_training_checkpoint",
    "network_state",
    "safe_load",
    "trusted",
    "read_model_file",
    "BUNDLED_MODELS",
    "model_file",
    "UntrustedFileError",
]

log = logging.getLogger("stcmot.checkpoints")


@dataclass(frozen=True)
class LoadReport:
    """What happened when a state dict was loaded into a module (all names are module names).

    Attributes:
        matched: keys loaded (present in both, same shape).
        missing: module keys the state dict did not provide (``num_batches_tracked`` counters
            are left out: they are not weights).
        unexpected: state-dict keys the module does not have.
        mismatched_shape: keys in both whose shapes differ (not loaded).
        shapes: for each mismatched key, ``(checkpoint shape, module shape)``.
    """

    matched: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    unexpected: list[str] = field(default_factory=list)
    mismatched_shape: list[str] = field(default_factory=list)
    shapes: dict[str, tuple[tuple[int, ...], tuple[int, ...]]] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """True when every module key was loaded and nothing was left over."""
        return not (self.missing or self.unexpected or self.mismatched_shape)

    def summary(self, limit: int = 5) -> str:
        """One line: the counts and the first ``limit`` names of each non-empty list."""

        def names(keys: list[str]) -> str:
            more = f", ... (+{len(keys) - limit})" if len(keys) > limit else ""
            return ", ".join(keys[:limit]) + more

        parts = [f"{len(self.matched)} matched"]
        if self.missing:
            parts.append(f"{len(self.missing)} missing [{names(self.missing)}]")
        if self.unexpected:
            parts.append(f"{len(self.unexpected)} unexpected [{names(self.unexpected)}]")
        if self.mismatched_shape:
            shown = [
                f"{k} {tuple(self.shapes[k][0])}->{tuple(self.shapes[k][1])}"
                for k in self.mismatched_shape
            ]
            parts.append(f"{len(shown)} shape mismatches [{names(shown)}]")
        return "; ".join(parts)


def _rename(key: str, prefix_map: Mapping[str, str] | None) -> str:
    if not prefix_map:
        return key
    for old in sorted(prefix_map, key=len, reverse=True):  # longest prefix wins
        if key.startswith(old):
            return prefix_map[old] + key[len(old) :]
    return key


def load_state_dict_report(
    module: nn.Module,
    state_dict: Mapping[str, torch.Tensor],
    *,
    prefix_map: Mapping[str, str] | None = None,
) -> LoadReport:
    """Load every entry of ``state_dict`` whose name and shape match ``module``; never raise.

    Args:
        module: the module to load into (in place).
        state_dict: checkpoint names to tensors; non-tensor values are ignored.
        prefix_map: checkpoint-name prefix to module-name prefix, applied before matching
            (longest prefix first; other keys unchanged), e.g. ``{"backbone.": ""}``.

    Returns:
        A :class:`LoadReport` with module names in each list, in the module's (or, for
        ``unexpected``, the checkpoint's) order.
    """
    own = module.state_dict()
    renamed: dict[str, torch.Tensor] = {}
    for key, value in state_dict.items():
        if isinstance(value, torch.Tensor):
            renamed[_rename(key, prefix_map)] = value

    load: dict[str, torch.Tensor] = {}
    mismatched: list[str] = []
    shapes: dict[str, tuple[tuple[int, ...], tuple[int, ...]]] = {}
    for key, value in renamed.items():
        if key not in own:
            continue
        if tuple(value.shape) != tuple(own[key].shape):
            mismatched.append(key)
            shapes[key] = (tuple(value.shape), tuple(own[key].shape))
        else:
            load[key] = value
    module.load_state_dict(load, strict=False)
    return LoadReport(
        matched=[k for k in own if k in load],
        missing=[k for k in own if k not in renamed and not k.endswith("num_batches_tracked")],
        unexpected=[k for k in renamed if k not in own],
        mismatched_shape=mismatched,
        shapes=shapes,
    )


def _strip_module_prefix(state_dict: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    # (Distributed)DataParallel saves every key under "module."
    return {(k[7:] if k.startswith("module.") else k): v for k, v in state_dict.items()}


class UntrustedFileError(StcmotError):
    """A checkpoint or weights file that only full unpickling could read (it can run code)."""


_TRUST = {"on": False}  # the process's setting: trusted() / --trust-checkpoint


@contextlib.contextmanager
def trusted(enabled: bool = True) -> Iterator[None]:
    """Within this block, files that need full unpickling are loaded (with a warning) instead
    of refused: only for files you trust, as opening them can run any code they carry."""
    before = _TRUST["on"]
    _TRUST["on"] = bool(enabled) or before
    try:
        yield
    finally:
        _TRUST["on"] = before


def is_trusted() -> bool:
    return _TRUST["on"]


def safe_load(path: str | os.PathLike, *, trust: bool | None = None) -> object:
    """``torch.load`` of a local file on the CPU with ``weights_only=True``.

    Args:
        path: the file.
        trust: load a file that needs full unpickling (runs any code it carries); None: the
            process's setting (:func:`trusted`, ``--trust-checkpoint``).

    Raises:
        UntrustedFileError: the file pickles more than tensors and plain containers, and
            loading is not trusted.
        Exception: what ``torch.load`` raises for a corrupt or truncated file.
    """
    path = Path(path)
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        if "unsupported global" not in str(exc).lower():
            raise  # a broken pickle (corrupt, truncated, another format), not a foreign object
        what = _unsafe_global(exc)
        if not (is_trusted() if trust is None else trust):
            raise UntrustedFileError(
                f"refused to load: the file pickles {what}, and unpickling that runs code "
                "from the file; if you trust where it came from, pass --trust-checkpoint "
                "(Python: trust=True, or stcmot.checkpoints.trusted())",
                file=path,
            ) from None
        log.warning(
            "%s pickles %s: loading it with full unpickling because it is trusted "
            "(--trust-checkpoint / trust=True), which runs any code the file carries",
            path,
            what,
        )
        return torch.load(path, map_location="cpu", weights_only=False)


def _unsafe_global(exc: BaseException) -> str:
    """What a ``weights_only`` load refused, in words (torch names the global)."""
    m = re.search(r"GLOBAL ([\w.]+)", str(exc))
    if m:
        return f"Python object {m.group(1)!r} besides tensors"
    return "Python objects besides tensors"


def read_checkpoint(path: str | os.PathLike) -> dict[str, torch.Tensor]:
    """Read a state dict from a local ``.pth``/``.pt``/``.ckpt`` or ``.safetensors`` file.

    A torch file may hold a bare state dict or a dict with a ``state_dict`` key (CenterNet,
    FairMOT, STCMOT, Lightning) or a ``model`` key; ``module.`` prefixes are removed. Torch
    files are read with ``weights_only=True`` (:func:`safe_load`): a file that needs full
    unpickling is refused unless loading is trusted.

    Raises:
        UntrustedFileError: the file needs full unpickling and is not trusted.
        StcmotError: the file is missing, unreadable, or holds no state dict.
    """
    p = Path(path).expanduser()
    if not p.is_file():
        raise StcmotError("weights file not found", file=p)
    try:
        if p.suffix == ".safetensors":
            from safetensors.torch import load_file

            obj: object = load_file(str(p), device="cpu")
        else:
            obj = safe_load(p)
    except UntrustedFileError:
        raise
    except Exception as exc:  # corrupt, truncated, or not a checkpoint at all
        kind = "safetensors" if p.suffix == ".safetensors" else "torch"
        raise StcmotError(
            f"cannot read weights file as a {kind} checkpoint ({type(exc).__name__}: "
            f"{str(exc).splitlines()[0] if str(exc) else ''})",
            file=p,
        ) from exc

    if isinstance(obj, Mapping):
        for key in ("state_dict", "model"):
            inner = obj.get(key)
            if isinstance(inner, Mapping):
                obj = inner
                break
    if isinstance(obj, nn.Module):
        obj = obj.state_dict()
    if not isinstance(obj, Mapping):
        raise StcmotError(f"weights file holds a {type(obj).__name__}, not a state dict", file=p)
    tensors = {str(k): v for k, v in obj.items() if isinstance(v, torch.Tensor)}
    if not tensors:
        raise StcmotError(
            "weights file holds no tensors (expected a state dict, or a dict with a "
            "'state_dict' or 'model' entry)",
            file=p,
        )
    return _strip_module_prefix(tensors)


def _find_prefix(state_dict: Mapping[str, torch.Tensor], own: list[str]) -> str:
    """The prefix ``P`` under which most of the module's keys sit (``''`` at the top level).

    Candidates come from the module's first key (``base.base_layer.0.weight`` found as
    ``model.backbone.base.base_layer.0.weight`` gives ``model.backbone.``); ties go to the
    shortest.
    """
    if not own:
        return ""
    anchor = own[0]
    candidates = {k[: -len(anchor)] for k in state_dict if k.endswith(anchor)}
    candidates = {p for p in candidates if p == "" or p.endswith(".")} | {""}
    return max(sorted(candidates, key=len), key=lambda p: sum(p + k in state_dict for k in own))


def load_weights_file(
    module: nn.Module,
    path: str | os.PathLike,
    *,
    keep: Iterable[str] | None = None,
    drop: Iterable[str] = (),
) -> LoadReport:
    """Load a local checkpoint into ``module`` and log the report.

    The module's keys are found inside the file wherever they sit: at the top level (an
    official CenterNet/FairMOT/STCMOT file, ``base.*``), or under a prefix such as
    ``model.backbone.`` (a checkpoint of a whole stcmot network), found from the module's
    first state-dict key. Keys outside that prefix belong to other parts and are ignored.

    Args:
        module: the backbone (or its body) to load into.
        path: the checkpoint file.
        keep: if given, only keys (after the prefix) starting with one of these are used, e.g.
            ``("base.", "dla_up.", "ida_up.")``; the heads in the same file are not reported.
        drop: key prefixes to discard on purpose (e.g. ``base.fc.``, the ImageNet classifier).

    Raises:
        StcmotError: the file cannot be read, or not one of its tensors fits the module.
    """
    state = read_checkpoint(path)
    own = list(module.state_dict())
    prefix = _find_prefix(state, own)
    if prefix:
        state = {k[len(prefix) :]: v for k, v in state.items() if k.startswith(prefix)}
    if keep is not None:
        keep = tuple(keep)
        state = {k: v for k, v in state.items() if k.startswith(keep)}
    drop = tuple(drop)
    if drop:
        state = {k: v for k, v in state.items() if not k.startswith(drop)}
    report = load_state_dict_report(module, state)
    if not report.matched:
        example = ", ".join(list(state)[:3]) or "none"
        raise StcmotError(
            f"no tensor in the weights file fits {type(module).__name__} (its first key is "
            f"{own[0] if own else '?'!r}; the file's: {example})",
            file=path,
        )
    level = logging.WARNING if (report.missing or report.mismatched_shape) else logging.INFO
    log.log(level, "loaded %s into %s: %s", path, type(module).__name__, report.summary())
    return report


# Authors' top-level names -> the names in STCMOTNet.
OFFICIAL_PREFIXES = {
    "base.": "backbone.base.",
    "dla_up.": "backbone.dla_up.",
    "ida_up.": "backbone.ida_up.",
    "hm.": "det.hm.",
    "wh.": "det.wh.",
    "reg.": "det.reg.",
    "id.": "reid.id.",
    "reid_cnn.": "tebm.",
    "hm_cnn.": "tdrm.",
}
# Keys the authors' files carry that no stcmot module has, dropped on purpose.
OFFICIAL_DROPPED = ("base.fc.",)


def load_network_weights(net: nn.Module, path: str | os.PathLike) -> LoadReport:
    """Load a checkpoint into an :class:`~stcmot.models.network.STCMOTNet`; never raises on mismatch.

    The layout is detected from the keys: a ``stcmot fit`` checkpoint (``net.*``), a plain
    stcmot network state dict (``backbone.*``), or an authors' file (``base.*``, ``hm.*``,
    ``reid_cnn.*``, ...). Loading ``ctdet_coco_dla_2x.pth`` fills the backbone, ``wh``, ``reg``
    and the first ``hm`` conv; the 80-class ``hm`` output conv is reported as a shape mismatch,
    and the ReID and temporal heads as missing (they start from their initialisation).

    Returns:
        The :class:`LoadReport` (matched / missing / unexpected / shape mismatches), also logged.

    Raises:
        StcmotError: the file is missing or not a checkpoint.
    """
    state = read_checkpoint(path)
    prefix_map: Mapping[str, str] | None
    if any(k.startswith(NET_PREFIX) for k in state):
        prefix_map = None
        state = network_state(state)
    elif any(k.startswith("backbone.") for k in state):
        prefix_map = None
    else:
        prefix_map = OFFICIAL_PREFIXES
        state = {k: v for k, v in state.items() if not k.startswith(OFFICIAL_DROPPED)}
    report = load_state_dict_report(net, state, prefix_map=prefix_map)
    log.info("loaded %s: %s", path, report.summary())
    return report


# The LightningModule holds the network as ``net``: its state-dict keys start with this.
NET_PREFIX = "net."


def network_state(state_dict: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The network's weights in a training checkpoint's state dict, ``net.`` stripped (the
    module's other entries, such as an EMA copy, are left out)."""
    n = len(NET_PREFIX)
    return {k[n:]: v for k, v in state_dict.items() if k.startswith(NET_PREFIX)}


def read_training_checkpoint(path: str | os.PathLike, *, trust: bool | None = None) -> dict:
    """A checkpoint written by ``stcmot fit`` (its recipe, identities and weights), read with
    ``weights_only=True`` (stcmot's checkpoints hold tensors and plain containers only).

    Args:
        path: the checkpoint.
        trust: load it even if it needs full unpickling (None: the process's setting,
            :func:`trusted`).

    Raises:
        UntrustedFileError: the file needs full unpickling and is not trusted.
        StcmotError: not a file, not a checkpoint, or not one of stcmot's.
    """
    path = Path(path)
    if not path.is_file():
        raise StcmotError("checkpoint not found", file=path)
    if path.stat().st_size == 0:
        raise StcmotError("cannot read checkpoint: the file is empty (0 bytes)", file=path)
    try:
        ckpt = safe_load(path, trust=trust)
    except UntrustedFileError:
        raise
    except Exception as exc:  # truncated, corrupt or not a torch file
        raise StcmotError(
            f"cannot read checkpoint: truncated, corrupt or not a torch file "
            f"({type(exc).__name__}: {_first_sentence(exc)})",
            file=path,
        ) from None
    hp = ckpt.get("hyper_parameters") if isinstance(ckpt, dict) else None
    described = isinstance(hp, dict) and ("recipe" in hp or "network" in hp)
    if described and not isinstance(hp.get("recipe", {}), dict):
        raise StcmotError(
            f"the checkpoint's stored recipe is a {type(hp['recipe']).__name__}, not a mapping "
            "(a damaged or foreign file)",
            file=path,
        )
    if not described or "state_dict" not in ckpt:
        raise StcmotError(
            "not an stcmot training checkpoint (no recipe inside); for the authors' weights "
            "use model.weights or --ckpt with stcmot fit",
            file=path,
        )
    return ckpt


def _first_sentence(exc: BaseException, limit: int = 160) -> str:
    """The exception text on one line, cut after its first sentence when long (torch's read
    errors go on with advice)."""
    text = " ".join(str(exc).split())
    if len(text) > limit and ". " in text:
        text = text[: text.index(". ") + 1]
    return text


# -- safetensors model files (no pickle at all) -------------------------------------------------
SAFETENSORS_KEY = "stcmot"  # the header's metadata entry: a JSON document
SAFETENSORS_FORMAT = 1


# models shipped inside the package (``stcmot/assets``), opened by name wherever a checkpoint is
# asked for: ``stcmot track --ckpt demo``, ``stcmot.load_model("demo")``. ``demo``: the synthetic
# recipe's model, 12 epochs on synthetic UAV video (``benchmarks/synthetic.py --write-demo``
# retrains it; how, and what it scores, is in the file's header notes)
BUNDLED_MODELS = {"demo": "demo.safetensors"}


def model_file(path: str | os.PathLike) -> Path:
    """The file a checkpoint argument names: a path, or the name of a bundled model
    (:data:`BUNDLED_MODELS`, such as ``demo``) where no file or folder of that name exists.

    Raises:
        StcmotError: a bundled model missing from this installation.
    """
    p = Path(path)
    name = str(path)
    if name not in BUNDLED_MODELS or p.exists():
        return p
    file = Path(__file__).resolve().parent / "assets" / BUNDLED_MODELS[name]
    if not file.is_file():
        raise StcmotError(
            f"the bundled model {name!r} is missing from this installation ({file}); reinstall "
            "stcmot, or name a checkpoint file"
        )
    return file


def read_model_file(path: str | os.PathLike, *, trust: bool | None = None) -> tuple[dict, dict]:
    """What rebuilds a trained network, and its weights, from a training checkpoint or a
    ``.safetensors`` model file: ``(description, state)`` where ``description`` has
    ``recipe`` (or ``network`` for a composed one) and ``imports``, and ``state`` the
    network's state dict (no ``net.`` prefix).

    ``path`` may be a bundled model's name (``demo``, :func:`model_file`).

    Raises:
        UntrustedFileError: a torch file that needs full unpickling, not trusted.
        StcmotError: unreadable, not a stcmot model file.
    """
    path = model_file(path)
    if path.suffix != ".safetensors":
        ckpt = read_training_checkpoint(path, trust=trust)
        hp = ckpt["hyper_parameters"]
        return dict(hp), network_state(ckpt["state_dict"])
    import json

    from safetensors import safe_open

    if not path.is_file():
        raise StcmotError("model file not found", file=path)
    try:
        with safe_open(str(path), framework="pt", device="cpu") as fh:
            header = fh.metadata() or {}
            state = {k: fh.get_tensor(k) for k in fh.keys()}  # noqa: SIM118 (not a dict)
    except Exception as exc:  # truncated, corrupt, another format
        raise StcmotError(
            f"cannot read the safetensors file ({type(exc).__name__}: {_first_sentence(exc)})",
            file=path,
        ) from None
    if SAFETENSORS_KEY not in header:
        raise StcmotError(
            "a safetensors file without stcmot's header (plain weights): load it with "
            "model.weights=... into a recipe's network, or export a model with stcmot export "
            "--format safetensors",
            file=path,
        )
    try:
        meta = json.loads(header[SAFETENSORS_KEY])
    except ValueError:
        raise StcmotError(
            "the file's stcmot header is not JSON (a damaged file)", file=path
        ) from None
    if not isinstance(meta.get("recipe") or {}, dict):
        raise StcmotError("the file's stored recipe is not a mapping (a damaged file)", file=path)
    description = {k: meta[k] for k in ("recipe", "network", "decode") if meta.get(k) is not None}
    description["imports"] = list((meta.get("recipe") or {}).get("imports") or [])
    return description, state
