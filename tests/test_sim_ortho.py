"""The orthographic-view grasping pipeline of ``zoo simulate views=ortho``, one step at a time.

Every step is checked on an object whose correct grasp is known: a box of 10 x 4 x 5 cm turned
by ``YAW`` about z, centred at ``(X0, Y0)`` on the table; the right grasp closes across its 4 cm
side through its centre, from above. See :mod:`zoo.sim.ortho` for the steps.
"""
import math

import numpy as np
import pytest

from zoo.ortho.grasps import view_depth_image, view_grasp_to_6dof
from zoo.sim.execute import GraspPose, SimParams
from zoo.sim.metric import default_camera
from zoo.sim.ortho import TABLE, camera_points, gripper_pose, ortho_planner, view_pixel

X0, Y0, YAW = 0.03, -0.02, 0.4
SIZE = (0.10, 0.04, 0.05)
CAM = default_camera()
PIXEL = view_pixel(CAM)
UP = np.array([0.0, 0.0, 1.0])


def _box_top(mirror: bool = False, step: float = 0.002) -> np.ndarray:
    """The points a camera straight above sees of the box: its top face (a grid, 2 mm apart)."""
    L, W, H = SIZE
    a, b = np.meshgrid(np.arange(-L / 2, L / 2 + 1e-9, step), np.arange(-W / 2, W / 2 + 1e-9, step), indexing="ij")
    a, b = a.ravel(), b.ravel()
    keep = ~((a > 0.02) & (b > 0.01))           # a notch: no symmetry, so the GOOD frame is unambiguous
    a, b = a[keep], b[keep]
    if mirror:
        b = -b
    c, s = math.cos(YAW), math.sin(YAW)
    return np.stack([X0 + c * a - s * b, Y0 + s * a + c * b, np.full(a.shape, H)], 1)


def _short_axis() -> np.ndarray:
    return np.array([-math.sin(YAW), math.cos(YAW), 0.0])


class ViewOracle:
    """A planar "model" that grasps a depth image's top surface (the pixels within 1 cm of the
    nearest) across its narrow side at its centroid."""

    input_size = (300, 300)

    def predict_grasps(self, depth, rgb=None, n=1):
        ys, xs = np.nonzero(depth < depth.min() + 0.01)
        if len(xs) < 10:
            return np.zeros((0, 6))
        ev, evec = np.linalg.eigh(np.cov(np.stack([xs, ys]).astype(np.float64)))
        minor = evec[:, 0]
        angle = (math.atan2(-minor[1], minor[0]) + math.pi / 2) % math.pi - math.pi / 2
        return np.array([[xs.mean(), ys.mean(), angle, math.sqrt(12 * ev[0]) + 14, 20.0, 1.0]])


# -- step 2: which side the view is seen from -------------------------------------------------------
def test_the_view_is_seen_from_the_camera_side():
    """A box top and its mirror image: GOOD's frame makes +w point down for one of them (Z = X x Y
    flips under a mirror), so without ``toward`` one view would look up through the table."""
    sides = []
    for mirror in (False, True):
        cloud = _box_top(mirror)
        _, plain = view_depth_image(cloud, bins=100, pixel=PIXEL, order_bins=15)
        _, facing = view_depth_image(cloud, bins=100, pixel=PIXEL, order_bins=15, toward=UP)
        sides.append(float(plain["side"] * plain["R"][plain["plane"][2]] @ UP))
        assert facing["side"] * facing["R"][facing["plane"][2]] @ UP == pytest.approx(1.0, abs=1e-6)
    assert sorted(np.sign(sides)) == [-1.0, 1.0]          # one of the two views came from below the table


# -- step 3: the view as a depth image, at the camera's pixel size, with the table around -----------
def test_view_image_has_the_camera_scale_and_the_table_as_background():
    cloud = _box_top(step=0.001)                           # denser than the pixels: no holes to close
    depth, info = view_depth_image(cloud, bins=120, pixel=PIXEL, toward=UP, support=TABLE, order_bins=15,
                                   camera_distance=0.5, close=1)
    assert info["pixel"] == pytest.approx(PIXEL) and depth.shape == (120, 120)
    top = depth < 0.5 + 1e-6                               # the top face: at the camera distance
    assert depth[~top] == pytest.approx(0.5 + SIZE[2], abs=1e-6)     # the table: 5 cm behind the top face
    area = top.sum() * PIXEL ** 2
    notch = 0.03 * 0.01
    assert area == pytest.approx(SIZE[0] * SIZE[1] - notch, rel=0.12)  # the box at the camera's scale
    rows, cols = np.nonzero(top)
    ev = np.linalg.eigvalsh(np.cov(np.stack([cols, rows]).astype(np.float64)))
    assert math.sqrt(12 * ev[0]) * PIXEL == pytest.approx(SIZE[1], rel=0.15)   # 4 cm across
    # filling the image instead (the earlier behaviour): pixels of L / bins, the box 120 px long
    _, fill = view_depth_image(cloud, bins=300, toward=UP, order_bins=15)
    assert fill["pixel"] == pytest.approx(fill["L"] / 300) and fill["pixel"] < PIXEL / 4


