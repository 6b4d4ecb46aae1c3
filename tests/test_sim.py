"""zoo.sim: camera maths, depth linearisation, grasp execution, determinism, CLI errors."""
from __future__ import annotations

import math
import sys

import numpy as np
import pytest

from zoo.sim.execute import grasp_pose_to_rect, pixel_to_world, rect_to_grasp_pose, world_to_pixel
from zoo.sim.world import SimCamera, linearise_depth, opengl_projection

CAM = SimCamera.from_fov((300, 300), 0.65, 0.45)
ODD = SimCamera(width=200, height=120, fx=300.0, fy=280.0, cx=80.0, cy=70.0, z=0.7, x=0.02, y=-0.01)


# -- pure conversions (no PyBullet) -----------------------------------------------------------
@pytest.mark.parametrize("cam", [CAM, ODD])
def test_pixel_world_round_trip(cam):
    rng = np.random.default_rng(0)
    u = rng.uniform(0, cam.width - 1, 50)
    v = rng.uniform(0, cam.height - 1, 50)
    z = rng.uniform(0.3, cam.z, 50)
    pts = pixel_to_world(u, v, z, cam)
    back = world_to_pixel(pts, cam)
    np.testing.assert_allclose(back, np.stack([u, v, z], -1), atol=1e-9)
    # the principal point looks straight down: it lands under the camera, z metres below it
    np.testing.assert_allclose(pixel_to_world(cam.cx, cam.cy, 0.5, cam), [cam.x, cam.y, cam.z - 0.5], atol=1e-12)
    # image right = world +x, image down = world -y
    d = pixel_to_world([cam.cx + 10, cam.cx], [cam.cy, cam.cy + 10], 0.5, cam) - [cam.x, cam.y, cam.z - 0.5]
    assert d[0, 0] > 0 and abs(d[0, 1]) < 1e-12 and d[1, 1] < 0 and abs(d[1, 0]) < 1e-12


def test_linearise_depth_inverts_the_projection():
    near, far = 0.05, 2.0
    P = np.array(opengl_projection(300, 300, 149.5, 149.5, 300, 300, near, far)).reshape(4, 4).T
    Z = np.array([0.05, 0.1, 0.4, 0.65, 1.5, 1.99])
    clip = P @ np.stack([np.zeros_like(Z), np.zeros_like(Z), -Z, np.ones_like(Z)])
    buffer = (clip[2] / clip[3] + 1) / 2
    np.testing.assert_allclose(linearise_depth(buffer, near, far), Z, rtol=1e-9)
    assert linearise_depth(np.array([1.0]), near, far)[0] == 0.0  # nothing hit -> no depth


def test_rect_to_grasp_pose_geometry():
    depth = np.full((300, 300), 0.65)
    depth[140:160, 100:200] = 0.60  # a 5 cm high bar
    rect = np.array([150.0, 150.0, 0.3, 60.0, 20.0, 0.9])
    g = rect_to_grasp_pose(rect, depth, CAM, grasp_depth=0.02, table_clearance=0.004, max_opening=0.12)
    x, y, _ = pixel_to_world(150.0, 150.0, 0.60, CAM)
    np.testing.assert_allclose(g.position, [x, y, 0.05 - 0.02], atol=1e-9)
    assert g.yaw == pytest.approx(0.3)
    assert g.width == pytest.approx(60.0 * 0.60 / CAM.fx) and not g.clipped
    assert g.quality == pytest.approx(0.9)
    # wider than the gripper: clipped to its opening, and flagged
    wide = rect_to_grasp_pose([150, 150, 0.0, 300.0, 20.0], depth, CAM, max_opening=0.12)
    assert wide.opening == pytest.approx(0.12) and wide.clipped and wide.width > 0.12
    # on the table the fingertips stop at the clearance
    low = rect_to_grasp_pose([20, 20, 0.0, 40.0, 10.0], depth, CAM, grasp_depth=0.05, table_clearance=0.004)
    assert low.position[2] == pytest.approx(0.004)
    # the inverse used to build known grasps
    back = grasp_pose_to_rect([x, y, 0.05], 0.3, g.width, CAM)
    np.testing.assert_allclose(back[:4], rect[:4], atol=1e-6)
    # no depth under the centre -> no grasp
    assert rect_to_grasp_pose(rect, np.zeros((300, 300)), CAM) is None


