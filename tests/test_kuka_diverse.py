"""`zoo data make kuka_diverse`: splits, the antipodal check, labelling by execution, Jacquard's layout read
back by the Jacquard reader, resuming, and the re-render from the compact labels."""
from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

pytest.importorskip("pybullet")

from datamodules.planar import PlanarGraspDataModule  # noqa: E402
from datamodules.planar.jacquard import JacquardDataset, read_jacquard_grasps  # noqa: E402
from zoo.cli import main  # noqa: E402
from zoo.errors import ConfigError  # noqa: E402
from zoo.sim.execute import SimParams  # noqa: E402
from zoo.sim.labelling import (  # noqa: E402
    NAMED_OBJECTS,
    LabelParams,
    antipodal_check,
    benchmark_scenes,
    candidates,
    label_stats,
    make_kuka_diverse,
    object_split,
    parse_objects,
    read_labels,
)
from zoo.sim.world import SimCamera  # noqa: E402

SMALL = ["--image-size", "160", "--positions", "4", "--angles", "4", "--openings", "0.08,0.11", "--budget", "4",
         "--scenes-per-object", "1"]


def test_splits_follow_the_benchmark():
    names = parse_objects(None)
    assert len(names) == 1000 + len(NAMED_OBJECTS)
    splits = [object_split(n) for n in names]
    assert splits.count("test") == 100 and splits.count("train") == 900
    assert object_split("random_urdfs/120") == "test" and object_split("random_urdfs/121") == "train"
    assert object_split("duck") == "named"
    total = {s: sum(benchmark_scenes(n) for n in names if object_split(n) == s) for s in ("train", "test")}
    assert total == {"train": 2000, "test": 300}
    assert parse_objects("1,2,3,4,10") == [f"random_urdfs/{i:03d}" for i in (1, 2, 3, 4, 10)]
    assert parse_objects("8-10,mug") == ["random_urdfs/008", "random_urdfs/009", "random_urdfs/010", "mug"]
    for bad in ("1000", "x", "5-2", ","):
        with pytest.raises(ConfigError, match="--objects"):
            parse_objects(bad)


def test_antipodal_check_on_a_box():
    """A 4 cm x 10 cm x 3 cm box seen from 0.6 m: closing across its 4 cm side with a 6 cm opening
    passes (normals along the axis); 3 cm lands a finger on it; along the 10 cm side with 6 cm too;
    a closing axis at 45 degrees to the faces is outside a 30 degree cone."""
    cam = SimCamera.from_fov((200, 200), 0.6, 0.3)
    ppm = cam.fx / 0.6                                          # pixels per metre on the table
    depth = np.full((200, 200), 0.6, np.float32)
    hw, hl = int(0.02 * ppm), int(0.05 * ppm)
    depth[100 - hl:100 + hl + 1, 100 - hw:100 + hw + 1] = 0.57  # long side along the image rows
    zc = 0.57
    w = lambda m: m * cam.fx / zc                               # noqa: E731
    rects = np.array([[100, 100, 0.0, w(0.06), w(0.02)],        # across the 4 cm side
                      [100, 100, 0.0, w(0.03), w(0.02)],        # opening narrower than the box
                      [100, 100, math.pi / 2, w(0.06), w(0.02)],  # along the 10 cm side
                      [100, 100, math.pi / 4, w(0.11), w(0.02)]], np.float32)
    score = antipodal_check(rects, depth, cam, SimParams(), cone_deg=30.0)
    assert score[0] > 0.9
    assert score[1] == 0 and score[2] == 0 and score[3] == 0