def test_side_view_background_meets_the_table():
    """A view whose rays are horizontal: pixels above the table see nothing (the cap behind the
    object), pixels below it the table's edge (at the nearest level)."""
    rng = np.random.default_rng(0)
    # a tall thin slab standing on the table: its side face (facing +x) is what the camera sees
    pts = np.stack([np.full(3000, 0.02), rng.uniform(-0.03, 0.03, 3000), rng.uniform(0.0, 0.2, 3000)], 1)
    pts[:, 0] += rng.normal(0, 1e-4, 3000)
    depth, info = view_depth_image(pts, bins=200, pixel=0.002, toward=[1.0, 0, 0], support=TABLE, order_bins=15,
                                   close=1)
    w = info["side"] * info["R"][info["plane"][2]]
    assert abs(w @ UP) < 1e-3                             # a side view
    assert depth.min() == pytest.approx(0.5, abs=1e-6)


# -- step 5: view rectangle -> 6-DoF, the known grasp ---------------------------------------------
@pytest.mark.parametrize("mirror", [False, True])
def test_view_grasp_comes_back_as_the_known_6dof_grasp(mirror):
    cloud = _box_top(mirror)
    depth, info = view_depth_image(cloud, bins=300, pixel=PIXEL, toward=UP, support=TABLE, order_bins=15)
    rect = ViewOracle().predict_grasps(depth)[0]
    g = view_grasp_to_6dof(rect, info, cloud)
    pose = g.pose
    # the centroid of the notched top lies off the box centre along its long axis
    notch_shift = -(0.03 * 0.01) * np.array([0.035, 0.015]) / (SIZE[0] * SIZE[1] - 0.03 * 0.01)
    c, s = math.cos(YAW), math.sin(YAW)
    b = notch_shift[1] * (-1 if mirror else 1)
    centre = np.array([X0 + c * notch_shift[0] - s * b, Y0 + s * notch_shift[0] + c * b, SIZE[2]])
    assert np.allclose(pose[:3, 3], centre, atol=0.002)
    assert np.allclose(pose[:3, 2], [0, 0, -1], atol=1e-6)                   # approach straight down
    # across the notched top's narrow direction: its minor principal axis in the world (x, y)
    ev, evec = np.linalg.eigh(np.cov(cloud[:, :2].T))
    minor = np.r_[evec[:, 0], 0.0]
    assert abs(abs(pose[:3, 0] @ minor) - 1) < 1 - math.cos(math.radians(1.5))
    assert abs(abs(pose[:3, 0] @ _short_axis()) - 1) < 1 - math.cos(math.radians(6))    # about the 4 cm side
    assert g.width == pytest.approx(SIZE[1] + 14 * PIXEL, abs=0.006)


# -- step 6: gripper pose, table clearance --------------------------------------------------------
def _view_grasp(rotation, centre, width=0.06):
    from zoo.ortho.grasps import ViewGrasp

    pose = np.eye(4)
    pose[:3, :3] = rotation
    pose[:3, 3] = centre
    return ViewGrasp(pose=pose, width=width, jaw=0.02, quality=0.9)


def test_gripper_pose_of_a_top_down_view_grasp():
    closing = _short_axis()
    approach = np.array([0.0, 0.0, -1.0])
    rot = np.stack([closing, np.cross(approach, closing), approach], 1)
    p = gripper_pose(_view_grasp(rot, [X0, Y0, 0.05]), SimParams(), 0.12)
    assert isinstance(p, GraspPose)
    assert p.position == pytest.approx((X0, Y0, 0.05 - 0.025))             # grasp_depth below the surface
    m = p.matrix()
    assert np.allclose(m[:, 2], UP) and np.allclose(m[:, 0], closing) and np.linalg.det(m) == pytest.approx(1.0)
    assert p.yaw == pytest.approx(YAW + math.pi / 2)
    low = gripper_pose(_view_grasp(rot, [X0, Y0, 0.01]), SimParams(), 0.12)
    assert low.position[2] == pytest.approx(SimParams().table_clearance)   # fingertips clear of the table


