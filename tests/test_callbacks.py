"""stcmot's callbacks and checkpoint IO on a plain ``lightning.Trainer`` with a toy module."""

from __future__ import annotations

import lightning as L
import pytest
import torch
from omegaconf import OmegaConf

from stcmot.callbacks import EMA, AtomicCheckpointIO, LearningCheck, SaveLast, ValidationTracking


class Toy(L.LightningModule):
    def __init__(self) -> None:
        super().__init__()
        self.layer = torch.nn.Linear(2, 1)

    def training_step(self, batch, batch_idx):
        x, y = batch
        return torch.nn.functional.mse_loss(self.layer(x), y)

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.1)

    def train_dataloader(self):
        g = torch.Generator().manual_seed(0)
        x = torch.randn(16, 2, generator=g)
        data = torch.utils.data.TensorDataset(x, x.sum(1, keepdim=True))
        return torch.utils.data.DataLoader(data, batch_size=4)


def fit(tmp_path, callbacks, epochs: int = 2) -> Toy:
    L.seed_everything(0, verbose=False)
    module = Toy()
    trainer = L.Trainer(
        max_epochs=epochs,
        accelerator="cpu",
        logger=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        default_root_dir=tmp_path,
        callbacks=callbacks,
        plugins=[AtomicCheckpointIO()],
    )
    trainer.fit(module)
    return module


def test_save_last_writes_every_epoch_atomically(tmp_path):
    last = tmp_path / "ckpt" / "last.ckpt"
    fit(tmp_path, [SaveLast(last)], epochs=2)
    ckpt = torch.load(last, weights_only=False)
    assert ckpt["epoch"] == 1 and ckpt["global_step"] == 8
    assert sorted(p.name for p in last.parent.iterdir()) == ["last.ckpt"]  # no temp files


def test_ema_saves_the_average_and_the_training_weights(tmp_path):
    last = tmp_path / "last.ckpt"
    ema = EMA(0.9)
    assert ema.decay == 0.9
    module = fit(tmp_path, [SaveLast(last), ema], epochs=1)
    ckpt = torch.load(last, weights_only=False)
    average, current = ckpt["state_dict"], ckpt["current_model_state"]
    assert set(average) == set(current) == {"layer.weight", "layer.bias"}
    assert not torch.equal(average["layer.weight"], current["layer.weight"])
    # when training ends the module holds the average
    assert torch.equal(module.layer.weight.detach(), average["layer.weight"])


def test_atomic_checkpoint_io_takes_no_storage_options(tmp_path):
    with pytest.raises(TypeError, match="storage_options"):
        AtomicCheckpointIO().save_checkpoint({}, tmp_path / "x.ckpt", storage_options={})


def test_validation_tracking_from_recipe():
    from stcmot.config import load_recipe

    cfg = load_recipe(
        "visdrone", ["data.val=some/val", "data.val_sequences=[a]", "eval.track_every_n_epochs=3"]
    )
    cb = ValidationTracking.from_recipe(OmegaConf.to_container(cfg, resolve=True))
    assert (str(cb.root), cb.sequences, cb.protocol, cb.every_n_epochs) == (
        "some/val",
        ["a"],
        "visdrone",
        3,
    )
    assert cb.tracker["name"] == cfg.tracker.name
    first = [g[0] if isinstance(g, list) else g for g in OmegaConf.to_container(cfg.data.classes)]
    assert cb.categories.tolist() == first  # the first category of each class group
    assert [e for e in range(10) if cb._due(e, last=9)] == [2, 5, 8, 9]
    last_only = ValidationTracking("v", {"name": "sort"}, categories=[1])
    assert [e for e in range(10) if last_only._due(e, last=9)] == [9]
    with pytest.raises(ValueError, match="every_n_epochs"):
        ValidationTracking("v", {"name": "sort"}, categories=[1], every_n_epochs=-1)


# -- LearningCheck ----------------------------------------------------------------------------
def _check(first: float, since: float, steps: int = 50) -> LearningCheck:
    check = LearningCheck(first_steps=steps)
    check.first = [first] * steps
    check.since = [since] * 20
    return check


def test_learning_check_finds_a_flat_heatmap_loss_and_an_f1_of_zero():
    # the failing bf16 run of issue 24: 3.16 in the first 50 steps, 2.98 later, F1 0
    message = _check(3.16, 2.98).message(3, 0.0)
    assert "validation F1 is 0.0 % after epoch 3" in message
    assert "train/hm is 2.98 over epoch" in message and "94 % of its 3.16" in message
    assert "trainer.precision=32-true" in message and "troubleshooting.md" in message
    # flat, not yet validated
    assert "94 %" in _check(3.16, 2.98).message(0, None)
    # an F1 of 0 alone (a short run of a network that learns)
    only_f1 = _check(3.1, 1.4).message(0, 0.0)
    assert "F1 is 0.0 %" in only_f1 and "train/hm" not in only_f1


def test_learning_check_is_quiet_when_the_network_learns():
    assert _check(3.1, 1.4).message(3, 0.45) is None  # fp32 of the synthetic recipe
    assert _check(3.1, 1.4).message(0, None) is None
    # a fine-tuned network starts low and stays there: it detects, so the flat loss is fine
    assert _check(1.2, 1.15).message(3, 0.5) is None
    # not enough steps for a reference yet
    short = LearningCheck(first_steps=50)
    short.first, short.since = [3.0] * 10, []
    assert short.message(0, None) is None


def test_learning_check_keeps_its_reference_in_checkpoints():
    check = _check(3.0, 2.9)
    check.warned = True
    restored = LearningCheck(first_steps=50)
    restored.load_state_dict(check.state_dict())
    assert restored.first == check.first and restored.warned
