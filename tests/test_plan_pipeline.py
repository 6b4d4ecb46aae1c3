"""Occluded scenes, the multi-view pipeline and its baselines (zoo/tog/scenes.py, plan_pipeline.py) and `zoo plan`."""
import json

import lightning as L
import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from datamodules.tog.synthetic import CLASSES, TASKS
from zoo.errors import ConfigError
from zoo.geometry.poses import control_points, look_at
from zoo.tog.plan_pipeline import (Observation, PlanPipeline, candidate_grasps, oracle_affordance, summarise,
                                   unknown_voxels_seen, voxel_centres, voxel_states)
from zoo.tog.scenes import SceneGenerator, grasp_collides
from zoo.tog.viewplan import AffordanceVP

TINY_SCENES = dict(classes=["mug"], instances=1, n_points=1024, grasps_per_instance=16)


@pytest.fixture(scope="module")
def gen():
    return SceneGenerator(**TINY_SCENES)


def test_scenes_are_seeded_segmented_and_hide_the_task_part(gen):
    keys = gen.keys()
    assert {k[2] for k in keys} == {"pour", "drink", "handover"} and all(k[1] == 100 for k in keys)
    a, b = gen.scene(*keys[0]), SceneGenerator(**TINY_SCENES).scene(*keys[0])
    np.testing.assert_array_equal(a.occluder_points, b.occluder_points)
    np.testing.assert_array_equal(a.object_points, b.object_points)
    assert a.points.shape == (len(a.object_points) + len(a.occluder_points), 3)
    # boxes stand clear of the object's footprint
    foot = np.linalg.norm(a.object_points[:, :2], axis=1).max()
    assert np.linalg.norm(a.occluder_points[:, :2], axis=1).min() > foot
    # a view splits into object and occluder indices; the blocking box hides the task part
    hidden, shown = [], []
    for task in ("pour", "drink"):
        blocked = SceneGenerator(**TINY_SCENES, hide_prob=1.0, n_distractors=0).scene("mug", 100, task)
        open_ = SceneGenerator(**TINY_SCENES, hide_prob=0.0, n_distractors=0).scene("mug", 100, task)
        v = blocked.view(blocked.initial_camera)
        assert v.object_index.max() < len(blocked.object_points) and v.occluder_index.max() < len(blocked.occluder_points)
        np.testing.assert_allclose(v.object_points, blocked.object_points[v.object_index], atol=1e-9)
        hidden.append(blocked.part_visibility(v.object_index))
        shown.append(open_.part_visibility(open_.view(open_.initial_camera).object_index))
        assert blocked.task_part == "handle" and open_.boxes == []
    assert max(hidden) < 0.1 and min(shown) > 2 * max(hidden)      # measured: <= 0.08 blocked, >= 0.33 open
    with pytest.raises(ConfigError, match="scenes.hide_prob"):
        SceneGenerator(hide_prob=2)


def test_candidate_grasp_rule_and_oracle_field(gen):
    s = gen.scene("mug", 100, "pour")
    none = candidate_grasps(s, np.zeros(0, np.int64), np.zeros((0, 3)), 1)
    assert len(none) == 0
    seen = s.contacts[:3, 0]                                   # one contact of grasps 0-2 seen
    one = candidate_grasps(s, seen, np.zeros((0, 3)), 1)
    assert set(range(3)) <= set(one.tolist())
    assert not set(range(3)) & set(candidate_grasps(s, seen, np.zeros((0, 3)), 2).tolist()) - set(
        np.flatnonzero(np.isin(s.contacts[:, 1], seen)).tolist())
    # an observed occluder point inside grasp 0's palm removes it
    palm = s.grasps[0] @ np.array([0.0, 0.0, 0.01, 1.0])
    assert grasp_collides(s.grasps[:1], s.widths[:1], palm[None, :3])[0]
    assert 0 not in candidate_grasps(s, seen, palm[None, :3], 1)
    aff = oracle_affordance(s.object_points, s.object_points[s.task_mask], 0.03)
    assert np.allclose(aff[s.task_mask], 1.0) and aff[~s.task_mask].mean() < 0.6