def test_gripper_pose_of_a_side_grasp_is_lifted_clear_of_the_table():
    from zoo.sim.gripper import lowest_point

    approach = np.array([-1.0, 0.0, 0.0])
    vertical = np.stack([UP, np.cross(approach, UP), approach], 1)     # closing axis vertical: the palm's end is lowest
    assert lowest_point(vertical @ np.diag([1.0, -1.0, -1.0]), 0.06) == pytest.approx(-0.10)
    p = gripper_pose(_view_grasp(vertical, [0.05, 0.0, 0.03]), SimParams(), 0.12)
    assert p.position[2] == pytest.approx(0.10 + SimParams().table_clearance)
    assert p.position[0] == pytest.approx(0.05 - 0.025)                 # grasp_depth along the approach (-x)
    flat = np.stack([np.array([0.0, 1.0, 0.0]), np.cross(approach, [0.0, 1.0, 0.0]), approach], 1)
    p = gripper_pose(_view_grasp(flat, [0.05, 0.0, 0.03]), SimParams(), 0.12)   # closing axis horizontal
    assert p.position[2] == pytest.approx(0.03)                        # the palm's 1.5 cm half-depth is clear
    rising = np.stack([np.array([1.0, 0, 0]), np.array([0, -1.0, 0]), UP], 1)
    assert gripper_pose(_view_grasp(rising, [0.0, 0.0, 0.02]), SimParams(), 0.12) == "from_below"


# -- steps 1-7 in PyBullet -----------------------------------------------------------------------
BOX_URDF = """<?xml version="1.0"?>
<robot name="box"><link name="base">
<contact><lateral_friction value="1.0"/></contact>
<inertial><origin xyz="0 0 0"/><mass value="0.2"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
<visual><geometry><box size="{sx} {sy} {sz}"/></geometry></visual>
<collision><geometry><box size="{sx} {sy} {sz}"/></geometry></collision>
</link></robot>
"""


@pytest.fixture(scope="module")
def pb():
    return pytest.importorskip("pybullet", reason="zoo.sim needs PyBullet (pip install -e \".[sim]\")")


def test_camera_points_and_the_executed_ortho_grasp(pb, tmp_path):
    from zoo.sim.execute import execute_grasp
    from zoo.sim.gripper import GripperParams
    from zoo.sim.world import ObjectSpec, World

    path = tmp_path / "box.urdf"
    path.write_text(BOX_URDF.format(sx=SIZE[0], sy=SIZE[1], sz=SIZE[2]))
    spec = ObjectSpec("box", path, "file")
    with World(CAM) as w:
        w.reset()
        w.add_object(spec, X0, Y0, YAW)
        w.settle()
        depth, rgb = w.render()
        # step 1: the cloud is the box's top face (and the sides the camera sees), in world metres
        pts = camera_points(depth, CAM)
        c, s = math.cos(YAW), math.sin(YAW)
        a = (pts[:, 0] - X0) * c + (pts[:, 1] - Y0) * s
        b = -(pts[:, 0] - X0) * s + (pts[:, 1] - Y0) * c
        assert np.abs(a).max() < SIZE[0] / 2 + 0.004 and np.abs(b).max() < SIZE[1] / 2 + 0.004
        assert np.median(pts[:, 2]) == pytest.approx(SIZE[2], abs=0.002)
        # steps 2-6: the planned grasp is the known one
        plan = ortho_planner(ViewOracle(), CAM, SimParams(), 0.12, 1)
        image, rows, poses = plan(depth, rgb)
        assert image.shape == (300, 300) and len(poses) == 1
        pose = poses[0]
        m = pose.matrix()
        # from above: the GOOD frame of the partial cloud (the top face and the sides the camera sees
        # in perspective) is within a few degrees of the box's
        assert m[:, 2] @ UP > math.cos(math.radians(5))
        assert abs(abs(m[:, 0] @ _short_axis()) - 1) < 1 - math.cos(math.radians(5))
        assert np.hypot(pose.position[0] - X0, pose.position[1] - Y0) < 0.006
        assert pose.position[2] == pytest.approx(SIZE[2] - 0.025, abs=0.003)
        assert SIZE[1] < pose.opening < 0.12
        # step 7: executed along that approach, it lifts the box
        out = execute_grasp(w, pose, GripperParams(), SimParams())
    assert out["success"] and out["reason"] == "lifted", out
    assert out["close"]["opening"] == pytest.approx(SIZE[1], abs=0.004)


def test_ortho_protocol_on_a_synthetic_object(pb, tmp_path):
    from zoo.sim.execute import run_protocol

    res = run_protocol(None, ["synthetic/box/1"], CAM, attempts=2, grasps_per_object=1, seed=0, cache_dir=tmp_path,
                       planner=ortho_planner(ViewOracle(), CAM, SimParams(), 0.12, 1),
                       params=SimParams(stop_on_success=False))
    assert res["overall"]["attempts"] == 2 and res["overall"]["grasp_success"] == 1.0, res["overall"]
    for rec in res["attempts"]:
        m = np.asarray(rec["grasp"]["rotation"]).reshape(3, 3)
        assert m[2, 2] > 0.99                                           # a flat box: the top view, from above


