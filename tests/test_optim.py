"""The optimiser group of the zoo models (zoo/optim.py): one group for every thread, each giving its defaults;
the learning-rate schedule: constant, or cosine over the run."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import lightning as L
import pytest
import torch

import zoo
from datamodules.planar import PlanarGraspDataModule
from zoo.errors import ConfigError
from zoo.optim import Optim
from zoo.planar import GGCNN
from zoo.registry import get
from zoo.tog import TOGv2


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


# -- one optimiser group (zoo.optim.Optim) for every thread, each giving only its defaults ---------------

def test_every_zoo_model_has_the_one_optim_group_with_only_its_thread_defaults():
    fields = [f.name for f in dataclasses.fields(Optim)]
    for name in zoo.models():
        group = get(name).hparams_class.groups()["optim"]
        assert issubclass(group, Optim), name
        assert [f.name for f in dataclasses.fields(group)] == fields, name      # same keys, same order in a checkpoint
        assert set(vars(group).get("__annotations__", {})) <= set(fields), name     # it re-declares defaults only,
        assert "check" not in vars(group), name                                       # and checks nothing of its own
    assert {get(n).hparams_class().optim.optimizer for n in zoo.models() if get(n).thread == "planar"} == {"adam"}
    assert {get(n).hparams_class().optim.optimizer for n in zoo.models() if get(n).thread == "tog"} == {"adamw"}


def test_the_optimizer_is_an_option_of_every_thread():
    opt = GGCNN(optim={"optimizer": "adamw", "weight_decay": 1e-2}).configure_optimizers()
    assert type(opt) is torch.optim.AdamW and opt.defaults["weight_decay"] == 1e-2 and opt.defaults["fused"]
    out = TOGv2(width=4, optim={"optimizer": "adam", "scheduler": "constant"}).configure_optimizers()
    assert type(out) is torch.optim.Adam and out.defaults["weight_decay"] == 1e-4 and not out.defaults["fused"]
    with pytest.raises(ConfigError, match=r"^model\.optim\.optimizer: must be one of \['adam', 'adamw'\], got 'sgd'$"):
        TOGv2(optim={"optimizer": "sgd"})


def test_checkpoints_without_the_optimizer_option_train_on_with_their_threads_optimiser():
    """The checkpoints of tests/data/legacy store flat ``lr`` / ``weight_decay`` and no optimiser."""
    legacy = Path(__file__).resolve().parent / "data" / "legacy"
    planar, tog = zoo.load(legacy / "ggcnn.ckpt"), zoo.load(legacy / "tog_v2.ckpt")
    assert planar.hp.optim.optimizer == "adam" and tog.hp.optim.optimizer == "adamw"
    opt = planar.configure_optimizers()
    assert type(opt) is torch.optim.Adam and opt.defaults["lr"] == 1e-3 and opt.defaults["weight_decay"] == 1e-5
    out = tog.configure_optimizers()
    assert type(out["optimizer"]) is torch.optim.AdamW and out["optimizer"].defaults["lr"] == 2e-3
