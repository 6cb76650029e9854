"""``stcmot export``: the streaming network as ONNX, with the previous frame's state explicit.

The graph takes one letterboxed frame and the previous frame's plain head outputs, and returns
this frame's refined outputs plus its own plain outputs (the next call's state)::

    inputs:  image (1, 3, H, W) float RGB in [0, 1]; prev_hm (1, C, H/4, W/4); prev_id (1, D, H/4, W/4)
    outputs: hm, wh, reg, id (this frame, TEBM/TDRM applied); next_hm, next_id (the state)

For the first frame of a video pass the frame's own plain outputs, or run the graph once with
zeros and then again with its ``next_*`` outputs (what ``STCMOTNet.step`` does in PyTorch).
Decoding (sigmoid, NMS, top-K) stays outside the graph. The file's metadata (key ``stcmot``)
holds a JSON document with what tracking needs beside the graph: the recipe (classes, decode
settings, tracker), the input size and the decode options, so ``stcmot track --onnx`` needs no
checkpoint (:class:`stcmot.runtime.OnnxModel`).
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import torch
from torch import nn

from stcmot.errors import StcmotError

INPUT_NAMES = ("image", "prev_hm", "prev_id")
# the key of the JSON document written into the ONNX file's metadata, and its layout version
ONNX_METADATA_KEY = "stcmot"
ONNX_METADATA_FORMAT = 1
OUTPUT_NAMES = ("hm", "wh", "reg", "id", "next_hm", "next_id")


class StreamingGraph(nn.Module):
    """One streaming step of an :class:`~stcmot.models.network.STCMOTNet` as a pure function."""

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.net = net

    def forward(self, image, prev_hm, prev_id):
        fm = self.net.backbone(image)
        plain = self.net.previous_outputs(fm)
        cur = self.net.current_outputs(fm, {"hm": prev_hm, "id": prev_id}, plain)
        return cur["hm"], cur["wh"], cur["reg"], cur["id"], plain["hm"], plain["id"]


def example_inputs(net: nn.Module, input_size: tuple[int, int] | None = None):
    """Zero inputs of the right shapes for ``net`` at ``input_size`` (default: the net's)."""
    h, w = input_size or net.input_size
    if h % 32 or w % 32:
        raise StcmotError(
            f"input size {h}x{w}: height and width must be multiples of 32", field="--input-size"
        )
    num_classes = net.det.hm[-1].out_channels
    dim = net.reid.id[-1].out_channels if hasattr(net.reid, "id") else 128
    image = torch.rand(1, 3, h, w)
    return image, torch.zeros(1, num_classes, h // 4, w // 4), torch.zeros(1, dim, h // 4, w // 4)


def _has_deform_conv(net: nn.Module) -> bool:
    """True when a module computes a deformable convolution (a ``dcn: false`` DLA keeps its
    ``DeformConv`` blocks, with plain convolutions inside: those export)."""
    from stcmot.backbones.dla import ModulatedDeformConv2d

    return any(
        isinstance(m, ModulatedDeformConv2d) or "DeformConv2d" in type(m).__name__
        for m in net.modules()
    )


def export_onnx(
    net: nn.Module, path: str | os.PathLike, *, input_size=None, opset: int = 18
) -> Path:
    """Export the streaming graph to ONNX (written to a temporary file, then renamed).

    Raises:
        StcmotError: the network has deformable convolutions (export a ``dcn: false`` backbone),
            or the exporter packages are missing.
    """
    if _has_deform_conv(net):
        raise StcmotError(
            "the network has deformable convolutions, which ONNX export does not support here: "
            "train or load a model with model.backbone.dcn=false (or a timm / tiny backbone)"
        )
    try:
        import onnx  # noqa: F401
    except ImportError:
        raise StcmotError(
            'ONNX export needs the onnx package: pip install -e ".[export]"'
        ) from None
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    graph = StreamingGraph(net).eval()
    inputs = example_inputs(net, input_size)
    from stcmot._io import names_path

    try:
        with names_path(path), torch.no_grad(), warnings.catch_warnings():
            # the graph is traced at one input size on purpose: the shape checks the tracer
            # turns into constants, the constant folding it skips and the instance norm (which
            # has no running statistics: train and eval are the same) are expected here
            warnings.filterwarnings("ignore", category=torch.jit.TracerWarning)
            warnings.filterwarnings("ignore", message=r"Constant folding - Only steps=1")
            warnings.filterwarnings(
                "ignore",
                message=r"ONNX export mode is set to TrainingMode.EVAL, but operator "
                r"'instance_norm'",
            )
            torch.onnx.export(
                graph,
                inputs,
                str(tmp),
                input_names=list(INPUT_NAMES),
                output_names=list(OUTPUT_NAMES),
                opset_version=opset,
                dynamo=False,
            )
        with names_path(path):
            _write_metadata(tmp, tracking_metadata(net, inputs[0].shape[2:]))
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def tracking_metadata(net: nn.Module, input_size) -> dict:
    """What tracking needs beside the graph: the recipe, the input size, the decode options."""
    from stcmot._version import __version__

    return {
        "format": ONNX_METADATA_FORMAT,
        "stcmot": __version__,
        "recipe": getattr(net, "recipe", None),
        "input_size": [int(v) for v in input_size],
        "decode": net.decode_settings(),
        "temporal": {"tebm": net.tebm is not None, "tdrm": net.tdrm is not None},
    }


def is_stcmot_export(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a file ``stcmot export`` wrote (an ONNX graph with stcmot's metadata
    or a ``.safetensors`` model file with its header key): what ``--out`` may replace."""
    import json
    import struct

    from stcmot.checkpoints import SAFETENSORS_KEY

    path = Path(path)
    with open(path, "rb") as fh:
        head = fh.read(8)
        if len(head) == 8:
            (n,) = struct.unpack("<Q", head)
            if 0 < n < 100_000_000 and fh.read(1) == b"{":  # a safetensors header
                fh.seek(8)
                header = json.loads(fh.read(n))
                return SAFETENSORS_KEY in (header.get("__metadata__") or {})
    import onnx

    model = onnx.load(str(path), load_external_data=False)
    return any(p.key == ONNX_METADATA_KEY for p in model.metadata_props)


def _write_metadata(path: Path, meta: dict) -> None:
    import json

    import onnx

    model = onnx.load(str(path))
    del model.metadata_props[:]
    entry = model.metadata_props.add()
    entry.key, entry.value = ONNX_METADATA_KEY, json.dumps(meta, sort_keys=True, default=str)
    onnx.save(model, str(path))


def verify_onnx(
    net: nn.Module, path: str | os.PathLike, *, input_size=None, seed: int = 0
) -> float | None:
    """Run the exported graph with onnxruntime on a random frame and a random state; return the
    largest absolute difference to PyTorch over all outputs (None when onnxruntime is missing)."""
    try:
        import onnxruntime as ort
    except ImportError:
        return None
    gen = torch.Generator().manual_seed(seed)
    image, hm, emb = example_inputs(net, input_size)
    image = torch.rand(image.shape, generator=gen)
    hm = torch.randn(hm.shape, generator=gen) - 2.0
    emb = torch.randn(emb.shape, generator=gen)
    with torch.no_grad():
        expected = StreamingGraph(net).eval()(image, hm, emb)
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    feeds = {"image": image.numpy(), "prev_hm": hm.numpy(), "prev_id": emb.numpy()}
    # a network without temporal heads has no state inputs (the exporter drops unused ones)
    declared = {i.name for i in session.get_inputs()}
    got = session.run(list(OUTPUT_NAMES), {k: v for k, v in feeds.items() if k in declared})
    return max(
        float((torch.from_numpy(g) - e).abs().max()) for g, e in zip(got, expected, strict=True)
    )


def _cast_if_finite(t: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    if not t.is_floating_point():
        return t
    cast = t.to(dtype)
    return cast if bool(cast.isfinite().all()) or not bool(t.isfinite().all()) else t


def write_model_safetensors(
    net: nn.Module,
    path: str | os.PathLike,
    *,
    dtype: torch.dtype | None = None,
    notes: dict | None = None,
) -> Path:
    """Write a trained network as a ``.safetensors`` file that needs no pickle to open: its
    weights, and in the header what rebuilds it (the recipe, or for a network composed in
    Python its slots' description; the user modules its plugins came from). Written to a
    temporary file, then renamed.

    Args:
        dtype: store the floating-point tensors in this type (``torch.float16`` halves the
            file; loading casts them back to the network's fp32 parameters); a tensor whose
            values the type cannot hold (beyond fp16's 65504: BatchNorm statistics can be) is
            kept in its own type.
        notes: JSON-able facts about the model kept in the header (``notes``), such as how it
            was trained and what it scores.

    Raises:
        StcmotError: a composed network that cannot be described; the folder is not writable.
    """
    import json

    from safetensors.torch import save

    from stcmot._io import atomic_write_bytes
    from stcmot._version import __version__
    from stcmot.checkpoints import SAFETENSORS_FORMAT, SAFETENSORS_KEY

    recipe = getattr(net, "recipe", None)
    meta = {"format": SAFETENSORS_FORMAT, "stcmot": __version__, "recipe": recipe}
    if not recipe:
        from stcmot.models.composition import describe_network

        meta["network"] = describe_network(net)
    else:
        meta["decode"] = net.decode_settings()
    if notes:
        meta["notes"] = notes
    state = {k: v.detach().cpu().contiguous() for k, v in net.state_dict().items()}
    if dtype is not None:  # a tensor the type cannot hold (fp16 tops out at 65504) stays as is
        state = {k: _cast_if_finite(v, dtype) for k, v in state.items()}
    path = Path(path)
    atomic_write_bytes(path, save(state, metadata={SAFETENSORS_KEY: json.dumps(meta, default=str)}))
    return path
