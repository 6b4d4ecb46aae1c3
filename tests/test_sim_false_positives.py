"""zoo.sim.false_positives: projected ground truth, the geometric check, the measurement, the CLI."""
from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from datamodules.geometry.planar_scenes import SyntheticPlanarGenerator
from datamodules.geometry.shapes import SHAPES, draw_shape
from zoo.sim.false_positives import (
    ObjectPose,
    dense_grasps,
    geometric_check,
    ground_truth_rects,
    local_grasp,
    score_grasp,
    summarise,
)
from zoo.sim.world import SimCamera, synthetic_shape

CAM = SimCamera.from_fov((300, 300), 0.65, 0.45)          # f = 433.33 px
GEN = SyntheticPlanarGenerator(size=(300, 300))            # margin 6 px, jaw 0.5 x width in [4, 80] px


def _box(L=0.10, Wd=0.04, top=0.05):
    shape = draw_shape("box", np.random.default_rng(0))
    shape.L, shape.Wd, shape.top = L, Wd, top
    shape.radius = math.hypot(L, Wd) / 2
    return shape


# a box 10 x 4 x 5 cm whose centre is 2 cm right of and 1 cm behind the camera axis, turned by 30 degrees
POSE = ObjectPose(x=0.02, y=-0.01, z=0.0, yaw=math.radians(30))


def test_projected_ground_truth_of_a_known_box_lands_where_it_should():
    shape = _box()
    gt = ground_truth_rects(shape, np.random.default_rng(1), POSE, CAM, GEN)
    s = CAM.fx / (CAM.z - 0.05)                           # pixels per metre on the box top: 722.2
    assert gt["scale"] == pytest.approx(433.3333333 / 0.60)
    u0 = CAM.cx + CAM.fx * 0.02 / 0.60                    # 163.94: x is image right
    v0 = CAM.cy + CAM.fx * 0.01 / 0.60                    # 156.72: world -y is image down
    assert gt["centre"] == pytest.approx((u0, v0))
    r = gt["rects"]
    assert 3 <= len(r) <= 7                               # across the short side only: the long side needs 84 px of
    # opening, whose half jaw (21 mm) leaves no room on a 4 cm side
    np.testing.assert_allclose(r[:, 2], math.radians(30 + 90 - 180), atol=1e-6)   # closing across: -60 deg
    np.testing.assert_allclose(r[:, 3], 0.04 * s + 12.0, atol=1e-4)                # thickness + 2 x 6 px margin
    np.testing.assert_allclose(r[:, 4], 0.5 * (0.04 * s + 12.0), atol=1e-4)
    # the centres lie on the box's long axis, image direction (cos 30, -sin 30) from the centre, within its length
    along = (r[:, 0] - u0) * math.cos(POSE.yaw) - (r[:, 1] - v0) * math.sin(POSE.yaw)
    across = (r[:, 0] - u0) * math.sin(POSE.yaw) + (r[:, 1] - v0) * math.cos(POSE.yaw)
    np.testing.assert_allclose(across, 0.0, atol=1e-3)
    half_jaw = 0.5 * (0.04 * s + 12.0) / (2 * s)
    assert (np.abs(along) <= (0.05 - half_jaw) * s + 1e-3).all()
    # the footprint drawn for the fingers' rule is the box: 10 x 4 cm at 722 px/m
    assert gt["mask"].sum() == pytest.approx(0.10 * 0.04 * s * s, rel=0.03)
    assert gt["mask"][round(v0), round(u0)] == 1 and gt["mask"][0, 0] == 0


def test_projected_ground_truth_matches_the_rendered_box(tmp_path):
    pytest.importorskip("pybullet")
    from datamodules.geometry.planar_scenes import SyntheticPlanarGenerator as Gen
    from zoo.sim.false_positives import object_pose
    from zoo.sim.world import PhysicsParams, World, resolve_object

    spec = resolve_object("synthetic/box/0", tmp_path)
    with World(CAM, PhysicsParams()) as world:
        world.reset()
        world.add_object(spec, 0.02, -0.01, math.radians(30))
        world.settle()
        pose = object_pose(*world.object_pose())
        depth, _ = world.render()
    assert (pose.x, pose.y, pose.yaw) == pytest.approx((0.02, -0.01, math.radians(30)), abs=1e-3)
    assert pose.tilt < 1e-3
    shape, rng = synthetic_shape("box", 0)
    gt = ground_truth_rects(shape, rng, pose, CAM, GEN)
    top = CAM.z - pose.z - shape.top
    for rect in gt["rects"]:
        cx, cy = (int(round(c)) for c in rect[:2])
        assert depth[cy, cx] == pytest.approx(top, abs=2e-3)                       # the centre is on the box top
        for x, y in Gen.finger_points(rect[None])[0].reshape(-1, 2):               # the fingers on the table
            assert depth[int(round(y)), int(round(x))] == pytest.approx(CAM.z, abs=2e-3)


