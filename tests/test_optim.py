"""The learning-rate schedule of the zoo models (zoo/optim.py): constant, or cosine over the run."""
from __future__ import annotations

import lightning as L
import pytest
import torch

from datamodules.planar import PlanarGraspDataModule
from zoo.errors import ConfigError
from zoo.planar import GGCNN


def _fit(model, epochs: int = 2) -> list[float]:
    lrs: list[float] = []

    class Record(L.Callback):
        def on_train_batch_start(self, trainer, *args):
            lrs.append(trainer.optimizers[0].param_groups[0]["lr"])

    dm = PlanarGraspDataModule(image_size=32, n_train=16, n_val=4, n_test=2, batch_size=4, num_workers=0, seed=0)
    L.Trainer(max_epochs=epochs, logger=False, enable_checkpointing=False, enable_progress_bar=False,
              enable_model_summary=False, limit_val_batches=0, accelerator="cpu", callbacks=[Record()]).fit(model, dm)
    return lrs


def test_cosine_decays_over_every_step_of_the_run_to_the_floor():
    torch.manual_seed(0)
    lrs = _fit(GGCNN(optim={"lr": 1e-3, "scheduler": "cosine", "min_lr_ratio": 0.1}))
    assert len(lrs) == 8                                     # 2 epochs x 4 batches
    assert lrs[0] == pytest.approx(1e-3)
    assert all(a > b for a, b in zip(lrs, lrs[1:]))          # decreasing at every step
    # the step after the last one would be at the floor: cos(pi * 7 / 8) of the way down
    assert lrs[-1] == pytest.approx(1e-4 + 0.5 * (1e-3 - 1e-4) * (1 + torch.cos(torch.tensor(torch.pi * 7 / 8)).item()))


def test_constant_is_the_planar_default_and_keeps_the_rate():
    model = GGCNN()
    assert model.hp.optim.scheduler == "constant"
    assert set(_fit(model, epochs=1)) == {1e-3}


@pytest.mark.parametrize("optim, key", [({"scheduler": "step"}, "model.optim.scheduler"),
                                        ({"min_lr_ratio": 2.0}, "model.optim.min_lr_ratio")])
def test_a_wrong_schedule_names_its_key(optim, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        GGCNN(optim=optim)
