"""What the simulated camera shows a planar model: a plain table, and the training pixel size a
checkpoint records (imported checkpoints: zoo import pixel_size=...)."""
import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from zoo.errors import ConfigError

pytest.importorskip("pybullet")


def _render(table_rgba):
    from zoo.sim.world import PhysicsParams, SimCamera, World

    world = World(SimCamera.from_fov((64, 64), 0.65, 0.45), PhysicsParams(table_rgba=table_rgba))
    world.reset()
    _, rgb = world.render()
    return rgb


def test_the_table_is_plain_unless_asked_for_pybullets_checkers():
    plain = _render((0.9, 0.9, 0.9, 1.0))
    assert plain.reshape(-1, 3).std(0).max() < 2.0
    checkers = _render(None)
    assert checkers.reshape(-1, 3).std(0).max() > 10.0


def test_simulate_config_checks_table_rgba_and_uses_the_recorded_pixel_size(tmp_path):
    from zoo.cli import compose
    from zoo.cli.simulate import _params, camera_from_config

    cfg, _ = compose("simulate", ["ckpt=x", "physics.table_rgba=[1, 0.5, 2, 1]"])
    with pytest.raises(ConfigError, match="physics.table_rgba"):
        _params(cfg)
    cfg, _ = compose("simulate", ["ckpt=x"])
    assert _params(cfg)[2].table_rgba == (0.9, 0.9, 0.9, 1.0)
    ckpt = tmp_path / "imported.ckpt"
    torch.save({"zoo_model": "grconvnet", "zoo_pixel_size": 0.0012}, ckpt)
    cam, note = camera_from_config(cfg.camera, ckpt)
    assert cam.fx == pytest.approx(0.65 / 0.0012) and "1.2 mm per pixel" in note
    off = OmegaConf.merge(cfg.camera, {"match_ckpt": False})
    cam, _ = camera_from_config(off, ckpt)
    assert cam.fx == pytest.approx(300 * 0.65 / 0.45)