def test_a_ground_truth_rectangle_is_rectangle_correct_and_passes_the_geometric_check():
    shape = _box()
    gt = ground_truth_rects(shape, np.random.default_rng(1), POSE, CAM, GEN)
    family = dense_grasps(shape, GEN.half_jaw(gt["scale"]))
    for rect in gt["rects"]:                               # a perfect predictor returns one of them
        assert score_grasp(rect, gt["rects"])["correct"]
        g = local_grasp(rect, shape, POSE, CAM, max_opening=0.12)
        assert g[3] == pytest.approx(0.04 + 12.0 / gt["scale"], rel=1e-6)           # opening in metres
        res = geometric_check(shape, g, family)
        assert res["pass"] and res["reason"] == "pass"
        assert res["span"] == pytest.approx(0.04, abs=1e-3) and res["part"] == pytest.approx(0.04)


@pytest.mark.parametrize("name", SHAPES)
def test_every_ground_truth_grasp_of_every_shape_passes_when_the_gripper_opens_wide_enough(name):
    pose = ObjectPose(x=-0.01, y=0.015, z=0.0, yaw=1.1)
    for index in range(4):
        shape, rng = synthetic_shape(name, index)
        gt = ground_truth_rects(shape, rng, pose, CAM, GEN)
        family = dense_grasps(shape, GEN.half_jaw(gt["scale"]))
        assert len(gt["rects"]) and len(family)
        for rect in gt["rects"]:
            res = geometric_check(shape, local_grasp(rect, shape, pose, CAM), family)
            assert res["pass"], (name, index, rect, res)


def test_the_rectangle_score_is_the_training_metric():
    from zoo.geometry.iou import rect_match

    rng = np.random.default_rng(3)
    gts = np.c_[rng.uniform(90, 110, (6, 2)), rng.uniform(-1.5, 1.5, 6), rng.uniform(20, 60, 6), rng.uniform(8, 30, 6)]
    hits = 0
    for _ in range(300):
        p = np.r_[rng.uniform(80, 120, 2), rng.uniform(-1.6, 1.6), rng.uniform(15, 70), rng.uniform(5, 35)]
        assert score_grasp(p, gts)["correct"] == rect_match(p, gts)
        hits += rect_match(p, gts)
    assert 10 < hits < 290                                  # both answers occur
    assert not score_grasp(None, gts)["correct"] and not score_grasp(gts[0], np.zeros((0, 5)))["correct"]


def test_a_grasp_turned_by_90_degrees_on_a_long_box_fails_both():
    shape = _box(L=0.14, Wd=0.03)
    gt = ground_truth_rects(shape, np.random.default_rng(2), POSE, CAM, GEN)
    family = dense_grasps(shape, GEN.half_jaw(gt["scale"]))
    for rect in gt["rects"]:
        turned = rect.copy()
        turned[2] += math.pi / 2                           # closing along the 14 cm side with the 3 cm opening
        m = score_grasp(turned, gt["rects"])
        assert not m["correct"] and m["best_iou"] == 0.0 and m["angle_error"] == pytest.approx(90.0, abs=1e-3)
        res = geometric_check(shape, local_grasp(turned, shape, POSE, CAM, max_opening=0.12), family)
        assert not res["pass"] and res["reason"] == "finger_on_object"


