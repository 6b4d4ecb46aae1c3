"""zoo sweep: specs, workers, resume, pruning, reports and the group tests of zoo/stats.py."""
import json
import sqlite3
from pathlib import Path

import numpy as np
import pytest
import yaml

from zoo.cli import main

TINY = ["trainer=debug", "trainer.limit_train_batches=1", "callbacks=minimal", "logger=none", "data.n_train=4",
        "data.n_val=2", "data.n_test=2", "data.batch_size=2", "data.num_workers=0", "data.image_size=96"]


def _spec(tmp_path: Path, name: str, **fields) -> Path:
    spec = {"base": ["model=ggcnn"], "metric": "val/loss", "direction": "minimize", "pruner": {"type": "none"},
            "sizes": {"smoke": TINY, "full": ["trainer=gpu"]}, **fields}
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path


def _trials(path: Path, study: str):
    import optuna

    from zoo.sweep import default_storage, open_storage

    return optuna.load_study(study_name=study, storage=open_storage(default_storage(path.parent, study))).get_trials()


@pytest.mark.timeout(240)
def test_grid_with_two_workers_runs_each_point_once(tmp_path):
    space = {"model.optim.lr": {"type": "categorical", "choices": [0.001, 0.002]}, "seed": {"type": "int", "low": 0, "high": 1}}
    path = _spec(tmp_path, "grid2", space=space, sampler={"type": "grid"}, trials=10)
    assert main(["sweep", str(path), "--workers", "2"]) == 0
    assert (tmp_path / "grid2.journal").is_file()
    trials = _trials(path, "grid2")
    done = [t for t in trials if t.state.name == "COMPLETE"]
    assert len(done) == 4 and len(trials) == 4                      # the grid has 4 points: trials is clipped
    assert len({tuple(sorted(t.params.items())) for t in done}) == 4
    assert {t.user_attrs["worker"]["pid"] for t in done}.__len__() >= 1
    for t in done:
        assert Path(t.user_attrs["run_dir"]).name == f"trial-{t.number:04d}"
        assert (Path(t.user_attrs["run_dir"]) / "fit_summary.json").is_file()
    assert main(["sweep", "report", str(path)]) == 0
    md = (tmp_path / "reports" / "grid2" / "report.md").read_text()
    table = md.split("## Grid table", 1)[1].split("\n\n")[2].splitlines()
    assert table[0].startswith("| model.optim.lr | n | val/loss |") and "val/acc_iou25" in table[0]
    rows = {r.split("|")[1].strip(): r.split("|") for r in table[2:]}
    assert set(rows) == {"0.001", "0.002"} and all(r[2].strip() == "2" for r in rows.values())
    for lr, r in rows.items():                                      # the mean and spread of the two seeds
        vals = sorted(t.value for t in done if t.params["model.optim.lr"] == float(lr))
        assert r[3].strip() == f"{np.mean(vals):.4f} ± {np.std(vals, ddof=1):.4f}"


