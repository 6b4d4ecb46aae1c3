"""A new planar model takes three places (ARCHITECTURE.md, "Where a change goes"): its file (the model
and its hyper-parameters), its config, one registration. A toy model written into a temporary folder
(outside the tree: ``@zoo.registry.register``, its config in a folder that ``hydra.searchpath`` adds,
its package allowed by ``GRASPZOO_ALLOW_TARGETS``) trains with ``zoo fit``, saves a checkpoint that
``zoo.load`` and ``load_from_checkpoint`` read back, and is listed by ``zoo models``."""
from __future__ import annotations

import csv
import importlib
import sys
import textwrap

import numpy as np
import pytest
import torch

import zoo
from zoo import registry
from zoo.cli import main
from zoo.errors import CheckpointError

pytestmark = pytest.mark.usefixtures("one_thread")

# 1. its file: the model, its hyper-parameters and its registration
TOY = '''
from dataclasses import dataclass

from torch import nn

from zoo.errors import check
from zoo.planar.ggcnn import DenseMapNet
from zoo.planar.hparams import PlanarHParams
from zoo.planar.module import PlanarGraspModule
from zoo.registry import register


@dataclass(frozen=True)
class ToyHParams(PlanarHParams):
    width: int = 4

    def check(self, prefix):
        super().check(prefix)
        check(self.width >= 1, f"{prefix}.width", f"must be an int >= 1, got {self.width!r}")


class ToyNet(DenseMapNet):
    def __init__(self, input_channels, width):
        super().__init__()
        self.encoder = nn.Sequential(nn.Conv2d(input_channels, width, 3, padding=1), nn.ReLU(inplace=True))
        self.decoder = nn.Sequential(nn.Conv2d(width, width, 3, padding=1), nn.ReLU(inplace=True))
        self._add_heads(width, kernel_size=1)


@register("toy_planar")
class ToyPlanar(PlanarGraspModule):
    hparams_class = ToyHParams
    input_size = (64, 64)

    def build_network(self):
        return ToyNet(self.input_channels, self.hp.width)
'''

# 2. its config (configs/model/toy_planar.yaml in the tree)
CONFIG = '''
_target_: toy_planar_zoo.ToyPlanar
_convert_: all
input_mode: ${data.input}
width: 3
optim:
  lr: 2.0e-3
'''

SMOKE = ["data.n_train=8", "data.n_val=4", "data.n_test=4", "data.batch_size=4", "data.num_workers=0",
         "data.image_size=64", "trainer.max_epochs=1", "++trainer.limit_train_batches=2",
         "++trainer.limit_val_batches=1", "++trainer.log_every_n_steps=1"]


@pytest.fixture
def toy(tmp_path, monkeypatch):
    """The toy model's module imported from a temporary folder (registering it) and its config folder;
    the registry and ``sys.modules`` are as before afterwards."""
    monkeypatch.setattr(registry, "MODELS", dict(registry.MODELS))
    src, configs = tmp_path / "src", tmp_path / "configs" / "model"
    src.mkdir()
    configs.mkdir(parents=True)
    (src / "toy_planar_zoo.py").write_text(textwrap.dedent(TOY))
    (configs / "toy_planar.yaml").write_text(textwrap.dedent(CONFIG))
    monkeypatch.syspath_prepend(str(src))
    monkeypatch.setenv("GRASPZOO_ALLOW_TARGETS", "toy_planar_zoo")
    assert "toy_planar" not in zoo.models()
    module = importlib.import_module("toy_planar_zoo")       # 3. the one registration runs on import
    yield module, tmp_path / "configs"
    sys.modules.pop("toy_planar_zoo", None)


def test_a_toy_planar_model_registered_once_trains_saves_loads_and_is_listed(toy, tmp_path, capsys):
    module, configs = toy
    assert "toy_planar" in zoo.models() and registry.get("toy_planar") is module.ToyPlanar
    assert module.ToyPlanar.zoo_name == "toy_planar"              # the registration names its checkpoints

    run = tmp_path / "run"
    assert main(["fit", f"hydra.searchpath=[file://{configs}]", "model=toy_planar", *SMOKE, f"run_dir={run}"]) == 0
    rows = list(csv.DictReader((run / "logs" / "metrics.csv").open()))
    assert [r["step"] for r in rows if r.get("train/loss")] == ["0", "1"]   # two optimiser steps
    ckpt = run / "checkpoints" / "last.ckpt"
    stored = torch.load(ckpt, map_location="cpu", weights_only=True)
    assert stored["zoo_model"] == "toy_planar"
    assert stored["hyper_parameters"]["width"] == 3 and stored["hyper_parameters"]["optim"]["lr"] == 2e-3

    model = zoo.load(ckpt)                                       # the normal loader, by the recorded name
    assert type(model) is module.ToyPlanar and not model.training
    assert model.hp.width == 3 and model.hp.optim.lr == 2e-3 and model.hp.optim.optimizer == "adam"
    for k, v in stored["state_dict"].items():
        torch.testing.assert_close(model.state_dict()[k], v, rtol=0, atol=0)
    again = module.ToyPlanar.load_from_checkpoint(ckpt, map_location="cpu")
    assert again.hp == model.hp
    depth = 0.6 + 0.05 * np.random.default_rng(0).random((64, 64), dtype=np.float32)
    assert model.predict_grasps(depth, n=3).shape[1] == 6          # its fast inference path (DenseMapNet's body)

    capsys.readouterr()
    assert main(["models"]) == 0
    listed = [line.split("│")[1:3] for line in capsys.readouterr().out.splitlines() if "toy_planar" in line]
    assert [[c.strip() for c in cells] for cells in listed] == [["toy_planar", "planar"]]

    registry.MODELS.pop("toy_planar")                            # without its registration the checkpoint is foreign
    with pytest.raises(CheckpointError, match="records model 'toy_planar', which this GraspZoo does not have"):
        zoo.load(ckpt)


def test_a_name_is_registered_once_and_a_class_answers_to_its_registration(toy, monkeypatch):
    module, _ = toy
    importlib.reload(module)                                     # its module imported again: the same registration
    assert registry.MODELS["toy_planar"] == "toy_planar_zoo:ToyPlanar"
    with pytest.raises(ValueError, match=r"^zoo model 'ggcnn' is already registered as zoo\.planar\.ggcnn:GGCNN; "):
        registry.register("ggcnn", "toy_planar_zoo:ToyPlanar")
    with pytest.raises(ValueError, match="has zoo_name 'toy_planar'; register it as 'toy_planar'"):
        registry.register("toy_other")(module.ToyPlanar)
    with pytest.raises(ValueError, match="lower-case letters"):
        registry.register("Toy-Planar", "toy_planar_zoo:ToyPlanar")
    # a MODELS line whose class records another name in its checkpoints is refused where it is read
    monkeypatch.setitem(registry.MODELS, "toy_copy", "toy_planar_zoo:ToyPlanar")
    with pytest.raises(ValueError, match="whose zoo_name is 'toy_planar'"):
        registry.get("toy_copy")


def test_every_registered_model_records_its_registered_name():
    for name in zoo.models():
        assert registry.get(name).zoo_name == name