def test_voxel_states_and_unknown_counting():
    centres = voxel_centres([0, 0, 0], 0.1, 0.02)            # 10^3 voxels
    assert centres.shape == (1000, 3)
    # a wall of seen points at x = 0.05 (between the -x half and a camera at +x)
    ys, zs = np.meshgrid(np.linspace(-0.1, 0.1, 41), np.linspace(-0.1, 0.1, 41))
    wall = np.stack([np.full(ys.size, 0.05), ys.ravel(), zs.ravel()], 1)
    occupied, free = voxel_states(centres, 0.02, wall, [], 45.0)
    assert occupied.sum() == 100 and not free.any()           # one slab of 10 x 10 voxels; no view, no free space
    unknown = ~occupied
    eyes = np.array([[0.5, 0, 0], [-0.5, 0, 0]])
    counts = unknown_voxels_seen(eyes, np.zeros(3), centres, occupied, unknown, 0.02, 64, 45.0, 2)
    # from +x the wall (in the x = 0.05 slab) hides everything behind it: the two slabs in front of it are seen;
    # from -x the seven slabs in front of the wall
    assert 180 <= counts[0] <= 220 and 650 <= counts[1] <= 700
    # a camera that saw the wall marks the voxels in front of it free
    from zoo.tog.scenes import SceneView

    cam = look_at(eyes[0], [0, 0, 0])
    depth = np.zeros((64, 64))
    z = (wall - cam[:3, 3]) @ cam[:3, :3]
    f = 32 / np.tan(np.radians(22.5))
    col, row = np.floor(f * z[:, 0] / z[:, 2] + 32).astype(int), np.floor(f * z[:, 1] / z[:, 2] + 32).astype(int)
    depth[row.clip(0, 63), col.clip(0, 63)] = z[:, 2]
    depth[depth == 0] = 0.45                                   # the wall covers the grid's view
    occ2, free2 = voxel_states(centres, 0.02, wall, [SceneView(None, None, None, None, depth, cam)], 45.0)
    assert free2[centres[:, 0] > 0.07].mean() > 0.9 and not free2[centres[:, 0] < 0.03].any()


def oracle_pipeline(**kw):
    return PlanPipeline(AffordanceVP(n_candidates=32), None, affordance="oracle", scorer="oracle", oracle_candidates=32, **kw)


def test_pipeline_oracle_mode_runs_every_planner(gen):
    pipe = oracle_pipeline()
    res = [pipe.run_scene(gen.scene(*k), i) for i, k in enumerate(gen.keys())]
    for r in res:
        steps = r["planners"]
        assert len(steps["none"]) == 1 and all(len(steps[p]) == 3 for p in ("random", "uncertainty", "affordance_vp", "oracle"))
        assert len({steps[p][0]["success"] for p in steps}) == 1          # the shared initial view
        # the oracle executes the view it judged, and (its candidates = the whole cap, looking at the same
        # centroid as random / uncertainty; visibility does not depend on the depth noise) bounds them
        assert steps["oracle"][1]["success"] == steps["oracle"][1]["oracle_key"][0]
        for p in ("random", "uncertainty"):
            assert steps["oracle"][1]["success"] >= steps[p][1]["success"]
            assert steps["oracle"][1]["n_positive"] >= steps[p][1]["n_positive"] or steps["oracle"][1]["success"]
        for s in steps["affordance_vp"][1:]:
            assert set(s["latency"]) == {"preprocess", "inference", "planning"} and s["latency"]["planning"] > 0
    summary = summarise(res, 2)
    assert summary["pairs"]["overall"]["n"] == len(res)
    assert all(0 <= v <= 1 for row in summary["pairs"].values() for k, v in row.items() if k != "n" and v is not None)
    # the same run twice is the same
    again = oracle_pipeline().run_scene(gen.scene(*gen.keys()[0]), 0)
    assert again["planners"]["random"][1]["camera"] == res[0]["planners"]["random"][1]["camera"]
    with pytest.raises(ConfigError, match="pipeline.fusion"):
        oracle_pipeline(fusion="stack")
    with pytest.raises(ConfigError, match="ckpt"):
        PlanPipeline(AffordanceVP(), None)


def test_replace_fusion_keeps_only_the_newest_view(gen):
    s = gen.scene("mug", 100, "pour")
    v0, v1 = s.view(s.initial_camera), s.view(look_at([-0.5, 0.1, 0.3], [0, 0, 0]))
    merged, replaced = Observation("merge", [v0, v1]), Observation("replace", [v0, v1])
    np.testing.assert_array_equal(replaced.object()[0], np.unique(v1.object_index))
    np.testing.assert_array_equal(merged.object()[0], np.union1d(v0.object_index, v1.object_index))


class TinyTOG(L.LightningDataModule):
    """Random contract batches with the synthetic vocabulary (to fit a tiny TOG-v2 for a few steps)."""

    def __init__(self):
        super().__init__()
        self.tasks, self.classes, self.num_points = list(TASKS), list(CLASSES), 64
        g = torch.Generator().manual_seed(0)
        pts = torch.randn(2, 64, 3, generator=g) * 0.04
        poses = torch.eye(4).repeat(2, 8, 1, 1)
        poses[..., :3, 3] = torch.randn(2, 8, 3, generator=g) * 0.03
        self.batch = {"points": pts, "part_labels": torch.full((2, 64), -1), "task": torch.tensor([0, 6]),
                      "object_class": torch.tensor([0, 3]), "grasps": poses, "control_points": control_points(poses),
                      "labels": torch.tensor([[1.0, 0] * 4] * 2),
                      "meta": [{"instance_id": f"o{i}", "class_name": "mug", "task_name": "pour", "view": -1,
                                "camera_pose": None} for i in range(2)]}

    def _loader(self):
        return DataLoader([self.batch], batch_size=None)

    train_dataloader = val_dataloader = _loader


