"""Feature-pyramid backbones with a neck to one stride-4 map: any timm model, and ``tiny``.

``timm:<name>`` builds ``timm.create_model(name, features_only=True)`` followed by a neck from
:data:`stcmot.necks.NECKS` (``upsample`` by default). ``tiny`` is a pure-torch pyramid of a
few strided convs with the same neck, about 60k parameters, for fast tests. timm is imported
only when a timm backbone is built.
"""

from __future__ import annotations

import difflib
import os
from collections.abc import Mapping, Sequence
from typing import Any

import torch
from torch import nn

from stcmot.backbones import BACKBONES
from stcmot.backbones.dla import check_input_size
from stcmot.checkpoints import LoadReport, load_weights_file
from stcmot.errors import StcmotError
from stcmot.necks import NECKS

__all__ = ["PyramidBackbone", "TinyBody", "timm_backbone", "tiny"]


class PyramidBackbone(nn.Module):
    """A body returning a list of feature maps, then a neck fusing them to stride 4.

    Args:
        body: ``forward(x) -> list of (B, C_i, H/s_i, W/s_i)``.
        neck: ``forward(list) -> (B, out_channels, H/4, W/4)`` with an ``out_channels`` attribute.
        feature_channels, feature_strides: C_i and s_i of the body's outputs.

    Attributes:
        out_channels: the neck's output channels.
        stride: 4.
        load_report: the report of a weights file loaded into the body, if any.
    """

    stride = 4

    def __init__(
        self,
        body: nn.Module,
        neck: nn.Module,
        feature_channels: Sequence[int],
        feature_strides: Sequence[int],
    ) -> None:
        super().__init__()
        self.body = body
        self.neck = neck
        self.feature_channels = [int(c) for c in feature_channels]
        self.feature_strides = [int(s) for s in feature_strides]
        self.out_channels = int(neck.out_channels)
        self.load_report: LoadReport | None = None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Images (B, 3, H, W), H and W multiples of 32 -> (B, out_channels, H/4, W/4)."""
        check_input_size(x)
        return self.neck(self.body(x))


def _build_neck(
    neck: str | Mapping[str, Any] | nn.Module,
    channels: Sequence[int],
    strides: Sequence[int],
    out_channels: int,
) -> nn.Module:
    return NECKS.build(
        neck, in_channels=list(channels), strides=list(strides), out_channels=out_channels
    )


# -- timm -------------------------------------------------------------------------------------
def _check_timm_name(timm: Any, model_name: str) -> None:
    if timm.is_model(model_name):
        return
    arch = model_name.split(".")[0]
    names = timm.list_models()
    close = difflib.get_close_matches(arch, names, n=5, cutoff=0.6)
    close += [n for n in timm.list_models(f"*{arch}*") if n not in close][: max(0, 5 - len(close))]
    hint = f"; close matches: {', '.join(close)}" if close else ""
    raise StcmotError(
        f"unknown timm model {model_name!r}{hint} (see timm.list_models('pattern*'))",
        field="name",
    )


@BACKBONES.register("timm:")
def timm_backbone(
    model_name: str,
    *,
    out_channels: int = 64,
    pretrained: bool = False,
    weights: str | os.PathLike | None = None,
    out_indices: Sequence[int] | None = None,
    neck: str | Mapping[str, Any] | nn.Module = "upsample",
    **timm_kwargs: Any,
) -> PyramidBackbone:
    """A timm model (``features_only=True``) + a neck to ``out_channels`` at stride 4.

    Args:
        model_name: any ``timm.list_models()`` name (``resnet18``, ``convnext_tiny``); as a
            registry name, ``timm:resnet18``.
        out_channels: channels of the output map (64 as the paper's DLA-34).
        pretrained: only meaningful with ``weights``; alone it is an error (no downloads).
        weights: a local timm state dict (``.safetensors``, ``.pth``) loaded into the timm
            model by name; the classifier keys it holds are reported as unexpected.
        out_indices: which timm feature levels to take (timm's default: all).
        neck: a neck name or spec from ``NECKS`` (built with ``in_channels``, ``strides``,
            ``out_channels``), or a built module.
        **timm_kwargs: passed to ``timm.create_model`` (e.g. ``drop_path_rate``).

    Raises:
        StcmotError: unknown model name (with close matches), ``pretrained`` without
            ``weights``, timm cannot build the model, or the weights file does not fit it.
    """
    import timm

    _check_timm_name(timm, model_name)
    if pretrained and weights is None:
        raise StcmotError(
            f"pretrained weights for timm model {model_name!r} cannot be downloaded: stcmot "
            "never uses the network. Pass a local file instead, e.g. "
            "model.backbone.weights: /path/to/model.safetensors",
            field="pretrained",
        )
    if out_indices is not None:
        timm_kwargs["out_indices"] = tuple(int(i) for i in out_indices)
    try:
        body = timm.create_model(model_name, features_only=True, pretrained=False, **timm_kwargs)
    except (TypeError, ValueError, RuntimeError, AssertionError, KeyError, IndexError) as exc:
        raise StcmotError(
            f"timm cannot build {model_name!r} with features_only=True and {timm_kwargs}: "
            f"{type(exc).__name__}: {exc}"
        ) from exc
    channels = body.feature_info.channels()
    strides = body.feature_info.reduction()
    model = PyramidBackbone(
        body, _build_neck(neck, channels, strides, out_channels), channels, strides
    )
    if weights is not None:
        model.load_report = load_weights_file(body, weights)
    return model


# -- tiny (tests) -----------------------------------------------------------------------------
def _conv_bn_relu(cin: int, cout: int, stride: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride=stride, padding=1, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class TinyBody(nn.Module):
    """Five strided 3x3 convs (stride 2 each); returns the maps at strides 4, 8, 16, 32.

    Args:
        widths: channels at strides 2, 4, 8, 16, 32.
    """

    def __init__(self, widths: Sequence[int] = (8, 16, 24, 32, 48)) -> None:
        super().__init__()
        w = [3, *[int(c) for c in widths]]
        self.stages = nn.ModuleList(_conv_bn_relu(w[i], w[i + 1], 2) for i in range(len(w) - 1))
        self.channels = w[2:]
        self.strides = [2 ** (i + 2) for i in range(len(self.channels))]

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        outs = []
        for i, stage in enumerate(self.stages):
            x = stage(x)  # (B, w_i, H / 2^(i+1), W / 2^(i+1))
            if i >= 1:
                outs.append(x)
        return outs


@BACKBONES.register("tiny")
def tiny(
    *,
    out_channels: int = 32,
    weights: str | os.PathLike | None = None,
    neck: str | Mapping[str, Any] | nn.Module = "upsample",
) -> PyramidBackbone:
    """A tiny pure-torch backbone for tests (about 60k parameters at 32 output channels).

    Args:
        out_channels: channels of the output map at stride 4.
        weights: a local checkpoint of a ``tiny`` backbone with the same sizes.
        neck: as for ``timm:``.
    """
    body = TinyBody()
    model = PyramidBackbone(
        body,
        _build_neck(neck, body.channels, body.strides, out_channels),
        body.channels,
        body.strides,
    )
    if weights is not None:
        model.load_report = load_weights_file(model, weights)
    return model
