"""The training data set: (frame t-1, frame t) pairs with pair-consistent augmentation and targets.

Every frame of every sequence is one sample (the current frame t); its reference frame is drawn
by the pair sampler inside ``__getitem__``, so shuffling and Lightning's distributed sampler work
on plain indices.
"""

from __future__ import annotations

import warnings
from collections.abc import Collection
from collections.abc import Sequence as Seq
from dataclasses import asdict

import numpy as np
import torch
from torch.utils.data import Dataset
from torch.utils.data.distributed import DistributedSampler

from stcmot.data.config import REDUCED_DECODE
from stcmot.data.labels import LabelledSequence
from stcmot.data.letterbox import letterbox_matrix, to_tensor_layout
from stcmot.data.samplers import PairSampler
from stcmot.data.targets import MAX_OBJECTS, MIN_OVERLAP, MIN_RADIUS, FrameTargets, build_targets
from stcmot.data.transforms import (
    AugmentConfig,
    AugmentedFrame,
    AugmentParams,
    augment_frame,
    output_size,
    random_matrix,
    sample_pair_params,
)
from stcmot.errors import DataError, DataWarning

FRAME_KEYS = ("image", "hm", "wh", "reg", "ind", "mask", "ids", "cls", "ignore")


class FramePairDataset(Dataset):
    """Frame pairs of labelled sequences, as dicts of tensors.

    Args:
        sequences: the split's labelled sequences (:func:`stcmot.data.labels.label_sequences`).
        num_classes: C, the heatmap channels.
        input_size: ``(height, width)`` of the network input, multiples of 32.
        sampler: the pair sampler (which earlier frame is t-1).
        augment: augmentation settings (``enabled=False`` for validation: letterbox only).
        max_objects: K, target slots per frame.
        min_radius: smallest heatmap Gaussian radius in output cells (official 0).
        min_overlap: the IoU of CenterNet's Gaussian radius, in (0, 1) (official 0.7).
        seed: base seed of the per-item random draws (pair gap, augmentation).
        reduced_decode: decode a frame at 1/2, 1/4 or 1/8 of its size when its augmented
            letterbox shrinks it at least that much (JPEG's reduced decode: several times
            cheaper for VisDrone-size frames; boxes scaled exactly). Only for augmented items:
            validation keeps the official full-size letterbox.
        skip: ``(sequence name, frame)`` of bad frames to leave out (``data.bad_frames: skip``,
            :func:`stcmot.data.check.find_bad_frames`): they are never frame t, and a frame
            t-1 the sampler draws on one moves forward to the next usable frame (so the gap
            only shrinks).
        skip_unreadable: a frame that fails to decode all the same is replaced by the next
            item with a warning (``skip``); otherwise its error stops the run.

    Each item is ``{"prev": frame, "cur": frame, "meta": meta}`` where a frame holds
    ``image`` (3, h, w) float32 RGB in [0, 1]; ``hm`` (C, h/4, w/4); ``wh``, ``reg`` (K, 2);
    ``ind``, ``ids``, ``cls`` (K,) int64; ``mask`` (K,) uint8; ``ignore`` (h/4, w/4) float32,
    and ``meta`` holds ``sequence`` (index into ``sequences``), ``frame``, ``prev_frame`` and
    ``num_objects``, ``truncated`` of frame t.
    """

    def __init__(
        self,
        sequences: Seq[LabelledSequence],
        *,
        num_classes: int,
        input_size: tuple[int, int],
        sampler: PairSampler,
        augment: AugmentConfig,
        max_objects: int = MAX_OBJECTS,
        min_radius: int = MIN_RADIUS,
        min_overlap: float = MIN_OVERLAP,
        seed: int = 0,
        reduced_decode: bool = REDUCED_DECODE,
        skip: Collection[tuple[str, int]] = (),
        skip_unreadable: bool = False,
    ) -> None:
        self.sequences = list(sequences)
        for ls in self.sequences:
            if not ls.sequence.has_images:
                raise DataError(
                    "sequence has no images; training needs frames", field=ls.sequence.name
                )
        self.num_classes = int(num_classes)
        self.input_size = (int(input_size[0]), int(input_size[1]))
        self.sampler = sampler
        self.augment = augment
        self.max_objects = int(max_objects)
        if int(min_radius) < 0:
            raise DataError(f"must be >= 0, got {min_radius}", field="min_radius")
        self.min_radius = int(min_radius)
        if not 0.0 < float(min_overlap) < 1.0:
            raise DataError(
                f"must lie strictly between 0 and 1, got {min_overlap}", field="min_overlap"
            )
        self.min_overlap = float(min_overlap)
        self.seed = int(seed)
        self.reduced_decode = bool(reduced_decode) and augment.enabled
        lengths = np.array([ls.sequence.num_frames for ls in self.sequences], dtype=np.int64)
        # (M, 2) rows of (sequence index, 1-based frame), all frames of all sequences
        seq_idx = np.repeat(np.arange(len(lengths)), lengths)
        starts = np.repeat(np.cumsum(lengths) - lengths, lengths)
        index = np.stack([seq_idx, np.arange(lengths.sum()) - starts + 1], axis=1)
        # per sequence, the usable frames in order (all of them unless some are skipped)
        self._usable: list[np.ndarray | None] = [None] * len(self.sequences)
        by_name = {ls.sequence.name: i for i, ls in enumerate(self.sequences)}
        offsets = np.cumsum(lengths) - lengths  # the index row of each sequence's frame 1
        bad = np.zeros(len(index), bool)
        for name, frame in skip:
            s = by_name.get(name)
            if s is not None and 1 <= frame <= lengths[s]:
                bad[offsets[s] + frame - 1] = True
        if bad.any():
            for s in np.unique(seq_idx[bad]):
                rows = index[(seq_idx == s) & ~bad]
                self._usable[int(s)] = rows[:, 1]
            index = index[~bad]
            if not len(index):
                raise DataError("every frame of the split is bad (data.bad_frames=skip)")
        self.index = index
        self.skip_unreadable = bool(skip_unreadable)

    def __len__(self) -> int:
        return int(self.index.shape[0])

    def _rng(self, item: int, epoch: int = 0) -> np.random.Generator:
        # A pure function of (seed, epoch, item): the same draws in any worker, after a resume
        # and on any rank, so an interrupted run replays its epoch exactly.
        return np.random.default_rng([self.seed, epoch, item])

    def pair_frames(self, item: int, rng: np.random.Generator) -> tuple[int, int, int]:
        """(sequence index, previous frame, current frame) of an item."""
        s, t = (int(v) for v in self.index[item])
        n = self.sequences[s].sequence.num_frames
        p = int(self.sampler.previous(np.array([t]), n, rng)[0])
        usable = self._usable[s]
        if usable is not None:  # a skipped frame t-1: the next usable one (t at the latest)
            p = int(usable[np.searchsorted(usable, p)])
        return s, p, t

    def __getitem__(self, index: int | tuple[int, int]) -> dict:
        """Item ``index``, or ``(item, epoch)`` as :class:`EpochShuffle` yields (a new draw of
        the pair gap and the augmentation every epoch)."""
        item, epoch = (int(index[0]), int(index[1])) if isinstance(index, tuple) else (index, 0)
        if not self.skip_unreadable:
            return self._item(item, epoch)
        for k in range(len(self)):
            try:
                return self._item((item + k) % len(self), epoch)
            except DataError as exc:  # passed the setup check but does not decode
                warnings.warn(
                    DataWarning(f"{exc.one_line()}: skipped (data.bad_frames=skip)"), stacklevel=2
                )
        raise DataError("no frame of the split can be read (data.bad_frames=skip)")

    def _item(self, item: int, epoch: int) -> dict:
        rng = self._rng(item, epoch)
        s, p, t = self.pair_frames(item, rng)
        ls = self.sequences[s]
        # augment_pair's draws, before reading: the decode reduction depends on them
        first, second = sample_pair_params(self.augment, self.input_size, rng)
        reduce_t = self._reduction(ls, second)
        reduce_p = self._reduction(ls, first)
        # checked: decodable, not truncated, one frame size
        img_t = ls.sequence.read_frame(t, reduce=reduce_t)
        same = p == t and reduce_p == reduce_t
        img_p = img_t if same else ls.sequence.read_frame(p, reduce=reduce_p)
        frames = []
        for f, image, params, r in ((p, img_p, first, reduce_p), (t, img_t, second, reduce_t)):
            boxes, cls, ids = ls.frame_objects(f)
            ignore = ls.frame_ignore(f)
            if r > 1:  # r divides the frame size: original pixel x is decoded pixel x / r
                boxes = boxes / r
                ignore = None if ignore is None else ignore / r
            frame = augment_frame(image, boxes, ignore, self.input_size, params, self.augment)
            frames.append((frame, self._targets(frame, cls, ids)))
        (fp, tp), (ft, tt) = frames
        meta = {
            "sequence": s,
            "frame": t,
            "prev_frame": p,
            "num_objects": tt.num_objects,
            "truncated": tt.truncated,
        }
        return {"prev": _frame_dict(fp, tp), "cur": _frame_dict(ft, tt), "meta": meta}

    def _reduction(self, ls: LabelledSequence, params: AugmentParams) -> int:
        """The decode reduction of a frame of ``ls`` drawn with ``params`` (1: full size)."""
        size = ls.sequence.image_size
        if not self.reduced_decode or size is None:
            return 1
        from stcmot.data.io import decode_reduction

        h, w = self.input_size
        lb = letterbox_matrix(tuple(size), (w, h))  # original -> input pixels
        warp = random_matrix(params, (h, w))[:2, :2] @ lb[:, :2]
        # the largest stretch of the composed warp: how wide one original pixel becomes
        magnification = float(np.linalg.svd(warp, compute_uv=False)[0])
        return decode_reduction(tuple(size), magnification)

    def _targets(self, frame: AugmentedFrame, cls: np.ndarray, ids: np.ndarray) -> FrameTargets:
        return build_targets(
            frame.boxes,
            cls[frame.keep],
            ids[frame.keep],
            frame.ignore,
            num_classes=self.num_classes,
            input_size=output_size(self.augment, self.input_size),
            max_objects=self.max_objects,
            min_radius=self.min_radius,
            min_overlap=self.min_overlap,
        )


