"""The training data settings (the recipe's ``data`` section): where the data is, which
classes are trained, how pairs are sampled, augmented and turned into targets.

:class:`DataConfig` is what :class:`~stcmot.data.datamodule.PairDataModule` takes; its rules
run when it is built (from a recipe: with the file and line of the key).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Literal

from stcmot.config import MISSING, KwargsOf, Plugin
from stcmot.data.targets import MAX_OBJECTS, MIN_OVERLAP, MIN_RADIUS
from stcmot.data.transforms import AugmentConfig
from stcmot.errors import StcmotError

__all__ = ["DataConfig", "REDUCED_DECODE"]

# training frames decoded at 1/2, 1/4, 1/8 of their size when the augmented letterbox shrinks
# them that much anyway (JPEG reduced decode; validation always decodes in full)
REDUCED_DECODE = True


@dataclass(frozen=True)
class DataConfig:
    """Where the data is, which classes are trained, and how pairs are made.

    Attributes:
        format: a reader of the ``datasets`` registry; None: detected from the layout.
        train: data set root of the training split (required).
        val: of the validation split (None: no validation).
        test: of the test split.
        train_sequences: restrict a split to these sequence names (also ``val_``, ``test_``).
        synth: when set, ``stcmot fit`` first writes a synthetic data set at ``train`` (and a
            smaller one at ``val``) with these :class:`stcmot.synth.SynthConfig` settings,
            unless one written with the same settings is there already.
        require_images: readers refuse sequences without frames.
        bad_frames: a frame whose image is missing, empty, cut off, undecodable or of another
            size (found by the check at setup, or when it is read): ``error`` refuses the data
            set in one line naming the first one; ``skip`` trains without those frames (never
            frame t or t-1) and says how many, listed in the run folder's ``bad_frames.txt``.
        check_frames: the check of every frame at setup: ``header`` (the header and the end
            of each file: seconds for a whole data set) or ``decode`` (decodes every frame too:
            minutes; finds files that are whole but damaged inside).
        classes: class index i is trained from the data set categories ``classes[i]`` (an id
            or a list of ids merged into one class). VisDrone: the paper's 10 classes.
        num_classes: C; must equal ``len(classes)``.
        untrained: categories not in ``classes`` are masked (``ignore``) or ``drop``\\ ped.
        drop_occlusion: official: VisDrone boxes with this occlusion level are skipped.
        input_size: ``(height, width)`` of the network input, multiples of 32.
        batch_size: pairs per training step (and per validation step unless
            ``val_batch_size``).
        num_workers: DataLoader worker processes.
        max_objects: K, target slots per frame (official 200).
        min_radius: smallest heatmap Gaussian radius in output cells (official 0).
        min_overlap: the IoU a box one Gaussian radius off still reaches (official 0.7).
        sampler: the ``samplers`` plugin that picks frame t-1 in training.
        val_sampler: the one for validation and test.
        augment: :class:`~stcmot.data.transforms.AugmentConfig`.
        reduced_decode: JPEG reduced decode of frames the augmentation shrinks anyway.
    """

    format: Annotated[str | None, Plugin("datasets")] = None
    train: str = MISSING
    val: str | None = None
    test: str | None = None
    train_sequences: list[str] | None = None
    val_sequences: list[str] | None = None
    test_sequences: list[str] | None = None
    synth: Annotated[dict | None, KwargsOf("stcmot.synth:SynthConfig", construct=True)] = None
    require_images: bool = True
    bad_frames: Literal["error", "skip"] = "error"
    check_frames: Literal["header", "decode"] = "header"
    classes: list[int | list[int]] = field(default_factory=lambda: list(range(1, 11)))
    num_classes: int = 10
    untrained: Literal["ignore", "drop"] = "ignore"
    drop_occlusion: float | None = 2
    input_size: tuple[int, int] = (608, 1088)
    batch_size: int = 16
    val_batch_size: int | None = None
    num_workers: int = 4
    max_objects: int = MAX_OBJECTS
    min_radius: int = MIN_RADIUS
    min_overlap: float = MIN_OVERLAP
    sampler: Annotated[str | dict, Plugin("samplers")] = field(
        default_factory=lambda: {"name": "adjacent", "max_gap": 3}
    )
    val_sampler: Annotated[str | dict, Plugin("samplers")] = field(
        default_factory=lambda: {"name": "fixed", "gap": 1}
    )
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    reduced_decode: bool = REDUCED_DECODE

    def __post_init__(self) -> None:
        size = self.input_size
        if len(size) != 2 or any(s <= 0 or s % 32 for s in size):
            raise StcmotError(
                f"expected [height, width], both positive multiples of 32, got {list(size)}",
                field="input_size",
            )
        crop = self.augment.crop
        if crop is not None and (
            len(crop) != 2
            or any(c <= 0 or c % 32 for c in crop)
            or any(c > s for c, s in zip(crop, size, strict=True))
        ):
            raise StcmotError(
                f"expected [height, width], positive multiples of 32 and at most "
                f"data.input_size {list(size)}, got {list(crop)}",
                field="augment.crop",
            )
        if len(self.classes) != self.num_classes:
            raise StcmotError(
                f"data.classes lists {len(self.classes)} classes but data.num_classes is "
                f"{self.num_classes}",
                field="num_classes",
            )
        for key in ("batch_size", "max_objects"):
            if getattr(self, key) < 1:
                raise StcmotError(
                    f"expected a positive integer, got {getattr(self, key)}", field=key
                )
        for key in ("num_workers", "min_radius"):
            if getattr(self, key) < 0:
                raise StcmotError(f"expected an integer >= 0, got {getattr(self, key)}", field=key)
        if not 0 < self.min_overlap < 1:
            raise StcmotError(
                f"expected an IoU strictly between 0 and 1, got {self.min_overlap}",
                field="min_overlap",
            )
