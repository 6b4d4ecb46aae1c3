"""studies/tog_viewplan/combine.py: pooling the view-planning runs of several TOG-v2 seeds."""
import json

import pytest

from conftest import load_study_script


@pytest.fixture(scope="module")
def combine():
    return load_study_script("studies/tog_viewplan/combine.py", "viewplan_combine")


def _step(success, camera):
    return {"success": success, "top_score": 0.5, "part_visibility": 0.3, "camera": camera,
            "latency": {"preprocess": 0.001, "inference": 0.01, "planning": 0.02}}


def _record(scene_id, cls, task, avp, unc):
    """One scene: every planner fails on the initial view; ``avp`` / ``unc`` say whether
    Affordance-VP / the uncertainty baseline succeed after each of the two extra views."""
    first = _step(False, [0.0, 0.5, 0.3])
    return {"scene": {"id": scene_id, "class": cls, "task": task, "instance": scene_id, "blocking": True, "family": "default"},
            "planners": {"none": [first],
                         "uncertainty": [first] + [_step(s, [0.5, 0.0, 0.3]) for s in unc],
                         "affordance_vp": [first] + [_step(s, [-0.5, 0.0, 0.3]) for s in avp]}}


def _seed_dir(root, name, records):
    run = root / name / "eval-default" / "20261215-000000"
    run.mkdir(parents=True)
    (run / "plan_results.json").write_text(json.dumps(records))
    return root / name


def test_seeds_pool_the_scenes_and_give_each_planner_a_spread_over_seeds(combine, tmp_path):
    # seed 0: Affordance-VP solves both pan scenes, the baseline one; seed 1: both solve everything
    s0 = _seed_dir(tmp_path, "seed0", [_record("pan-pour-1", "pan", "pour", [True, True], [False, False]),
                                       _record("pan-pour-2", "pan", "pour", [True, True], [True, True])])
    s1 = _seed_dir(tmp_path, "seed1", [_record("pan-pour-1", "pan", "pour", [True, True], [True, True]),
                                       _record("pan-pour-2", "pan", "pour", [True, True], [True, True])])
    out = tmp_path / "out"
    combine.seeds(str(out), [str(s0), str(s1)])
    md = (out / "seeds.md").read_text()
    row = next(ln for ln in md.split("## Every family together")[1].splitlines() if ln.startswith("| pan-pour"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    cols = ["object-task", "none@0", "uncertainty@1", "uncertainty@2", "affordance_vp@1", "affordance_vp@2"]
    got = dict(zip(cols, cells))
    assert got["none@0"] == "0.00 ± 0.00"
    assert got["uncertainty@1"] == "0.75 ± 0.35"            # 0.5 and 1.0 over the two seeds
    assert got["affordance_vp@1"] == "1.00 ± 0.00"
    tests = next(ln for ln in md.split("Sign tests of Affordance-VP")[1].splitlines() if ln.startswith("| pan-pour"))
    assert "1/0 p=1.000" in tests                            # one (scene, seed) case only Affordance-VP solves
    assert (out / "tables.md").is_file() and (out / "plan_sign_tests.csv").is_file()
    assert "4 scenes" not in md and "(2 scenes per seed)" in md


def test_seeds_refuse_runs_on_different_scenes(combine, tmp_path):
    s0 = _seed_dir(tmp_path, "seed0", [_record("pan-pour-1", "pan", "pour", [True, True], [True, True])])
    s1 = _seed_dir(tmp_path, "seed1", [_record("pan-pour-9", "pan", "pour", [True, True], [True, True])])
    with pytest.raises(SystemExit, match="scenes differ"):
        combine.seeds(str(tmp_path / "out"), [str(s0), str(s1)])
    with pytest.raises(SystemExit, match="no eval"):
        combine.seeds(str(tmp_path / "out"), [str(tmp_path / "missing")])