def _frame_dict(frame: AugmentedFrame, targets: FrameTargets) -> dict[str, torch.Tensor]:
    fields = asdict(targets)
    out = {"image": torch.from_numpy(to_tensor_layout(frame.image))}
    for key in FRAME_KEYS[1:]:
        out[key] = torch.from_numpy(np.ascontiguousarray(fields[key]))
    return out


def augment_config(section, *, train: bool) -> AugmentConfig:
    """An :class:`AugmentConfig` from a recipe's ``data.augment`` section (checked as the recipe
    is); ``train=False`` keeps the settings but turns the random draws off (letterbox only)."""
    import dataclasses

    from stcmot.config import instantiate

    config = section if isinstance(section, AugmentConfig) else instantiate(AugmentConfig, section)
    return config if train else dataclasses.replace(config, enabled=False)


class EpochShuffle(DistributedSampler):
    """Shuffled training order that is a pure function of ``(seed, epoch)``; yields
    ``(item, epoch)`` so that each item's random draws are too.

    A :class:`~torch.utils.data.distributed.DistributedSampler` (Lightning calls
    ``set_epoch`` on it and leaves it in place under DDP): each of ``num_replicas`` ranks gets
    its share. A resumed run therefore sees the same pairs, augmented the same way, as an
    uninterrupted one.
    """

    def __iter__(self):
        epoch = int(self.epoch)
        return ((int(i), epoch) for i in super().__iter__())
