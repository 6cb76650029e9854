"""Where and how a trained network runs when it tracks: the device, the precision, the backend.

The tracking loop (:func:`stcmot.track.track_source`) calls a *streaming model*: one object that
takes a frame and returns its detections, keeping the previous frame's state inside::

    model.reset()                    # between videos
    dets = model.step(image)         # (H, W, 3) uint8 BGR -> Detections (image pixels)
    model.recipe, model.input_size   # what tracking needs to know about it
    model.configure_decode({...})    # model.decode.* (DECODE_KEYS)

Two implementations, so that tracking, validation tracking and workers never branch on the
backend:

- :class:`TorchModel`: the PyTorch network (:class:`~stcmot.models.network.STCMOTNet`) on a
  device (``cpu``, ``cuda:N``) in a precision (fp32, or bf16 / fp16 autocast);
- :class:`OnnxModel`: the graph ``stcmot export`` writes, run by ONNX Runtime; the file's
  metadata carries the recipe (classes, decode settings, tracker), so nothing else is needed.

:func:`open_model` picks one from a path (``.onnx`` or a checkpoint). A bare ``STCMOTNet``
also has ``reset``/``step`` and is used as is where it already sits (validation during fit).
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from stcmot.errors import StcmotError
from stcmot.models.config import DecodeConfig

DECODE_KEYS = tuple(f.name for f in dataclasses.fields(DecodeConfig))

__all__ = [
    "DEVICES",
    "PRECISIONS",
    "TorchModel",
    "OnnxModel",
    "open_model",
    "resolve_device",
    "resolve_inference_precision",
    "is_onnx_path",
]

from stcmot.devices import (  # noqa: E402 (re-exported: the runtime's public names)
    DEVICES,
    PRECISIONS,
    is_onnx_path,
    resolve_device,
    resolve_inference_precision,
)


# -- the PyTorch backend -----------------------------------------------------------------------
class TorchModel:
    """The PyTorch network as a streaming model on a device, in a precision.

    Args:
        net: the trained :class:`~stcmot.models.network.STCMOTNet` (moved to ``device`` and put
            in eval mode here).
        device: ``auto``, ``cpu``, ``cuda`` or ``cuda:N`` (:func:`resolve_device`).
        precision: ``auto``, ``32``, ``bf16`` or ``16`` (:func:`resolve_inference_precision`);
            16-bit precisions run the network under autocast (the modules that need fp32, such
            as TEBM's descriptor, keep it) with channels-last memory, as training does.
        compile: compile the backbone with ``torch.compile`` (inductor, weights frozen into
            the graph, channels-last). The first frame pays the compilation (about 20 s for
            DLA-34 on a 2-core CPU; again for another input size); the network is then for
            tracking only (its backbone is the compiled wrapper).
    """

    backend = "torch"

    def __init__(
        self, net, *, device: Any = "auto", precision: Any = "auto", compile: bool = False
    ) -> None:
        import torch

        self.device = resolve_device(device)
        self.precision = resolve_inference_precision(precision, self.device)
        self.net = net.to(self.device).eval()
        self.compiled = bool(compile)
        if self.precision != "32" or self.compiled:
            self.net = self.net.to(memory_format=torch.channels_last)
        self._dtype = {"bf16": torch.bfloat16, "16": torch.float16}.get(self.precision)
        if self.compiled:
            # inductor with freezing: the weights become constants of the compiled graph, which
            # folds BatchNorm into the convolutions and picks prepacked kernels; the backbone is
            # where the time goes (the heads and the decode stay eager)
            import logging

            # "No CUDA runtime is found" from the C++ toolchain probe: not the user's concern
            logging.getLogger("torch.utils.cpp_extension").setLevel(logging.ERROR)
            self.net.backbone = torch.compile(self.net.backbone, options={"freezing": True})

    # what tracking reads from a streaming model
    @property
    def recipe(self) -> dict | None:
        return getattr(self.net, "recipe", None)

    @property
    def input_size(self) -> tuple[int, int]:
        return self.net.input_size

    DECODE_KEYS = DECODE_KEYS  # the model.decode keys (the network's own list)

    def configure_decode(self, decode) -> None:
        self.net.configure_decode(decode)

    def reset(self) -> None:
        self.net.reset()

    def step(self, image: np.ndarray):
        """One frame's detections (:meth:`STCMOTNet.step`) on this device and precision."""
        import torch

        if self._dtype is None:
            return self.net.step(image)
        with torch.autocast(self.device.type, dtype=self._dtype):
            return self.net.step(image)

    def describe(self) -> str:
        compiled = ", compiled" if self.compiled else ""
        return f"PyTorch on {self.device}, {_PRECISION_WORDS[self.precision]}{compiled}"


_PRECISION_WORDS = {"32": "fp32", "bf16": "bf16 autocast", "16": "fp16 autocast"}


# -- the ONNX Runtime backend ------------------------------------------------------------------
def _onnxruntime():
    try:
        import onnxruntime
    except ImportError:
        raise StcmotError(
            'tracking with an ONNX file needs onnxruntime: pip install -e ".[export]" '
            "(or onnxruntime-gpu for the CUDA provider)"
        ) from None
    return onnxruntime


class OnnxModel:
    """The exported streaming graph (``stcmot export``) as a streaming model, run by ONNX
    Runtime with the same decode as the PyTorch network.

    Args:
        path: the ``.onnx`` file.
        device: ``auto`` (the CUDA provider when onnxruntime has it and a GPU is visible, else
            the CPU), ``cpu``, ``cuda`` or ``cuda:N``.
        threads: intra-op threads (default: ``torch.get_num_threads()``, so that workers and
            ``OMP_NUM_THREADS`` limit both backends alike).

    Raises:
        StcmotError: onnxruntime is missing, the file is not a stcmot streaming graph, or the
            device has no provider.
    """

    backend = "onnx"
    precision = "32"

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        device: Any = "auto",
        threads: int | None = None,
    ) -> None:
        import torch

        from stcmot.models.decode import DecodeOptions

        ort = _onnxruntime()
        self.path = Path(path)
        if not self.path.is_file():
            raise StcmotError("ONNX file not found", file=self.path)
        available = ort.get_available_providers()
        auto = str(device or "auto").strip().lower() == "auto"
        if auto:
            cuda = "CUDAExecutionProvider" in available and torch.cuda.is_available()
            self.device = torch.device("cuda", 0) if cuda else torch.device("cpu")
        else:
            self.device = resolve_device(device)
        if self.device.type == "cuda":
            if "CUDAExecutionProvider" not in available:
                raise StcmotError(
                    f"--device {device}: this onnxruntime has no CUDA provider (it has "
                    f"{', '.join(available)}): pip install onnxruntime-gpu, or track the "
                    "checkpoint with PyTorch"
                )
            providers = [("CUDAExecutionProvider", {"device_id": self.device.index or 0})]
        else:
            providers = ["CPUExecutionProvider"]
        options = ort.SessionOptions()
        options.intra_op_num_threads = int(threads or torch.get_num_threads())
        options.inter_op_num_threads = 1
        options.log_severity_level = 3  # warnings about unused initializers are not the user's
        try:
            self.session = ort.InferenceSession(
                str(self.path), sess_options=options, providers=providers
            )
        except Exception as exc:  # onnxruntime raises its own exception types
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise StcmotError(f"not a readable ONNX model ({first})", file=self.path) from None
        inputs = {i.name: i for i in self.session.get_inputs()}
        outputs = [o.name for o in self.session.get_outputs()]
        from stcmot.export import INPUT_NAMES, ONNX_METADATA_KEY, OUTPUT_NAMES

        if (
            "image" not in inputs
            or set(outputs) != set(OUTPUT_NAMES)
            or set(inputs) - set(INPUT_NAMES)
        ):
            raise StcmotError(
                "not a stcmot streaming graph (inputs "
                f"{', '.join(inputs)}; outputs {', '.join(outputs)}): export it with stcmot export",
                file=self.path,
            )
        shape = inputs["image"].shape  # [1, 3, H, W]
        if not all(isinstance(v, int) for v in shape[2:]):
            raise StcmotError(
                f"the graph's image input has no fixed size ({shape})", file=self.path
            )
        self.input_size = (int(shape[2]), int(shape[3]))
        self._state_inputs = [n for n in INPUT_NAMES[1:] if n in inputs]
        self._state_shapes = {n: [int(v) for v in inputs[n].shape] for n in self._state_inputs}
        meta = self.session.get_modelmeta().custom_metadata_map.get(ONNX_METADATA_KEY)
        self.metadata = json.loads(meta) if meta else None
        # None for a file exported before stcmot wrote metadata: tracking then needs --recipe
        self.recipe = (self.metadata or {}).get("recipe")
        self._decode = DecodeOptions()
        self._decode.configure_decode((self.metadata or {}).get("decode") or {})
        self._prev: dict[str, np.ndarray] | None = None

    DECODE_KEYS = TorchModel.DECODE_KEYS

    def configure_decode(self, decode) -> None:
        self._decode.configure_decode(decode)

    def reset(self) -> None:
        self._prev = None

    def _run(self, x: np.ndarray, prev: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        feeds = {"image": x}
        feeds.update({n: prev[n] for n in self._state_inputs})
        from stcmot.export import OUTPUT_NAMES

        return dict(zip(OUTPUT_NAMES, self.session.run(list(OUTPUT_NAMES), feeds), strict=True))

    def step(self, image: np.ndarray):
        """One frame's detections; the first frame after :meth:`reset` is its own previous
        frame, as in PyTorch (the graph then runs twice: once for the frame's plain outputs)."""
        import torch

        from stcmot.models.decode import prepare_frame

        x, matrix = prepare_frame(image, self.input_size)
        if self._prev is None:
            if self._state_inputs:
                zeros = {n: np.zeros(s, np.float32) for n, s in self._state_shapes.items()}
                first = self._run(x, zeros)
                self._prev = {"prev_hm": first["next_hm"], "prev_id": first["next_id"]}
            else:
                self._prev = {}
        out = self._run(x, self._prev)
        self._prev = {"prev_hm": out["next_hm"], "prev_id": out["next_id"]}
        maps = {k: torch.from_numpy(out[k]) for k in ("hm", "wh", "reg", "id")}
        return self._decode.frame_detections(maps, matrix, image.shape)

    def describe(self) -> str:
        provider = self.session.get_providers()[0]
        return f"ONNX Runtime ({provider}), fp32"


# -- choosing one ------------------------------------------------------------------------------
def open_model(
    model: Any,
    *,
    device: Any = "auto",
    precision: Any = "auto",
    compile: bool = False,
):
    """A streaming model for tracking from a checkpoint, an ONNX file or a network.

    Args:
        model: a training checkpoint (``last.ckpt``; loaded with
            :func:`~stcmot.models.api.load_model`), an ``.onnx`` file from ``stcmot export``,
            or an ``STCMOTNet``.
        device: ``auto``, ``cpu``, ``cuda`` or ``cuda:N``.
        precision: ``auto``, ``32``, ``bf16`` or ``16`` (an ONNX graph runs in fp32: ``auto``
            or ``32`` only).
        compile: ``torch.compile`` the backbone (:class:`TorchModel`; not for ONNX files).

    Returns:
        A :class:`TorchModel` or an :class:`OnnxModel`.
    """
    if is_onnx_path(model):
        value = str(precision if precision is not None else "auto").lower()
        if value not in ("auto", "32", "32-true", "fp32"):
            raise StcmotError(
                f"--precision {precision}: an exported ONNX graph runs in fp32; track the "
                "checkpoint for bf16 or fp16 (--ckpt with --precision)"
            )
        if compile:
            raise StcmotError("--compile is for a checkpoint (PyTorch); an ONNX graph is run as is")
        return OnnxModel(model, device=device)
    if isinstance(model, (str, os.PathLike)):
        from stcmot.models.api import load_model

        dev = resolve_device(device)
        resolve_inference_precision(precision, dev)  # a bad value fails before the load
        net = load_model(model, device=dev)
        return TorchModel(net, device=dev, precision=precision, compile=compile)
    return TorchModel(model, device=device, precision=precision, compile=compile)
