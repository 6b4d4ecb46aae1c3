"""zoo sweep against one SQLite storage from several processes: no configuration is drawn twice
(concurrent workers, a resumed study), first starts on a new database do not collide, a metric
that no trial logs stops the study with one line, and the printed report command is exact.

Trials are `zoo classify` evaluations of a tiny synthetic object set (a second or two each)."""
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from zoo.cli import main

ROOT = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
BASE = ["data=synthetic_objects", "objects.n_per_class=3", "objects.n_points=120", "objects.classes=[bottle,fork,plate]",
        "model.bins=5", "plot=false"]


def _spec(tmp_path: Path, name: str, **fields) -> Path:
    spec = {"verb": "classify", "base": BASE, "metric": "instance_accuracy", "direction": "maximize",
            "pruner": {"type": "none"}, "space": {"eval.test_fraction": {"type": "float", "low": 0.3, "high": 0.6}},
            **fields}
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path


def _zoo(*args):
    return subprocess.Popen([sys.executable, "-m", "zoo", *args], env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _study(url: str, name: str):
    import optuna

    from zoo.sweep import open_storage

    return optuna.load_study(study_name=name, storage=open_storage(url))


@pytest.mark.timeout(300)
@pytest.mark.parametrize("sampler", ["tpe", "random"])
def test_concurrent_processes_and_a_resume_never_repeat_a_configuration(tmp_path, sampler):
    path = _spec(tmp_path, f"conc_{sampler}", sampler={"type": sampler, "seed": 0}, trials=2)
    url = f"sqlite:///{tmp_path / 'shared.db'}"
    args = ["sweep", str(path), "--study", "S", "--storage", url, "--trials", "2"]
    procs = [_zoo(*args) for _ in range(2)]          # two first starts on a database that does not exist yet
    outs = [p.communicate(timeout=240) for p in procs]
    for p, (out, err) in zip(procs, outs):
        assert p.returncode == 0, err[-2000:]
        assert "UNIQUE constraint" not in err and "Traceback" not in err
    study = _study(url, "S")
    assert [t.state.name for t in study.trials] == ["COMPLETE"] * 2
    assert len({t.user_attrs["worker"]["pid"] for t in study.trials}) == 2     # one trial in each process

    assert main([*args[:-1], "3"]) == 0                                          # resumed with one more trial
    trials = _study(url, "S").trials
    assert [t.state.name for t in trials] == ["COMPLETE"] * 3
    values = [t.params["eval.test_fraction"] for t in trials]
    assert len(set(values)) == 3, values


def test_the_study_seed_gives_each_trial_number_its_own_reproducible_draws(tmp_path):
    import optuna

    from zoo.sweep import load_spec
    from zoo.sweep.storage import make_sampler, trial_seed

    assert trial_seed(0, 0) != trial_seed(0, 1) and trial_seed(0, 1) == trial_seed(0, 1) != trial_seed(1, 1)
    spec = load_spec(_spec(tmp_path, "seeded", sampler={"type": "random", "seed": 7}, trials=3))

    def draws(url):        # three trials asked by three fresh processes' worth of samplers
        out = []
        for _ in range(3):
            study = optuna.create_study(study_name="x", storage=url, load_if_exists=True, sampler=make_sampler(spec))
            trial = study.ask()
            out.append(trial.suggest_float("eval.test_fraction", 0.3, 0.6))
            study.tell(trial, 0.5)
        return out

    a = draws(f"sqlite:///{tmp_path / 'a.db'}")
    assert len(set(a)) == 3
    assert draws(f"sqlite:///{tmp_path / 'b.db'}") == a                    # the same seed: the same study
    assert all(0.3 <= v <= 0.6 for v in a)


@pytest.mark.timeout(120)
def test_concurrent_first_opens_of_a_new_database_all_succeed(tmp_path):
    url = f"sqlite:///{tmp_path / 'fresh.db'}"
    start = time.time() + 6          # every process imports first, then all open at the same moment
    script = ("import sys, time; from zoo.sweep.storage import open_storage; import optuna; "
              "time.sleep(max(0.0, float(sys.argv[2]) - time.time())); "
              "optuna.create_study(study_name='s', storage=open_storage(sys.argv[1]), load_if_exists=True); print('ok')")
    procs = [subprocess.Popen([sys.executable, "-c", script, url, str(start)], env=ENV, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(4)]
    outs = [p.communicate(timeout=100) for p in procs]
    assert [p.returncode for p in procs] == [0] * 4, [err[-800:] for _, err in outs]
    assert all(out.strip() == "ok" for out, _ in outs)
    assert len(_study(url, "s").trials) == 0


def test_a_metric_no_trial_logs_stops_the_study_after_one_trial(tmp_path, capsys):
    path = _spec(tmp_path, "nometric", sampler={"type": "random", "seed": 0}, trials=3, metric="accuracy")
    assert main(["sweep", str(path)]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and err[0].startswith("zoo sweep: error: spec.metric:"), err
    assert "'accuracy'" in err[0] and "instance_accuracy" in err[0] and "class_accuracy" in err[0]
    trials = _study(f"sqlite:///{tmp_path / 'nometric.db'}", "nometric").trials
    assert [t.state.name for t in trials] == ["FAIL"]                           # stopped after the first trial
    assert "spec.metric" in trials[0].user_attrs["error"]


def test_report_hint_is_the_exact_command(tmp_path, capsys):
    folder = tmp_path / "my sweeps"
    folder.mkdir()
    path = _spec(folder, "hint", sampler={"type": "random", "seed": 0}, trials=1)
    url = f"sqlite:///{folder / 'other.db'}"
    assert main(["sweep", str(path), "--study", "named", "--storage", url]) == 0
    line = next(ln for ln in capsys.readouterr().out.splitlines() if "report: " in ln)
    hint = line.split("report: ", 1)[1]
    import shlex

    words = shlex.split(hint)
    assert words[:3] == ["zoo", "sweep", "report"] and words[3] == str(path)
    assert words[words.index("--study") + 1] == "named" and words[words.index("--storage") + 1] == url
    assert main(words[1:]) == 0                                                   # it reports that very study
    md = (folder / "reports" / "named" / "report.md").read_text()
    assert md.count("| COMPLETE |") == 1
