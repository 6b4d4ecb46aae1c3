"""View-planning scene families (zoo/tog/scenes.py): each family's geometry does what it claims, the
eval / tune splits are disjoint, and on the grazing family the scene-uncertainty baseline and an
oracle-affordance Affordance-VP choose different views."""
import warnings

import numpy as np
import pytest

from zoo.errors import ConfigError
from zoo.tog.plan_pipeline import (PlanPipeline, sign_test_p, summarise, summary_rows, view_angle_deg, views_differ,
                                   voxel_centres, voxel_states)
from zoo.tog.scenes import FAMILIES, SceneGenerator, incidence_deg, segments_through_box
from zoo.tog.viewplan import AffordanceVP

PAIRS = ["pan-pour", "watering_can-dispense", "brush-brush", "cup-drink"]
# the three pairs whose task part is a proper part (the cup's body is the whole cup)
PART_PAIRS = PAIRS[:3]
SMALL = dict(instances=2, n_points=1024, grasps_per_instance=16)


def scenes_of(family, pairs=PART_PAIRS, **kw):
    gen = SceneGenerator(pairs=pairs, family=family, **{**SMALL, **kw})
    return [gen.scene(*k) for k in gen.keys()]


def initial_unknown(scene):
    """Unknown voxels of the uncertainty baseline's grid after the initial view, and the view."""
    v = scene.view(scene.initial_camera)
    centres = voxel_centres(v.object_points.mean(0), 0.15, 0.02)
    occupied, free = voxel_states(centres, 0.02, np.concatenate([v.object_points, v.occluder_points]), [v], 45.0)
    return centres[~occupied & ~free], v


def test_segments_through_box_and_incidence():
    box = {"centre": [0.0, 0.0, 0.0], "size": [0.1, 0.1, 0.1], "yaw": 0.7}
    eye = np.array([1.0, 0.0, 0.0])
    targets = np.array([[-1.0, 0.0, 0.0], [-1.0, 0.5, 0.0], [0.5, 0.0, 0.0], [0.0, 0.0, 0.0]])
    # through the box; beside it; stops short of it; ends at its centre (inside: hit)
    assert segments_through_box(eye, targets, box).tolist() == [True, False, False, True]
    n = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    np.testing.assert_allclose(incidence_deg(np.zeros((2, 3)), n, eye), [0.0, 90.0], atol=1e-9)


def test_family_and_split_keys_and_config_errors():
    gen = SceneGenerator(pairs=PAIRS, family="all", instances=1, n_points=512, grasps_per_instance=16)
    keys = gen.keys()
    assert {k[3] for k in keys} == set(FAMILIES) and {f"{k[0]}-{k[2]}" for k in keys} == set(PAIRS)
    assert len(keys) == len(FAMILIES) * len(PAIRS)
    ids = {gen.scene(*k).scene_id for k in keys}
    assert len(ids) == len(keys)                                # every family's scene has its own id
    tune = SceneGenerator(pairs=PAIRS, split="tune", instances=3, n_points=512, grasps_per_instance=16)
    ev = SceneGenerator(pairs=PAIRS, split="eval", instances=3, n_points=512, grasps_per_instance=16)
    assert not {k[1] for k in tune.keys()} & {k[1] for k in ev.keys()}           # no instance in both
    with pytest.raises(ConfigError, match="scenes.tune_first_instance"):
        SceneGenerator(instances=150)                        # eval 100..249 would overlap tune 200..
    with pytest.raises(ConfigError, match="scenes.family"):
        SceneGenerator(family="sideways")
    with pytest.raises(ConfigError, match="scenes.split"):
        SceneGenerator(split="test")
    with pytest.raises(ConfigError, match="scenes.pairs"):
        SceneGenerator(pairs=["pan-cut"])