def test_yaw_is_the_world_direction_of_the_image_axis():
    # the grasp axis (cos a, -sin a) on screen (y down) is (cos a, sin a) in the world
    a = 0.7
    p0 = pixel_to_world(150.0, 150.0, 0.6, CAM)
    p1 = pixel_to_world(150.0 + 10 * math.cos(a), 150.0 - 10 * math.sin(a), 0.6, CAM)
    d = (p1 - p0)[:2]
    assert math.atan2(d[1], d[0]) == pytest.approx(a)


def test_sim_imports_without_pybullet(monkeypatch):
    monkeypatch.setitem(sys.modules, "pybullet", None)
    from zoo.sim.world import require_pybullet

    with pytest.raises(ImportError, match=r'pip install -e "\.\[sim\]"'):
        require_pybullet()


def test_simulate_without_pybullet_says_how_to_install(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "pybullet", None)
    from zoo.cli import main

    assert main(["simulate", "ckpt=whatever.ckpt"]) == 2
    err = capsys.readouterr().err
    assert 'pip install -e ".[sim]"' in err


# -- PyBullet ----------------------------------------------------------------------------------
BOX_URDF = """<?xml version="1.0"?>
<robot name="box"><link name="b">
  <contact><lateral_friction value="1.0"/></contact>
  <inertial><mass value="{mass}"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  <visual><geometry><box size="{sx} {sy} {sz}"/></geometry></visual>
  <collision><geometry><box size="{sx} {sy} {sz}"/></geometry></collision>
</link></robot>
"""


@pytest.fixture(scope="module")
def pb():
    return pytest.importorskip("pybullet", reason="zoo.sim needs PyBullet (pip install -e \".[sim]\")")


def _box(tmp_path, name, sx, sy, sz, mass=0.2):
    from zoo.sim.world import ObjectSpec

    path = tmp_path / f"{name}.urdf"
    path.write_text(BOX_URDF.format(sx=sx, sy=sy, sz=sz, mass=mass))
    return ObjectSpec(name, path, "file")


def _place(world, spec, x, y, yaw):
    world.reset()
    world.add_object(spec, x, y, yaw)
    world.settle()
    return world.render()


def test_depth_buffer_gives_the_table_distance(pb):
    from zoo.sim.world import World

    for cam in (CAM, SimCamera.from_fov((64, 96), 0.9, 0.6)):
        with World(cam) as w:
            w.reset()
            depth, rgb = w.render()
        assert depth.shape == (cam.height, cam.width) and rgb.shape == (cam.height, cam.width, 3)
        np.testing.assert_allclose(depth, cam.z, atol=2e-4)  # z-depth: the same at every pixel of a flat table


def test_render_puts_points_where_the_pinhole_model_does(pb, tmp_path):
    from zoo.sim.world import World

    plate = _box(tmp_path, "plate", 0.1, 0.06, 0.002)
    for cam in (CAM, ODD):
        with World(cam) as w:
            depth, _ = _place(w, plate, cam.x, cam.y, 0.0)
        ys, xs = np.nonzero(depth < cam.z - 0.001)
        top = world_to_pixel([cam.x, cam.y, 0.004], cam)
        assert abs(xs.mean() - top[0]) < 0.3 and abs(ys.mean() - top[1]) < 0.3
        assert len(xs) == pytest.approx(0.1 * 0.06 * cam.fx * cam.fy / top[2] ** 2, rel=0.05)
        assert np.median(depth[ys, xs]) == pytest.approx(cam.z - 0.002, abs=1.5e-3)


def _run_grasp(spec, x, y, yaw, grasp_xy, grasp_yaw, width, gripper=None):
    from zoo.sim.execute import SimParams, execute_grasp
    from zoo.sim.gripper import GripperParams
    from zoo.sim.world import World

    gp = gripper or GripperParams()
    with World(CAM) as w:
        depth, _ = _place(w, spec, x, y, yaw)
        top = w.p.getAABB(w.object_id)[1][2]
        rect = grasp_pose_to_rect([grasp_xy[0], grasp_xy[1], top], grasp_yaw, width, CAM)
        pose = rect_to_grasp_pose(rect, depth, CAM, max_opening=gp.max_opening)
        assert pose is not None
        return pose, execute_grasp(w, pose, gp, SimParams())


