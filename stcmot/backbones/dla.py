"""DLA-34 with the DLAUp + IDAUp neck (CenterNet/FairMOT/STCMOT "dla_34") to a stride-4 map.

Attribute names follow CenterNet's ``pose_dla_dcn.py`` so that the authors' checkpoints
(``ctdet_coco_dla_2x.pth``, FairMOT and STCMOT models) load by name: ``base.*`` (the DLA
body), ``dla_up.ida_{0,1,2}.{proj,up,node}_i.*`` and ``ida_up.{proj,up,node}_{1,2}.*``. The
deformable convolutions are DCNv2 (modulated) computed by ``torchvision.ops.deform_conv2d``, so
no compiled extension is needed.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence

import torch
from torch import nn
from torchvision.ops import deform_conv2d

from stcmot.backbones import BACKBONES
from stcmot.checkpoints import LoadReport, load_weights_file
from stcmot.errors import StcmotError

__all__ = [
    "DLA",
    "DLABackbone",
    "DLAUp",
    "IDAUp",
    "DeformConv",
    "ModulatedDeformConv2d",
    "check_input_size",
    "dla34",
    "dla_tiny",
]

BN_MOMENTUM = 0.1  # official: STCMOT.py:21 (PyTorch's default)
DLA34_LEVELS = (1, 1, 1, 2, 2, 1)  # official dla34
DLA34_CHANNELS = (16, 32, 64, 128, 256, 512)
# Keys of an official checkpoint that belong to the backbone; heads, TEBM and TDRM are not ours.
BACKBONE_KEYS = ("base.", "dla_up.", "ida_up.")
# The ImageNet classifier that CenterNet creates when loading ImageNet weights (base.fc); unused.
IGNORED_KEYS = ("base.fc.",)


def check_input_size(x: torch.Tensor, multiple: int = 32) -> None:
    """Raise :class:`StcmotError` unless ``x`` is (B, 3, H, W) with H and W multiples of 32.

    DLA's tree sums and the x2 upsampling of the necks need every stride-2 step to halve the
    map exactly, down to stride 32.
    """
    if x.ndim != 4 or x.shape[1] != 3:
        raise StcmotError(f"a backbone takes images (B, 3, H, W), got shape {tuple(x.shape)}")
    h, w = int(x.shape[-2]), int(x.shape[-1])
    if h % multiple or w % multiple:
        fix = f"{math.ceil(h / multiple) * multiple}x{math.ceil(w / multiple) * multiple}"
        raise StcmotError(
            f"backbone input is {h}x{w} (HxW); both must be multiples of {multiple} "
            f"(pad or resize, e.g. to {fix})"
        )


# -- DLA body ---------------------------------------------------------------------------------
def _conv_bn_relu(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    """3x3 conv (no bias) + BN + ReLU: ``level0``/``level1`` (names ``.0`` conv, ``.1`` BN)."""
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride=stride, padding=1, bias=False),
        nn.BatchNorm2d(cout, momentum=BN_MOMENTUM),
        nn.ReLU(inplace=True),
    )


class BasicBlock(nn.Module):
    """Residual unit: two 3x3 convs with BN; the shortcut is given by the tree (or is ``x``)."""

    def __init__(self, cin: int, cout: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride=stride, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(cout, momentum=BN_MOMENTUM)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(cout, cout, 3, stride=1, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout, momentum=BN_MOMENTUM)

    def forward(self, x: torch.Tensor, residual: torch.Tensor | None = None) -> torch.Tensor:
        residual = x if residual is None else residual
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + residual)


class Root(nn.Module):
    """Aggregation node: 1x1 conv over the concatenated children + BN + ReLU (no residual)."""

    def __init__(self, cin: int, cout: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, 1, stride=1, padding=0, bias=False)
        self.bn = nn.BatchNorm2d(cout, momentum=BN_MOMENTUM)
        self.relu = nn.ReLU(inplace=True)

    def forward(self, children: list[torch.Tensor]) -> torch.Tensor:
        return self.relu(self.bn(self.conv(torch.cat(children, dim=1))))


class Tree(nn.Module):
    """Hierarchical DLA tree of ``levels`` levels; a level-1 tree is two blocks and a root.

    Args:
        levels: tree depth (1 or more).
        cin, cout: input and output channels.
        stride: stride of the first block (the tree input is max-pooled for the shortcut).
        level_root: pass the pooled input to the root as an extra child (levels 3 to 5).
        root_dim: channels entering the root (0: ``2 * cout``, plus ``cin`` with level_root).
    """

    def __init__(
        self,
        levels: int,
        cin: int,
        cout: int,
        stride: int = 1,
        level_root: bool = False,
        root_dim: int = 0,
    ) -> None:
        super().__init__()
        if root_dim == 0:
            root_dim = 2 * cout
        if level_root:
            root_dim += cin
        self.levels = levels
        self.level_root = level_root
        if levels == 1:
            self.tree1: nn.Module = BasicBlock(cin, cout, stride)
            self.tree2: nn.Module = BasicBlock(cout, cout, 1)
            self.root = Root(root_dim, cout)
        else:
            self.tree1 = Tree(levels - 1, cin, cout, stride, root_dim=0)
            self.tree2 = Tree(levels - 1, cout, cout, 1, root_dim=root_dim + cout)
        self.downsample = nn.MaxPool2d(stride, stride=stride) if stride > 1 else None
        self.project = None
        if cin != cout:
            self.project = nn.Sequential(
                nn.Conv2d(cin, cout, 1, stride=1, bias=False),
                nn.BatchNorm2d(cout, momentum=BN_MOMENTUM),
            )
            if levels > 1:
                # official quirk kept for checkpoint names: a deeper tree's projection is
                # computed and then discarded (its level-1 subtree projects again), so these
                # weights never get a gradient. We skip it and freeze it (DDP would otherwise
                # complain about unused parameters).
                self.project.requires_grad_(False)

    def forward(
        self,
        x: torch.Tensor,
        residual: torch.Tensor | None = None,
        children: list[torch.Tensor] | None = None,
    ) -> torch.Tensor:
        children = [] if children is None else children
        bottom = self.downsample(x) if self.downsample is not None else x
        if self.levels == 1:
            # the shortcut of the first block is the pooled (and projected) input; a residual
            # passed in by a parent tree is recomputed here, exactly as in the official code
            residual = self.project(bottom) if self.project is not None else bottom
        if self.level_root:
            children.append(bottom)
        x1 = self.tree1(x, residual)
        if self.levels == 1:
            x2 = self.tree2(x1)
            return self.root([x2, x1, *children])
        children.append(x1)
        return self.tree2(x1, children=children)


class DLA(nn.Module):
    """The DLA body (names ``base_layer``, ``level0`` ... ``level5``).

    ``forward`` returns the six level outputs at strides 1, 2, 4, 8, 16, 32 with ``channels``
    channels, e.g. for dla34 at 608x1088: level2 (B, 64, 152, 272) ... level5 (B, 512, 19, 34).
    """

    def __init__(self, levels: Sequence[int], channels: Sequence[int]) -> None:
        super().__init__()
        if len(levels) != 6 or len(channels) != 6:
            raise StcmotError(f"DLA needs 6 levels and 6 channels, got {levels}, {channels}")
        c = list(channels)
        self.channels = c
        # 7x7 stride-1 stem (official); names base_layer.0 (conv), base_layer.1 (BN)
        self.base_layer = nn.Sequential(
            nn.Conv2d(3, c[0], 7, stride=1, padding=3, bias=False),
            nn.BatchNorm2d(c[0], momentum=BN_MOMENTUM),
            nn.ReLU(inplace=True),
        )
        self.level0 = self._conv_level(c[0], c[0], levels[0], stride=1)
        self.level1 = self._conv_level(c[0], c[1], levels[1], stride=2)
        self.level2 = Tree(levels[2], c[1], c[2], 2, level_root=False)
        self.level3 = Tree(levels[3], c[2], c[3], 2, level_root=True)
        self.level4 = Tree(levels[4], c[3], c[4], 2, level_root=True)
        self.level5 = Tree(levels[5], c[4], c[5], 2, level_root=True)

    @staticmethod
    def _conv_level(cin: int, cout: int, convs: int, stride: int) -> nn.Sequential:
        # official _make_conv_level: `convs` conv-BN-ReLU triples, the first strided, flattened
        # into one Sequential (level0.0 conv, level0.1 BN, level0.2 ReLU, level0.3 conv, ...)
        layers: list[nn.Module] = []
        for i in range(convs):
            layers.extend(_conv_bn_relu(cin if i == 0 else cout, cout, stride if i == 0 else 1))
        return nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        x = self.base_layer(x)
        outs = []
        for i in range(6):
            x = getattr(self, f"level{i}")(x)
            outs.append(x)
        return outs


# -- deformable convolution (DCNv2 layout) ----------------------------------------------------
class ModulatedDeformConv2d(nn.Module):
    """DCNv2 modulated deformable conv with the ``dcn_v2.DCN`` parameter layout.

    ``weight`` (cout, cin, k, k), ``bias`` (cout,), and ``conv_offset_mask``: a k x k conv
    predicting ``3 * k * k`` channels per position, the first ``2 * k * k`` the offsets in
    torchvision's (and DCNv2's) order (dy, dx for each kernel tap, taps row by row) and the last
    ``k * k`` the mask logits (mask = sigmoid). ``conv_offset_mask`` starts at zero: zero
    offsets and mask 0.5, so at init this is half of a plain conv with the same weights.
    """

    def __init__(
        self, cin: int, cout: int, kernel_size: int = 3, stride: int = 1, padding: int = 1
    ) -> None:
        super().__init__()
        self.stride = (stride, stride)
        self.padding = (padding, padding)
        k = kernel_size
        self.taps = k * k
        self.weight = nn.Parameter(torch.empty(cout, cin, k, k))
        self.bias = nn.Parameter(torch.empty(cout))
        self.conv_offset_mask = nn.Conv2d(
            cin, 3 * self.taps, k, stride=stride, padding=padding, bias=True
        )
        self.reset_parameters()

    def reset_parameters(self) -> None:
        # DCNv2's init: weight U(-1/sqrt(n), 1/sqrt(n)) with n = cin * k * k, bias 0
        n = self.weight.shape[1] * self.taps
        stdv = 1.0 / math.sqrt(n)
        nn.init.uniform_(self.weight, -stdv, stdv)
        nn.init.zeros_(self.bias)
        nn.init.zeros_(self.conv_offset_mask.weight)
        nn.init.zeros_(self.conv_offset_mask.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        om = self.conv_offset_mask(x)  # (B, 3*k*k, H', W')
        offset = om[:, : 2 * self.taps]  # (B, 2*k*k, H', W'): DCNv2's cat(o1, o2)
        mask = torch.sigmoid(om[:, 2 * self.taps :])  # (B, k*k, H', W')
        return deform_conv2d(
            x, offset, self.weight, self.bias, stride=self.stride, padding=self.padding, mask=mask
        )


class DeformConv(nn.Module):
    """3x3 conv (deformable or plain) + BN + ReLU: official ``DeformConv`` (``conv``, ``actf``)."""

    def __init__(self, cin: int, cout: int, dcn: bool = True) -> None:
        super().__init__()
        self.actf = nn.Sequential(nn.BatchNorm2d(cout, momentum=BN_MOMENTUM), nn.ReLU(inplace=True))
        if dcn:
            self.conv: nn.Module = ModulatedDeformConv2d(cin, cout, 3, stride=1, padding=1)
        else:
            self.conv = nn.Conv2d(cin, cout, 3, stride=1, padding=1, bias=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.actf(self.conv(x))


# -- DLAUp / IDAUp neck -----------------------------------------------------------------------
def fill_up_weights(up: nn.ConvTranspose2d) -> None:
    """Set a depthwise transposed conv to bilinear upsampling (official ``fill_up_weights``)."""
    w = up.weight  # (C, 1, k, k)
    k = w.shape[-1]
    f = math.ceil(k / 2)
    c = (2 * f - 1 - f % 2) / (2.0 * f)
    r = 1 - torch.abs(torch.arange(k, dtype=torch.float64) / f - c)  # (k,)
    kernel = (r[:, None] * r[None, :]).to(w.dtype)  # (k, k)
    with torch.no_grad():
        w.copy_(kernel.expand_as(w))


class IDAUp(nn.Module):
    """Iterative deep aggregation: bring each coarser map to the first one's scale and fuse.

    For i >= 1: ``proj_i`` (3x3 DeformConv channels[i] -> out), ``up_i`` (depthwise transposed
    conv by ``up_factors[i]``, bilinear init, trainable), ``node_i`` (3x3 DeformConv on the sum
    with the previous fused map).

    Args:
        out_channels: channels of every fused map (must equal ``channels[0]``).
        channels: input channels, finest first.
        up_factors: each input's scale relative to the first (``[1, 2, 4]``).
        dcn: deformable (True, official) or plain 3x3 convs.
    """

    def __init__(
        self,
        out_channels: int,
        channels: Sequence[int],
        up_factors: Sequence[int],
        dcn: bool = True,
    ) -> None:
        super().__init__()
        self.num_inputs = len(channels)
        for i in range(1, len(channels)):
            f = int(up_factors[i])
            up = nn.ConvTranspose2d(
                out_channels,
                out_channels,
                2 * f,
                stride=f,
                padding=f // 2,
                output_padding=0,
                groups=out_channels,
                bias=False,
            )
            fill_up_weights(up)
            setattr(self, f"proj_{i}", DeformConv(channels[i], out_channels, dcn))
            setattr(self, f"up_{i}", up)
            setattr(self, f"node_{i}", DeformConv(out_channels, out_channels, dcn))

    def forward(self, layers: Sequence[torch.Tensor]) -> list[torch.Tensor]:
        """``layers`` finest first; returns the fused maps, ``[layers[0], fused_1, ...]``.

        Each ``fused_i`` has ``out_channels`` channels at ``layers[0]``'s resolution; the last
        one aggregates everything.
        """
        outs = [layers[0]]
        for i in range(1, self.num_inputs):
            y = getattr(self, f"up_{i}")(getattr(self, f"proj_{i}")(layers[i]))
            outs.append(getattr(self, f"node_{i}")(y + outs[-1]))
        return outs


class DLAUp(nn.Module):
    """Deep-to-shallow fusion of the body's levels with ``len(channels) - 1`` IDAUp stages.

    With dla34's levels 2..5 (channels [64, 128, 256, 512], scales [1, 2, 4, 8]): ``ida_0``
    fuses levels 4-5 at stride 16 (256 ch), ``ida_1`` levels 3-5 at stride 8 (128 ch),
    ``ida_2`` levels 2-5 at stride 4 (64 ch): 2 + 4 + 6 = 12 DeformConvs (official).
    """

    def __init__(self, channels: Sequence[int], scales: Sequence[int], dcn: bool = True) -> None:
        super().__init__()
        channels = list(channels)
        in_channels = list(channels)
        scales = [int(s) for s in scales]
        self.num_levels = len(channels)
        for i in range(len(channels) - 1):
            j = len(channels) - i - 2  # the level this stage fuses down to
            ida = IDAUp(channels[j], in_channels[j:], [s // scales[j] for s in scales[j:]], dcn=dcn)
            setattr(self, f"ida_{i}", ida)
            # the maps above j now sit at level j's scale with its channel count
            scales[j + 1 :] = [scales[j]] * (len(scales) - j - 1)
            in_channels[j + 1 :] = [channels[j]] * (len(channels) - j - 1)

    def forward(self, layers: Sequence[torch.Tensor]) -> list[torch.Tensor]:
        """``layers`` finest first (dla34: levels 2..5); returns one map per level, finest first.

        ``out[k]`` is the deepest fusion at level k's scale (channels of level k); the last is
        the coarsest input unchanged.
        """
        layers = list(layers)
        outs = [layers[-1]]
        for i in range(self.num_levels - 1):
            j = self.num_levels - i - 2
            layers = layers[:j] + getattr(self, f"ida_{i}")(layers[j:])
            outs.insert(0, layers[-1])
        return outs


# -- the backbone -----------------------------------------------------------------------------
class DLABackbone(nn.Module):
    """DLA body + DLAUp (levels 2..5) + IDAUp over the first three outputs: the stride-4 map FM.

    Official: ``DLASeg`` with ``down_ratio=4``, ``last_level=5``; the output has
    ``channels[2]`` channels (64 for dla34).

    Args:
        levels: blocks per level (dla34: ``(1, 1, 1, 2, 2, 1)``).
        channels: channels per level (dla34: ``(16, 32, 64, 128, 256, 512)``).
        dcn: deformable 3x3 convs in the neck (official) or plain ones (faster; exportable).

    Attributes:
        out_channels: channels of the output map (``channels[2]``).
        stride: 4.
        load_report: the :class:`LoadReport` of the weights file loaded by the builder, if any.
    """

    stride = 4
    first_level = 2  # log2(down_ratio = 4)
    last_level = 5

    def __init__(
        self,
        levels: Sequence[int] = DLA34_LEVELS,
        channels: Sequence[int] = DLA34_CHANNELS,
        dcn: bool = True,
    ) -> None:
        super().__init__()
        self.dcn = bool(dcn)
        self.base = DLA(levels, channels)
        c = list(channels)[self.first_level :]  # [64, 128, 256, 512]
        scales = [2**i for i in range(len(c))]  # [1, 2, 4, 8]
        self.dla_up = DLAUp(c, scales, dcn=dcn)
        n = self.last_level - self.first_level  # 3 maps enter the final IDAUp
        self.ida_up = IDAUp(c[0], c[:n], [2**i for i in range(n)], dcn=dcn)
        self.out_channels = c[0]
        self.load_report: LoadReport | None = None
        self._init_body()

    def _init_body(self) -> None:
        # He init of the DLA body (the DLA authors' normal(0, sqrt(2 / (k*k*cout)))); checkpoints
        # overwrite it. The neck keeps DCNv2 / PyTorch defaults and the bilinear upsampling.
        for m in self.base.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Images (B, 3, H, W), H and W multiples of 32 -> FM (B, out_channels, H/4, W/4)."""
        check_input_size(x)
        levels = self.base(x)  # 6 maps, strides 1..32
        fused = self.dla_up(levels[self.first_level :])  # strides 4, 8, 16, 32
        n = self.last_level - self.first_level
        return self.ida_up(fused[:n])[-1]  # (B, C, H/4, W/4)

    def load_weights(self, path: str | os.PathLike) -> LoadReport:
        """Load ``base.*``, ``dla_up.*``, ``ida_up.*`` from a local checkpoint; keep the report.

        Works with the official CenterNet/FairMOT/STCMOT files (keys at the top level; their
        heads are ignored) and with stcmot checkpoints (keys under a prefix, found by name).
        ``base.fc.*`` (ImageNet classifier) is dropped. With ``dcn=False`` the offset convs of
        a DCN checkpoint are reported as unexpected.
        """
        self.load_report = load_weights_file(self, path, keep=BACKBONE_KEYS, drop=IGNORED_KEYS)
        return self.load_report