def test_two_regions_only_one_occluded_region_holds_the_task_part():
    for s in scenes_of("two_regions", pairs=PAIRS):
        eye = s.initial_camera[:3, 3]
        roles = [b["role"] for b in s.boxes]
        assert roles.count("blocking") == 1 and roles.count("decoy") == 1
        blocking, decoy = (next(b for b in s.boxes if b["role"] == r) for r in ("blocking", "decoy"))
        task = s.object_points[s.task_mask]
        # the blocking box stands on the line of sight to the task part, the decoy on none of it
        assert segments_through_box(eye, task, blocking).mean() > 0.75, s.scene_id
        assert not segments_through_box(eye, task, decoy).any(), s.scene_id
        for b in s.boxes:
            if b["role"] == "distractor":
                assert not segments_through_box(eye, task, b).any(), s.scene_id
        unknown, v = initial_unknown(s)
        assert s.part_visibility(v.object_index) < 0.35, s.scene_id         # the task part is mostly hidden ...
        behind_decoy = segments_through_box(eye, unknown, decoy)
        assert behind_decoy.sum() >= 100, s.scene_id                        # ... and so is a second region
        d = np.sqrt(((unknown[behind_decoy][:, None] - task[None]) ** 2).sum(-1).min(1))
        assert np.mean(d < 0.02) < 0.05, s.scene_id                         # which is away from the task part
        assert decoy["size"][2] > blocking["size"][2], s.scene_id                # the decoy is the taller box


def test_grazing_task_part_seen_at_a_grazing_angle_while_a_larger_region_is_unobserved():
    for s in scenes_of("grazing"):
        eye = s.initial_camera[:3, 3]
        assert [b["role"] for b in s.boxes].count("blocking") == 0 and not s.blocking
        decoy = next(b for b in s.boxes if b["role"] == "decoy")
        task = s.object_points[s.task_mask]
        for b in s.boxes:                                   # no box hides any of the task part
            assert not segments_through_box(eye, task, b).any(), (s.scene_id, b["role"])
        unknown, v = initial_unknown(s)
        vis = s.part_visibility(v.object_index)
        seen = v.object_index[s.task_mask[v.object_index]]
        inc = incidence_deg(s.object_points[seen], s.normals[seen], eye).mean()
        assert vis >= 0.05, s.scene_id                                      # visible ...
        assert inc >= 45.0 and inc >= s.info["face_on_incidence_deg"] + 8.0, (s.scene_id, inc, s.info)   # ... but grazing
        assert vis < max(s.info["ring_visibility"]), s.scene_id             # another camera sees more of it
        behind_decoy = segments_through_box(eye, unknown, decoy).sum()
        near_task = (np.sqrt(((unknown[:, None] - task[None]) ** 2).sum(-1).min(1)) < 0.03).sum()
        assert behind_decoy > 2 * near_task, (s.scene_id, behind_decoy, near_task)


def test_self_occlusion_hides_the_task_part_behind_the_body():
    for s in scenes_of("self_occlusion"):
        eye = s.initial_camera[:3, 3]
        task = s.object_points[s.task_mask]
        assert all(b["role"] == "distractor" for b in s.boxes)
        for b in s.boxes:                                   # no box between the camera and the task part
            assert not segments_through_box(eye, task, b).any(), s.scene_id
        _, v = initial_unknown(s)
        vis = s.part_visibility(v.object_index)
        ring = s.info["ring_visibility"]
        assert vis == pytest.approx(min(ring), abs=0.02) and vis <= 0.5 * max(ring), (s.scene_id, vis, ring)
        # what hides the rest of the task part is the object itself: rendering the object alone sees no more of it
        alone = s.part_visibility(s.view(s.initial_camera).object_index)
        assert alone == pytest.approx(vis, abs=1e-9)


def test_default_family_unchanged_by_the_family_option():
    a = SceneGenerator(classes=["mug"], instances=1, n_points=512, grasps_per_instance=16).scene("mug", 100, "pour")
    b = SceneGenerator(classes=["mug"], instances=1, n_points=512, grasps_per_instance=16, family="default").scene("mug", 100, "pour", "default")
    np.testing.assert_array_equal(a.occluder_points, b.occluder_points)
    assert a.scene_id == "mug-pour-100" and a.family == "default"


