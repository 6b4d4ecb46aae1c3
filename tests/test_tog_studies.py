"""TOG studies (issue 19): per-grasp test results, instance-paired statistics, the affordance quality
measure, a pinned test benchmark (data.test_seed) and the study specs; small hand-made inputs."""
import csv
import math
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from zoo.errors import ConfigError
from zoo.metrics.affordance import AffordanceQuality, affordance_quality
from zoo.metrics.grouped_map import grouped_average_precision, resampled_grouped_map
from zoo.sweep.seeds import claim_verdict
from zoo.tog.report import bootstrap_draws, instance_bootstrap, read_tog_items, trial_maps

ROOT = Path(__file__).resolve().parents[1]


# -- weighted (resampled) grouped AP ----------------------------------------------------------------
def test_resampled_grouped_map_known_answers():
    s, y, g = [0.9, 0.8, 0.7, 0.6], [1, 0, 1, 0], [0, 0, 0, 0]
    # every entry once: AP = (1/1 + 2/3) / 2
    assert resampled_grouped_map(s, y, g, np.ones((1, 4), int))[0] == pytest.approx(5 / 6)
    # the first entry twice: a tie block of two positives (precision 2/2), then 3/4
    assert resampled_grouped_map(s, y, g, [[2, 1, 1, 1]])[0] == pytest.approx((1 + 1 + 0.75) / 3)
    # the second positive left out: AP 1
    assert resampled_grouped_map(s, y, g, [[1, 1, 0, 1]])[0] == pytest.approx(1.0)
    # no weighted positive: NaN; two groups: the mean of their APs
    assert math.isnan(resampled_grouped_map(s, y, g, [[0, 1, 0, 1]])[0])
    two = resampled_grouped_map([0.9, 0.1, 0.8, 0.2], [1, 0, 0, 1], [5, 5, 7, 7], [[1, 1, 1, 1]])[0]
    assert two == pytest.approx((1.0 + 0.5) / 2)


def test_resampled_grouped_map_is_grouped_ap_of_the_repeated_entries():
    rng = np.random.default_rng(3)
    n = 200
    s = np.round(rng.random(n), 1)                    # many ties
    y = (rng.random(n) < 0.4).astype(int)
    g = rng.integers(0, 6, n)
    w = rng.integers(0, 3, (4, n))
    got = resampled_grouped_map(s, y, g, w)
    for k in range(4):
        rep = np.repeat(np.arange(n), w[k])
        _, ap, npos = grouped_average_precision(torch.tensor(s[rep]), torch.tensor(y[rep]), torch.tensor(g[rep]))
        assert got[k] == pytest.approx(float(ap[npos > 0].mean()), rel=1e-5)