def _antipodal_reference(rects, depth, cam, sim, cone_deg):
    """The antipodal check one rectangle at a time (as first written): the vectorised check must score alike."""
    from zoo.sim.gripper import FINGER_SIZE

    h_img, w_img = depth.shape
    height = np.where(depth > 0, cam.z - depth, 0.0).astype(np.float32)
    smooth = cv2.GaussianBlur(height, (0, 0), 2.0)
    gx, gy = cv2.Sobel(smooth, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(smooth, cv2.CV_32F, 0, 1, ksize=3)
    out = np.zeros(len(rects), np.float32)
    for i, (u, v, a, w, j) in enumerate(np.asarray(rects, np.float64)):
        r, c = int(round(v)), int(round(u))
        patch = depth[max(0, r - 2):r + 3, max(0, c - 2):c + 3]
        z = patch[patch > 0]
        zc = float(np.median(z)) if z.size else 0.0
        if zc <= 0:
            continue
        tip = max(cam.z - zc - sim.grasp_depth, sim.table_clearance)
        t = FINGER_SIZE[0] * cam.fx / zc
        d, n = np.array([math.cos(a), -math.sin(a)]), np.array([math.sin(a), math.cos(a)])
        s = np.arange(-(w / 2 + t), w / 2 + t + 1e-9, 1.0)
        pts = np.array([u, v]) + s[None, :, None] * d + np.linspace(-j / 2, j / 2, 3)[:, None, None] * n
        ix, iy = np.rint(pts[..., 0]).astype(int), np.rint(pts[..., 1]).astype(int)
        inside = (ix >= 0) & (ix < w_img) & (iy >= 0) & (iy < h_img)
        prof = np.where(inside, height[iy.clip(0, h_img - 1), ix.clip(0, w_img - 1)], 0.0).max(0)
        foot = np.abs(s) >= w / 2
        solid = (prof > tip + 0.003) & ~foot
        if (prof[foot] > tip).any() or not solid.any():
            continue
        idx = np.nonzero(solid)[0]
        cos = []
        for k, sign in ((idx[-1], 1.0), (idx[0], -1.0)):
            x, y = int(ix[1, k].clip(0, w_img - 1)), int(iy[1, k].clip(0, h_img - 1))
            g = -np.array([gx[y, x], gy[y, x]], np.float64)
            norm = float(np.linalg.norm(g))
            cos.append(float(np.dot(g, d) * sign / norm) if norm > 1e-9 else 0.0)
        if min(cos) >= math.cos(math.radians(cone_deg)):
            out[i] = min(cos)
    return out


def test_antipodal_check_scores_as_the_per_rectangle_check():
    """A box, a box turned by 30 degrees, a lying cylinder and a hole in the depth, some shapes cut
    by the image border: every candidate's score is the one-at-a-time check's, to the bit."""
    cam = SimCamera.from_fov((240, 240), 0.6, 0.3)
    depth = np.full((240, 240), 0.6, np.float32)
    depth[40:90, 30:60] = 0.565
    turned = cv2.boxPoints(((160.0, 70.0), (60.0, 28.0), 30.0)).astype(np.int32)
    cv2.fillPoly(depth, [turned], 0.57)
    xs = np.arange(240)
    depth[150:230, :] = np.where(np.abs(xs - 120) < 25, 0.6 - np.sqrt(np.clip(25.0 ** 2 - (xs - 120.0) ** 2, 0, None)) / 500,
                                 0.6)[None, :].astype(np.float32)
    depth[0:30, 200:240] = 0.58                                  # cut by the border
    depth[60:64, 40:44] = 0.0                                    # no depth here
    rng = np.random.default_rng(0)
    params = LabelParams(image_size=240, positions=60, angles=12, openings=(0.03, 0.05, 0.08, 0.11))
    rects, _ = candidates(depth < 0.599, depth, cam, params, rng)
    rects = np.concatenate([rects, [[239.0, 0.0, 0.3, 40.0, 8.0], [0.0, 120.0, 1.2, 3.0, 2.0]]]).astype(np.float32)
    for cone in (30.0, 45.0, 60.0):
        score = antipodal_check(rects, depth, cam, SimParams(), cone)
        ref = _antipodal_reference(rects, depth, cam, SimParams(), cone)
        assert np.array_equal(score, ref), cone
        assert 0 < (score > 0).sum() < len(score)
    assert antipodal_check(np.zeros((0, 5), np.float32), depth, cam, SimParams(), 45.0).shape == (0,)


def test_batched_grasp_poses_equal_one_at_a_time():
    from zoo.sim.execute import rect_to_grasp_pose, rects_to_grasp_poses

    cam = SimCamera.from_fov((160, 160), 0.6, 0.3)
    depth = np.full((160, 160), 0.6, np.float32)
    depth[60:100, 70:90] = 0.55
    depth[:10, :10] = 0.0
    rows = np.array([[80, 80, 0.3, 30, 8], [2, 2, -1.0, 20, 5], [150, 20, 1.5, 200, 5]], np.float64)
    batch = rects_to_grasp_poses(rows, depth, cam, max_opening=0.1)
    assert [repr(g) for g in batch] == [repr(rect_to_grasp_pose(r, depth, cam, max_opening=0.1)) for r in rows]  # nan quality
    assert batch[1] is None and batch[2].clipped and rects_to_grasp_poses(np.zeros((0, 5)), depth, cam) == []


def test_scene_seconds_are_the_workers_cpu_time(monkeypatch, tmp_path):
    """A scene's ``seconds`` (the record's, and what the CLI's "s of one core" averages) is this process's
    CPU time, not the wall clock: on a shared machine the wall clock counts other work too."""
    import types

    import zoo.sim.labelling as labelling

    ticks = iter(range(0, 10 ** 6, 100))
    fake = types.SimpleNamespace(process_time=lambda: float(next(ticks)), perf_counter=lambda: 0.0)
    monkeypatch.setattr(labelling, "time", fake)
    params = LabelParams(image_size=96, positions=2, angles=2, openings=(0.08,), budget=1)
    record, _ = labelling.label_scene(labelling.Scene("random_urdfs/001", 0), params, tmp_path)
    assert record["seconds"] == 100.0
    summary = labelling._label_job((labelling.Scene("random_urdfs/002", 0), params.to_dict(), str(tmp_path / "o"),
                                    str(tmp_path)))
    assert summary["seconds"] == 200.0                            # labelling and writing the files


@pytest.fixture(scope="module")
def labelled(tmp_path_factory):
    """Three objects (two training, one test, one named), one scene each, labelled by execution."""
    out = tmp_path_factory.mktemp("kuka") / "set"
    assert main(["data", "make", "kuka_diverse", "--out", str(out), "--objects", "1,10,duck", *SMALL]) == 0
    return out


def test_layout_records_and_reader(labelled):
    out = labelled
    scenes = {"train": "random_001", "test": "random_010", "named": "duck"}
    for split, obj in scenes.items():
        folder = out / split / obj
        sid = f"0_{obj}"
        for suffix in ("RGB.png", "perfect_depth.tiff", "mask.png", "grasps.txt", "negatives.txt", "camera.json"):
            assert (folder / f"{sid}_{suffix}").is_file(), (split, suffix)
        depth = cv2.imread(str(folder / f"{sid}_perfect_depth.tiff"), cv2.IMREAD_UNCHANGED)
        assert depth.dtype == np.float32 and depth.shape == (160, 160)
        mask = cv2.imread(str(folder / f"{sid}_mask.png"), cv2.IMREAD_UNCHANGED)
        assert set(np.unique(mask)) <= {0, 255} and (mask > 0).sum() > 50
        # the object is nearer than the table where the mask says so
        assert depth[mask > 0].max() < depth[mask == 0].min()
        cam = json.loads((folder / f"{sid}_camera.json").read_text())
        assert cam["width"] == 160 and cam["camera_to_world"][2][3] == pytest.approx(0.6)
        assert cam["pixel_size_at_table"] == pytest.approx(0.3 / 160)
        rec = json.loads((out / "labels" / "scenes" / split / f"{sid}.json").read_text())
        # every stored label was executed, and only within the budget
        assert len(rec["positives"]) + len(rec["negatives"]) == rec["executed"] <= 4
        pos = read_jacquard_grasps(folder / f"{sid}_grasps.txt")
        np.testing.assert_allclose(pos, np.asarray(rec["positives"]).reshape(-1, 5), atol=2e-3)
        neg = read_jacquard_grasps(folder / f"{sid}_negatives.txt")
        assert len(neg) == len(rec["negatives"])
        for g in np.concatenate([pos, neg]):                    # centres on the object
            assert mask[int(round(g[1])), int(round(g[0]))] > 0
    total = sum(len(json.loads(p.read_text())["positives"]) for p in (out / "labels" / "scenes").glob("*/*.json"))
    assert total > 0, "no grasp held in any scene"
    ds = JacquardDataset(out, image_size=96, input="rgbd")
    assert sorted(set(ds.object_ids)) == ["duck", "random_001", "random_010"]
    s = ds.load(0)
    assert s["depth"].shape == (96, 96) and s["rgb"].shape == (96, 96, 3)
    dm = PlanarGraspDataModule(source="jacquard", root=str(out), split="object", image_size=96, batch_size=1,
                               num_workers=0, val_fraction=0.3, test_fraction=0.3)
    dm.setup()
    assert sum(len(dm.split_record["ids"][p]) for p in ("train", "val", "test")) == 3


def test_readme_and_labels_file(labelled):
    text = (labelled / "README.md").read_text()
    assert "Positives per scene" in text and "| theta (deg) |" in text and "| opening (m) |" in text
    params, recs = read_labels(labelled / "labels" / "train.npz")
    assert params.image_size == 160 and params.openings == (0.08, 0.11)
    assert [r["sid"] for r in recs] == ["0_random_001"]
    stats = label_stats(recs)
    assert stats["executed"] == recs[0]["executed"]
    assert sum(p for p, _ in stats["per_angle"].values()) == stats["positives"]
    assert set(stats["per_opening"]) <= {0.08, 0.11}


def test_rerun_skips_and_settings_must_match(labelled, capsys):
    grasps = labelled / "train" / "random_001" / "0_random_001_grasps.txt"
    before = grasps.stat().st_mtime_ns
    assert main(["data", "make", "kuka_diverse", "--out", str(labelled), "--objects", "1,10,duck", *SMALL]) == 0
    assert "3 already there" in capsys.readouterr().out
    assert grasps.stat().st_mtime_ns == before
    with pytest.raises(ConfigError, match="budget"):
        make_kuka_diverse(labelled, ["random_urdfs/001"], LabelParams(image_size=160, budget=5), 1, progress=False)


def test_from_labels_rerenders_the_labelled_scenes(labelled, tmp_path):
    out = tmp_path / "copy"
    assert main(["data", "make", "kuka_diverse", "--out", str(out), "--from-labels", str(labelled / "labels"),
                 "--workers", "2"]) == 0
    files = sorted(p.relative_to(labelled) for p in labelled.glob("*/*/*") if p.is_file())
    assert len(files) == 18
    for rel in files:
        a, b = labelled / rel, out / rel
        if rel.suffix == ".tiff":
            np.testing.assert_allclose(cv2.imread(str(b), cv2.IMREAD_UNCHANGED), cv2.imread(str(a), cv2.IMREAD_UNCHANGED),
                                       atol=1e-6)
        else:
            assert a.read_bytes() == b.read_bytes(), rel


def test_bad_output_folder(tmp_path):
    (tmp_path / "other.txt").write_text("x")
    with pytest.raises(ConfigError, match="--out"):
        from zoo.cli.data import run

        run(["make", "kuka_diverse", "--out", str(tmp_path), "--objects", "1", *SMALL])


def test_shared_trial_path_full_orientation_drop_and_after_lift(tmp_path):
    """The labeller's hooks of the shared trial path: World.drop with a full orientation, settled until
    it rests, and run_trial's after_lift (the shake) run only on a held object; losing it there is
    ``shaken_off``; a rebuild repeats the drop."""
    from zoo.sim.execute import grasp_pose_to_rect, rect_to_grasp_pose, run_trial, shake
    from zoo.sim.gripper import GripperParams
    from zoo.sim.world import World, resolve_object

    cam = LabelParams(image_size=160).camera()
    cube = resolve_object("cube", tmp_path)
    q = (math.sin(math.pi / 4), 0.0, 0.0, math.cos(math.pi / 4))   # on its side: still flat on the table
    calls = []

    def counted(world, gripper, top):
        calls.append(np.asarray(top).tolist())
        return shake(0.03)(world, gripper, top)

    def knock_off(world, gripper, top):
        pos, orn = world.p.getBasePositionAndOrientation(world.object_id)
        world.p.resetBasePositionAndOrientation(world.object_id, [pos[0] + 0.2, pos[1], 0.03], orn)
        world.step(60)
        return 60

    with World(cam) as w:
        snap = w.drop(cube, 0.01, -0.01, orientation=q, clearance=0.03, max_settle_steps=960)
        assert snap.drop_orientation == q and snap.clearance == 0.03
        assert 120 <= snap.settle_steps <= 960 and snap.speed[0] < 1e-3 and snap.speed[1] < 1e-2
        depth, _ = w.render()
        top = w.p.getAABB(w.object_id)[1][2]
        pose = lambda dy: rect_to_grasp_pose(grasp_pose_to_rect([snap.position[0], snap.position[1] + dy, top], 0.0, 0.08, cam),  # noqa: E731
                                             depth, cam)
        sim = SimParams()
        held = run_trial(w, snap, pose(0.0), GripperParams(), sim, after_lift=counted)
        assert held["success"] and held["reason"] == "lifted" and len(calls) == 1
        # with an after_lift the lift is not cut short as carried: it runs to its top, then the shake
        assert held["decided"] != "carried" and held["object_bottom"] >= sim.success_height
        missed = run_trial(w, snap, pose(0.09), GripperParams(), sim, after_lift=counted)
        assert not missed["success"] and len(calls) == 1           # nothing held: no shake
        lost = run_trial(w, snap, pose(0.0), GripperParams(), sim, after_lift=knock_off)
        assert lost["reason"] == "shaken_off" and not lost["success"]
        rebuilt = run_trial(w, snap, pose(0.0), GripperParams(), sim, "rebuild")
        assert rebuilt["replay_error"] < 1e-6 and rebuilt["success"]
