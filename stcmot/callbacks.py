"""The Lightning callbacks and checkpoint IO of ``stcmot fit``, for any ``lightning.Trainer``.

``trainer = lightning.Trainer(callbacks=[SaveLast("run/last.ckpt"), EMA(0.999),
ValidationTracking("data/val", {"name": "bytetrack"}, categories=[1, 4])],
plugins=[AtomicCheckpointIO()])``: what :func:`stcmot.train.make_trainer` builds from a recipe.
Importing this module imports Lightning (``import stcmot`` does not).
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from lightning.fabric.plugins.io.torch_io import TorchCheckpointIO
from lightning.pytorch.callbacks import Checkpoint, WeightAveraging

from stcmot._io import atomic_write

__all__ = [
    "AtomicCheckpointIO",
    "SaveLast",
    "EMA",
    "ema_average",
    "ValidationTracking",
    "ValidationSummary",
    "LearningCheck",
]


class AtomicCheckpointIO(TorchCheckpointIO):
    """Lightning's ``TorchCheckpointIO``, writing each checkpoint to a temporary file in its
    own folder and renaming it into place: a kill mid-write never leaves a corrupt
    ``last.ckpt`` (Lightning's own writes go through the system temp folder and a move, which
    is a copy across file systems). Pass it as ``Trainer(plugins=[AtomicCheckpointIO()])``."""

    def save_checkpoint(self, checkpoint, path, storage_options=None) -> None:
        if storage_options is not None:
            raise TypeError("AtomicCheckpointIO.save_checkpoint takes no storage_options")
        from stcmot._io import os_error_behind

        try:
            with atomic_write(path, "wb") as fh:
                torch.save(checkpoint, fh)
        except RuntimeError as exc:  # torch's zip writer: "file write failed", no errno
            behind = os_error_behind(path, exc)
            if behind is None:
                raise
            raise behind from exc  # the previous checkpoint at ``path`` is intact


class SaveLast(Checkpoint):  # a Checkpoint: Lightning runs it after the other callbacks
    """Write ``path`` (``last.ckpt``) at the end of every training epoch.

    Lightning's ``ModelCheckpoint(save_last=True)`` writes ``last.ckpt`` only when it saves a
    top-k checkpoint, which with ``check_val_every_n_epoch > 1`` (or no validation split)
    can be never before the run ends: a killed run then has nothing to resume from.

    Args:
        path: the checkpoint file to (over)write.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)

    def on_train_epoch_end(self, trainer, pl_module) -> None:
        if not trainer.sanity_checking and not trainer.fast_dev_run:
            trainer.save_checkpoint(self.path, weights_only=False)  # a full, resumable one


def ema_average(decay: float):
    """The ``multi_avg_fn`` of ``torch.optim.swa_utils.AveragedModel`` for a weight EMA.

    After ``n`` updates the average moves towards the weights by ``1 - d``, with
    ``d = min(decay, (1 + n) / (10 + n))``: it forgets the random initial weights within the
    first few dozen steps instead of about ``1 / (1 - decay)``. Integer buffers (BatchNorm's
    step counter) take the current value. The averaged model calls it once per device and
    dtype group, so the update count is read once per step (no per-tensor device sync).
    """

    def average(avgs: list, currents: list, count: torch.Tensor) -> None:
        if not avgs[0].is_floating_point():
            for a, c in zip(avgs, currents, strict=True):
                a.copy_(c)
            return
        n = float(count)
        weight = 1.0 - min(decay, (1.0 + n) / (10.0 + n))
        for a, c in zip(avgs, currents, strict=True):
            a.lerp_(c, weight)

    return average


class EMA(WeightAveraging):
    """Lightning's ``WeightAveraging`` with :func:`ema_average` (the recipe's ``optim.ema_decay``).

    The average is updated after each optimizer step; buffers (BatchNorm statistics) are
    averaged too. Lightning swaps the averaged weights in for validation, saves them as the
    checkpoint's ``state_dict`` (the training weights go to ``current_model_state``, so
    ``--resume`` continues exactly) and leaves them in the module when training ends.

    Args:
        decay: the EMA decay per optimizer step, in (0, 1).
    """

    def __init__(self, decay: float) -> None:
        super().__init__(multi_avg_fn=ema_average(float(decay)))
        self.decay = float(decay)

    def setup(self, trainer, pl_module, stage: str) -> None:
        # Lightning sets callbacks up before the strategy moves the module to its device,
        # so the average would stay on the CPU: keep it on the device that trains
        if self._device is None:
            self._device = trainer.strategy.root_device
        super().setup(trainer, pl_module, stage)