def test_known_good_grasp_lifts_the_box(pb, tmp_path):
    box = _box(tmp_path, "box", 0.10, 0.04, 0.05)  # long side along x before the yaw
    yaw = 0.4
    # across the narrow (4 cm) side at the centre: the closing axis is the box's y axis
    pose, out = _run_grasp(box, 0.03, -0.02, yaw, (0.03, -0.02), yaw + math.pi / 2, 0.04 + 0.02)
    assert out["success"], out
    assert out["reason"] == "lifted" and out["object_bottom"] > 0.15
    assert out["close"]["reason"] == "contact" and out["close"]["opening"] == pytest.approx(0.04, abs=0.004)


def test_grasp_beside_the_object_fails(pb, tmp_path):
    box = _box(tmp_path, "box", 0.10, 0.04, 0.05)
    _, out = _run_grasp(box, 0.0, 0.0, 0.0, (0.0, 0.09), math.pi / 2, 0.06)
    assert not out["success"] and out["reason"] == "missed"


def test_grasp_wider_than_the_gripper_fails(pb, tmp_path):
    from zoo.sim.gripper import GripperParams

    wide = _box(tmp_path, "wide", 0.16, 0.16, 0.05)  # too wide for a 0.12 m opening either way
    pose, out = _run_grasp(wide, 0.0, 0.0, 0.0, (0.0, 0.0), 0.0, 0.18, GripperParams(max_opening=0.12))
    assert pose.clipped and pose.opening == pytest.approx(0.12)
    assert not out["success"] and out["reason"] in ("blocked", "dropped")


def _oracle(camera):
    """A test double of a planar model: grasps the object across its narrow side through its centroid."""

    def predict(depth, rgb):
        mask = (depth > 0) & (depth < camera.z - 0.005)
        ys, xs = np.nonzero(mask)
        if len(xs) < 10:
            return np.zeros((0, 6))
        c = np.cov(np.stack([xs, ys]))
        evals, evecs = np.linalg.eigh(c)
        minor = evecs[:, 0]  # across the narrow side, in (x, y-down) pixels
        angle = math.atan2(-minor[1], minor[0])
        angle = (angle + math.pi / 2) % math.pi - math.pi / 2
        narrow = 4 * math.sqrt(evals[0]) * 1.0  # ~ full width of a uniform bar (sqrt(12) sigma) + margin
        return np.array([[xs.mean(), ys.mean(), angle, narrow + 14, 20.0, 1.0]])

    return predict


def test_protocol_with_an_oracle_and_determinism(pb, tmp_path):
    from zoo.sim.execute import markdown_table, run_protocol

    box = tmp_path / "bar.urdf"
    box.write_text(BOX_URDF.format(sx=0.10, sy=0.035, sz=0.05, mass=0.2))
    objects = [str(box), "synthetic/box/1"]
    runs = [run_protocol(_oracle(CAM), objects, CAM, attempts=2, grasps_per_object=1, seed=3, cache_dir=tmp_path)
            for _ in range(2)]
    a, b = runs
    assert a["overall"]["grasp_success"] == 1.0 and a["overall"]["object_success"] == 1.0, markdown_table(a)
    strip = lambda r: [{k: v for k, v in x.items()} for x in r["attempts"]]  # noqa: E731
    assert strip(a) == strip(b)  # bit-identical records (poses, heights, forces)
    assert all(r["replay_error"] == 0.0 for r in a["attempts"])  # every reset reproduces the rendered scene
    c = run_protocol(_oracle(CAM), objects, CAM, attempts=2, grasps_per_object=1, seed=4, cache_dir=tmp_path)
    assert [r["object_pose"] for r in c["attempts"]] != [r["object_pose"] for r in a["attempts"]]

    def beside(depth, rgb):  # grasps on the empty table: never lifts anything
        rows = _oracle(CAM)(depth, rgb)
        rows[:, 0] = np.where(rows[:, 0] > 150, rows[:, 0] - 100, rows[:, 0] + 100)
        return rows

    d = run_protocol(beside, objects[:1], CAM, attempts=2, grasps_per_object=1, seed=3, cache_dir=tmp_path)
    assert d["overall"]["grasp_success"] == 0.0 and d["overall"]["objects_grasped"] == 0


