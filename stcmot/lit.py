"""The LightningModule: the network, its loss, optimizer and schedule, metrics and logging."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import lightning as L
import torch

from stcmot._hardware import resolve_channels_last
from stcmot.errors import StcmotError
from stcmot.losses import STCMOTLoss
from stcmot.metrics import MAP_DETECTIONS, DetectionF1, mean_average_precision
from stcmot.models.network import build_network
from stcmot.optim import OptimConfig, build_optimizer


def target_boxes(frame: Mapping[str, torch.Tensor], stride: int = 4) -> list[torch.Tensor]:
    """Per image, the (n, 5) ``x1, y1, x2, y2, class`` ground truth in input pixels from targets."""
    w_map = frame["hm"].shape[-1]
    out = []
    for ind, wh, reg, cls, mask in zip(
        frame["ind"], frame["wh"], frame["reg"], frame["cls"], frame["mask"], strict=True
    ):
        m = mask.bool()
        cx = (ind[m] % w_map).float() + reg[m, 0]
        cy = torch.div(ind[m], w_map, rounding_mode="floor").float() + reg[m, 1]
        half = wh[m] / 2
        boxes = (
            torch.stack([cx - half[:, 0], cy - half[:, 1], cx + half[:, 0], cy + half[:, 1]], 1)
            * stride
        )
        out.append(torch.cat([boxes, cls[m, None].float()], 1))
    return out


class STCMOTModule(L.LightningModule):
    """STCMOT training as Lightning expects it: any network, the STCMOT loss, the optimiser.

    A recipe-free use::

        net = STCMOTNet(backbone, det, reid, tebm=tebm, tdrm=tdrm)
        module = STCMOTModule(net, num_ids=dm.num_ids, lr=2e-3, lr_steps=(10,))
        lightning.Trainer(max_epochs=12).fit(module, datamodule=dm)

    Args:
        net: the two-frame network (:class:`~stcmot.models.network.STCMOTNet`).
        num_ids: identities per class of the training split (sizes the ReID classifiers;
            :attr:`PairDataModule.num_ids <stcmot.data.datamodule.PairDataModule.num_ids>`).
        optim: :class:`~stcmot.optim.OptimConfig` (or a mapping of its fields).
        loss: keyword arguments of :class:`~stcmot.losses.STCMOTLoss` (term weights, ...).
        channels_last: run the network on NHWC tensors (a speed option, same numbers).
        val_threshold: score threshold of the validation precision / recall / F1.
        reid_dim: the embedding width D (default: ``net.reid.dim``).
        recipe: the resolved recipe this module was built from, if any (stored in every
            checkpoint, so that :func:`stcmot.load_model` rebuilds the network through the
            registries); :meth:`from_recipe` sets it.
        describe: store a description of ``net`` in the checkpoints (each slot's registry
            spec, or its class and constructor arguments), from which :func:`stcmot.load_model`
            rebuilds it; on when there is no recipe or the network is not the recipe's. A
            network that cannot be described is refused here, not when it is loaded.
        **optim_fields: :class:`~stcmot.optim.OptimConfig` fields given one by one
            (``lr=...``), applied over ``optim``.
    """

    def __init__(
        self,
        net: torch.nn.Module,
        num_ids: Sequence[int],
        *,
        optim: OptimConfig | Mapping[str, Any] | None = None,
        loss: Mapping[str, Any] | None = None,
        channels_last: bool = False,
        val_threshold: float = 0.4,
        reid_dim: int | None = None,
        recipe: Mapping[str, Any] | None = None,
        describe: bool = False,
        **optim_fields: Any,
    ) -> None:
        super().__init__()
        optim = _optim_config(optim, optim_fields)
        loss = dict(loss or {})
        dim = reid_dim if reid_dim is not None else getattr(getattr(net, "reid", None), "dim", None)
        if dim is None:
            raise StcmotError(
                f"{type(net).__name__} has no reid head with a dim: STCMOTModule trains an "
                "STCMOTNet (backbone, det, reid, tebm, tdrm); pass reid_dim= for a ReID head "
                "without a dim attribute"
            )
        hparams: dict[str, Any] = {"num_ids": [int(n) for n in num_ids]}
        if recipe is not None:
            hparams["recipe"] = dict(recipe)  # what load_model rebuilds the network from
        if describe or recipe is None:  # a network composed in Python: its slots, checked now
            from stcmot.imports import imported
            from stcmot.models.composition import describe_network

            hparams["network"] = describe_network(net)
            hparams["imports"] = imported()
        hparams.update(
            optim={
                k: list(v) if isinstance(v, tuple) else v
                for k, v in dataclasses.asdict(optim).items()
            },
            loss=loss,
            channels_last=bool(channels_last),
            val_threshold=float(val_threshold),
        )
        self.save_hyperparameters(hparams)
        self.net = net
        self.loss = STCMOTLoss(num_ids, int(dim), **loss)
        self.optim = optim
        self.channels_last = bool(channels_last)
        self.val_threshold = float(val_threshold)  # official high-score band 0.4
        self.val_detection = DetectionF1(threshold=self.val_threshold)
        self.val_map = mean_average_precision()

    @classmethod
    def from_recipe(
        cls, recipe: Any, num_ids: Sequence[int], net=None, *, describe: bool = False
    ) -> STCMOTModule:
        """The module of a resolved recipe (a DictConfig or plain mapping): its network (built
        through the registries unless ``net`` is given; ``describe=True`` when that network is
        not the recipe's own, so that checkpoints describe it), loss, optimiser and layout."""
        from stcmot.config import instantiate
        from stcmot.models.config import ModelConfig

        if type(recipe).__module__.startswith("omegaconf"):
            from omegaconf import OmegaConf

            recipe = OmegaConf.to_container(recipe, resolve=True)
        model = instantiate(ModelConfig, recipe["model"], "model")
        if net is None:
            net = build_network(recipe["model"], recipe["data"]["input_size"])
        return cls(
            net,
            num_ids,
            optim=instantiate(OptimConfig, recipe["optim"], "optim"),
            loss=model.loss,
            channels_last=resolve_channels_last(recipe["model"], recipe.get("trainer") or {}),
            reid_dim=model.reid_dim,
            recipe=recipe,
            describe=describe,
        )

    def forward(self, prev_images, cur_images):
        return self.net(prev_images, cur_images)

    def setup(self, stage: str) -> None:
        if self.channels_last:  # parameters keep the layout when a checkpoint is loaded
            self.net.to(memory_format=torch.channels_last)

    def _images(self, frame) -> torch.Tensor:
        image = frame["image"]
        return image.contiguous(memory_format=torch.channels_last) if self.channels_last else image

    def _step(self, batch, with_id: bool, training: bool = False):
        # training: the box branches only at the object centres the loss reads (the same
        # values and gradients, about a tenth less work per step); validation decodes maps
        box_at = batch["cur"]["ind"] if training else None
        prev_out, cur_out = self.net(
            self._images(batch["prev"]), self._images(batch["cur"]), box_at=box_at
        )
        loss, terms = self.loss(prev_out, cur_out, batch, with_id=with_id)
        return loss, terms, cur_out

    def training_step(self, batch, batch_idx: int):
        loss, terms, _ = self._step(batch, with_id=True, training=True)
        if not torch.isfinite(loss):
            bad = [k for k, v in terms.items() if not torch.isfinite(v)]
            where = f"epoch {self.current_epoch} step {self.global_step} (terms: {', '.join(bad) or 'loss'})"
            if self.optim.nonfinite == "skip":
                import warnings

                warnings.warn(
                    f"non-finite loss at {where}: batch skipped (optim.nonfinite=skip)",
                    stacklevel=2,
                )
                self.log("train/skipped_batches", 1.0, reduce_fx="sum", batch_size=1)
                return None  # Lightning skips the optimizer step
            raise StcmotError(
                f"non-finite loss at {where}; lower optim.lr or check the data, "
                "or set optim.nonfinite=skip to skip such batches"
            )
        b = batch["cur"]["image"].shape[0]
        self.log_dict({f"train/{k}": v for k, v in terms.items()}, batch_size=b)
        self.log("loss", terms["loss"], prog_bar=True, logger=False, batch_size=b)
        return loss

    def validation_step(self, batch, batch_idx: int):
        loss, terms, cur_out = self._step(batch, with_id=False)
        b = batch["cur"]["image"].shape[0]
        self.log_dict(
            {f"val/{k}": v for k, v in terms.items() if k != "id"}, batch_size=b, sync_dist=True
        )
        out = self.net.decode_maps(cur_out, with_embeddings=False)
        gt = target_boxes(batch["cur"])
        self.val_detection.update(out.boxes, out.scores, out.classes, gt)
        n = MAP_DETECTIONS  # the decode sorts by score: the best n of each image
        self.val_map.update(
            [
                {"boxes": b[:n].float(), "scores": s[:n].float(), "labels": c[:n]}
                for b, s, c in zip(out.boxes, out.scores, out.classes, strict=True)
            ],
            [{"boxes": g[:, :4], "labels": g[:, 4].long()} for g in gt],
        )

    def on_validation_epoch_end(self) -> None:
        # torchmetrics' compute() gathers every rank's states: the values are global and equal
        # on all ranks (sync_dist averages equal numbers, and tells Lightning they are synced)
        scores = self.val_detection.compute()
        self.log_dict({f"val/{k}": v for k, v in scores.items()}, sync_dist=True)
        self.val_detection.reset()
        ap = self.val_map.compute()
        metrics = {"val/mAP": ap["map"], "val/mAP_50": ap["map_50"]}
        classes = ap.get("classes")
        if classes is not None and ap["map_per_class"].numel() == classes.numel():
            for c, value in zip(classes.reshape(-1), ap["map_per_class"].reshape(-1), strict=True):
                metrics[f"val/AP_class{int(c)}"] = value
        self.log_dict({k: v.float() for k, v in metrics.items()}, sync_dist=True)
        self.val_map.reset()

    def configure_optimizers(self):
        groups = [{"params": self.net.parameters()}, {"params": self.loss.parameters()}]
        opt, sched = build_optimizer(self.optim, groups)
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "epoch"}}


def _optim_config(optim, fields: Mapping[str, Any]) -> OptimConfig:
    """An :class:`OptimConfig` from a config, a mapping or None, with ``fields`` over it."""
    if optim is None:
        optim = OptimConfig()
    elif not isinstance(optim, OptimConfig):
        optim = OptimConfig(**dict(optim))
    if fields:
        known = {f.name for f in dataclasses.fields(OptimConfig)}
        unknown = sorted(set(fields) - known)
        if unknown:
            raise StcmotError(
                f"STCMOTModule got unknown argument(s) {', '.join(unknown)} (the optimiser "
                f"settings are {', '.join(sorted(known))})"
            )
        optim = dataclasses.replace(optim, **fields)
    return optim