def test_the_geometric_check_names_why_a_grasp_fails():
    shape = _box()
    family = dense_grasps(shape, GEN.half_jaw(CAM.fx / 0.6))
    assert geometric_check(shape, (0.2, 0.0, math.pi / 2, 0.06), family)["reason"] == "off_object"
    assert geometric_check(shape, (0.0, 0.0, math.pi / 2, 0.03), family)["reason"] == "finger_on_object"  # narrower than 4 cm
    # near the box's end the fingers would hang over it: no grasp of the family is crossed there
    assert geometric_check(shape, (0.048, 0.0, math.pi / 2, 0.06), family)["reason"] == "no_part"
    # across the box at 45 degrees: not within 30 degrees of a graspable direction; with 50 degrees allowed the
    # fingers close on the 4 cm part crossed at 45 degrees (5.7 cm of it)
    assert geometric_check(shape, (0.0, 0.0, math.radians(45), 0.07), family)["reason"] == "no_part"
    res = geometric_check(shape, (0.0, 0.0, math.radians(45), 0.07), family, angle_tol=math.radians(50))
    assert res["pass"] and res["span"] == pytest.approx(0.04 * math.sqrt(2), abs=1e-3)
    # a rim grasp of the mug opened so wide that the fingers close across the whole mug and its handle
    mug, _ = synthetic_shape("ring_handle", 0)
    fam = dense_grasps(mug, GEN.half_jaw(CAM.fx / (CAM.z - mug.top)))
    rc = mug.R - mug.t / 2
    assert geometric_check(mug, (-rc, 0.0, math.pi, 0.03), fam)["pass"]                  # the rim alone
    res = geometric_check(mug, (-rc, 0.0, math.pi, 2 * (rc + mug.R + mug.p) + 0.01), fam)
    assert res["reason"] == "wider_than_part" and res["span"] == pytest.approx(2 * mug.R + mug.p, abs=1.5e-3)
    # a grasp clipped by the gripper: the 12 cm opening is narrower than the 16 cm box's long side
    long_box = _box(L=0.16, Wd=0.07)
    fam = dense_grasps(long_box, lambda t: 0.0)
    assert geometric_check(long_box, (0.0, 0.0, 0.0, 0.12), fam)["reason"] == "finger_on_object"
    assert geometric_check(long_box, (0.0, 0.0, 0.0, 0.18), fam)["pass"]


def test_summary_counts_and_false_positive_rates():
    def row(rc, sim, geo, upright=True):
        return {"upright": upright, "rect_correct": rc, "sim_success": sim, "geometric": geo,
                "sim_reason": "lifted" if sim else "dropped", "geometric_reason": "pass" if geo else "no_part"}

    rows = [row(True, True, True), row(True, False, True), row(True, False, False), row(False, True, False),
            row(False, False, False), row(True, True, True, upright=False)]
    s = summarise(rows)
    assert (s["scenes"], s["evaluated"], s["not_upright"]) == (6, 5, 1)
    assert (s["rect_correct"], s["sim_success"], s["geometric_pass"]) == (3, 2, 2)
    assert s["rect_correct_sim_fail"] == 2 and s["fp_sim_rate"] == pytest.approx(2 / 3)
    assert s["rect_correct_geo_fail"] == 1 and s["fp_geo_rate"] == pytest.approx(1 / 3)
    assert s["rect_wrong_sim_success"] == 1 and s["geo_pass_sim_fail"] == 1
    assert s["geo_sim_agreement"] == pytest.approx(3 / 5)
    assert s["fp_sim_reasons"] == {"dropped": 2} and s["fp_geo_reasons"] == {"no_part": 1}
    empty = summarise([row(False, False, False)])
    assert empty["fp_sim_rate"] is None and empty["rect_accuracy"] == 0.0


# -- PyBullet ----------------------------------------------------------------------------------
def _consistent(result):
    rows, s = result["scenes"], result["summary"]
    ev = [r for r in rows if r["upright"]]
    assert s["evaluated"] == len(ev) and s["scenes"] == len(rows)
    assert s["rect_correct"] == sum(r["rect_correct"] for r in ev)
    assert s["sim_success"] == sum(r["sim_success"] for r in ev)
    assert s["geometric_pass"] == sum(r["geometric"] for r in ev)
    assert s["rect_correct_sim_fail"] == sum(r["rect_correct"] and not r["sim_success"] for r in ev)
    assert s["rect_correct_geo_fail"] == sum(r["rect_correct"] and not r["geometric"] for r in ev)
    assert s["rect_correct_sim_fail"] <= s["rect_correct"] and s["rect_correct_geo_fail"] <= s["rect_correct"]
    for r in rows:
        assert r["sim_reason"] in ("lifted", "missed", "dropped", "blocked", "no_grasp", "no_depth")
        assert r["sim_success"] == (r["sim_reason"] == "lifted")
        assert r["geometric"] == (r["geometric_reason"] == "pass")