def test_missing_urdf_is_a_clear_error(pb, tmp_path):
    from zoo.errors import DataError
    from zoo.sim.world import resolve_object

    missing = tmp_path / "nope" / "thing.urdf"
    with pytest.raises(DataError, match=str(missing)):
        resolve_object(str(missing))
    with pytest.raises(DataError, match="random_urdfs/9999/9999.urdf"):
        resolve_object("random_urdfs/9999")
    with pytest.raises(DataError, match="not a known object"):
        resolve_object("no_such_alias")
    assert resolve_object("mug").urdf.is_file()


def test_synthetic_shapes_export_as_closed_convex_pieces(pb, tmp_path):
    from scipy.spatial import ConvexHull

    from datamodules.planar.synthetic import EXTRA_SHAPES, SHAPES
    from zoo.sim.world import World, resolve_object, synthetic_pieces

    for shape in SHAPES + EXTRA_SHAPES:
        pieces = synthetic_pieces(shape, 0)
        assert pieces and all(ConvexHull(p).volume > 0 for p in pieces)
        top = max(p[:, 2].max() for p in pieces)
        assert 0.005 < top < 0.2 and min(p[:, 2].min() for p in pieces) == pytest.approx(0.0, abs=1e-12)
    with World(CAM) as w:
        w.reset()
        w.add_object(resolve_object("synthetic/ring_handle/0", tmp_path), 0.0, 0.0, 0.0)
        w.settle()
        depth, _ = w.render()
    # a mug from above: its rim is higher than its inside bottom, which is higher than the table
    from datamodules.planar.shapes import draw_shape  # the same draw as synthetic_pieces
    import zlib

    s = draw_shape("ring_handle", np.random.default_rng([0, zlib.crc32(b"ring_handle")]), 0.006)
    assert CAM.z - depth.min() == pytest.approx(s.top, abs=3e-3)
    assert CAM.z - depth[149, 149] == pytest.approx(s.bottom, abs=3e-3)


def test_simulate_rejects_foreign_checkpoints(pb, tmp_path, capsys):
    from zoo.cli import main

    junk = tmp_path / "random.ckpt"
    junk.write_bytes(np.random.default_rng(0).bytes(256))
    assert main(["simulate", f"ckpt={junk}", "objects=[cube]", f"runs_root={tmp_path}"]) == 2
    err = capsys.readouterr().err
    assert "ckpt" in err and "random.ckpt: not a readable checkpoint (not a PyTorch checkpoint" in err and len(err.strip().splitlines()) == 1
    assert main(["simulate", f"ckpt={tmp_path / 'missing.ckpt'}"]) == 2
    assert "checkpoint not found" in capsys.readouterr().err
    assert main(["simulate", f"ckpt={junk}", "objects=[cube,nowhere/thing.urdf]"]) == 2
    assert "URDF not found" in capsys.readouterr().err
    assert not any(tmp_path.glob("simulate-*"))  # nothing written for a failed start


def test_simulate_rejects_a_model_of_another_thread(pb, tmp_path, monkeypatch, capsys):
    import lightning as L
    import torch

    from zoo import registry
    from zoo.cli import main

    class OtherThread(L.LightningModule):
        thread = "tog"
        zoo_name = "other_thread"

        def __init__(self):
            super().__init__()
            self.save_hyperparameters()
            self.lin = torch.nn.Linear(2, 2)

    monkeypatch.setattr(sys.modules[__name__], "OtherThread", OtherThread, raising=False)
    monkeypatch.setitem(registry.MODELS, "other_thread", f"{__name__}:OtherThread")
    path = tmp_path / "tog.ckpt"
    torch.save({"state_dict": OtherThread().state_dict(), "hyper_parameters": {}, "zoo_model": "other_thread",
                "pytorch-lightning_version": L.__version__}, path)
    assert main(["simulate", f"ckpt={path}", "objects=[cube]", f"runs_root={tmp_path}"]) == 2
    err = capsys.readouterr().err
    assert "ckpt" in err and "tog model" in err and "planar" in err


