"""``build_model(recipe)`` and ``load_model(checkpoint)``: the public ways to get a network."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from stcmot.errors import StcmotError


def build_model(recipe: Any, overrides=()):
    """The network (an ``nn.Module``) of a recipe name, path or loaded recipe, untrained.

    Backbone weights named in ``model.backbone.weights`` are loaded from local files.
    """
    from omegaconf import OmegaConf

    from stcmot.config import TRAINING_PLUGINS, load_recipe
    from stcmot.models.network import build_network

    cfg = load_recipe(recipe, overrides, plugins=TRAINING_PLUGINS, check_trainer=False)
    data = OmegaConf.to_container(cfg, resolve=True)
    return build_network(data["model"], data["data"]["input_size"])


def read_training_checkpoint(path: str | os.PathLike) -> dict:
    """A checkpoint written by ``stcmot fit`` (its recipe, identities and weights).

    Raises:
        StcmotError: not a file, not a checkpoint, or not one of stcmot's.
    """
    import torch

    path = Path(path)
    if not path.is_file():
        raise StcmotError("checkpoint not found", file=path)
    if path.stat().st_size == 0:
        raise StcmotError("cannot read checkpoint: the file is empty (0 bytes)", file=path)
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # truncated, corrupt or not a torch file
        raise StcmotError(
            f"cannot read checkpoint: truncated, corrupt or not a torch file "
            f"({type(exc).__name__}: {_first_sentence(exc)})",
            file=path,
        ) from None
    hp = ckpt.get("hyper_parameters") if isinstance(ckpt, dict) else None
    if not isinstance(hp, dict) or "recipe" not in hp or "state_dict" not in ckpt:
        raise StcmotError(
            "not an stcmot training checkpoint (no recipe inside); for the authors' weights "
            "use model.weights or --ckpt with stcmot fit",
            file=path,
        )
    return ckpt


def load_model(checkpoint: str | os.PathLike, *, device: str = "cpu", eval: bool = True):
    """Rebuild a trained network from a ``stcmot fit`` checkpoint, through the registries.

    Args:
        checkpoint: ``last.ckpt`` or any checkpoint of a run.
        device: where to put it.
        eval: switch to eval mode (inference).
    """
    from stcmot.backbones._weights import load_state_dict_report
    from stcmot.models.network import build_network

    ckpt = read_training_checkpoint(checkpoint)
    recipe = ckpt["hyper_parameters"]["recipe"]
    net = build_network(recipe["model"], recipe["data"]["input_size"])
    state = {k[len("net.") :]: v for k, v in ckpt["state_dict"].items() if k.startswith("net.")}
    # never raises: a shape mismatch is reported with the other mismatches, not as a traceback
    report = load_state_dict_report(net, state)
    if not report.ok:
        raise StcmotError(
            f"checkpoint does not match the network of its recipe (another architecture?): "
            f"{report.summary(limit=3)}",
            file=checkpoint,
        )
    net.recipe = recipe
    net.to(device)
    return net.eval() if eval else net


def _first_sentence(exc: BaseException, limit: int = 160) -> str:
    """The exception text on one line, cut after its first sentence when long (torch's read
    errors go on with advice)."""
    text = " ".join(str(exc).split())
    if len(text) > limit and ". " in text:
        text = text[: text.index(". ") + 1]
    return text
