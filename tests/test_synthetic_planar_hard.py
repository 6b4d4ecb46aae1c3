"""The generator's clutter options and extra shapes, and the `synthetic_planar_hard` preset."""
import math

import numpy as np
import pytest
from omegaconf import OmegaConf

from datamodules.planar.synthetic import EXTRA_SHAPES, SHAPES, SyntheticPlanarGenerator
from grasp_probes import lookup, raised_along_opening

ROOT_CFG = "configs/data/synthetic_planar_hard.yaml"


def hard_kwargs(root):
    return OmegaConf.to_container(OmegaConf.load(root / ROOT_CFG).generator)


def test_defaults_do_not_draw_the_extra_shapes():
    assert not set(EXTRA_SHAPES) & set(SHAPES)
    g = SyntheticPlanarGenerator(size=(120, 120), seed=0)
    assert g.shapes == SHAPES and g.overlap == 0 and g.debris == (0, 0)
    assert all(set(g.sample(i)["shapes"]) <= set(SHAPES) for i in range(10))


@pytest.mark.parametrize("name", EXTRA_SHAPES)
def test_extra_shapes_have_grasps_across_their_parts(name):
    """Noise-free, flat table: the part between the fingers is as thick as width - 2 margin."""
    g = SyntheticPlanarGenerator(size=(200, 200), shapes=(name,), max_objects=1, noise_std=0.0,
                                 hole_prob=0.0, hole_blobs=(0, 0), tilt=0.0, seed=3)
    total = 0
    for i in range(6):
        s = g.sample(i)
        assert s["shapes"] == [name]
        height = g.camera_height - s["depth"].astype(np.float64)
        for cx, cy, a, w, _ in s["grasps"].astype(np.float64):
            total += 1
            high = raised_along_opening(height, cx, cy, a, w)
            assert not high[0] and not high[-1], f"{name}: a finger touches the part"
            assert high.sum() * 0.25 == pytest.approx(w - 2 * g.margin_px, abs=2.5), name
    assert total >= 12


def test_wires_are_thinner_than_the_default_thinnest_part():
    g = SyntheticPlanarGenerator(size=(300, 300), shapes=("wire",), max_objects=1, seed=1)
    widths = np.concatenate([g.sample(i)["grasps"][:, 3] for i in range(10)]) - 2 * g.margin_px
    assert widths.max() <= 4.5 and widths.min() >= 1.5       # 2-4 px parts (default thinnest: 4 px)


def test_overlap_lets_objects_occlude_each_other():
    kw = dict(size=(160, 160), min_objects=6, max_objects=6, shapes=("box", "stick", "wire"), seed=2,
              hole_prob=0.0, hole_blobs=(0, 0))
    touching = 0
    for overlap in (0.0, 0.4):
        g = SyntheticPlanarGenerator(overlap=overlap, **kw)
        for i in range(12):
            s = g.sample(i)
            m = s["mask"]
            # two different objects side by side: only possible when they may overlap
            pairs = np.concatenate([np.stack([m[:, 1:], m[:, :-1]], -1).reshape(-1, 2),
                                    np.stack([m[1:], m[:-1]], -1).reshape(-1, 2)])
            n = int(((pairs[:, 0] > 0) & (pairs[:, 1] > 0) & (pairs[:, 0] != pairs[:, 1])).sum())
            if overlap == 0:
                assert n == 0
            touching += n
            assert set(np.unique(m)) == set(range(len(s["shapes"]) + 1))   # every object stays visible
            g_ = s["grasps"].astype(np.float64)
            oid = s["grasp_object"].astype(int)
            assert (lookup(m, g_[:, :2]) == oid).all()
            for k in range(len(g_)):   # nothing but the own object between the fingers
                t = np.linspace(-0.5, 0.5, 17) * g_[k, 3]
                line = np.stack([g_[k, 0] + t * math.cos(g_[k, 2]), g_[k, 1] - t * math.sin(g_[k, 2])], -1)
                assert set(np.unique(lookup(m, line))) <= {0, oid[k]}
    assert touching > 0


def test_debris_is_ungraspable_and_marked():
    g = SyntheticPlanarGenerator(size=(160, 160), debris=(8, 8), noise_std=0.0, hole_prob=0.0, hole_blobs=(0, 0),
                                 tilt=0.0, seed=4)
    for i in range(6):
        s = g.sample(i)
        bumps = s["mask"] == -1
        assert bumps.any()
        rise = g.camera_height - s["depth"][bumps]
        assert rise.min() >= 0.003 - 1e-6 and rise.max() <= 0.012 + 1e-6
        ends = SyntheticPlanarGenerator.finger_points(s["grasps"]).reshape(-1, 2)
        assert (lookup(s["mask"], ends) != -1).all()
        assert (lookup(s["mask"], s["grasps"][:, :2]) > 0).all()


@pytest.mark.parametrize("kwargs,name", [(dict(overlap=1.5), "overlap"), (dict(overlap=-0.1), "overlap"),
                                         (dict(debris=(3, 1)), "debris"), (dict(debris=5), "debris"),
                                         (dict(shapes=("arc", "blob")), "blob")])
def test_bad_arguments_raise(kwargs, name):
    with pytest.raises(ValueError, match=name):
        SyntheticPlanarGenerator(**kwargs)


def test_hard_preset_composes_and_is_harder(root):
    from datamodules.planar import PlanarGraspDataModule
    from zoo.cli import compose

    cfg, _ = compose("fit", ["data=synthetic_planar_hard", "data.image_size=96", "data.num_workers=0"])
    assert cfg.data._target_ == "datamodules.planar.PlanarGraspDataModule"
    kw = hard_kwargs(root)
    assert OmegaConf.to_container(cfg.data.generator) == kw
    dm = PlanarGraspDataModule(image_size=96, n_train=2, n_val=2, n_test=2, batch_size=2, num_workers=0, generator=kw)
    batch = next(iter(dm.val_dataloader()))
    assert batch["image"].shape == (2, 1, 96, 96) and np.isfinite(batch["image"].numpy()).all()
    hard = SyntheticPlanarGenerator(size=(200, 200), seed=0, **kw)
    easy = SyntheticPlanarGenerator(size=(200, 200), seed=0)
    n_hard = np.mean([len(hard.sample(i)["shapes"]) for i in range(10)])
    n_easy = np.mean([len(easy.sample(i)["shapes"]) for i in range(10)])
    assert n_hard > n_easy
