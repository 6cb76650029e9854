"""The LightningDataModule: train / val / test frame-pair loaders built from a recipe."""

from __future__ import annotations

import dataclasses
import os
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader

from stcmot.data import SAMPLERS, load_sequences
from stcmot.data.config import DataConfig
from stcmot.data.labels import ClassMap, LabelledSequence, label_sequences
from stcmot.data.pairs import EpochShuffle, FramePairDataset, augment_config
from stcmot.errors import DataError


class PairDataModule(L.LightningDataModule):
    """Frame pairs for training and evaluation.

    Args:
        config: a :class:`~stcmot.data.config.DataConfig`, a mapping of its fields (a recipe's
            ``data`` section), or None to give the fields as keyword arguments.
        seed: base seed of the per-item draws (the recipe's ``seed``).
        **fields: :class:`~stcmot.data.config.DataConfig` fields (``train=``,
            ``input_size=``, ...), applied over ``config``.

    A recipe-free use: ``PairDataModule(train="data/synthetic/train", input_size=(320, 512),
    batch_size=2, num_workers=0)``.

    After ``setup("fit")``, :attr:`num_ids` holds the number of training identities of each
    class (the size of each class's ReID classifier) and :attr:`class_counts` the number of
    trained boxes of each class over all training frames; :attr:`bad_frames` the frames of
    each split that the setup check found bad (``data.bad_frames``).
    """

    def __init__(
        self, config: DataConfig | Mapping[str, Any] | None = None, *, seed: int = 0, **fields
    ) -> None:
        super().__init__()
        from stcmot.config import instantiate

        if config is None:
            config = instantiate(DataConfig, fields, "data")
        elif not isinstance(config, DataConfig):
            config = instantiate(DataConfig, {**_plain(config), **fields}, "data")
        elif fields:
            config = dataclasses.replace(config, **fields)
        self.config: DataConfig = config
        self.seed = int(seed)
        self.class_map = ClassMap.from_recipe(config.classes, config.untrained)
        self.num_ids: list[int] | None = None
        self.class_counts: list[int] | None = None  # trained boxes per class (training split)
        self.datasets: dict[str, FramePairDataset] = {}
        # per split, the frames the setup check found bad (left out with data.bad_frames=skip)
        self.bad_frames: dict[str, list] = {}
        # the splits whose missing root data.synth may create (from_recipe: not a root the
        # command line moved while data.synth came from the recipe file)
        self.synth_creates: frozenset[str] = frozenset({"train", "val"})

    @classmethod
    def from_recipe(cls, recipe) -> PairDataModule:
        """Build from a whole recipe (name, path or loaded config): ``data`` and ``seed``."""
        from stcmot.config import command_line_keys, load_recipe

        if isinstance(recipe, (str, Path)):
            recipe = load_recipe(recipe)
        dm = cls(recipe["data"], seed=int(recipe["seed"]))
        cli = command_line_keys(recipe)
        if not any(k == "data.synth" or k.startswith("data.synth.") for k in cli):
            # data.synth from the recipe file writes only where the file puts the data: a
            # root moved on the command line is the user's data, never filled unasked
            dm.synth_creates = frozenset(s for s in ("train", "val") if f"data.{s}" not in cli)
        return dm

    # -- preparation ---------------------------------------------------------------------------
    def prepare_data(self) -> None:
        """Write the synthetic data set first when the recipe asks for it (``data.synth``)."""
        synth = self.config.synth
        if not synth:
            return
        from stcmot.synth import SynthConfig, ensure_synthesized

        base = dict(synth)
        if "size" in base:
            base["size"] = tuple(base["size"])
        train = SynthConfig(**base)
        # the validation split: a quarter of the sequences, another seed
        val = dataclasses.replace(
            train, sequences=max(1, train.sequences // 4), seed=train.seed + 1000
        )
        for split, conf in (("train", train), ("val", val)):
            root = getattr(self.config, split)
            if root:  # a cache: generated on first use, again when data.synth changes
                ensure_synthesized(
                    root,
                    conf,
                    progress="bar",
                    create=split in self.synth_creates,
                    what=f"data.{split}",
                )

    def _labelled(self, split: str) -> tuple[list[LabelledSequence], list[int]]:
        root = getattr(self.config, split)
        if not root:
            raise DataError(f"the recipe has no data.{split} root", field=f"data.{split}")
        names = getattr(self.config, f"{split}_sequences")
        if not Path(root).exists():
            raise DataError(
                f"data set root does not exist: point data.{split}=/path/to/it at your copy, or "
                "set $STCMOT_DATA to the folder holding it (the bundled recipes read "
                "$STCMOT_DATA, default ./data)",
                file=root,
                field=f"data.{split}",
            )
        c = self.config
        seqs = load_sequences(
            root,
            c.format,
            sequences=names,
            require_images=c.require_images,
            bad_frames=c.bad_frames,
        )
        if not seqs:
            raise DataError("no sequences found", file=root, field=f"data.{split}")
        self._check_frames(split, seqs)
        return label_sequences(seqs, self.class_map, drop_occlusion=c.drop_occlusion)

    def _check_frames(self, split: str, seqs) -> None:
        """Every frame's header and end at setup (``data.check_frames``): ``data.bad_frames``
        ``error`` refuses the split here, ``skip`` records the frames to leave out."""
        from stcmot.data.check import bad_frames_error, find_bad_frames, skipped_line

        c = self.config
        bad = find_bad_frames(seqs, decode=c.check_frames == "decode")
        self.bad_frames[split] = bad
        if not bad:
            return
        if c.bad_frames == "error":
            raise bad_frames_error(
                bad,
                field=f"data.{split}",
                hint="data.bad_frames=skip trains without the bad frames",
            )
        if os.environ.get("LOCAL_RANK", "0") == "0":  # once, not per process of a DDP run
            print(
                f"stcmot: data.{split}: {skipped_line(bad)}; first: {bad[0].line()}",
                file=sys.stderr,
            )

    def _dataset(self, split: str, train: bool) -> FramePairDataset:
        labelled, num_ids = self._labelled(split)
        if train:
            self.num_ids = num_ids
            classes = np.concatenate([np.zeros(0, np.int64), *(seq.cls for seq in labelled)])
            counts = np.bincount(classes, minlength=self.class_map.num_classes)
            self.class_counts = [int(n) for n in counts]
        c = self.config
        return FramePairDataset(
            labelled,
            num_classes=self.class_map.num_classes,
            input_size=c.input_size,
            sampler=SAMPLERS.build(c.sampler if train else c.val_sampler),
            augment=augment_config(c.augment, train=train),
            max_objects=c.max_objects,
            min_radius=c.min_radius,
            min_overlap=c.min_overlap,
            seed=self.seed,
            reduced_decode=c.reduced_decode,
            skip={(b.sequence, b.frame) for b in self.bad_frames.get(split, ())},
            skip_unreadable=c.bad_frames == "skip",
        )

    def setup(self, stage: str | None = None) -> None:
        if stage in (None, "fit") and "train" not in self.datasets:
            self.datasets["train"] = self._dataset("train", train=True)
        if stage in (None, "fit", "validate") and self.config.val and "val" not in self.datasets:
            self.datasets["val"] = self._dataset("val", train=False)
        if stage in (None, "test") and self.config.test and "test" not in self.datasets:
            self.datasets["test"] = self._dataset("test", train=False)

    # -- loaders -------------------------------------------------------------------------------
    def _loader(self, split: str, train: bool) -> DataLoader:
        if split not in self.datasets:
            raise DataError(
                f"no {split} data: set data.{split} in the recipe", field=f"data.{split}"
            )
        workers = self.config.num_workers
        batch = (
            self.config.batch_size
            if train
            else self.config.val_batch_size or self.config.batch_size
        )
        sampler = None
        if train:
            trainer = getattr(self, "trainer", None)
            sampler = EpochShuffle(
                self.datasets[split],
                num_replicas=trainer.world_size if trainer is not None else 1,
                rank=trainer.global_rank if trainer is not None else 0,
                shuffle=True,
                seed=self.seed,
            )
        return DataLoader(
            self.datasets[split],
            batch_size=int(batch),
            sampler=sampler,
            drop_last=train and len(self.datasets[split]) > int(batch),
            num_workers=workers,
            persistent_workers=workers > 0,
            pin_memory=torch.cuda.is_available(),
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", train=True)

    def val_dataloader(self):
        # no validation split: an empty list makes Lightning skip the validation loop
        return self._loader("val", train=False) if "val" in self.datasets else []

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", train=False)


def _plain(config: Any) -> dict:
    if type(config).__module__.startswith("omegaconf"):
        from omegaconf import OmegaConf

        return OmegaConf.to_container(config, resolve=True)
    return dict(config)