def test_restaurant_objects_and_the_thesis_preset(pb, tmp_path, run_zoo):
    from datamodules.objects import OBJECT_CLASSES
    from zoo.sim.world import World, resolve_object

    spec = resolve_object("restaurant/mug/1", tmp_path)
    assert spec.source == "restaurant" and spec.urdf.is_file()
    assert len(list(tmp_path.glob("restaurant_mug_1_*.obj"))) == 2          # body and handle
    with World(CAM) as w:
        w.reset()
        w.add_object(spec, 0.0, 0.0, 0.0)
        w.settle()
        assert w.object_bottom() == pytest.approx(0.0, abs=0.004)           # standing on the table
    res = run_zoo("simulate", "ckpt=x.ckpt", "preset=thesis", "views=ortho", "--cfg", "job")
    assert res.returncode == 0, res.stderr
    import yaml

    cfg = yaml.safe_load(res.stdout)
    assert cfg["objects"] == [f"restaurant/{c}/{i}" for c in OBJECT_CLASSES for i in range(3)]
    assert cfg["attempts"] == 3 and cfg["grasps_per_object"] == 1 and cfg["execution"]["stop_on_success"] is False


def test_simulate_views_ortho_end_to_end(pb, tmp_path, run_zoo):
    """`zoo simulate views=ortho` on one object: each executed grasp approaches orthogonally to its
    view plane (the gripper's z is the view normal), from the camera's side, above the table."""
    import json

    import lightning as L
    import torch

    from zoo.planar import GGCNN

    torch.manual_seed(0)
    model = GGCNN(quality_threshold=0.1)
    with torch.no_grad():
        model.net.heads["quality"].bias.fill_(1.0)          # untrained weights, but grasps above the threshold
    ckpt = tmp_path / "ggcnn.ckpt"
    torch.save({"state_dict": model.state_dict(), "hyper_parameters": dict(model.hparams), "zoo_model": "ggcnn",
                "pytorch-lightning_version": L.__version__}, ckpt)
    out = tmp_path / "run"
    res = run_zoo("simulate", f"ckpt={ckpt}", "objects=[restaurant/mug/0]", "attempts=1", "grasps_per_object=2",
                  "views=ortho", f"run_dir={out}", "images=true", "execution.stop_on_success=false")
    assert res.returncode == 0, res.stderr
    result = json.loads((out / "sim_results.json").read_text())
    assert result["views"] == "ortho" and result["per_category"]["restaurant/mug"]["objects"] == 1
    executed = [r for r in result["attempts"] if "steps" in r]
    assert executed, result["overall"]
    for rec in executed:
        g = rec["grasp"]
        rot = np.asarray(g["rotation"]).reshape(3, 3)
        assert np.allclose(rot.T @ rot, np.eye(3), atol=1e-9)
        assert np.allclose(rot[:, 2], g["view_normal"], atol=1e-9)          # approach = -normal of the view plane
        assert rot[2, 2] >= 0 and g["position"][2] >= 0.004 - 1e-9
        assert np.hypot(*g["position"][:2]) < 0.45 / math.sqrt(2) + 0.06     # inside the 0.45 m wide view
    assert (out / "images" / "restaurant_mug_0_t0.png").is_file()


def test_ortho_options_and_categories_are_checked():
    from zoo.errors import ConfigError, DataError
    from zoo.sim.execute import object_category
    from zoo.sim.ortho import ortho_options

    assert ortho_options({"order_bins": 300, "order": "spatial"}) == {"order_bins": 300, "order": "spatial"}
    for bad, key in (({"order_bins": 0}, "ortho.order_bins"), ({"order": "random"}, "ortho.order"),
                     ({"pixel": -1.0}, "ortho.pixel"), ({"bins": 3}, "ortho.bins")):
        with pytest.raises(ConfigError, match=key):
            ortho_options(bad)
    assert object_category("restaurant/mug/2") == "restaurant/mug" and object_category("mug") == "mug"
    assert object_category("synthetic/box") == "synthetic/box" and object_category("random_urdfs/000") == "random_urdfs"
    cloud = _box_top()
    with pytest.raises(ConfigError, match="pixel"):
        view_depth_image(cloud, bins=64, pixel=0.0)
    with pytest.raises(DataError, match="toward"):
        view_depth_image(cloud, bins=64, toward=[0.0, 0.0, 0.0])
    with pytest.raises(DataError, match="support"):
        view_depth_image(cloud, bins=64, support=((0, 0, 0), (0, 0, 0)))
    with pytest.raises(DataError, match="no point"):           # 2 pixels of 1 um at the centre: between grid points
        view_depth_image(cloud, bins=2, pixel=1e-6)