def test_simulate_cli_end_to_end(pb, tmp_path, run_zoo, root):
    import json

    ckpt = root / "checkpoints" / "demo" / "checkpoints" / "last.ckpt"
    fx = CAM.fx                     # no training config beside the checkpoint: the default camera
    if ckpt.is_file():              # the demo's camera is matched to its training crops (f = size * height / fov)
        import yaml

        size = yaml.safe_load((ckpt.parent.parent / "config.yaml").read_text())["data"]["image_size"]
        fx = size * 0.65 / 0.45
    else:                           # a fresh clone: an untrained GG-CNN checkpoint serves the protocol
        import lightning as L
        import torch

        from zoo.planar import GGCNN

        model = GGCNN()
        ckpt = tmp_path / "ggcnn.ckpt"
        torch.save({"state_dict": model.state_dict(), "hyper_parameters": dict(model.hparams), "zoo_model": "ggcnn",
                    "pytorch-lightning_version": L.__version__}, ckpt)
    out = tmp_path / "run"
    res = run_zoo("simulate", f"ckpt={ckpt}", "objects=[synthetic/box/0]", "attempts=1", "grasps_per_object=1",
                  f"run_dir={out}", "images=true")
    assert res.returncode == 0, res.stderr
    result = json.loads((out / "sim_results.json").read_text())
    assert result["overall"]["attempts"] == 1 and result["protocol"]["camera"]["fx"] == pytest.approx(fx, rel=1e-6)
    assert (out / "sim_results.md").read_text().count("| synthetic/box/0 |") == 1
    assert (out / "images" / "synthetic_box_0_t0.png").is_file() and (out / "simulate_config.yaml").is_file()
    assert [json.loads(x)["object"] for x in (out / "sim_objects.jsonl").read_text().splitlines()] == ["synthetic/box/0"]
    assert result["overall"]["poses"] == 1 and "top-1 success" in (out / "sim_results.md").read_text()


# -- the restore path: the settled scene kept in memory -----------------------------------------
def _fixed_trials(tmp_path):
    """A bar dropped at a fixed pose and grasps that lift it, miss it and are blocked by it."""
    bar = _box(tmp_path, "bar", 0.10, 0.035, 0.05)
    x, y, yaw = 0.02, -0.01, 0.3
    across = yaw + math.pi / 2
    return bar, (x, y, yaw), [((x, y), across, 0.055), ((x, y + 0.09), across, 0.06), ((x, y), yaw, 0.06)]


def test_free_distance_is_where_a_moving_box_first_meets_another():
    from zoo.sim.execute import free_distance

    lo, hi = np.array([-0.01, -0.01, 0.10]), np.array([0.01, 0.01, 0.12])  # a 2 cm box, 10 cm up
    block = (np.array([-0.05, -0.05, 0.0]), np.array([0.05, 0.05, 0.04]))   # its top at 4 cm
    table = ((-math.inf, -math.inf, -math.inf), (math.inf, math.inf, 0.0))
    down = np.array([0.0, 0.0, -1.0])
    assert free_distance(lo, hi, down, [block, table]) == pytest.approx(0.06)  # 10 cm down to the block's 4 cm
    assert free_distance(lo, hi, down, [table]) == pytest.approx(0.10)
    assert free_distance(lo, hi, np.array([1.0, 0.0, 0.0]), [block, table]) == math.inf  # passes over it
    slant = np.array([1.0, 0.0, -1.0]) / math.sqrt(2)  # along 45 degrees: the block's side first
    far = (np.array([0.05, -0.05, 0.0]), np.array([0.2, 0.05, 0.2]))
    assert free_distance(lo, hi, slant, [far]) == pytest.approx(0.04 * math.sqrt(2))
    assert free_distance(lo, hi, down, [(lo - 0.001, hi + 0.001)]) == 0.0  # already overlapping