def test_end_to_end_on_three_scenes_with_a_model(grasping_ggcnn, tmp_path):
    pytest.importorskip("pybullet")
    from zoo.sim.false_positives import false_positives_table

    _, model = grasping_ggcnn
    rows = false_positives_table([{"label": "ggcnn", "model": model}], tmp_path / "fp.csv",
                                 shapes=("box", "stick", "cylinder"), scenes=3, seed=0, cache_dir=tmp_path)
    result = rows[0]["result"]
    assert [r["object"] for r in result["scenes"]] == ["synthetic/box/0", "synthetic/stick/0", "synthetic/cylinder/0"]
    _consistent(result)
    assert all(r["rect"] is not None and len(r["rect"]) == 6 for r in result["scenes"])   # quality 0: always a grasp
    with open(tmp_path / "fp.csv") as f:
        table = list(csv.DictReader(f))
    assert len(table) == 1 and table[0]["label"] == "ggcnn" and table[0]["model"] == "ggcnn"
    assert int(table[0]["rect_correct"]) == result["summary"]["rect_correct"]
    assert int(table[0]["sim_success"]) == result["summary"]["sim_success"]


def test_the_labels_themselves_through_the_simulator(tmp_path):
    pytest.importorskip("pybullet")
    from zoo.sim.execute import run_protocol
    from zoo.sim.false_positives import rectangle_false_positives

    res = rectangle_false_positives("oracle", shapes=("box", "stick"), scenes=2, seed=0, cache_dir=tmp_path)
    _consistent(res)
    assert res["summary"]["rect_correct"] == 2 and res["summary"]["geometric_pass"] == 2
    assert res["summary"]["sim_success"] == 2 and res["summary"]["fp_sim_rate"] == 0.0
    assert all(r["replay_error"] < 1e-9 for r in res["scenes"])
    # the execution is zoo simulate's rank 1: replaying the box's label through run_protocol gives the same outcome
    box = res["scenes"][0]
    out = run_protocol(lambda depth, rgb: np.asarray([box["rect"]]), ["synthetic/box/0"], CAM, attempts=1,
                       grasps_per_object=1, seed=0, cache_dir=tmp_path)
    assert out["attempts"][0]["success"] == box["sim_success"] and out["attempts"][0]["reason"] == box["sim_reason"]


def test_simulate_cli_false_positives(grasping_ggcnn, tmp_path, capsys):
    pytest.importorskip("pybullet")
    from zoo.cli import main

    path, _ = grasping_ggcnn
    out = tmp_path / "run"
    code = main(["simulate", "mode=false_positives", f"false_positives.ckpts=[{path},oracle]", "false_positives.scenes=2",
                 "false_positives.shapes=[box]", "false_positives.labels=[random,labels]", f"run_dir={out}"])
    assert code == 0, capsys.readouterr().err
    with open(out / "false_positives.csv") as f:
        table = list(csv.DictReader(f))
    assert [r["label"] for r in table] == ["random", "labels"] and [r["scenes"] for r in table] == ["2", "2"]
    assert table[1]["rect_accuracy"] == "1.0"
    with open(out / "false_positives_scenes.csv") as f:
        scenes = list(csv.DictReader(f))
    assert [(s["label"], s["object"]) for s in scenes] == [("random", "synthetic/box/0"), ("random", "synthetic/box/1"),
                                                           ("labels", "synthetic/box/0"), ("labels", "synthetic/box/1")]
    md = (out / "false_positives.md").read_text()
    assert "| random | 2 |" in md and "| labels | 2 | 2/2 = 100.0% |" in md
    assert len(json.loads((out / "false_positives.json").read_text())) == 2