def _no_download(pretrained: bool, weights: str | os.PathLike | None, what: str) -> None:
    if pretrained and weights is None:
        raise StcmotError(
            f"pretrained weights for {what} cannot be downloaded: stcmot never uses the network. "
            "Pass a local checkpoint instead, e.g. model.backbone.weights: /path/to/file "
            "(for DLA-34 the authors start from CenterNet's ctdet_coco_dla_2x.pth)",
            field="pretrained",
        )


@BACKBONES.register("dla34")
def dla34(
    *, dcn: bool = True, weights: str | os.PathLike | None = None, pretrained: bool = False
) -> DLABackbone:
    """DLA-34 + DLAUp + IDAUp (official STCMOT/FairMOT backbone): 64 channels at stride 4.

    Args:
        dcn: DCNv2 deformable convs in the neck (official); False uses plain 3x3 convs.
        weights: a local checkpoint to load (official files load by name; see
            ``DLABackbone.load_weights``).
        pretrained: only meaningful with ``weights``; alone it is an error (no downloads).
    """
    _no_download(pretrained, weights, "dla34")
    model = DLABackbone(DLA34_LEVELS, DLA34_CHANNELS, dcn=dcn)
    if weights is not None:
        model.load_weights(weights)
    return model


@BACKBONES.register("dla_tiny")
def dla_tiny(
    *, out_channels: int = 16, dcn: bool = True, weights: str | os.PathLike | None = None
) -> DLABackbone:
    """A tiny DLA with dla34's structure for tests: channels (8, 16, c, 2c, 2c, 4c), c = out.

    Args:
        out_channels: c, the output channels (16 by default).
        dcn: as for dla34.
        weights: a local checkpoint of a dla_tiny with the same ``out_channels``.
    """
    c = int(out_channels)
    model = DLABackbone(DLA34_LEVELS, (8, 16, c, 2 * c, 2 * c, 4 * c), dcn=dcn)
    if weights is not None:
        model.load_weights(weights)
    return model
