"""The recipe schema: every section, key, type and default a recipe may use.

Defaults are the paper's values (ICME 2024, Sec. IV-A) or, where the paper is silent, the
authors' code (see docs/recipes.md). Sections typed ``dict`` are open: ``trainer`` is handed to
``lightning.Trainer`` as is, and plugin specs (``{name: ..., **kwargs}``) are checked against the
plugin's own signature by its registry.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

MISSING = "???"  # OmegaConf's mandatory-value marker


class Spec(dict):
    """Type marker: a plugin spec, a registry name or a mapping ``{name: ..., **kwargs}``."""


def _spec(name: str, **kwargs: Any):
    return field(default_factory=lambda: {"name": name, **kwargs})


@dataclass
class AugmentSection:
    """Pair-consistent training augmentation (official-code.md §3.5 values)."""

    enabled: bool = True
    pair_consistent: bool = True  # one draw for both frames; False = official independent draws
    hsv: list[float] | None = field(default_factory=lambda: [0.5, 1.5])  # S, V factor range
    degrees: float = 5.0
    translate: float = 0.1
    scale: list[float] = field(default_factory=lambda: [0.5, 1.2])
    shear: float = 2.0
    flip: float = 0.5
    # [h, w]: train on random windows of the augmented input (same scale, fewer pixels per
    # step); multiples of 32, inside data.input_size. null: the whole input
    crop: list[int] | None = None


@dataclass
class DataSection:
    """Where the data is, which classes are trained, and how pairs are sampled."""

    format: str | None = None  # a reader in the `datasets` registry; None = auto-detect
    train: str = MISSING  # data set root of the training split
    val: str | None = None
    test: str | None = None
    train_sequences: list[str] | None = None  # restrict to these sequence names
    val_sequences: list[str] | None = None
    test_sequences: list[str] | None = None
    # Synthetic data: when set, `stcmot fit` first writes a data set at `train` (and `val`)
    # with `stcmot synth` (keys of stcmot.data.synth.SynthConfig), unless one written with
    # the same settings is there already.
    synth: dict | None = None
    require_images: bool = True
    # Class index i is trained from the data set categories classes[i] (an id or a list of ids
    # merged into one class). VisDrone: the paper's 10 classes; UAVDT: one "vehicle" class.
    classes: list[int | list[int]] = field(default_factory=lambda: list(range(1, 11)))
    num_classes: int = 10
    untrained: Literal["ignore", "drop"] = (
        "ignore"  # categories not in `classes`: masked or dropped
    )
    drop_occlusion: float | None = 2  # official: VisDrone boxes with occlusion == 2 skipped
    input_size: list[int] = field(default_factory=lambda: [608, 1088])  # (height, width), x32
    batch_size: int = 16
    val_batch_size: int | None = None
    num_workers: int = 4
    max_objects: int = 200  # official K: target slots per frame
    # smallest heatmap Gaussian radius in output cells (official 0: CenterNet's radius, which
    # is 0 for objects of about 2 x 3 cells, so a peak one cell off is a full negative)
    min_radius: int = 0
    # IoU that a box one Gaussian radius off its object's box still reaches (official 0.7,
    # CenterNet's gaussian_radius); lower values give wider peaks to objects of every size
    min_overlap: float = 0.7
    sampler: Spec = _spec("adjacent", max_gap=3)
    val_sampler: Spec = _spec("fixed", gap=1)
    augment: AugmentSection = field(default_factory=AugmentSection)
    # training frames decoded at 1/2, 1/4, 1/8 of their size when the augmented letterbox
    # shrinks them that much anyway (JPEG reduced decode; validation always decodes in full)
    reduced_decode: bool = True


@dataclass
class ModelSection:
    """The network composition (backbone -> neck -> heads -> temporal heads)."""

    backbone: Spec = _spec("dla34")
    neck: Spec | None = None
    heads: dict = field(default_factory=dict)  # head key -> spec or null
    num_classes: int = 10
    reid_dim: int = 128
    head_conv: int = 256
    weights: str | None = None  # local checkpoint / pretrained file
    loss: dict = field(default_factory=dict)
    decode: dict = field(default_factory=dict)
    # fit/validate/test run the network on channels-last (NHWC) tensors: the faster layout of
    # oneDNN (CPU) and cuDNN convolutions with 16-bit autocast (about 1.25x per bf16 training
    # step on an AMX CPU), but slower in fp32 on an AVX2 one; auto: on with 16-bit autocast
    channels_last: bool | Literal["auto"] = False


@dataclass
class OptimSection:
    """Optimizer and learning-rate schedule (paper: Adam 7e-5, x0.1 after epoch 20 of 30)."""

    name: Literal["adam", "adamw", "sgd"] = "adam"
    lr: float = 7e-5
    weight_decay: float = 0.0
    momentum: float = 0.9  # sgd only
    lr_steps: list[int] = field(default_factory=lambda: [20])
    lr_gamma: float = 0.1
    warmup_epochs: int = 0
    nonfinite: Literal["stop", "skip"] = "stop"  # a NaN/inf loss stops the run or skips the batch
    # exponential moving average of the weights (not in the paper): validation, checkpoints
    # and the trained model use the averaged weights; null = off (the official training)
    ema_decay: float | None = None


@dataclass
class CheckpointSection:
    monitor: str | None = None
    mode: Literal["min", "max"] = "min"
    save_last: bool = True
    every_n_epochs: int = 1
    save_top_k: int = 1


@dataclass
class CallbacksSection:
    checkpoint: CheckpointSection = field(default_factory=CheckpointSection)
    progress_bar: Literal["tqdm", "rich", "none"] = "tqdm"
    lr_monitor: bool = True


@dataclass
class EvalSection:
    protocol: Literal["visdrone", "uavdt", "mot"] = "visdrone"
    classes: list[int] | None = None  # None = the protocol's own classes
    iou_threshold: float = 0.5
    # During fit: track the validation sequences with the recipe's tracker and log val/MOTA,
    # val/IDF1 every N epochs (0 = after the last epoch only; negative = never).
    track_every_n_epochs: int = 0


@dataclass
class RunSection:
    root: str = "runs"  # runs go to <root>/<verb>/<name>
    name: str | None = None  # default: the recipe's name
    exist_ok: bool = False  # reuse the folder instead of adding -2, -3, ...


@dataclass
class Recipe:
    """A whole recipe."""

    name: str = MISSING  # set from the file name when absent
    seed: int = 317  # official: torch.manual_seed(317)
    model: ModelSection = field(default_factory=ModelSection)
    data: DataSection = field(default_factory=DataSection)
    optim: OptimSection = field(default_factory=OptimSection)
    trainer: dict = field(default_factory=dict)  # lightning.Trainer(**trainer)
    callbacks: CallbacksSection = field(default_factory=CallbacksSection)
    logger: Literal["csv", "tensorboard", "none"] = "csv"
    tracker: Spec = _spec("bytetrack")
    eval: EvalSection = field(default_factory=EvalSection)
    run: RunSection = field(default_factory=RunSection)


# Plugin specs in a recipe and the registry each is checked against.
PLUGIN_SPECS: dict[str, str] = {
    "model.backbone": "backbones",
    "model.neck": "necks",
    "model.heads.*": "heads",
    "data.sampler": "samplers",
    "data.val_sampler": "samplers",
    "data.format": "datasets",
    "tracker": "trackers",
}