def test_restore_brings_back_the_settled_scene_before_each_attempt(pb, tmp_path):
    from zoo.sim.execute import SimParams, run_trial
    from zoo.sim.gripper import GripperParams
    from zoo.sim.world import World

    bar, (x, y, yaw), grasps = _fixed_trials(tmp_path)
    with World(CAM) as w:
        snap = w.drop(bar, x, y, yaw)
        depth, _ = w.render()
        top = w.p.getAABB(w.object_id)[1][2]
        for (gx, gy), gyaw, width in grasps[::-1]:  # the lifting grasp last
            pose = rect_to_grasp_pose(grasp_pose_to_rect([gx, gy, top], gyaw, width, CAM), depth, CAM)
            out = run_trial(w, snap, pose, GripperParams(), SimParams())
            assert out["replay_error"] == 0.0  # the pose before the grasp is the settled one, exactly
        moved, _ = w.object_pose()
        assert out["success"] and moved[2] - snap.position[2] > 0.005  # the last attempt lifted the bar ...
        w.restore(snap)
        pos, orn = w.object_pose()
        assert pos.tolist() == list(snap.position) and orn.tolist() == list(snap.orientation)  # ... restored
        # one gripper served every attempt: loaded once, parked in the saved scene out of sight and reach
        from zoo.sim.gripper import Gripper

        assert w.p.getNumBodies() == 3
        gripper = w.p.getBodyUniqueId(2)
        assert w.p.getBasePositionAndOrientation(gripper)[0] == pytest.approx(Gripper.PARK)
        assert not w.p.getClosestPoints(gripper, w.object_id, 1.0) and not w.p.getClosestPoints(gripper, w.plane_id, 1.0)
        again, _ = w.render()
        assert np.array_equal(again, depth)  # the camera sees the settled scene as before the attempts
        old = snap
        w.drop(bar, x, y, yaw)
        with pytest.raises(ValueError, match="last drop"):
            w.restore(old)


def test_restore_path_outcomes_equal_the_rebuild_path(pb, tmp_path):
    from zoo.sim.execute import SimParams, run_trial
    from zoo.sim.gripper import GripperParams
    from zoo.sim.world import World

    bar, (x, y, yaw), grasps = _fixed_trials(tmp_path)
    outcomes = {}
    for path in ("rebuild", "restore"):
        with World(CAM) as w:
            snap = w.drop(bar, x, y, yaw)
            depth, _ = w.render()
            top = w.p.getAABB(w.object_id)[1][2]
            outs = []
            for (gx, gy), gyaw, width in grasps:
                pose = rect_to_grasp_pose(grasp_pose_to_rect([gx, gy, top], gyaw, width, CAM), depth, CAM)
                outs.append(run_trial(w, snap, pose, GripperParams(), SimParams(), path))
            outcomes[path] = outs
    reb, res = outcomes["rebuild"], outcomes["restore"]
    assert [o["reason"] for o in reb] == ["lifted", "missed", "blocked"]
    assert [(o["success"], o["reason"]) for o in res] == [(o["success"], o["reason"]) for o in reb]
    assert [o["close"]["reason"] for o in res] == [o["close"]["reason"] for o in reb]
    # the lift is decided once the bar rides with the gripper clear of the table, long before the full
    # path has it at success_height; the full path then lifts it all the way
    assert res[0]["decided"] == "carried" and res[0]["object_bottom"] < SimParams().success_height
    assert reb[0]["object_bottom"] > 0.15 and reb[0]["decided"] is None
    assert res[1]["decided"] == res[2]["decided"] == "lost"
    # the same descent to 10 micrometres, although the hover was skipped and the free flight leapt over
    assert res[0]["descent_error"] == pytest.approx(reb[0]["descent_error"], abs=1e-5)
    assert all(3 * a["steps"] < b["steps"] for a, b in zip(res, reb))  # far fewer steps simulated