class ValidationTracking(L.Callback):
    """Track the validation sequences with the module's network and log ``val/MOTA``,
    ``val/IDF1`` and ``val/IDSW``, in memory: the numbers of ``stcmot track`` then
    ``stcmot eval`` on the same split (:func:`stcmot.track.track_and_evaluate`). With several
    processes each tracks its share of the sequences and every rank logs the whole split's
    scores (a checkpoint can monitor them).

    Args:
        root: the validation data set root (images and GT).
        tracker: the tracker's recipe section, ``{"name": "bytetrack", ...}``.
        protocol: the evaluation protocol (``visdrone``, ``uavdt``, ``mot``, ``motmetrics``).
        categories: class index -> the data set category written for it
            (:func:`stcmot.track.categories_of`).
        sequences: only these sequences (all when None).
        every_n_epochs: track after every n-th epoch and after the last; 0: after the last
            only.
        bad_frames: ``skip``: bad frames are tracked through without detections
            (``data.bad_frames``).
    """

    def __init__(
        self,
        root: str | os.PathLike,
        tracker: Mapping[str, Any],
        protocol: str = "visdrone",
        *,
        categories: Sequence[int],
        sequences: Sequence[str] | None = None,
        every_n_epochs: int = 0,
        bad_frames: str = "error",
    ) -> None:
        if every_n_epochs < 0:
            raise ValueError(f"every_n_epochs must be >= 0, got {every_n_epochs}")
        self.root = Path(root)
        self.tracker = dict(tracker)
        self.protocol = protocol
        self.categories = np.asarray(categories, dtype=np.int64)
        self.sequences = None if sequences is None else list(sequences)
        self.every_n_epochs = int(every_n_epochs)
        self.bad_frames = bad_frames

    @classmethod
    def from_recipe(cls, recipe: Mapping[str, Any]) -> ValidationTracking:
        """From a resolved recipe: ``data.val``, ``data.val_sequences``, ``data.classes``,
        ``tracker``, ``eval.protocol`` and ``eval.track_every_n_epochs``."""
        from stcmot.track import categories_of

        data, ev = recipe["data"], recipe["eval"]
        return cls(
            data["val"],
            recipe["tracker"],
            ev["protocol"],
            categories=categories_of(recipe),
            sequences=data.get("val_sequences"),
            every_n_epochs=int(ev["track_every_n_epochs"]),
            bad_frames=data.get("bad_frames", "error"),
        )

    def _due(self, epoch: int, last: int) -> bool:
        every = self.every_n_epochs
        return epoch == last if every == 0 else (epoch + 1) % every == 0 or epoch == last

    def on_validation_epoch_end(self, trainer, pl_module) -> None:
        due = self._due(trainer.current_epoch, trainer.max_epochs - 1)
        if trainer.sanity_checking or not due:
            return
        from stcmot.track import track_and_evaluate

        # several processes: each tracks its share of the sequences, all score the whole set
        share = (trainer.global_rank, trainer.world_size) if trainer.world_size > 1 else None

        net = pl_module.net
        was_training = net.training
        net.eval()
        try:
            with warnings.catch_warnings():
                # the evaluator's notes (a sequence with no tracks yet, ...): result.warnings
                warnings.simplefilter("ignore", UserWarning)
                result = track_and_evaluate(
                    net,
                    self.root,
                    self.tracker,
                    self.protocol,
                    categories=self.categories,
                    sequences=self.sequences,
                    share=share,
                    bad_frames=self.bad_frames,
                )
        finally:
            net.train(was_training)
        o = result.overall
        values = {"val/MOTA": o.mota, "val/IDF1": o.idf1, "val/IDSW": float(o.idsw)}
        # the same numbers on every rank (so a checkpoint can monitor them there too)
        pl_module.log_dict(
            {k: float(v) for k, v in values.items() if v is not None}, sync_dist=share is not None
        )


