"""``build_model(recipe)`` and ``load_model(checkpoint)``: the public ways to get a network."""

from __future__ import annotations

import os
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


def load_model(
    checkpoint: str | os.PathLike, *, device: Any = "auto", eval: bool = True, trust: bool = False
):
    """Rebuild a trained network from a checkpoint: through the registries from its recipe, or,
    for a network composed in Python, from the description of its slots it stores.

    Args:
        checkpoint: ``last.ckpt`` or any checkpoint of a run, a ``.safetensors`` model
            file (``stcmot export --format safetensors``: no pickle at all), or ``"demo"``:
            the model shipped with stcmot (the synthetic recipe's, trained on synthetic UAV
            video; :data:`stcmot.checkpoints.BUNDLED_MODELS`).
        device: where to put it: ``auto`` (CUDA when available, else the CPU), ``cpu``,
            ``cuda`` or ``cuda:N`` (:func:`stcmot.runtime.resolve_device`). To track with it on
            a device in a precision, or with an exported ONNX file, use
            :func:`stcmot.runtime.open_model`.
        eval: switch to eval mode (inference).
        trust: load a file that needs full unpickling, which runs any code it carries (only
            for files you trust; stcmot's own checkpoints never need it).

    Raises:
        UntrustedFileError: the file needs full unpickling and ``trust`` is False.
        StcmotError: an ONNX file (that is :func:`~stcmot.runtime.open_model`'s), a device this
            machine does not have, an unreadable or mismatched checkpoint.
    """
    from stcmot.devices import is_onnx_path, resolve_device

    if is_onnx_path(checkpoint):
        raise StcmotError(
            "an ONNX file is not a checkpoint: track it with stcmot track --onnx, or open it "
            "with stcmot.runtime.open_model",
            file=checkpoint,
        )
    device = resolve_device(device, field="device")
    from stcmot.checkpoints import load_state_dict_report, model_file, read_model_file
    from stcmot.models.network import build_network

    checkpoint = model_file(checkpoint)  # a path, or a bundled model's name ("demo")

    hp, state = read_model_file(checkpoint, trust=True if trust else None)
    recipe = hp.get("recipe") or {}
    imports = [*recipe.get("imports", []), *hp.get("imports", [])]
    if imports:  # the code its plugins came from (recorded at fit time)
        from stcmot.imports import import_modules

        import_modules(dict.fromkeys(imports), what=f"the checkpoint {checkpoint}")
    if "network" in hp:  # composed in Python: rebuilt from its slots' description
        from stcmot.models.composition import build_described

        net = build_described(hp["network"])
    else:
        net = build_network(recipe["model"], recipe["data"]["input_size"])
    bad = [k for k, v in state.items() if v.is_floating_point() and not bool(v.isfinite().all())]
    if bad:  # a diverged run: its detections would all be empty, silently
        raise StcmotError(
            f"the checkpoint holds non-finite weights (NaN or inf) in {len(bad)} tensor(s), "
            f"e.g. {bad[0]}: the run diverged; use an earlier checkpoint of it",
            file=checkpoint,
        )
    # never raises: a shape mismatch is reported with the other mismatches, not as a traceback
    report = load_state_dict_report(net, state)
    if not report.ok:
        raise StcmotError(
            "checkpoint does not match the network of its "
            f"{'description' if 'network' in hp else 'recipe'} (another architecture?): "
            f"{report.summary(limit=3)}",
            file=checkpoint,
        )
    net.recipe = recipe or None
    net.to(device)
    return net.eval() if eval else net