@pytest.mark.parametrize("case", ["weak_fingers", "slippery_fingers", "one_finger_on_top"])
def test_early_exits_keep_the_outcome_of_every_step(pb, tmp_path, case):
    """Grasps whose outcome an early exit could get wrong: fingers too weak (3 N) or too slippery (friction
    0.05) to hold the bar at once, which slides before it is carried, must not be called carried while
    it slips; a grasp off the bar's centre puts one finger on its top, the other closes to shut beside
    it (the decided stall of the close) and the lift loses the bar. Each keeps the outcome, the close's
    reason and the descent of the rebuild path, which simulates every step."""
    from zoo.sim.execute import SimParams, run_trial
    from zoo.sim.gripper import GripperParams
    from zoo.sim.world import World

    bar, (x, y, yaw), _ = _fixed_trials(tmp_path)
    across = yaw + math.pi / 2
    centre, width, gp = (x, y), 0.055, GripperParams()
    if case == "weak_fingers":
        gp = GripperParams(finger_force=3.0)
    elif case == "slippery_fingers":
        gp = GripperParams(friction=0.05)
    else:
        centre, width = (x + math.cos(across) * 0.03, y + math.sin(across) * 0.03), 0.06
    out = {}
    for path in ("rebuild", "restore"):
        with World(CAM) as w:
            snap = w.drop(bar, x, y, yaw)
            depth, _ = w.render()
            top = w.p.getAABB(w.object_id)[1][2]
            pose = rect_to_grasp_pose(grasp_pose_to_rect([centre[0], centre[1], top], across, width, CAM), depth, CAM)
            out[path] = run_trial(w, snap, pose, gp, SimParams(), path)
    reb, res = out["rebuild"], out["restore"]
    assert (res["success"], res["reason"], res["close"]["reason"]) == (reb["success"], reb["reason"], reb["close"]["reason"])
    assert res["descent_error"] == pytest.approx(reb["descent_error"], abs=1e-4)
    assert res["steps"] < reb["steps"] / 3
    if case == "one_finger_on_top":
        assert reb["reason"] == "blocked" and reb["close"]["reason"] == "stalled" and res["decided"] == "lost"
    else:
        assert reb["success"] and res["decided"] == "carried"
        assert reb["close"]["reason"] == ("stalled" if case == "weak_fingers" else "contact")


def test_a_slipping_object_is_not_called_carried():
    """The carried verdict needs the object riding with the rising gripper in both fingers, clear of the
    table: a slip faster than ``slip_speed``, a finger off it, the lift's speed-up or the table still
    near each withhold it (and any one breaks the streak)."""
    from zoo.sim.execute import SimParams, _Watch

    class G:
        params = type("P", (), {"lift_speed": 0.25})()

    w = _Watch.__new__(_Watch)
    w.g = G()
    ok = dict(lin=(0.0, 0.0, 0.249), glin=(0.0, 0.0, 0.25), forces=(40.0, 40.0))
    assert w._carrying(**ok)
    assert not w._carrying(**{**ok, "lin": (0.0, 0.06, 0.25)})        # sliding along the jaw
    assert not w._carrying(**{**ok, "lin": (0.0, 0.0, 0.18)})         # left behind, falling back
    assert not w._carrying(**{**ok, "forces": (40.0, 0.0)})           # one finger off it
    assert not w._carrying(**{**ok, "glin": (0.0, 0.0, 0.2), "lin": (0.0, 0.0, 0.2)})  # still speeding up
    assert _Watch.lifted_off > 0 and _Watch.lifted_off < SimParams().success_height


def test_unknown_trial_path_is_a_config_error(pb, tmp_path):
    from zoo.errors import ConfigError
    from zoo.sim.execute import run_protocol

    with pytest.raises(ConfigError, match="trial_path"):
        run_protocol(_oracle(CAM), ["cube"], CAM, attempts=1, grasps_per_object=1, trial_path="replay", cache_dir=tmp_path)