class ValidateLastEpoch(L.Callback):
    """Validate after the last epoch of every fit, however short.

    A recipe that validates every n epochs (``trainer.check_val_every_n_epoch``) would end a
    run of fewer epochs, or of a number that n does not divide, without a validation: no
    validation line, no best checkpoint, no :class:`LearningCheck` verdict. This turns the
    last epoch into a validated one; the other epochs keep the recipe's rhythm.
    """

    def on_train_epoch_start(self, trainer, pl_module) -> None:
        every, last = trainer.check_val_every_n_epoch, trainer.max_epochs
        if not every or last is None or last < 1:  # every step-based or endless run: as set
            return
        if trainer.current_epoch == last - 1 and last % every:
            trainer.check_val_every_n_epoch = 1


class ValidationSummary(L.Callback):
    """One line on stderr after each validation: the detection scores and, when the
    sequences were tracked, MOTA / IDF1 (the same numbers as ``metrics.csv``).

    It runs at ``on_validation_end``, after the module and :class:`ValidationTracking` have
    logged; rank zero only.
    """

    KEYS = (
        ("val/precision", "precision", 100.0, "%"),
        ("val/recall", "recall", 100.0, "%"),
        ("val/f1", "F1", 100.0, "%"),
        ("val/mAP_50", "mAP50", 100.0, "%"),
        ("val/MOTA", "MOTA", 1.0, "%"),
        ("val/IDF1", "IDF1", 1.0, "%"),
    )

    def __init__(self) -> None:
        self.lines: list[str] = []  # what was printed (for tests and notebooks)

    def on_validation_end(self, trainer, pl_module) -> None:  # every val/* logged by now
        if trainer.sanity_checking or not trainer.is_global_zero:
            return
        metrics = trainer.callback_metrics
        parts = []
        for key, label, scale, unit in self.KEYS:
            if key in metrics:
                parts.append(f"{label} {float(metrics[key]) * scale:.1f} {unit}")
        if parts:
            line = f"stcmot: epoch {trainer.current_epoch} validation: {', '.join(parts)}"
            self.lines.append(line)
            import sys

            bar = trainer.progress_bar_callback
            if bar is not None and getattr(bar, "is_enabled", False):
                bar.print(line, file=sys.stderr)  # on its own line, above the bar
            else:
                print(line, file=sys.stderr, flush=True)