@pytest.mark.parametrize("args, key", [
    (["false_positives.scenes=0"], "false_positives.scenes"),
    (["false_positives.iou=1.5"], "false_positives.iou"),
    (["false_positives.shapes=[box,blob]"], "false_positives.shapes"),
    (["false_positives.labels=[a,b]"], "false_positives.labels"),
    (["+false_positives.bogus=1"], "false_positives.bogus"),
    (["mode=sometimes"], "mode"),
    (["false_positives.ckpts=[nowhere.ckpt]"], "false_positives.ckpts"),
])
def test_simulate_cli_false_positives_bad_input(grasping_ggcnn, tmp_path, capsys, args, key):
    pytest.importorskip("pybullet")
    from zoo.cli import main

    path, _ = grasping_ggcnn
    assert main(["simulate", "mode=false_positives", f"ckpt={path}", f"runs_root={tmp_path}", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert key in err and len(err.splitlines()) == 1


def test_simulate_cli_false_positives_over_a_study_runs_folder(grasping_ggcnn, tmp_path, capsys):
    """Every trial of a sweep's runs folder, with the camera and the ground truth's pixel rules of its training data."""
    pytest.importorskip("pybullet")
    import shutil

    from zoo.cli import main

    path, _ = grasping_ggcnn
    runs = tmp_path / "runs" / "study"
    for k, margin in enumerate((3.0, 9.0)):
        (runs / f"trial-000{k}" / "checkpoints").mkdir(parents=True)
        shutil.copy(path, runs / f"trial-000{k}" / "checkpoints" / "last.ckpt")
        (runs / f"trial-000{k}" / "config.yaml").write_text(
            f"data:\n  source: synthetic\n  image_size: 96\n  generator:\n    margin_px: {margin}\n")
    (runs / "trial-0002").mkdir()                           # a trial that failed before saving: left out
    out = tmp_path / "run"
    assert main(["simulate", "mode=false_positives", f"false_positives.runs_dir={runs}", "false_positives.scenes=1",
                 f"run_dir={out}"]) == 0, capsys.readouterr().err
    with open(out / "false_positives.csv") as f:
        table = list(csv.DictReader(f))
    assert [r["label"] for r in table] == ["trial-0000", "trial-0001"]
    assert [r["run_dir"] for r in table] == [str(runs / "trial-0000"), str(runs / "trial-0001")]
    rows = json.loads((out / "false_positives.json").read_text())
    assert [r["result"]["protocol"]["generator"]["margin_px"] for r in rows] == [3.0, 9.0]
    assert rows[0]["result"]["protocol"]["camera"]["fx"] == pytest.approx(96 * 0.65 / 0.45)
    assert main(["simulate", "mode=false_positives", f"false_positives.runs_dir={tmp_path / 'nowhere'}",
                 f"runs_root={tmp_path}"]) == 2
    assert "false_positives.runs_dir" in capsys.readouterr().err
    # checkpoint=tested: the checkpoint each run's test_metrics.json names, found in the run's own folder
    shutil.move(runs / "trial-0001" / "checkpoints" / "last.ckpt", runs / "trial-0001" / "checkpoints" / "best-epoch003.ckpt")
    (runs / "trial-0001" / "test_metrics.json").write_text(json.dumps({"ckpt": "/moved/away/checkpoints/best-epoch003.ckpt"}))
    out2 = tmp_path / "tested"
    assert main(["simulate", "mode=false_positives", f"false_positives.runs_dir={runs}", "false_positives.checkpoint=tested",
                 "false_positives.scenes=1", f"run_dir={out2}"]) == 0, capsys.readouterr().err
    with open(out2 / "false_positives.csv") as f:
        assert [r["ckpt"] for r in csv.DictReader(f)] == [str(runs / "trial-0001" / "checkpoints" / "best-epoch003.ckpt")]
    (runs / "trial-0001" / "checkpoints" / "best-epoch003.ckpt").unlink()
    assert main(["simulate", "mode=false_positives", f"false_positives.runs_dir={runs}", "false_positives.checkpoint=tested",
                 f"run_dir={tmp_path / 'x'}"]) == 2
    assert "best-epoch003.ckpt is missing" in capsys.readouterr().err


def test_bad_arguments_of_the_library_call():
    from zoo.errors import ConfigError
    from zoo.sim.false_positives import rectangle_false_positives

    with pytest.raises(ConfigError, match="false_positives.shapes.*blob"):
        rectangle_false_positives("oracle", shapes=("box", "blob"))
    with pytest.raises(ConfigError, match="false_positives.scenes"):
        rectangle_false_positives("oracle", scenes=0)
    with pytest.raises(ConfigError, match="false_positives.generator.*margin_px"):
        rectangle_false_positives("oracle", generator={"margin_px": -1.0})
    with pytest.raises(ConfigError, match="model.*'perfect'"):
        rectangle_false_positives("perfect")
    with pytest.raises(TypeError, match="model must be"):
        rectangle_false_positives(42)