# -- the metrics: top-1 success per pose, no grasp, lifted within N tries, total success ---------
def test_top1_success_is_the_best_grasp_once_per_pose_and_no_grasp_is_its_own_rate(pb, tmp_path):
    from zoo.sim.execute import markdown_table, run_protocol, summary_line

    calls = []

    def sometimes(depth, rgb):  # one grasp that lifts on poses 0 and 2, nothing above the threshold on pose 1
        calls.append(1)
        return np.zeros((0, 6)) if len(calls) == 2 else _oracle(CAM)(depth, rgb)

    finished = []
    res = run_protocol(sometimes, ["synthetic/box/1"], CAM, attempts=3, grasps_per_object=2, seed=3, cache_dir=tmp_path,
                       on_object=finished.append)
    ov = res["overall"]
    # rank 1 lifted on pose 0 and is executed again on pose 2 (a success does not retire a rank by default)
    assert [(r["trial"], r["rank"], r["reason"]) for r in res["attempts"]] == [
        (0, 0, "lifted"), (0, 1, "no_grasp"), (1, 0, "no_grasp"), (1, 1, "no_grasp"), (2, 0, "lifted"), (2, 1, "no_grasp")]
    assert (ov["poses"], ov["top1_successes"], ov["top1_success"]) == (3, 2, pytest.approx(2 / 3))
    assert (ov["no_grasp_poses"], ov["no_grasp_rate"], ov["top1_success_with_grasp"]) == (1, pytest.approx(1 / 3), 1.0)
    assert (ov["tries_per_object"], ov["objects_grasped"], ov["attempts"], ov["successes"]) == (6, 1, 6, 2)
    assert ov["total_success"] == ov["grasp_success"] == pytest.approx(2 / 6)
    assert [f["object"] for f in finished] == ["synthetic/box/1"] and len(finished[0]["attempts_records"]) == 6
    assert finished[0]["top1_success"] == pytest.approx(2 / 3)
    table = markdown_table(res)
    assert "| object | poses | top-1 success | no grasp | lifted within 6 tries |" in table
    assert "| synthetic/box/1 | 3 | 2/3 = 66.7% | 1 | yes | 6 | 2 |" in table
    assert summary_line(res).startswith("top-1 success 2/3 = 66.7% of the poses")
    assert "no grasp above the threshold on 1/3 = 33.3% poses" in summary_line(res)
    thesis = markdown_table(res, "thesis")
    assert "| object | grasps | successes | total success | grasped |" in thesis and "| **all** | 6 | 2 | **33.3%** |" in thesis
    assert summary_line(res, "thesis").startswith("object success (lifted within 6 tries) 1/1 = 100.0%")


def test_stop_on_success_leaves_top1_undefined(pb, tmp_path):
    from zoo.sim.execute import SimParams, markdown_table, run_protocol

    res = run_protocol(_oracle(CAM), ["synthetic/box/1"], CAM, attempts=2, grasps_per_object=1, seed=3, cache_dir=tmp_path,
                       params=SimParams(stop_on_success=True))
    assert res["overall"]["attempts"] == 1 and res["overall"]["top1_success"] is None
    assert "- (stop_on_success)" in markdown_table(res)


def _untrained_ckpt(tmp_path):
    import lightning as L
    import torch

    from zoo.planar import GGCNN

    model = GGCNN()
    ckpt = tmp_path / "ggcnn.ckpt"
    torch.save({"state_dict": model.state_dict(), "hyper_parameters": dict(model.hparams), "zoo_model": "ggcnn",
                "pytorch-lightning_version": L.__version__}, ckpt)
    return ckpt


def test_an_interrupted_simulate_keeps_the_finished_objects(pb, tmp_path, monkeypatch, capsys):
    import json

    import zoo.sim.execute as execute
    from zoo.cli import main

    def two_then_ctrl_c(predict, objects, camera, on_object=None, **kwargs):
        for name in objects[:2]:
            on_object({"object": name, "top1_success": 1.0, "attempts_records": []})
        raise KeyboardInterrupt

    monkeypatch.setattr(execute, "run_protocol", two_then_ctrl_c)
    out = tmp_path / "run"
    code = main(["simulate", f"ckpt={_untrained_ckpt(tmp_path)}", "objects=[cube,mug,duck]", f"run_dir={out}", "images=false"])
    assert code == 130
    lines = (out / "sim_objects.jsonl").read_text().splitlines()
    assert [json.loads(x)["object"] for x in lines] == ["cube", "mug"]
    captured = capsys.readouterr()
    assert f"per-object results: {out / 'sim_objects.jsonl'}" in captured.out
    assert f"interrupted: 2 of 3 objects finished, their results in {out / 'sim_objects.jsonl'}" in captured.err


def test_report_is_checked(pb, tmp_path, capsys):
    from zoo.cli import main

    assert main(["simulate", f"ckpt={_untrained_ckpt(tmp_path)}", "objects=[cube]", "report=grasp", f"runs_root={tmp_path}"]) == 2
    assert "report: must be one of top1, thesis, got 'grasp'" in capsys.readouterr().err
