"""Checkpoints written by an earlier GraspZoo (flat hyper-parameters, ``tests/data/legacy/``,
made by ``make_legacy_checkpoints.py`` there) still load with ``zoo.load`` and give the outputs
recorded when they were made: maps, loss (target encoding + loss weights), decoded rectangles
(decoding settings); for TOG-v2 scores, affordance and the loss parts (affordance settings)."""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

import zoo
from zoo.tog import TOGv2

DATA = Path(__file__).resolve().parent / "data" / "legacy"

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.mark.parametrize("name", ["gaussian_gcnn_ggt", "ggcnn"])
def test_planar_legacy_checkpoint(name):
    ref = np.load(DATA / f"{name}.npz")
    model = zoo.load(DATA / f"{name}.ckpt")
    assert not model.training
    x, grasps = torch.from_numpy(ref["image"]), torch.from_numpy(ref["grasps"])
    with torch.no_grad():
        outputs = model(x)
        loss = float(model.compute_loss(outputs, grasps)["loss"])
        rows = model.decode({k: v for k, v in outputs.items() if "/" not in k}, n=5).numpy()
    assert sorted("map_" + k.replace("/", "_") for k in outputs) == sorted(k for k in ref.files if k.startswith("map_"))
    for k, v in outputs.items():
        np.testing.assert_allclose(v.numpy(), ref["map_" + k.replace("/", "_")], atol=1e-5, err_msg=k)
    np.testing.assert_allclose(loss, ref["loss"][0], rtol=1e-5)
    np.testing.assert_allclose(rows, ref["rows"], atol=1e-4)
    assert np.isfinite(rows).all(-1).sum() >= 2          # the comparison reads real rectangles


def test_tog_v2_legacy_checkpoint():
    from tests.test_tog_models import make_batch

    ref = np.load(DATA / "tog_v2.npz")
    model = zoo.load(DATA / "tog_v2.ckpt")
    batch = make_batch(b=2, seed=int(ref["batch_seed"][0]))
    np.testing.assert_allclose(batch["points"][0].numpy(), ref["points"])
    scores = model.score(ref["points"], "stab", ref["grasps"], object_class="mug")
    np.testing.assert_allclose(np.asarray(scores), ref["scores"], atol=1e-6)
    np.testing.assert_allclose(model.affordance(ref["points"], "cut", object_class="knife"), ref["affordance"], atol=1e-6)
    with torch.no_grad():
        losses = model.compute_loss(model(batch), batch)
    for k, v in losses.items():
        np.testing.assert_allclose(float(v), ref["loss_" + k][0], rtol=1e-5, err_msg=k)
    assert {"loss_grasp", "loss_affordance"} <= set(ref.files)


def test_tog_v2_legacy_checkpoint_reads_its_earlier_names_without_a_warning():
    """The legacy checkpoint stores affordance_weight / affordance_sigma (earlier names of
    model.affordance.weight / .sigma): it loads into the one name, with no DeprecationWarning
    (the user cannot respell a checkpoint), by zoo.load and by load_from_checkpoint."""
    stored = torch.load(DATA / "tog_v2.ckpt", map_location="cpu", weights_only=True)["hyper_parameters"]
    assert stored["affordance_weight"] == 0.7 and "affordance" not in stored
    with warnings.catch_warnings():
        warnings.filterwarnings("error", ".* is an earlier name of ", DeprecationWarning)
        for model in (zoo.load(DATA / "tog_v2.ckpt"), TOGv2.load_from_checkpoint(DATA / "tog_v2.ckpt", map_location="cpu")):
            assert model.hp.affordance.weight == 0.7 and model.hp.affordance.sigma == 0.02
            assert model.hparams["affordance"] == {"weight": 0.7, "sigma": 0.02, "rep_alpha": 0.3}
    with pytest.warns(DeprecationWarning, match=r"model\.affordance_weight"):
        TOGv2(**{k: v for k, v in stored.items()})          # the same names given by hand do warn
