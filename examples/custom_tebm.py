"""A custom TEBM in one file of your own, trained from the CLI without packaging it.

A gated boosting of frame t's embeddings by frame t-1's: ``cur_id * sigmoid(conv(prev_id))``.
It fills the ``tebm`` slot of the network (``forward(prev_id, cur_id)``, docs/plugins.md) and
takes the ``dim`` the network offers to every head.

    stcmot fit --import examples/custom_tebm.py --recipe synthetic \\
        "model.heads.tebm={name: gated_tebm}" trainer.max_steps=5
    stcmot track --ckpt runs/fit/synthetic/checkpoints/last.ckpt --source data/synthetic/val

The run's config.yaml and checkpoints record the import (as an absolute path), so
``stcmot track --ckpt`` and ``stcmot.load_model`` import this file again by themselves.
"""

import torch
from torch import nn

from stcmot import HEADS


@HEADS.register("gated_tebm")
class GatedTEBM(nn.Module):
    """Frame t's ReID map re-weighted by a learned gate of frame t-1's."""

    def __init__(self, dim: int = 128) -> None:
        super().__init__()
        self.gate = nn.Conv2d(dim, dim, kernel_size=1)
        nn.init.zeros_(self.gate.weight)
        nn.init.constant_(self.gate.bias, 3.0)  # starts near the identity (sigmoid(3) = 0.95)

    def forward(self, prev_id: torch.Tensor, cur_id: torch.Tensor) -> torch.Tensor:
        return cur_id * torch.sigmoid(self.gate(prev_id))
