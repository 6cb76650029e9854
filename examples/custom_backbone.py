"""A backbone of your own, registered by decorator and named in a recipe.

Any module that maps images (B, 3, H, W) to a stride-4 map (B, F, H/4, W/4) and says F in
``out_channels`` fills the backbone slot (docs/plugins.md). This one is a small strided
convolution stack with one upsampling step:

    stcmot fit --import examples/custom_backbone.py --recipe synthetic \\
        "model.backbone={name: strided, width: 32}"
"""

from torch import nn

from stcmot import BACKBONES


@BACKBONES.register("strided")
class StridedBackbone(nn.Module):
    """Three stride-2 convolutions (stride 8), then a 2x upsampling to stride 4."""

    def __init__(self, width: int = 32) -> None:
        super().__init__()
        self.width = width
        self.out_channels = width

        def block(cin: int, cout: int) -> nn.Sequential:
            return nn.Sequential(
                nn.Conv2d(cin, cout, 3, stride=2, padding=1, bias=False),
                nn.BatchNorm2d(cout),
                nn.ReLU(inplace=True),
            )

        self.body = nn.Sequential(
            block(3, width // 2), block(width // 2, width), block(width, width)
        )
        self.up = nn.Upsample(scale_factor=2, mode="nearest")

    def forward(self, images):
        return self.up(self.body(images))
