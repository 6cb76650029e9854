"""The recipe schema: each section is the configuration class of what it configures.

A recipe is checked by building these classes (:func:`stcmot.config.load_recipe`): unknown
keys are refused with the file, line and the closest valid key; values are type-checked from
the annotations; each rule lives in the ``__post_init__`` of the class it guards, each default
in that class alone. Open sections name the signature they are passed to
(:class:`~stcmot.config.KwargsOf`), plugin specs the registry that checks them
(:class:`~stcmot.config.Plugin`). docs/recipes.md lists every key.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Literal

from stcmot.config import MISSING, KwargsOf, Plugin, removed
from stcmot.data.config import DataConfig
from stcmot.errors import StcmotError
from stcmot.models.config import ModelConfig
from stcmot.optim import OptimConfig
from stcmot.runs import RunConfig

__all__ = ["Recipe", "EvalConfig", "CallbacksConfig", "CheckpointConfig"]


@dataclass(frozen=True)
class CheckpointConfig:
    """``lightning.pytorch.callbacks.ModelCheckpoint`` settings of ``stcmot fit``."""

    monitor: str | None = None
    mode: Literal["min", "max"] = "min"
    save_last: bool = True
    every_n_epochs: int = 1
    save_top_k: int = 1


@dataclass(frozen=True)
class CallbacksConfig:
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    progress_bar: Literal["tqdm", "rich", "none"] = "tqdm"
    lr_monitor: bool = True


@removed(
    classes=(
        "eval.classes was never used: each protocol fixes its classes (VisDrone Task 4b: "
        "pedestrian, car, van, truck, bus; see docs/evaluation.md); remove the key",
        None,
    ),
    iou_threshold=(
        "eval.iou_threshold was never used: the official protocols fix the IoU threshold at "
        "0.5 (see docs/evaluation.md); remove the key",
        0.5,
    ),
)
@dataclass(frozen=True)
class EvalConfig:
    """How runs are scored.

    Attributes:
        protocol: the protocol of ``stcmot eval`` and of the validation tracking during fit.
        track_every_n_epochs: during fit, track the validation sequences with the recipe's
            tracker and log val/MOTA, val/IDF1 every N epochs (0: after the last epoch only;
            negative: never).
    """

    protocol: Literal["visdrone", "uavdt", "mot"] = "visdrone"
    track_every_n_epochs: int = 0


# lightning.Trainer's documented ranges of the counts a recipe sets (its own checks run only
# when the Trainer is built, after the run folder and the data)
_TRAINER_RANGES = (
    ("max_epochs", -1, "an integer >= -1 (-1: no limit)"),
    ("max_steps", -1, "an integer >= -1 (-1: no limit)"),
    ("min_epochs", 0, "an integer >= 0"),
    ("min_steps", 0, "an integer >= 0"),
    ("check_val_every_n_epoch", 1, "an integer >= 1"),
    ("log_every_n_steps", 1, "an integer >= 1"),
    ("accumulate_grad_batches", 1, "an integer >= 1"),
    ("num_sanity_val_steps", -1, "an integer >= -1"),
    ("limit_train_batches", 0, "a number >= 0 (a count, or a fraction <= 1)"),
    ("limit_val_batches", 0, "a number >= 0 (a count, or a fraction <= 1)"),
    ("limit_test_batches", 0, "a number >= 0 (a count, or a fraction <= 1)"),
    ("devices", 1, "a device count >= 1, a list or 'auto'"),
)


@dataclass(frozen=True)
class Recipe:
    """A whole recipe: the sections above plus the trainer and the tracker."""

    name: str = MISSING  # set from the file name when absent
    # modules or .py files imported before the recipe is checked (their plugins can be
    # named in it); load_recipe adds what the process imported (stcmot.imports)
    imports: list[str] = field(default_factory=list)
    seed: int = 317  # official: torch.manual_seed(317)
    model: ModelConfig = field(default_factory=ModelConfig)
    data: DataConfig = field(default_factory=DataConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    # lightning.Trainer(**trainer)
    trainer: Annotated[
        dict,
        KwargsOf(
            "lightning:Trainer",
            what="not a lightning.Trainer argument",
            # stcmot resolves precision "auto" by the machine (docs/recipes.md)
            also=(("precision", ("auto",)),),
        ),
    ] = field(default_factory=dict)
    callbacks: CallbacksConfig = field(default_factory=CallbacksConfig)
    logger: Literal["csv", "tensorboard", "none"] = "csv"
    tracker: Annotated[str | dict, Plugin("trackers")] = field(
        default_factory=lambda: {"name": "bytetrack"}
    )
    eval: EvalConfig = field(default_factory=EvalConfig)
    run: RunConfig = field(default_factory=RunConfig)

    def __post_init__(self) -> None:
        for key, lowest, meaning in _TRAINER_RANGES:
            value = self.trainer.get(key)
            if isinstance(value, (int, float)) and not isinstance(value, bool) and value < lowest:
                raise StcmotError(
                    f"expected {meaning}, got {value} (lightning.Trainer's range)",
                    field=f"trainer.{key}",
                )
        weights = (self.model.loss or {}).get("hm_class_weights")
        if weights is not None and weights != "balanced":
            n = self.data.num_classes
            if not (
                isinstance(weights, list)
                and len(weights) == n
                and all(
                    isinstance(w, (int, float)) and not isinstance(w, bool) and 0 < w < float("inf")
                    for w in weights
                )
            ):
                raise StcmotError(
                    f"expected 'balanced' or a list of {n} positive numbers (one per class), "
                    f"got {weights}",
                    field="model.loss.hm_class_weights",
                )
