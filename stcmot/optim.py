"""Optimiser settings (the recipe's ``optim`` section) and what they build: the optimiser over
the network's and the loss's parameters, and the epoch-wise learning-rate schedule.

Light at import: torch is imported by the functions that build.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Literal

from stcmot.errors import StcmotError

__all__ = ["OptimConfig", "build_optimizer", "lr_factor"]


@dataclass(frozen=True)
class OptimConfig:
    """Optimiser and learning-rate schedule (paper: Adam 7e-5, x0.1 after epoch 20 of 30).

    Attributes:
        name: ``adam``, ``adamw`` or ``sgd``.
        lr: the learning rate, > 0.
        weight_decay: L2 penalty (``adamw``: decoupled).
        momentum: ``sgd`` only.
        lr_steps: epochs after which the rate is multiplied by ``lr_gamma``.
        lr_gamma: the factor at each step.
        warmup_epochs: linear warm-up over this many epochs first (0: none).
        nonfinite: a NaN/inf loss ``stop``\\ s the run or ``skip``\\ s the batch.
        ema_decay: exponential moving average of the weights (not in the paper): validation,
            checkpoints and the trained model use the averaged weights; None: off (official).
    """

    name: Literal["adam", "adamw", "sgd"] = "adam"
    lr: float = 7e-5
    weight_decay: float = 0.0
    momentum: float = 0.9
    lr_steps: tuple[int, ...] = field(default=(20,))
    lr_gamma: float = 0.1
    warmup_epochs: int = 0
    nonfinite: Literal["stop", "skip"] = "stop"
    ema_decay: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "lr_steps", tuple(int(s) for s in self.lr_steps))
        if not self.lr > 0:
            raise StcmotError(f"expected a positive learning rate, got {self.lr}", field="lr")
        if self.ema_decay is not None and not 0 < self.ema_decay < 1:
            raise StcmotError(
                f"expected a decay strictly between 0 and 1 (or null: off), got {self.ema_decay}",
                field="ema_decay",
            )
        if self.name not in ("adam", "adamw", "sgd"):
            raise StcmotError(f"unknown optimiser {self.name!r}", field="name")


def lr_factor(config: OptimConfig, epoch: int) -> float:
    """The learning-rate multiplier of an epoch: ``lr_gamma`` per finished step (paper: x0.1
    once epoch 20 is finished), after an optional linear warm-up."""
    f = config.lr_gamma ** sum(epoch >= s for s in config.lr_steps)
    warmup = config.warmup_epochs
    return f * min(1.0, (epoch + 1) / (warmup + 1)) if warmup > 0 else f


def build_optimizer(config: OptimConfig, groups: Iterable[dict]):
    """``(optimizer, LambdaLR scheduler)`` for parameter groups (``[{"params": ...}, ...]``)."""
    import functools

    import torch

    groups = list(groups)
    if config.name == "adam":
        opt = torch.optim.Adam(groups, lr=config.lr, weight_decay=config.weight_decay)
    elif config.name == "adamw":
        opt = torch.optim.AdamW(groups, lr=config.lr, weight_decay=config.weight_decay)
    else:
        opt = torch.optim.SGD(
            groups, lr=config.lr, momentum=config.momentum, weight_decay=config.weight_decay
        )
    sched = torch.optim.lr_scheduler.LambdaLR(opt, functools.partial(lr_factor, config))
    return opt, sched