class LearningCheck(L.Callback):
    """Say so, in one warning line, when a fit is not learning to detect.

    Checked after each validation (and at the end of a fit that never validated):

    - **F1 at 0**: the validation detection F1 (``val/f1``) is 0, no detection above the
      validation threshold matched a box;
    - **a flat heatmap loss**: the mean ``train/hm`` since the previous check is at least
      ``plateau`` (85 %) of its mean over the first ``first_steps`` training batches, while
      the validation F1 (if any) is below 5 %. (The reference holds the first steps' fast
      drop, when the network learns the background prior; after it a network that learns
      keeps falling, 3.1 to 1.4 within the synthetic recipe's first epoch, while one that
      detects nothing stays near the reference: 2.98 against 3.16 in the bf16 failure of
      issue 24.)

    The warning is a :class:`~stcmot.errors.TrainingWarning` (``stcmot: warning:`` at the CLI)
    naming the numbers and docs/troubleshooting.md, "A fit that does not learn". It is given
    once when first found, and at the end of the fit again if the last check still finds it
    (also in a resumed run). Its state (the first steps' values) is saved in checkpoints, so a
    resumed run compares with the same start. Batches skipped for a non-finite loss are not
    counted. Rank zero only.

    Args:
        first_steps: training steps whose mean heatmap loss is the reference.
        plateau: the share of that reference at or above which the loss counts as flat.
    """

    DOC = "docs/troubleshooting.md, 'A fit that does not learn'"

    def __init__(self, first_steps: int = 50, plateau: float = 0.85) -> None:
        self.first_steps = int(first_steps)
        self.plateau = float(plateau)
        self.first: list = []  # train/hm of the first steps (floats, or 0-d tensors until read)
        self.since: list = []  # train/hm after them, since the previous check
        self.since_epoch = 0  # the first epoch of ``since``
        self.warned = False  # given in this run or the one it resumes
        self.last_message: str | None = None
        self.checks = 0
        self.printed_at = -1  # the check whose warning this process printed

    def state_dict(self) -> dict[str, Any]:
        return {"first": _values(self.first), "warned": self.warned}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.first = [float(v) for v in state_dict.get("first", [])]
        self.warned = bool(state_dict.get("warned", False))

    def on_train_epoch_start(self, trainer, pl_module) -> None:
        if not self.since:
            self.since_epoch = trainer.current_epoch

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        value = trainer.callback_metrics.get("train/hm")
        if value is None or outputs is None:  # None: a batch skipped (optim.nonfinite=skip)
            return
        # kept as a tensor: reading it here would synchronise a GPU every step
        value = value.detach() if isinstance(value, torch.Tensor) else float(value)
        (self.first if len(self.first) < self.first_steps else self.since).append(value)

    def message(self, epoch: int, f1: float | None) -> str | None:
        """The warning for the state after ``epoch`` (validation F1 ``f1`` or None), or None."""
        facts = []
        if f1 is not None and f1 <= 0.0:
            facts.append(f"validation F1 is 0.0 % after epoch {epoch}")
        first, since = _values(self.first), _values(self.since)
        if len(first) == self.first_steps and since and (f1 is None or f1 < 0.05):
            start, now = float(np.mean(first)), float(np.mean(since))
            if now >= self.plateau * start:
                epochs = (
                    f"epoch {epoch}"
                    if self.since_epoch >= epoch
                    else f"epochs {self.since_epoch}-{epoch}"
                )
                facts.append(
                    f"train/hm is {now:.2f} over {epochs}, {100 * now / start:.0f} % of its "
                    f"{start:.2f} in the first {self.first_steps} steps"
                )
        if not facts:
            return None
        return (
            f"the network is not learning to detect: {'; '.join(facts)}. Train longer if the "
            "run is short; else try trainer.precision=32-true, another optim.lr or a larger "
            f"data.batch_size, and check the labels ({self.DOC})"
        )

    def _check(self, trainer, f1: float | None, epoch: int | None = None) -> None:
        self.checks += 1
        epoch = trainer.current_epoch if epoch is None else epoch
        self.last_message = self.message(epoch, f1)
        self.since = []
        if self.last_message and not self.warned and trainer.is_global_zero:
            from stcmot.errors import TrainingWarning

            self.warned, self.printed_at = True, self.checks
            warnings.warn(self.last_message, TrainingWarning, stacklevel=2)

    def on_validation_end(self, trainer, pl_module) -> None:
        if trainer.sanity_checking:
            return
        f1 = trainer.callback_metrics.get("val/f1")
        self._check(trainer, None if f1 is None else float(f1))

    def on_train_end(self, trainer, pl_module) -> None:
        if self.checks == 0:  # never validated: the heatmap loss alone
            # the epoch counter has moved past the last finished epoch by now
            self._check(trainer, None, max(trainer.current_epoch - 1, self.since_epoch))
        # still not learning at the last check, and that is not the line just printed (a
        # warning of an earlier check, or of the run this one resumes)
        if self.last_message and self.printed_at != self.checks and trainer.is_global_zero:
            from stcmot.errors import TrainingWarning

            warnings.warn(
                f"at the end of the fit, {self.last_message}", TrainingWarning, stacklevel=2
            )


def _values(values: list) -> list[float]:
    """The finite floats of a list of floats and 0-d tensors (one device read for all)."""
    if not values:
        return []
    tensors = [v for v in values if isinstance(v, torch.Tensor)]
    read = torch.stack(tensors).float().cpu().tolist() if tensors else []
    it = iter(read)
    out = [next(it) if isinstance(v, torch.Tensor) else float(v) for v in values]
    return [v for v in out if np.isfinite(v)]
