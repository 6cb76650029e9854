"""``stcmot fit | validate | test``: compose recipe, DataModule, LightningModule and Trainer."""

from __future__ import annotations

import contextlib
import dataclasses
import os
import shutil
import sys
from pathlib import Path
from typing import Any

from stcmot._hardware import resolve_precision
from stcmot.errors import StcmotError

RUN_DIR_ENV = "STCMOT_RUN_DIR"  # DDP children reuse the run folder rank 0 created


def _container(cfg) -> dict:
    from omegaconf import OmegaConf

    return OmegaConf.to_container(cfg, resolve=True)


def _resume_paths(resume: str | os.PathLike) -> tuple[Path, Path]:
    """(run folder, checkpoint) from ``--resume RUN_DIR`` or ``--resume path/to/last.ckpt``."""
    path = Path(resume)
    if path.is_dir():
        ckpt = path / "checkpoints" / "last.ckpt"
        run_dir = path
    else:
        ckpt, run_dir = path, path.parent.parent
    if not ckpt.is_file():
        raise StcmotError("nothing to resume: no checkpoint", file=ckpt)
    return run_dir, ckpt


def _validation_tracking(cfg):
    """The recipe's :class:`~stcmot.callbacks.ValidationTracking`, or None when it has no
    validation split, ``eval.track_every_n_epochs`` is negative or no tracker is registered."""
    if int(cfg.eval.track_every_n_epochs) < 0 or not cfg.data.val:
        return None
    from stcmot.trackers import TRACKERS

    if not TRACKERS.list():
        return None
    from stcmot.callbacks import ValidationTracking

    return ValidationTracking.from_recipe(_container(cfg))


def _is_checkpoint_io(plugin) -> bool:
    from lightning.fabric.plugins.io.checkpoint_io import CheckpointIO

    return isinstance(plugin, CheckpointIO)


@contextlib.contextmanager
def out_of_memory_hint(cfg, stage: str):
    """Turn an accelerator out-of-memory error into a one-line :class:`StcmotError` that says
    what was being run and which recipe keys lower the memory (the user's fix)."""
    import torch

    try:
        yield
    except torch.OutOfMemoryError as exc:
        data, trainer = cfg.data, cfg.trainer
        h, w = data.input_size
        batch = data.batch_size if stage == "fit" else (data.val_batch_size or data.batch_size)
        precision = trainer.get("precision", "32")
        if precision == "auto":  # say what it was on this machine
            from stcmot._hardware import resolve_precision

            precision = f"auto ({resolve_precision(_container(trainer))})"
        first = " ".join(str(exc).split())[:120]
        raise StcmotError(
            f"out of accelerator memory in {stage} at data.batch_size={batch} (per device), "
            f"data.input_size=[{h}, {w}], trainer.precision={precision} ({first}); lower "
            f"data.batch_size (data.val_batch_size for validation) or data.input_size, use "
            f"trainer.precision=16-mixed or bf16-mixed, or keep the batch with "
            f"trainer.accumulate_grad_batches",
            field="data.batch_size",
        ) from None


@contextlib.contextmanager
def lightning_refusals(trainer, stage: str):
    """Turn a setting Lightning refuses only once ``fit`` or ``validate`` has begun (for
    example ``trainer.val_check_interval`` above the epoch's batches) into a one-line
    :class:`StcmotError` naming ``trainer``. Only ``ValueError`` and Lightning's
    ``MisconfigurationException`` raised by Lightning's own code before the first training
    step count: an error from stcmot, torch or the user's code, or one after training began,
    stays what it is."""
    from lightning.fabric.utilities.exceptions import MisconfigurationException

    try:
        yield
    except (ValueError, MisconfigurationException) as exc:
        tb = exc.__traceback__
        while tb.tb_next is not None:  # the frame that raised it
            tb = tb.tb_next
        where = Path(tb.tb_frame.f_code.co_filename).parts
        if "lightning" not in where or "stcmot" in where or trainer.global_step > 0:
            raise
        raise _refused(exc, f" when {stage} began") from exc