def test_resume_runs_only_the_missing_trials_and_report(tmp_path):
    space = {"model.optim.lr": {"type": "float", "low": 1e-4, "high": 1e-2, "log": True}}
    path = _spec(tmp_path, "tpe", space=space, sampler={"type": "tpe", "seed": 0}, trials=3)
    assert main(["sweep", str(path), "--trials", "2"]) == 0
    first = {t.number: t.datetime_complete for t in _trials(path, "tpe")}
    assert len(first) == 2
    assert main(["sweep", str(path)]) == 0
    trials = _trials(path, "tpe")
    assert [t.state.name for t in trials] == ["COMPLETE"] * 3
    assert all(t.datetime_complete == first[t.number] for t in trials if t.number in first)   # none re-run
    assert main(["sweep", str(path)]) == 0                            # nothing left to do
    assert len(_trials(path, "tpe")) == 3
    t = trials[0]
    assert set(t.user_attrs) >= {"metric", "run_dir", "overrides", "config"}
    assert f"model.optim.lr={t.params['model.optim.lr']!r}" in t.user_attrs["overrides"]

    assert main(["sweep", "report", str(path)]) == 0
    out = tmp_path / "reports" / "tpe"
    md = (out / "report.md").read_text()
    assert "| number | model.optim.lr | val/loss | state |" in md and md.count("| COMPLETE |") == 3
    assert "## Best configuration" in md
    for png in ("history.png", "param_model_optim_lr.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_pruner_prunes(tmp_path):
    space = {"model.optim.lr": {"type": "categorical", "choices": [0.001, 0.002]}}
    path = _spec(tmp_path, "prune", space=space, sampler={"type": "grid"}, trials=2,
                 pruner={"type": "threshold", "upper": -1.0})          # every reported val/loss is above it
    assert main(["sweep", str(path)]) == 0
    assert [t.state.name for t in _trials(path, "prune")] == ["PRUNED", "PRUNED"]


def test_failed_trial_is_recorded_and_study_goes_on(tmp_path):
    space = {"model.decoding.nms_window": {"type": "categorical", "choices": [0, 5]}}     # 0 is refused by the model
    path = _spec(tmp_path, "fail", space=space, sampler={"type": "grid"}, trials=2)
    assert main(["sweep", str(path)]) == 0
    trials = {t.params["model.decoding.nms_window"]: t for t in _trials(path, "fail")}
    assert trials[0].state.name == "FAIL" and "model.decoding.nms_window" in trials[0].user_attrs["error"]
    assert trials[5].state.name == "COMPLETE"


def test_a_metric_no_trial_logs_stops_the_study_with_one_line(tmp_path, capsys):
    space = {"model.optim.lr": {"type": "float", "low": 1e-4, "high": 1e-2, "log": True}}
    path = _spec(tmp_path, "nometric", space=space, sampler={"type": "tpe", "seed": 0}, trials=3, metric="val/nope")
    assert main(["sweep", str(path)]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and err[0].startswith("zoo sweep: error: spec.metric: 'val/nope'"), err
    assert "val/loss" in err[0] and "val/acc" in err[0]                        # what was logged
    trials = _trials(path, "nometric")
    assert [t.state.name for t in trials] == ["FAIL"] and "val/nope" in trials[0].user_attrs["error"]


@pytest.mark.parametrize("fields,key", [
    ({"bogus": 1}, "spec.bogus"),
    ({"space": {}}, "spec.space"),
    ({"direction": "up"}, "spec.direction"),
    ({"sampler": {"type": "annealing"}}, "spec.sampler.type"),
    ({"space": {"model.optim.lr": {"type": "float", "low": 1.0, "high": 0.1}}}, "spec.space.model.optim.lr.low"),
    ({"space": {"model.optim.lr": {"type": "beta"}}}, "spec.space.model.optim.lr.type"),
    ({"trials": 0}, "spec.trials"),
    ({"sampler": {"type": "repeat", "configs": [], "seeds": [0]}}, "spec.sampler.configs"),
    ({"reuse": "other"}, "spec.reuse"),
    ({"reuse": ["bad"]}, "spec.reuse"),
])
def test_bad_spec_is_one_line_error_naming_the_field(tmp_path, capsys, fields, key):
    base = {"space": {"model.optim.lr": {"type": "float", "low": 1e-4, "high": 1e-2}}, "sampler": {"type": "tpe"}}
    path = _spec(tmp_path, "bad", **{**base, **fields})
    assert main(["sweep", str(path)]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and err[0].startswith("zoo sweep: error:") and key in err[0], err
    assert not list(tmp_path.glob("*.db")) and not (tmp_path / "runs").exists()


def test_bad_override_in_spec_is_refused_before_any_trial(tmp_path, capsys):
    path = _spec(tmp_path, "badkey", space={"model.nope": {"type": "int", "low": 1, "high": 2}})
    assert main(["sweep", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "model.nope" in err[0]


def test_repeat_spec_grid_of_configs_and_seeds(tmp_path):
    from zoo.sweep import load_spec

    path = _spec(tmp_path, "rep", sampler={"type": "repeat", "configs": [{"model.optim.lr": 0.001}, {"model.optim.lr": 0.01}],
                                          "seeds": [0, 1, 2]}, trials=100)
    spec = load_spec(path)
    assert spec.grid() == {"config": [0, 1], "seed": [0, 1, 2]} and spec.n_target() == 6
    assert spec.overrides()[-len(TINY):] == TINY


@pytest.mark.timeout(240)
def test_reuse_records_identical_trials_of_another_study_instead_of_running_them(tmp_path, capsys):
    import csv

    first = _spec(tmp_path, "first", sampler={"type": "repeat", "seeds": [0, 1],
                                              "configs": [{"name": "slow", "model.optim.lr": 0.001}, {"name": "fast", "model.optim.lr": 0.01}]})
    assert main(["sweep", str(first)]) == 0
    before = {(t.params["config"], t.params["seed"]): t for t in _trials(first, "first")}
    # the second study writes the shared configuration differently (the default NMS window spelt
    # out, the learning rate in its base): the composed configs are equal, so those trials are reused
    second = _spec(tmp_path, "second", base=["model=ggcnn", "model.optim.lr=0.001"], reuse=["first", "absent"],
                   sampler={"type": "repeat", "seeds": [0, 1],
                            "configs": [{"name": "same", "model.decoding.nms_window": 21}, {"name": "wider", "model.decoding.nms_window": 31}]})
    capsys.readouterr()
    assert main(["sweep", str(second)]) == 0
    out = capsys.readouterr().out
    assert "no study 'absent'" in out and "4 complete trials of study first" in out
    trials = _trials(second, "second")
    assert [t.state.name for t in trials] == ["COMPLETE"] * 4
    for t in trials:
        src = t.user_attrs.get("reused_from")
        if t.params["config"] == 0:             # = first's "slow" at the same seed, not run again
            orig = before[(0, t.params["seed"])]
            assert src == {"study": "first", "trial": orig.number}
            assert t.value == orig.value and t.user_attrs["run_dir"] == orig.user_attrs["run_dir"]
            assert t.user_attrs["config"]["name"] == "same"                     # this study's name for it
            assert not (tmp_path / "runs" / "second" / f"trial-{t.number:04d}").exists()
        else:                                    # NMS 31 was never run: trained here
            assert src is None and Path(t.user_attrs["run_dir"]).parent.name == "second"
    assert main(["sweep", "report", str(second)]) == 0
    md = (tmp_path / "reports" / "second" / "report.md").read_text()
    assert "Reused: 2 trials" in md
    with open(tmp_path / "reports" / "second" / "trials.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert sorted(r["reused_from"] for r in rows) == ["", ""] + sorted(f"first#{before[(0, s)].number}" for s in (0, 1))


def test_shipped_specs_load(root):
    from zoo.sweep import load_spec

    for name in ("gaussian_sigma", "angle_bins", "gaussian_ablation"):
        for size in ("smoke", "full"):
            spec = load_spec(root / "sweeps" / f"{name}.yaml", size=size)
            assert "model=gaussian_gcnn" in spec.base and spec.study == name
    assert load_spec(root / "sweeps" / "gaussian_ablation.yaml").n_target() == 8


def test_anova_when_normal_matches_scipy():
    from scipy import stats

    from zoo.stats import compare_groups

    rng = np.random.default_rng(0)
    groups = {"a": list(rng.normal(0.0, 1.0, 12)), "b": list(rng.normal(0.5, 1.0, 12)), "c": list(rng.normal(1.0, 1.0, 12))}
    assert all(stats.shapiro(v).pvalue > 0.05 for v in groups.values())
    res = compare_groups(groups)
    ref = stats.f_oneway(*groups.values())
    assert res["test"] == "anova" and res["normal"]
    assert res["statistic"] == pytest.approx(ref.statistic) and res["p"] == pytest.approx(ref.pvalue)


def test_kruskal_when_a_group_is_not_normal_or_too_small():
    from scipy import stats

    from zoo.stats import compare_groups

    skewed = [0.0] * 9 + [10.0, 11.0, 50.0]
    assert stats.shapiro(skewed).pvalue < 0.05
    groups = {"a": [1.0, 1.2, 0.9, 1.1, 1.05, 0.95, 1.0, 1.15, 0.85, 1.1, 1.0, 0.9], "b": skewed}
    res = compare_groups(groups)
    ref = stats.kruskal(*groups.values())
    assert res["test"] == "kruskal" and not res["normal"]
    assert res["statistic"] == pytest.approx(ref.statistic) and res["p"] == pytest.approx(ref.pvalue)
    small = compare_groups({"a": [1.0, 2.0], "b": [3.0, 4.0, 5.0]})    # n < 3: normality cannot be shown
    assert small["test"] == "kruskal" and small["shapiro"]["a"] is None


@pytest.mark.parametrize("given", [["--storage", "old.journal"], ["--storage=old.journal"], []])
def test_worker_command_lines_name_the_resolved_storage_once(monkeypatch, given):
    import subprocess

    from zoo.sweep import worker

    seen = []

    class Done:
        def __init__(self, cmd, env):
            seen.append(cmd)

        def wait(self, timeout=None):
            return 0

        def poll(self):
            return 0

    monkeypatch.setattr(subprocess, "Popen", Done)
    monkeypatch.setattr(worker.time, "sleep", lambda s: None)
    argv = ["spec.yaml", "size=cpu", *given, "--workers", "2"]
    assert worker.run_workers(argv, "/abs/new.journal", 2) == [0, 0]
    for i, cmd in enumerate(seen):
        assert cmd.count("--storage") == 1 and not any(a.startswith("--storage=") for a in cmd)
        assert cmd[cmd.index("--storage") + 1] == "/abs/new.journal"
        assert cmd[-2:] == ["--worker", str(i)] and "size=cpu" in cmd and "old.journal" not in cmd


@pytest.mark.timeout(240)
def test_reuse_keys_each_trial_by_the_config_it_ran_not_by_todays_defaults(tmp_path, capsys):
    """A trial that ran before a default changed (GGT's σ_q: 1/12 then, 1/3 now) without spelling it
    stands for a row that spells the value it trained with, not for a row at today's default."""
    import optuna
    from omegaconf import OmegaConf

    from zoo.cli.fit import TRIAL
    from zoo.sweep import open_storage

    base = ["model=gaussian_gcnn", "model.ggt=true"]
    ran = optuna.create_study(study_name="ran", storage=open_storage(str(tmp_path / "ran.journal")), direction="minimize")
    # trial 0 trained at the default of its day (1/12) and did not spell it; trial 1 spelt 1/3;
    # trial 2's run folder has no config file: what it trained is unknown, so it is not reused
    for n, (extra, sigma) in enumerate([([], 1 / 12), (["model.targets.sigma_q=0.3333333333333333"], 1 / 3), ([], None)]):
        run = tmp_path / "runs" / "ran" / f"trial-{n:04d}"
        overrides = base + TINY + extra + [f"seed={n // 2}", f"run_dir={run}"]
        cfg, _ = TRIAL.compose(overrides)
        run.mkdir(parents=True)
        if sigma is not None:
            cfg.model.targets.sigma_q = sigma
            (run / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
        ran.add_trial(optuna.trial.create_trial(value=0.1 * (n + 1), user_attrs={"overrides": overrides, "run_dir": str(run)}))
    path = _spec(tmp_path, "now", base=base, reuse=["ran"], sampler={"type": "repeat", "seeds": [0], "configs": [
        {"name": "sigma_1_12", "model.targets.sigma_q": 1 / 12}, {"name": "sigma_1_3", "model.targets.sigma_q": 1 / 3}]})
    capsys.readouterr()
    assert main(["sweep", str(path)]) == 0
    assert "2 complete trials of study ran may stand for trials of this one; 1 left out: no config file" in capsys.readouterr().out
    got = {t.user_attrs["config"]["name"]: t.user_attrs.get("reused_from") for t in _trials(path, "now")}
    assert got == {"sigma_1_12": {"study": "ran", "trial": 0}, "sigma_1_3": {"study": "ran", "trial": 1}}