# -- per-grasp test items -> instance / class / task mAP ------------------------------------------------
def _write_items(path: Path, rows: list[tuple]) -> Path:
    """rows: (instance, class, task, score, label[, stage2])."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["item", "id", "instance_id", "class_name", "task_name", "view", "grasp", "score", "label", "stage2"])
        for j, r in enumerate(rows):
            inst, cls, task, score, label = r[:5]
            stage2 = r[5] if len(r) > 5 else ""
            w.writerow([0, f"{inst}/-1/{task}", inst, cls, task, -1, j, score, label, stage2])
    return path


HAND = [("i1", "mug", "pour", 0.9, 1), ("i1", "mug", "pour", 0.1, 0),        # instance AP 1
        ("i2", "mug", "pour", 0.8, 0), ("i2", "mug", "pour", 0.2, 1)]        # instance AP 1/2


def test_trial_maps_on_hand_made_items(tmp_path):
    items = read_tog_items(_write_items(tmp_path / "t.csv", HAND))
    assert items["instances"] == ["i1", "i2"]
    assert trial_maps(items, "instance_map")[0] == pytest.approx(0.75)
    # class mug: 0.9 (1), 0.8 (0), 0.2 (1), 0.1 (0) -> (1 + 2/3) / 2
    assert trial_maps(items, "class_map")[0] == pytest.approx(5 / 6)
    assert trial_maps(items, "task_map")[0] == pytest.approx(5 / 6)
    counts = np.array([[2, 0], [1, 2]])
    inst = trial_maps(items, "instance_map", counts, ["i1", "i2"])
    assert inst == pytest.approx([1.0, (1 + 0.5 + 0.5) / 3])
    cls = trial_maps(items, "class_map", counts, ["i1", "i2"])
    # i2 twice: 0.9 (1), 0.8 (0) x2, 0.2 (1) x2, 0.1 (0) -> (1 + 2 * 3/5) / 3
    assert cls == pytest.approx([1.0, (1 + 2 * 0.6) / 3])


def test_trial_maps_stage2_keeps_the_stage2_pairs(tmp_path):
    rows = [r + (1,) for r in HAND] + [("i3", "pan", "cut", 0.95, 0, 0), ("i3", "pan", "cut", 0.05, 1, 0)]
    items = read_tog_items(_write_items(tmp_path / "t.csv", rows))
    assert trial_maps(items, "instance_map_stage2")[0] == pytest.approx(0.75)
    assert trial_maps(items, "instance_map")[0] == pytest.approx((1 + 0.5 + 0.5) / 3)
    assert trial_maps(items, "instance_map_all")[0] == pytest.approx((1 + 0.5 + 0.5) / 3)


def test_instance_bootstrap_known_answers(tmp_path):
    insts = [f"i{k}" for k in range(8)]
    good = read_tog_items(_write_items(tmp_path / "good.csv", [(i, "mug", "pour", s, l) for i in insts
                                                                for s, l in ((0.9, 1), (0.1, 0))]))
    half = read_tog_items(_write_items(tmp_path / "half.csv", [(i, "mug", "pour", s, l) for i in insts
                                                                for s, l in ((0.9, 0), (0.1, 1))]))
    draws = bootstrap_draws(insts, n_boot=500, seed=0)
    assert draws.shape == (500, 8) and (draws.sum(1) == 8).all()
    a = [trial_maps(good, "instance_map", draws, insts)]
    b = [trial_maps(half, "instance_map", draws, insts)]
    r = instance_bootstrap(a, b, [1.0], [0.5])
    # every instance: AP 1 against 1/2, so every resample differs by exactly 1/2
    assert r["diff"] == pytest.approx(0.5) and r["lo"] == pytest.approx(0.5) and r["hi"] == pytest.approx(0.5)
    assert r["p"] == pytest.approx(1 / 501)
    assert claim_verdict(r) == "supported (a > b)"
    same = instance_bootstrap(a, a, [1.0], [1.0])
    assert same["diff"] == 0 and same["p"] == 1.0 and claim_verdict(same).startswith("not shown")
    # non-inferiority: a at most 0.6 worse than b is supported; at most 0.4 worse is contradicted
    worse = instance_bootstrap(b, a, [0.5], [1.0])
    assert claim_verdict(worse, margin=0.6).startswith("supported")
    assert claim_verdict(worse, margin=0.4).startswith("contradicted")
    assert claim_verdict({"diff": -0.1, "lo": -0.3, "hi": 0.1, "p": 0.4}, margin=0.2).startswith("not shown")


# -- affordance quality ------------------------------------------------------------------------------
def test_affordance_quality_hand_made():
    # five points on the x axis, 1 cm apart; the task part is the last two
    pts = torch.tensor([[[0.00, 0, 0], [0.01, 0, 0], [0.02, 0, 0], [0.03, 0, 0], [0.04, 0, 0]]]).repeat(3, 1, 1)
    part = torch.tensor([[0, 0, 0, 1, 1]] * 2 + [[0, 0, 0, 0, 0]], dtype=torch.int8)
    prob = torch.tensor([[0.1, 0.2, 0.3, 0.8, 0.9],       # perfect: AP 1, peak on the part
                         [0.9, 0.1, 0.2, 0.8, 0.3],       # peak 3 cm from the part; positives ranked 2nd and 3rd: AP (1/2 + 2/3) / 2
                         [0.5, 0.5, 0.5, 0.5, 0.5]])      # no task part (incompatible pair): skipped
    q = affordance_quality(pts, prob, part)
    assert q["valid"].tolist() == [True, True, False]
    assert q["ap"][:2].tolist() == pytest.approx([1.0, (1 / 2 + 2 / 3) / 2])
    assert q["peak_dist"][:2].tolist() == pytest.approx([0.0, 0.03])
    assert q["peak_hit"][:2].tolist() == [1.0, 0.0]
    assert math.isnan(q["ap"][2])
    m = AffordanceQuality()
    m.update(pts, prob, part)
    m.update(pts[:1], prob[:1], torch.full_like(part[:1], -1))          # parts unknown: skipped
    out = m.compute()
    assert float(out["ap"]) == pytest.approx((1 + 7 / 12) / 2) and float(out["peak_dist"]) == pytest.approx(0.015)
    assert float(out["peak_hit"]) == pytest.approx(0.5) and float(out["samples"]) == 2 and float(m.skipped) == 2
    with pytest.raises(ValueError, match="task_part"):
        affordance_quality(pts, prob, part[:, :3])


# -- the data: task-part labels and a pinned test benchmark ------------------------------------------------
def _dm(**kw):
    from datamodules.tog import TOGDataModule

    args = dict(n_instances_per_class=4, num_points=64, grasps_per_sample=8, n_surface_points=256,
                generator={"classes": ["mug", "knife", "hammer"]})
    args.update(kw)
    dm = TOGDataModule(**args)
    dm.setup()
    return dm


def _part_ids(dm, part):
    ds = dm.datasets[part]
    return [(ds.item(i)["instance_id"], ds.item(i)["task"]) for i in range(len(ds))]


def test_task_part_labels_follow_the_task():
    from datamodules.tog import PARTS, TASK_PARTS

    dm = _dm()
    ds = dm.datasets["test"]
    seen = set()
    for i in range(len(ds)):
        s = ds[i]
        part = TASK_PARTS[s["meta"]["class_name"]].get(s["meta"]["task_name"])
        want = np.zeros(64, np.int8) if part is None else (s["part_labels"].numpy() == PARTS.index(part)).astype(np.int8)
        assert s["task_part"].numpy().tolist() == want.tolist()
        seen.add(part is None)
    assert seen == {True, False}                  # compatible and incompatible pairs both checked
    batch = dm.collate([ds[0], ds[1]])
    assert batch["task_part"].shape == (2, 64)


def test_test_seed_pins_the_test_samples_whatever_the_seed():
    a, b = _dm(seed=0, test_seed=5), _dm(seed=1, test_seed=5)
    assert _part_ids(a, "test") == _part_ids(b, "test")
    ta, tb = a.datasets["test"], b.datasets["test"]
    assert all(torch.equal(ta[i]["points"], tb[i]["points"]) for i in range(len(ta)))
    # the other groups: the same objects, divided into train and val by the trial's seed
    assert sorted(_part_ids(a, "train") + _part_ids(a, "val")) == sorted(_part_ids(b, "train") + _part_ids(b, "val"))
    assert _part_ids(a, "val") != _part_ids(b, "val")
    # test_seed == seed is test_seed=null exactly; without it the test part follows the seed
    c, d = _dm(seed=2, test_seed=2), _dm(seed=2)
    for part in ("train", "val", "test"):
        assert _part_ids(c, part) == _part_ids(d, part)
    assert torch.equal(c.datasets["test"][0]["points"], d.datasets["test"][0]["points"])
    assert _part_ids(_dm(seed=0), "test") != _part_ids(_dm(seed=1), "test")
    # the task split too
    ta, tb = _dm(split="task", seed=0, test_seed=5), _dm(split="task", seed=1, test_seed=5)
    assert _part_ids(ta, "test") == _part_ids(tb, "test")
    with pytest.raises(ConfigError, match="data.test_seed"):
        _dm(test_seed="0")


# -- a fit that tests its best checkpoint writes per-grasp items that give its test mAPs --------------------
@pytest.mark.slow
def test_fit_test_best_writes_tog_items_that_reproduce_the_test_maps(tmp_path):
    import json
    import os
    import subprocess
    import sys

    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "zoo", "fit", "model=tog_v2", "data=synthetic_tog", "callbacks=minimal", "logger=csv",
           "trainer=debug", "trainer.max_epochs=1", "data.n_instances_per_class=2", "data.num_points=128",
           "data.grasps_per_sample=8", "data.batch_size=4", "model.width=4", "model.npoints=[32,8]", "model.knn=8",
           "data.test_seed=0", "seed=1", "test_best=true", "monitor.metric=val/instance_map",
           "trainer.limit_test_batches=null", f"run_dir={run}"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    res = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    test = json.loads((run / "test_metrics.json").read_text())["test"]
    items = read_tog_items(run / "test_items.csv")
    for m in ("instance_map", "class_map", "task_map"):
        assert trial_maps(items, m)[0] == pytest.approx(test[f"test/{m}"], abs=1e-5)
    for k in ("affordance_ap", "affordance_peak_dist", "affordance_peak_hit"):
        assert math.isfinite(test[f"test/{k}"])
    assert 0 <= test["test/affordance_ap"] <= 1


# -- the report ------------------------------------------------------------------------------------
def _tog_study(tmp_path: Path):
    import optuna
    from optuna.distributions import CategoricalDistribution

    spec_path = tmp_path / "fake_tog.yaml"
    spec_path.write_text(yaml.safe_dump({
        "study": "fake_tog", "metric": "val/instance_map", "test": True,
        "sampler": {"type": "repeat", "seeds": [0, 1],
                    "configs": [{"name": "v1", "model": "tog_v1"}, {"name": "v2", "model": "tog_v2"}]},
        "claims": [{"name": "v2 beats v1", "a": "v2", "b": "v1", "metric": "instance_map"},
                   {"name": "v1 near v2", "a": "v1", "b": "v2", "metric": "instance_map", "margin": 0.6}],
        "sizes": {"smoke": []}}))
    study = optuna.create_study(study_name="fake_tog", direction="maximize")
    dists = {"config": CategoricalDistribution([0, 1]), "seed": CategoricalDistribution([0, 1])}
    insts = [f"i{k}" for k in range(6)]
    for ci, name in enumerate(("v1", "v2")):
        for seed in (0, 1):
            run = tmp_path / "runs" / f"{name}-{seed}"
            # v2 ranks every instance's positive first (AP 1); v1 second (AP 1/2)
            good = name == "v2"
            rows = [(i, "mug", "pour", s, l) for i in insts for s, l in (((0.9, 1), (0.1, 0)) if good else ((0.9, 0), (0.1, 1)))]
            _write_items(run / "test_items.csv", rows)
            (run / "logs").mkdir()
            (run / "logs" / "metrics.csv").write_text("epoch,step,val/instance_map\n0,9,0.4\n1,19,0.5\n2,29,0.5\n")
            v = 1.0 if good else 0.5
            test = {"test/instance_map": v, "test/class_map": v, "test/task_map": v,
                    "test/affordance_ap": 0.6 + 0.1 * seed, "test/affordance_peak_dist": 0.01}
            study.add_trial(optuna.trial.create_trial(
                params={"config": ci, "seed": seed}, distributions=dists, value=0.5,
                user_attrs={"run_dir": str(run), "test_items": str(run / "test_items.csv"), "test": test,
                            "converged": True, "config": {"name": name, "seed": seed}}))
    return study, spec_path


def test_report_of_a_hand_made_tog_study(tmp_path):
    from zoo.sweep import load_spec, write_report

    study, spec_path = _tog_study(tmp_path)
    md = write_report(study, tmp_path / "report", load_spec(spec_path)).read_text()
    assert "## Test mAP over seeds" in md and "## Test accuracy over seeds" not in md
    table = md.split("## Test mAP over seeds", 1)[1].split("##", 1)[0]
    head = next(line for line in table.splitlines() if line.startswith("| configuration"))
    assert head.split("|")[4:7] == [" instance_map ", " class_map ", " task_map "] and "affordance AP" in head
    v2 = next(line for line in table.splitlines() if line.startswith("| v2 "))
    assert "| 1.000 ± 0.000 [1.000, 1.000] |" in v2 and "0.650 ± 0.071" in v2 and "| 10.0 ± 0.0" in v2
    claims = md.split("## Claims", 1)[1].split("##", 1)[0]
    beats = next(line for line in claims.splitlines() if line.startswith("| v2 beats v1"))
    assert "+0.500 [+0.500, +0.500]" in beats and f"{1 / 2001:.2g}" in beats and "supported (a > b)" in beats
    near = next(line for line in claims.splitlines() if line.startswith("| v1 near v2"))
    assert "(margin 0.6)" in near and "supported (a − b > −0.6)" in near
    assert "## Paired comparisons on instance mAP" in md and (tmp_path / "report" / "learning_curves.png").is_file()


def test_report_does_not_pair_rows_tested_on_different_instances(tmp_path):
    from zoo.sweep import load_spec, write_report

    study, spec_path = _tog_study(tmp_path)
    t = [t for t in study.trials if t.params == {"config": 0, "seed": 1}][0]
    _write_items(Path(t.user_attrs["test_items"]), [("other", "mug", "pour", 0.9, 1)])
    md = write_report(study, tmp_path / "report", load_spec(spec_path)).read_text()
    assert "not compared: a row lacks per-grasp test results of some trial, or its trials were tested on different instances" in md


# -- the specs ------------------------------------------------------------------------------------------
def test_claims_accept_tog_metrics_and_margins(tmp_path):
    from zoo.sweep import load_spec

    base = {"study": "x", "metric": "val/instance_map", "test": True,
            "sampler": {"type": "repeat", "seeds": [0], "configs": [{"name": "a"}, {"name": "b"}]}, "sizes": {"smoke": []}}
    p = tmp_path / "x.yaml"
    p.write_text(yaml.safe_dump({**base, "claims": [{"a": "a", "b": "b", "metric": "task_map_stage2", "margin": 0.02}]}))
    c = load_spec(p).claims[0]
    assert c["metric"] == "task_map_stage2" and c["margin"] == 0.02
    for bad, key in (({"margin": -1}, "claims[0].margin"), ({"margin": "small"}, "claims[0].margin"),
                     ({"metric": "instance_mAP"}, "claims[0].metric")):
        p.write_text(yaml.safe_dump({**base, "claims": [{"a": "a", "b": "b", "metric": "instance_map", **bad}]}))
        with pytest.raises(ConfigError, match=key.replace("[", r"\[").replace("]", r"\]")):
            load_spec(p)


@pytest.mark.parametrize("name", ["tog_coupling", "tog_lambda", "tog_graph"])
def test_tog_study_specs_load_in_every_size(name):
    from zoo.sweep import load_spec

    raw = yaml.safe_load((ROOT / "sweeps" / f"{name}.yaml").read_text())
    assert raw["test"] is True and raw["sampler"]["seeds"] == [0, 1, 2] and "data.test_seed=0" in raw["base"]
    for size in raw["sizes"]:
        spec = load_spec(ROOT / "sweeps" / f"{name}.yaml", size=size)
        assert spec.n_target() == len(raw["sampler"]["configs"]) * 3 == spec.trials
        assert spec.claims and all(c["metric"] in ("instance_map", "task_map") for c in spec.claims)


def test_tog_graph_spec_compares_graph_rows_with_their_controls():
    raw = yaml.safe_load((ROOT / "sweeps" / "tog_graph.yaml").read_text())
    rows = {c["name"]: c for c in raw["sampler"]["configs"]}
    assert "data.split=task" in raw["base"]
    for name, row in rows.items():
        graph = row.get("model.graph")
        assert graph in ("data", "learnt", "none"), name
        assert (row.get("data.graph") == "shuffled") == ("shuffled" in name), name
    for c in raw["claims"]:
        if "shuffled" in c["name"]:
            assert rows[c["a"]].get("data.graph") == "data" and rows[c["b"]].get("data.graph") == "shuffled"
            assert rows[c["a"]]["model"] == rows[c["b"]]["model"] and rows[c["a"]]["data.views"] == rows[c["b"]]["data.views"]
