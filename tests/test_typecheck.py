"""Config values are checked against the constructors' annotations before anything runs (zoo/typecheck.py)."""
import pytest

from zoo.errors import ConfigError
from zoo.typecheck import check_config_types, check_value

DATA = {"_target_": "datamodules.planar.PlanarGraspDataModule", "batch_size": 8, "image_size": 96,
        "augment": {"rotate": 10.0}, "val_fraction": 0.1}
TRAINER = {"_target_": "lightning.pytorch.Trainer", "max_epochs": 3, "devices": "auto", "deterministic": False}
MODEL = {"_target_": "zoo.planar.GGCNN", "lr": 1e-3, "max_width": 150, "input_mode": "depth"}


def cfg(**changes):
    out = {"data": dict(DATA), "trainer": dict(TRAINER), "model": dict(MODEL), "seed": 0}
    for key, value in changes.items():
        group, name = key.split("__")
        out[group][name] = value
    return out


def test_a_valid_config_passes():
    check_config_types(cfg())
    check_config_types(cfg(data__image_size=96.0, model__max_width=150, trainer__devices=2))   # 96.0 is 96; int for float


@pytest.mark.parametrize("key, value, expect", [
    ("data__batch_size", 1.5, "data.batch_size: must be an integer, got 1.5"),
    ("data__batch_size", "abc", "data.batch_size: must be an integer, got 'abc'"),
    ("data__batch_size", True, "data.batch_size: must be an integer, got True"),
    ("trainer__max_epochs", "abc", "trainer.max_epochs: must be an integer, got 'abc'"),
    ("trainer__deterministic", "yes", "trainer.deterministic"),
    ("model__lr", "abc", "model.optim.lr: must be a number, got 'abc'"),     # a flat key of earlier versions, in its group
    ("model__optim", {"weight_decay": "abc"}, "model.optim.weight_decay: must be a number, got 'abc'"),
    ("model__decoding", {"nms_window": 1.5}, "model.decoding.nms_window: must be an integer, got 1.5"),
    ("model__input_mode", 3, "model.input_mode: must be a string, got 3"),
])
def test_wrong_types_name_the_full_key(key, value, expect):
    with pytest.raises(ConfigError) as exc:
        check_config_types(cfg(**{key: value}))
    assert expect in str(exc.value)


def test_unions_and_unjudged_annotations():
    from typing import Optional

    check_value("k", None, int)
    check_value("k", 3, Optional[int])
    check_value("k", "x", int | str)
    check_value("k", "${data.input}", str)           # interpolations are judged once resolved
    with pytest.raises(ConfigError, match="must be an integer or true or false"):
        check_value("k", "x", int | bool)
    check_value("k", object(), list[int] | None)      # containers of classes: not judged
    check_config_types({"_target_": "no.such.module.Thing", "x": 1})   # an unknown target is instantiate's to report
