"""Hyper-parameter groups (zoo/hparams.py, zoo/planar/hparams.py, zoo/tog/hparams.py): the
dataclasses are the one home of the defaults and configs/model/*.yaml document the same values
with the same nesting; plain values in checkpoints; flat keys of earlier versions."""
from __future__ import annotations

from pathlib import Path

import pytest
from omegaconf import OmegaConf

import zoo
from zoo.errors import ConfigError
from zoo.hparams import translate_overrides
from zoo.registry import get, hparams_classes

CONFIGS = Path(__file__).resolve().parents[1] / "configs" / "model"


def yaml_values(name: str) -> tuple[dict, set[str]]:
    """The model config as plain values, without Hydra's keys; and the keys set by interpolation."""
    cfg = OmegaConf.load(CONFIGS / f"{name}.yaml")
    interpolated = {k for k in cfg if OmegaConf.is_interpolation(cfg, k)}
    plain = OmegaConf.to_container(cfg, resolve=False)
    return {k: v for k, v in plain.items() if not k.startswith("_") and k not in interpolated}, interpolated


@pytest.mark.parametrize("name", zoo.models())
def test_yaml_documents_exactly_the_dataclass_defaults(name):
    cls = get(name)
    defaults = cls.hparams_class().as_dict()
    values, interpolated = yaml_values(name)
    assert set(values) | interpolated == set(defaults), f"configs/model/{name}.yaml keys differ from {cls.hparams_class.__name__}"
    for key, val in values.items():
        assert val == defaults[key], f"configs/model/{name}.yaml: {key} = {val!r}, the default is {defaults[key]!r}"
    assert OmegaConf.load(CONFIGS / f"{name}.yaml")._target_.rsplit(".", 1)[1] == cls.__name__


def test_a_wrong_yaml_default_would_be_caught():
    cls = get("gaussian_gcnn")
    values, _ = yaml_values("gaussian_gcnn")
    values["targets"]["sigma_q"] = 0.083333            # the rounded value the YAML held before
    assert values["targets"] != cls.hparams_class().as_dict()["targets"]


@pytest.mark.parametrize("name", zoo.models())
def test_checkpoint_values_are_plain_and_rebuild_the_same_model_options(name):
    cls = get(name)
    hp = cls.hparams_class.from_config({}, "model")
    stored = hp.as_dict()

    def plain(v):
        if isinstance(v, dict):
            return all(isinstance(k, str) and plain(x) for k, x in v.items())
        if isinstance(v, list):
            return all(plain(x) for x in v)
        return isinstance(v, (bool, int, float, str))

    assert plain(stored)
    assert cls.hparams_class.from_config(stored, "model") == hp


def test_numbers_are_stored_as_the_field_type_and_flat_keys_go_to_their_group():
    from zoo.planar import GaussianGCNN
    from zoo.tog import TOGv2

    m = GaussianGCNN(channels=4, sigma_q=1, nms_window=9.0, lr=1)
    assert type(m.hparams.targets["sigma_q"]) is float and m.hp.targets.sigma_q == 1.0
    assert type(m.hparams.decoding["nms_window"]) is int and m.hp.decoding.nms_window == 9
    assert m.hp.optim.lr == 1.0 and "sigma_q" not in m.hparams
    with pytest.warns(DeprecationWarning, match=r"model\.affordance_weight is an earlier name of model\.affordance\.weight"):
        t = TOGv2(width=4, affordance_weight=1, affordance_sigma=0.02)
    assert type(t.hparams.affordance["weight"]) is float and t.hp.affordance.weight == 1.0
    assert t.hp.affordance.sigma == 0.02
    with pytest.raises(ConfigError, match=r"model\.channels: must be an int"):
        GaussianGCNN(channels=4.5)
    with pytest.raises(ConfigError, match=r"model\.optim\.lr: must be a number"):
        GaussianGCNN(optim={"lr": "fast"})
    with pytest.raises(ConfigError, match=r"model\.affordance\.sigma: must be > 0"):
        TOGv2(affordance={"sigma": 0})


def test_flat_command_line_keys_are_rewritten_to_their_group():
    with pytest.warns(DeprecationWarning) as record:
        out = translate_overrides(["model=gaussian_gcnn", "model.sigma_q=0.1", "+model.lr=2e-3", "model.channels=4",
                                   "model.affordance_weight=1", "model.targets.band=0.5", "data.band=1", "model.k=3"],
                                  hparams_classes)
    # the one flat key that was another name of its option warns; flat paths of the same name do not
    assert [str(w.message).split(":")[0] for w in record if issubclass(w.category, DeprecationWarning)] == \
        ["model.affordance_weight is an earlier name of model.affordance.weight"]
    assert out == ["model=gaussian_gcnn", "model.targets.sigma_q=0.1", "+model.optim.lr=2e-3", "model.channels=4",
                   "model.affordance.weight=1", "model.targets.band=0.5", "data.band=1", "model.k=3"]


def test_translation_asks_for_the_models_only_when_an_override_may_need_them():
    asked = []

    def classes():
        asked.append(1)
        return hparams_classes()

    assert translate_overrides(["model=ggcnn", "data.batch_size=2", "model.targets.band=0.5"], classes) == \
        ["model=ggcnn", "data.batch_size=2", "model.targets.band=0.5"]
    assert asked == []                          # no flat model key: no model imported
    assert translate_overrides(["model.sigma_q=0.1"], classes) == ["model.targets.sigma_q=0.1"] and asked == [1]
    with pytest.raises(TypeError):
        translate_overrides(["model.sigma_q=0.1"])     # zoo.hparams does not know the registry: the caller names the models


def test_composed_config_reaches_the_model_groups():
    from hydra.utils import instantiate

    from zoo.cli import compose

    cfg, _ = compose("fit", ["model=gaussian_gcnn", "model.channels=4", "model.targets.sigma_q=0.2",
                             "model.decoding.angle_readout=argmax", "model.sigma_a=2.0"])
    model = instantiate(cfg.model)
    assert model.hp.targets.sigma_q == 0.2 and model.hp.targets.sigma_a == 2.0
    assert model.hp.decoding.angle_readout == "argmax" and model.hp.channels == 4


def test_shipped_sweeps_search_only_model_keys_that_exist():
    """Every ``model.*`` key a sweep spec searches (space or repeated configs) is a key of the
    model config its base selects: a renamed hyper-parameter cannot leave a sweep behind."""
    root = CONFIGS.parents[1]
    checked = 0
    for spec_path in sorted((root / "sweeps").glob("*.yaml")):
        spec = OmegaConf.to_container(OmegaConf.load(spec_path))
        model = next((b.split("=", 1)[1] for b in spec.get("base", []) if b.startswith("model=")), None)
        if model is None:
            continue
        cfg = OmegaConf.load(CONFIGS / f"{model}.yaml")
        keys = list(spec.get("space", {}))
        for config in spec.get("sampler", {}).get("configs", []):
            keys += list(config)
        for size in spec.get("sizes", {}).values():
            keys += [o.split("=", 1)[0] for o in size]
        for key in keys:
            if key.startswith("model."):
                assert OmegaConf.select(cfg, key[len("model."):]) is not None, f"{spec_path.name}: {key} is not in configs/model/{model}.yaml"
                checked += 1
    assert checked >= 8
