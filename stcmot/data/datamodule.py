"""The LightningDataModule: train / val / test frame-pair loaders built from a recipe."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader

from stcmot.data import SAMPLERS, load_sequences
from stcmot.data.labels import ClassMap, LabelledSequence, label_sequences
from stcmot.data.pairs import EpochShuffle, FramePairDataset, augment_config
from stcmot.errors import DataError


class PairDataModule(L.LightningDataModule):
    """Frame pairs for training and evaluation, from a recipe's ``data`` section.

    Args:
        data: the recipe's ``data`` section (a DictConfig or a plain mapping).
        seed: base seed of the per-item draws (the recipe's ``seed``).

    After ``setup("fit")``, :attr:`num_ids` holds the number of training identities of each
    class (the size of each class's ReID classifier) and :attr:`class_counts` the number of
    trained boxes of each class over all training frames.
    """

    def __init__(self, data: Any, seed: int = 0) -> None:
        super().__init__()
        if type(data).__module__.startswith("omegaconf"):
            from omegaconf import OmegaConf

            data = OmegaConf.to_container(data, resolve=True)
        self.cfg = dict(data)
        self.seed = int(seed)
        self.class_map = ClassMap.from_recipe(self.cfg["classes"], self.cfg["untrained"])
        self.num_ids: list[int] | None = None
        self.class_counts: list[int] | None = None  # trained boxes per class (training split)
        self.datasets: dict[str, FramePairDataset] = {}

    @classmethod
    def from_recipe(cls, recipe) -> PairDataModule:
        """Build from a whole recipe (name, path or loaded config)."""
        if isinstance(recipe, (str, Path)):
            from stcmot.config import load_recipe

            recipe = load_recipe(recipe)
        return cls(recipe["data"], seed=int(recipe["seed"]))

    # -- preparation ---------------------------------------------------------------------------
    def prepare_data(self) -> None:
        """Write the synthetic data set first when the recipe asks for it (``data.synth``)."""
        synth = self.cfg.get("synth")
        if not synth:
            return
        from stcmot.synth import SynthConfig, ensure_synthesized

        base = dict(synth)
        if "size" in base:
            base["size"] = tuple(base["size"])
        for split, seed_offset in (("train", 0), ("val", 1000)):
            root = self.cfg.get(split)
            if root:
                conf = dict(base)
                if split == "val":  # a smaller, differently seeded validation split
                    conf["sequences"] = max(1, int(conf.get("sequences", 4)) // 4)
                conf["seed"] = int(conf.get("seed", 0)) + seed_offset
                # a cache: generated on first use, again when data.synth changes
                ensure_synthesized(root, SynthConfig(**conf))

    def _labelled(self, split: str) -> tuple[list[LabelledSequence], list[int]]:
        root = self.cfg.get(split)
        if not root:
            raise DataError(f"the recipe has no data.{split} root", field=f"data.{split}")
        names = self.cfg.get(f"{split}_sequences")
        seqs = load_sequences(
            root, self.cfg.get("format"), sequences=names, require_images=self.cfg["require_images"]
        )
        if not seqs:
            raise DataError("no sequences found", file=root, field=f"data.{split}")
        return label_sequences(seqs, self.class_map, drop_occlusion=self.cfg.get("drop_occlusion"))

    def _dataset(self, split: str, train: bool) -> FramePairDataset:
        labelled, num_ids = self._labelled(split)
        if train:
            self.num_ids = num_ids
            classes = np.concatenate([np.zeros(0, np.int64), *(seq.cls for seq in labelled)])
            counts = np.bincount(classes, minlength=self.class_map.num_classes)
            self.class_counts = [int(n) for n in counts]
        spec = self.cfg["sampler"] if train else self.cfg["val_sampler"]
        return FramePairDataset(
            labelled,
            num_classes=self.class_map.num_classes,
            input_size=tuple(self.cfg["input_size"]),
            sampler=SAMPLERS.build(spec),
            augment=augment_config(self.cfg["augment"], train=train),
            max_objects=self.cfg["max_objects"],
            min_radius=int(self.cfg.get("min_radius", 0)),
            min_overlap=float(self.cfg.get("min_overlap", 0.7)),
            seed=self.seed,
            reduced_decode=bool(self.cfg.get("reduced_decode", True)),
        )

    def setup(self, stage: str | None = None) -> None:
        if stage in (None, "fit") and "train" not in self.datasets:
            self.datasets["train"] = self._dataset("train", train=True)
        if (
            stage in (None, "fit", "validate")
            and self.cfg.get("val")
            and "val" not in self.datasets
        ):
            self.datasets["val"] = self._dataset("val", train=False)
        if stage in (None, "test") and self.cfg.get("test") and "test" not in self.datasets:
            self.datasets["test"] = self._dataset("test", train=False)

    # -- loaders -------------------------------------------------------------------------------
    def _loader(self, split: str, train: bool) -> DataLoader:
        if split not in self.datasets:
            raise DataError(
                f"no {split} data: set data.{split} in the recipe", field=f"data.{split}"
            )
        workers = int(self.cfg["num_workers"])
        batch = (
            self.cfg["batch_size"]
            if train
            else (self.cfg.get("val_batch_size") or self.cfg["batch_size"])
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