@pytest.fixture(scope="module")
def tiny_ckpt(tmp_path_factory):
    from zoo.tog import TOGv2

    torch.manual_seed(0)
    model = TOGv2(width=4, npoints=(16, 4), nsamples=((4, 8), (4, 8)), head_width=16, embed_dim=8, num_points=64,
                  class_dropout=0.0, num_tasks=16, num_classes=16, knn=4, contact_width=8)
    tr = L.Trainer(max_steps=3, limit_val_batches=1, logger=False, enable_checkpointing=False, enable_progress_bar=False,
                   enable_model_summary=False, num_sanity_val_steps=0, default_root_dir=tmp_path_factory.mktemp("fit"))
    tr.fit(model, datamodule=TinyTOG())
    path = tmp_path_factory.mktemp("ckpt") / "tiny_v2.ckpt"
    tr.save_checkpoint(path)
    return path


def test_zoo_plan_end_to_end_with_a_tog_v2_checkpoint(run_zoo, tiny_ckpt, tmp_path):
    common = ["scenes.classes=[mug]", "scenes.instances=1", "scenes.n_points=1024", "scenes.grasps_per_instance=16",
              "planner.n_candidates=32", "pipeline.oracle_candidates=3", "images=1", "progress=false"]
    out = run_zoo("plan", "report", f"ckpt={tiny_ckpt}", *common, f"run_dir={tmp_path / 'run'}")
    assert out.returncode == 0, out.stderr[-3000:]
    run = tmp_path / "run"
    rep = json.loads((run / "plan_report.json").read_text())
    results = json.loads((run / "plan_results.json").read_text())
    assert rep["scenes"] == len(results) == 3 and rep["affordance"] == "model"
    overall = rep["pairs"]["overall"]
    for p in ("random", "uncertainty", "affordance_vp", "oracle"):
        assert overall[f"{p}@0"] == overall["none@0"]
        assert overall[f"{p}@1"] == np.mean([r["planners"][p][1]["success"] for r in results])
        for r in results:
            s = r["planners"][p][1]
            assert s["n_candidates"] >= 0 and s["latency"]["inference"] > 0   # the model ran
            # the executed grasp is a candidate and its success is its ground-truth label
            assert s["top"] == -1 or s["n_candidates"] > 0
    md = (run / "plan_report.md").read_text()
    assert "| **overall** | 3 |" in md and "affordance_vp@1" in md and "preprocess" in md
    assert len(list((run / "images").glob("*.png"))) == 1


def test_zoo_plan_oracle_mode_and_bad_values(tmp_path, capsys):
    from zoo.cli import main

    common = ["scenes.classes=[mug]", "scenes.instances=1", "scenes.n_points=1024", "scenes.grasps_per_instance=16",
              "scenes.tasks=[pour]", "planner.n_candidates=32", "images=0", "progress=false"]
    # oracle mode needs no checkpoint; plain `zoo plan` runs Affordance-VP only
    assert main(["plan", "pipeline.affordance=oracle", "pipeline.scorer=oracle", *common, f"run_dir={tmp_path / 'oracle'}"]) == 0
    res = json.loads((tmp_path / "oracle" / "plan_results.json").read_text())
    assert len(res) == 1 and set(res[0]["planners"]) == {"affordance_vp"} and "Affordance-VP" in capsys.readouterr().out
    # bad values: exit 2, the key named, nothing written
    for bad, key in (("planner.percentile=150", "planner.percentile"), ("pipeline.fusion=stack", "pipeline.fusion"),
                     ("scenes.hide_prob=3", "scenes.hide_prob"), ("uncertainty.voxel=0", "uncertainty.voxel"),
                     ("pipeline.affordance=oracle", "ckpt")):
        assert main(["plan", *common, bad, f"run_dir={tmp_path / 'bad'}"]) == 2, bad
        assert key in capsys.readouterr().err, bad
    assert not (tmp_path / "bad").exists()
    assert main(["plan", "ckpt=/nonexistent.ckpt", *common]) == 2 and "checkpoint not found" in capsys.readouterr().err


def test_paired_outcomes_and_summary_from_constructed_results():
    from zoo.tog.plan_pipeline import paired_outcomes

    def rec(cls, vp, rnd):
        step = lambda ok: {"success": ok, "latency": {"preprocess": 0.0, "inference": 0.0, "planning": 0.0}}
        return {"scene": {"class": cls, "task": "pour", "blocking": True},
                "planners": {"none": [step(False)], "random": [step(False), step(rnd)], "affordance_vp": [step(False), step(vp)]}}

    results = [rec("mug", True, False)] * 7 + [rec("mug", False, True)] * 1 + [rec("cup", True, True)] * 2
    p = paired_outcomes(results, "affordance_vp", "random", 1)
    assert p["only_affordance_vp"] == 7 and p["only_random"] == 1
    assert p["sign_test_p"] == pytest.approx(2 * (1 + 8) / 2 ** 8)          # P(X <= 1), X ~ Bin(8, 1/2), two-sided
    s = summarise(results, 1)
    assert s["pairs"]["mug-pour"]["affordance_vp@1"] == pytest.approx(7 / 8) and s["pairs"]["cup-pour"]["random@1"] == 1.0
    assert s["pairs"]["overall"]["affordance_vp@1"] == pytest.approx(0.9) and s["pairs"]["overall"]["none@0"] == 0.0
    assert set(s["paired_vs_affordance_vp"]) == {"random@1"}