def _refused(exc: Exception, when: str = "") -> StcmotError:
    """The one line for settings Lightning refused (its message on one line)."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return StcmotError(f"Lightning refused these settings{when}: {text}", field="trainer")


def make_trainer(cfg, run_dir: Path, fitting: bool = False, extra_callbacks=(), **overrides: Any):
    """``lightning.Trainer(**cfg.trainer)`` with stcmot's callbacks and logger in ``run_dir``
    (``fitting``: the training-only ones too, the weight average of ``optim.ema_decay``), and
    ``extra_callbacks`` after them."""
    import lightning as L
    from lightning.pytorch.callbacks import (
        LearningRateMonitor,
        ModelCheckpoint,
        RichProgressBar,
        TQDMProgressBar,
    )

    from stcmot._framework import quiet
    from stcmot.callbacks import (
        EMA,
        AtomicCheckpointIO,
        LearningCheck,
        SaveLast,
        ValidateLastEpoch,
        ValidationSummary,
    )

    quiet()

    cb = cfg.callbacks
    ck = cb.checkpoint
    # a validation metric can only be monitored when there is a validation split
    monitor = ck.monitor if (cfg.data.val and ck.monitor) else None
    callbacks = [
        ModelCheckpoint(
            dirpath=run_dir / "checkpoints",
            monitor=monitor,
            mode=ck.mode,
            save_last=False,  # SaveLast below: after every epoch, validated or not
            save_top_k=ck.save_top_k if monitor else 1,
            every_n_epochs=ck.every_n_epochs,
        )
    ]
    if ck.save_last:
        callbacks.append(SaveLast(run_dir / "checkpoints" / "last.ckpt"))
    if cb.progress_bar == "rich":
        callbacks.append(RichProgressBar())
    elif cb.progress_bar == "tqdm":
        callbacks.append(TQDMProgressBar())
    logger: Any = False
    if cfg.logger == "csv":
        from lightning.pytorch.loggers import CSVLogger

        logger = CSVLogger(run_dir, name="logs")  # logs/version_N: a resumed run adds a version
    elif cfg.logger == "tensorboard":
        from lightning.pytorch.loggers import TensorBoardLogger

        try:
            import tensorboard  # noqa: F401
        except ImportError:
            try:
                import tensorboardX  # noqa: F401
            except ImportError:
                raise StcmotError(
                    "logger: tensorboard needs the tensorboard package (pip install tensorboard); "
                    "or use logger=csv",
                    field="logger",
                ) from None

        logger = TensorBoardLogger(run_dir, name="logs")
    if logger and cb.lr_monitor:
        callbacks.append(LearningRateMonitor(logging_interval="epoch"))
    tracking = _validation_tracking(cfg)
    if tracking is not None:
        callbacks.append(tracking)
    callbacks.append(ValidationSummary())  # one line per validation on stderr
    if fitting:  # one warning line when the network is not learning to detect
        callbacks.append(LearningCheck())
        callbacks.append(ValidateLastEpoch())  # however short the run
    if fitting and cfg.optim.get("ema_decay"):
        # after the tracking callback: its validation tracking runs with the averaged weights,
        # which this one swaps out again at the end of the validation epoch
        callbacks.append(EMA(float(cfg.optim.ema_decay)))
    callbacks += list(extra_callbacks)
    trainer_cfg = _container(cfg)["trainer"]
    said = None
    if "precision" in trainer_cfg:  # stcmot's "auto": the fast one on this machine
        chosen = resolve_precision(trainer_cfg)
        if trainer_cfg["precision"] == "auto":
            said = f"trainer.precision auto: {chosen} on this machine"
        trainer_cfg["precision"] = chosen
    # the training line says the network's size; trainer.enable_model_summary=true shows
    # Lightning's table of modules
    trainer_cfg.setdefault("enable_model_summary", False)
    plugins = trainer_cfg.pop("plugins", None) or []
    plugins = list(plugins) if isinstance(plugins, (list, tuple)) else [plugins]
    if not any(_is_checkpoint_io(p) for p in plugins):
        plugins.append(AtomicCheckpointIO())
    kwargs = {
        **trainer_cfg,
        "plugins": plugins,
        "default_root_dir": str(run_dir),
        "callbacks": callbacks,
        "logger": logger,
        "enable_progress_bar": cb.progress_bar != "none",
        **overrides,
    }
    from lightning.fabric.utilities.exceptions import MisconfigurationException

    try:
        trainer = L.Trainer(**kwargs)
    except (ValueError, TypeError, ImportError, MisconfigurationException) as exc:
        # a combination of trainer.* values Lightning refuses (the types were checked), or an
        # accelerator whose package is not installed (tpu without torch_xla)
        raise _refused(exc) from exc
    _find_unused_parameters(trainer.strategy)
    if said:  # once the settings are accepted
        from lightning.pytorch.utilities import rank_zero_info

        rank_zero_info(said)
    return trainer


def _find_unused_parameters(strategy) -> None:
    """Let DDP look for the parameters a step did not use, whichever way it was chosen
    (``strategy: ddp``, ``ddp_spawn``, or ``auto`` with several devices): a batch trains only
    the ReID classifiers of the classes it holds, so without it the first batch that lacks a
    class stops the fit. An explicit ``ddp_find_unused_parameters_false`` is kept."""
    from lightning.pytorch.strategies import DDPStrategy

    if isinstance(strategy, DDPStrategy):
        strategy._ddp_kwargs.setdefault("find_unused_parameters", True)


def _device_name(trainer) -> str:
    """``cpu``, ``cuda:0``, or ``2 x cuda`` for a fit over several devices."""
    try:
        device = trainer.strategy.root_device
    except Exception:  # an accelerator Lightning cannot name before it starts
        return str(type(trainer.accelerator).__name__).replace("Accelerator", "").lower()
    n = int(getattr(trainer, "num_devices", 1) or 1)
    return f"{n} x {device.type}" if n > 1 else str(device)


def fit(
    cfg=None,
    *,
    resume: str | None = None,
    name: str | None = None,
    init: str | None = None,
    overrides=(),
    net=None,
    module=None,
    callbacks=(),
    trust: bool = False,
) -> Path:
    """Train a recipe; returns the run folder (``runs/fit/<name>``).

    The recipe gives the data, the trainer, the run folder and, unless ``net`` or ``module``
    is given, the network: a network or a whole :class:`~stcmot.lit.STCMOTModule` composed in
    Python trains the same way, and its checkpoints describe it so that
    :func:`stcmot.load_model` (and ``fit --resume``) rebuild it.

    Args:
        cfg: the loaded recipe (ignored when resuming: the run's own ``config.yaml`` is used).
        net: a built network (an :class:`~stcmot.models.network.STCMOTNet`) to train instead
            of the recipe's ``model`` (the recipe's loss and optimiser settings still apply).
        module: a built :class:`~stcmot.lit.STCMOTModule` to train as it is (its ``num_ids``
            must be the training split's).
        resume: a run folder or checkpoint to continue exactly (optimizer, schedule, epoch).
        name: run name (default: the recipe's).
        init: a checkpoint whose network weights start the training (an stcmot checkpoint).
        overrides: with ``resume``, ``key=value`` changes to the run's recipe (for example a
            larger ``trainer.max_epochs`` to extend a finished run); saved into its config.yaml.
        callbacks: Lightning callbacks to add to stcmot's (a timer, your own logging, ...).
        trust: load checkpoint and weights files (``resume``, ``init``, ``model.weights``,
            backbone weights) that need full unpickling, which runs any code they carry.
    """
    from stcmot.checkpoints import trusted

    with trusted(trust):
        return _fit(cfg, resume, name, init, overrides, net, module, callbacks)


def _fit(cfg, resume, name, init, overrides, net, module, callbacks) -> Path:
    import lightning as L

    from stcmot.config import TRAINING_PLUGINS, load_recipe
    from stcmot.data.datamodule import PairDataModule
    from stcmot.lit import STCMOTModule
    from stcmot.runs import start_run

    ckpt_path = None
    if resume:
        run_dir, ckpt_path = _resume_paths(resume)
        from stcmot.checkpoints import read_training_checkpoint

        read_training_checkpoint(ckpt_path)  # one loading path: a bad file is one clean line
        cfg = load_recipe(run_dir / "config.yaml", overrides, plugins=TRAINING_PLUGINS)
        if overrides:
            _check_resume_keeps_ema(run_dir / "config.yaml", cfg)
            from stcmot.config import save_recipe

            save_recipe(cfg, run_dir / "config.yaml")
    elif os.environ.get(RUN_DIR_ENV) and os.environ.get("LOCAL_RANK", "0") != "0":
        run_dir = Path(os.environ[RUN_DIR_ENV])  # a DDP child process: rank 0 made the folder
    else:
        run_dir = None
    if cfg is None:
        raise StcmotError("fit needs a recipe (--recipe) or a run to resume (--resume)")
    if run_dir is None:  # before the data and the network: a run folder can be made there
        from stcmot._io import check_output_dir

        check_output_dir(cfg.run.root, what="run.root")
    L.seed_everything(int(cfg.seed), workers=True, verbose=False)
    from stcmot.models.network import build_network

    recipe = _container(cfg)
    composed = net is not None or module is not None
    if ckpt_path is not None and not composed:
        from stcmot.checkpoints import read_training_checkpoint

        described = read_training_checkpoint(ckpt_path)["hyper_parameters"].get("network")
        if described is not None:  # a composed network's run: rebuilt from its description
            from stcmot.models.composition import build_described

            net, composed = build_described(described), True
    if net is None and module is None:
        net = build_network(recipe["model"], recipe["data"]["input_size"])  # model errors first
    init_state = None
    if init:  # a training checkpoint or a .safetensors model file: read before the data
        from stcmot.checkpoints import read_model_file

        init_state = read_model_file(init)[1]
    dm = PairDataModule.from_recipe(cfg)
    dm.prepare_data()
    dm.setup("fit")
    if _resolve_class_weights(cfg, dm.class_counts):
        recipe = _container(cfg)
    if module is None:
        module = STCMOTModule.from_recipe(recipe, dm.num_ids, net=net, describe=composed)
    elif list(module.hparams["num_ids"]) != list(dm.num_ids):
        raise StcmotError(
            f"the module was built for {list(module.hparams['num_ids'])} identities per class, "
            f"the training split has {dm.num_ids}: build it with num_ids=dm.num_ids"
        )
    if init_state is not None:
        module.net.load_state_dict(init_state, strict=False)
    made_here, fresh = run_dir is None, []
    if run_dir is None:
        root = Path(cfg.run.root)
        fresh = [d for d in (root / "fit", root) if not d.exists()]  # innermost first
        run_dir = start_run(cfg, "fit", name)

    def remove_run() -> None:  # a refused fit leaves no run folder behind, nor those made for it
        if made_here and os.environ.get("LOCAL_RANK", "0") == "0":
            shutil.rmtree(run_dir, ignore_errors=True)
            for d in fresh:
                with contextlib.suppress(OSError):
                    d.rmdir()

    try:  # Lightning's own checks of the trainer settings, before anything is said or written
        trainer = make_trainer(cfg, run_dir, fitting=True, extra_callbacks=callbacks)
    except StcmotError:
        remove_run()
        raise
    if os.environ.get("LOCAL_RANK", "0") == "0":
        size = sum(p.numel() for p in module.net.parameters()) / 1e6
        print(
            f"stcmot: training in {run_dir} (config.yaml, checkpoints/, logs/): a network of "
            f"{size:.1f} M parameters, {trainer.precision} on {_device_name(trainer)}",
            file=sys.stderr,
            flush=True,
        )
    # data.bad_frames=skip: what the check left out, once per file (val may share train's)
    skipped = list({b.path: b for bad in dm.bad_frames.values() for b in bad}.values())
    if skipped and os.environ.get("LOCAL_RANK", "0") == "0":
        from stcmot.data.check import write_bad_frames

        write_bad_frames(run_dir / "bad_frames.txt", skipped)
    previous = os.environ.get(RUN_DIR_ENV)
    os.environ[RUN_DIR_ENV] = str(run_dir)  # inherited by DDP child processes
    try:
        with out_of_memory_hint(cfg, "fit"), lightning_refusals(trainer, "fit"):
            from stcmot.checkpoints import is_trusted

            trainer.fit(
                module,
                datamodule=dm,
                ckpt_path=str(ckpt_path) if ckpt_path else None,
                weights_only=not is_trusted(),  # the resumed file: no code from it
            )
    except StcmotError:
        if trainer.global_step == 0:  # refused (or out of memory) before the first step
            remove_run()
        raise
    finally:
        if previous is None:
            os.environ.pop(RUN_DIR_ENV, None)
        else:
            os.environ[RUN_DIR_ENV] = previous
    if skipped and trainer.is_global_zero:
        from stcmot.data.check import skipped_line

        verbs = {"train": "trained", "val": "validated"}
        went = [
            f"{verbs.get(split, split)} without {skipped_line(bad).replace(' skipped', '')}"
            for split, bad in dm.bad_frames.items()
            if bad
        ]
        print(f"stcmot: {', '.join(went)}: listed in {run_dir / 'bad_frames.txt'}", file=sys.stderr)
    return run_dir


def _check_resume_keeps_ema(saved: Path, cfg) -> None:
    """``--resume`` cannot switch ``optim.ema_decay`` on or off: with it, a checkpoint's
    ``state_dict`` is the average and the training weights are elsewhere, so the run would
    not continue exactly. (Another decay value is fine.)"""
    from stcmot.config import TRAINING_PLUGINS, load_recipe

    before = load_recipe(saved, plugins=TRAINING_PLUGINS).optim.ema_decay
    after = cfg.optim.ema_decay
    if bool(before) != bool(after):
        raise StcmotError(
            f"the run was trained with optim.ema_decay={before}; --resume cannot turn the "
            f"weight average {'off' if before else 'on'} (start a new fit, with --ckpt to "
            f"start from its weights)",
            field="optim.ema_decay",
        )


def _resolve_class_weights(cfg, counts: list[int]) -> bool:
    """``model.loss.hm_class_weights: balanced`` -> the weights of the training split's box
    counts, written into ``cfg`` (and so into the run's config.yaml and checkpoints).
    Returns whether ``cfg`` changed."""
    if (cfg.model.get("loss") or {}).get("hm_class_weights") != "balanced":
        return False
    from lightning.pytorch.utilities import rank_zero_info

    from stcmot.losses import balanced_class_weights

    weights = balanced_class_weights(counts)
    cfg.model.loss.hm_class_weights = weights

    rank_zero_info(
        f"model.loss.hm_class_weights balanced: {weights} (training boxes per class {counts})"
    )
    return True


def evaluate(cfg, stage: str, ckpt: str, name: str | None = None) -> Path:
    """``validate`` or ``test`` a checkpoint on the recipe's val / test split."""
    import lightning as L

    from stcmot.checkpoints import read_training_checkpoint
    from stcmot.data.datamodule import PairDataModule
    from stcmot.lit import STCMOTModule
    from stcmot.runs import start_run

    L.seed_everything(int(cfg.seed), workers=True, verbose=False)
    data = PairDataModule.from_recipe(cfg).config
    # both stages run the validation loop on the chosen split (test has no labels of its own)
    if stage == "test":
        data = dataclasses.replace(data, val=data.test, val_sequences=data.test_sequences)
    if not data.val:
        raise StcmotError(f"the recipe has no data.{'test' if stage == 'test' else 'val'} split")
    dm = PairDataModule(data, seed=int(cfg.seed))
    saved = read_training_checkpoint(ckpt)
    hp = saved["hyper_parameters"]
    if not isinstance(hp.get("recipe"), dict) or not isinstance(hp.get("num_ids"), list):
        raise StcmotError(
            f"{stage} needs a checkpoint that stcmot fit wrote from a recipe (with the "
            "recipe and the training split's identities); this one holds the network alone: "
            "score it with stcmot track then stcmot eval",
            file=ckpt,
        )
    module = STCMOTModule.from_recipe(hp["recipe"], hp["num_ids"])
    module.load_state_dict(saved["state_dict"])
    run_dir = start_run(cfg, stage, name)
    trainer = make_trainer(cfg, run_dir)
    try:
        with out_of_memory_hint(cfg, stage), lightning_refusals(trainer, stage):
            trainer.validate(module, datamodule=dm)
    except StcmotError:
        shutil.rmtree(run_dir, ignore_errors=True)  # nothing of a refused run is kept
        raise
    return run_dir