def test_uncertainty_and_oracle_affordance_vp_choose_different_views_on_grazing():
    gen = SceneGenerator(pairs=PART_PAIRS, family="grazing", **SMALL)
    pipe = PlanPipeline(AffordanceVP(), None, affordance="oracle", scorer="oracle", extra_views=1,
                        planners=["none", "uncertainty", "affordance_vp"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        results = [pipe.run_scene(gen.scene(*k), i) for i, k in enumerate(gen.keys())]
    angles = [view_angle_deg(r["planners"]["uncertainty"][1]["camera"], r["planners"]["affordance_vp"][1]["camera"])
              for r in results]
    assert np.mean(np.asarray(angles) > 45.0) >= 0.8, angles
    d = views_differ(results, "uncertainty", "affordance_vp", 1)
    assert d["n"] == len(results) and d["differ"] == pytest.approx(np.mean(np.asarray(angles) > 45.0))
    s = summarise(results, 1)
    fam = s["families"]["grazing"]
    assert set(fam["pairs"]) == set(PART_PAIRS) | {"overall"}
    assert fam["views_differ"]["overall"]["@1"]["differ"] == pytest.approx(d["differ"])
    assert "uncertainty|affordance_vp@1" in fam["sign_tests"]["overall"]
    succ, tests = summary_rows(s)
    assert {r["family"] for r in succ} == {"grazing"} and any(r["planner"] == "affordance_vp" and r["extra_views"] == 1
                                                               and r["views_differ_uncertainty_vs_affordance_vp"] == d["differ"]
                                                               for r in succ if r["pair"] == "overall")
    assert {(t["planner_a"], t["planner_b"]) for t in tests} == {("none", "uncertainty"), ("none", "affordance_vp"),
                                                                 ("uncertainty", "affordance_vp")}


def test_sign_test_matches_scipy_binomtest():
    from scipy.stats import binomtest

    assert sign_test_p(7, 1) == pytest.approx(2 * (1 + 8) / 2 ** 8)
    assert sign_test_p(3, 12) == pytest.approx(binomtest(3, 15).pvalue)
    assert sign_test_p(0, 0) == 1.0


def test_zoo_plan_report_per_family_csvs_and_bad_values(tmp_path, capsys):
    import csv

    from zoo.cli import main

    common = ["pipeline.affordance=oracle", "pipeline.scorer=oracle", "scenes.pairs=[brush-brush]", "scenes.instances=1",
              "scenes.n_points=1024", "scenes.grasps_per_instance=16", "planner.n_candidates=32", "pipeline.extra_views=1",
              "pipeline.oracle_candidates=2", "images=0", "progress=false"]
    assert main(["plan", "report", "scenes.family=all", *common, f"run_dir={tmp_path / 'run'}"]) == 0
    with open(tmp_path / "run" / "plan_table.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["family"] for r in rows} == set(FAMILIES) and {r["pair"] for r in rows} == {"brush-brush", "overall"}
    avp = [r for r in rows if r["planner"] == "affordance_vp" and r["extra_views"] == "1"]
    assert len(avp) == 2 * len(FAMILIES) and all(r["views_differ_uncertainty_vs_affordance_vp"] in ("0", "1") for r in avp)
    with open(tmp_path / "run" / "plan_sign_tests.csv") as fh:
        tests = list(csv.DictReader(fh))
    assert {(t["planner_a"], t["planner_b"]) for t in tests} >= {("uncertainty", "affordance_vp"), ("random", "affordance_vp")}
    assert "## Scene family `self_occlusion`" in (tmp_path / "run" / "plan_report.md").read_text()
    capsys.readouterr()
    for bad, key in (("scenes.family=sideways", "scenes.family"), ("scenes.split=test", "scenes.split"),
                     ("differ_deg=0", "differ_deg"), ("scenes.pairs=[pan-cut]", "scenes.pairs"),
                     ("scenes.tune_first_instance=100", "scenes.tune_first_instance")):
        assert main(["plan", "report", *common, bad, f"run_dir={tmp_path / 'bad'}"]) == 2, bad
        assert key in capsys.readouterr().err, bad
    assert not (tmp_path / "bad").exists()
