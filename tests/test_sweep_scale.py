"""zoo sweep at scale: a killed worker loses nothing, and workers share a PostgreSQL study.

The PostgreSQL test needs a server: `.ci/run` starts one (``.ci/postgres.sh``) and exports its URL
as ``GRASPZOO_TEST_POSTGRES``; without a reachable server the test is skipped with the reason.
"""
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from test_sweep import _spec, _trials
from zoo.cli import main

ROOT = Path(__file__).resolve().parent.parent
PG_URL = os.environ.get("GRASPZOO_TEST_POSTGRES", "postgresql://postgres@127.0.0.1:55432/graspzoo_test")


def _states(path, study):
    try:
        return [t.state.name for t in _trials(path, study)]
    except KeyError:            # the worker has not created the study yet
        return []


def _grid_worker_stopped_mid_study(tmp_path, name: str, sig) -> tuple[Path, str]:
    """A grid study of 3 points run by one worker process, sent ``sig`` while its second (or later)
    trial runs; returns the spec path and the journal."""
    space = {"model.optim.lr": {"type": "categorical", "choices": [0.001, 0.002, 0.003]}}
    path = _spec(tmp_path, name, space=space, sampler={"type": "grid"}, trials=3)
    storage = str(tmp_path / f"{name}.journal")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    # SIGINT at its default even where the suite runs in the background (nohup ... &), which ignores it
    worker = subprocess.Popen([sys.executable, "-m", "zoo", "sweep", str(path), "--storage", storage, "--worker", "0"],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.time() + 200
        while time.time() < deadline:
            time.sleep(0.3)
            if Path(storage).exists():
                states = _states(path, name)
                if states.count("COMPLETE") >= 1 and "RUNNING" in states:
                    break
            assert worker.poll() is None, "the worker ended before the signal"
        else:
            pytest.fail("no trial was running within 200 s")
        worker.send_signal(sig)
        worker.wait(timeout=120)
    finally:
        if worker.poll() is None:
            worker.kill()
    return path, storage


@pytest.mark.timeout(300)
def test_killed_worker_mid_study_then_rerun_completes_with_nothing_lost_or_repeated(tmp_path):
    path, storage = _grid_worker_stopped_mid_study(tmp_path, "crash", signal.SIGKILL)
    before = {t.number: (t.params["model.optim.lr"], t.datetime_complete) for t in _trials(path, "crash") if t.state.name == "COMPLETE"}
    assert "RUNNING" in _states(path, "crash")                   # the killed trial is left running ...

    assert main(["sweep", str(path), "--storage", storage]) == 0
    trials = _trials(path, "crash")
    done = [t for t in trials if t.state.name == "COMPLETE"]
    assert sorted(t.params["model.optim.lr"] for t in done) == [0.001, 0.002, 0.003]      # every point once
    assert all((t.params["model.optim.lr"], t.datetime_complete) == before[t.number] for t in done if t.number in before)
    failed = [t for t in trials if t.state.name == "FAIL"]
    assert failed and all("died" in t.user_attrs.get("error", "") for t in failed)  # ... then failed and retried
    assert not [t for t in trials if t.state.name == "RUNNING"]


@pytest.mark.timeout(300)
def test_ctrl_c_mid_grid_study_then_rerun_runs_the_interrupted_point_and_no_other_twice(tmp_path):
    # a grid sampler counts a failed trial's point as visited: without the re-enqueue on resume the
    # interrupted point would never run and the last trial would repeat a random finished point
    path, storage = _grid_worker_stopped_mid_study(tmp_path, "intr", signal.SIGINT)
    failed = [t for t in _trials(path, "intr") if t.state.name == "FAIL"]
    assert [t.user_attrs.get("error") for t in failed] == ["interrupted"]
    lost = failed[0].params["model.optim.lr"]

    assert main(["sweep", str(path), "--storage", storage]) == 0
    trials = _trials(path, "intr")
    done = [t for t in trials if t.state.name == "COMPLETE"]
    assert sorted(t.params["model.optim.lr"] for t in done) == [0.001, 0.002, 0.003]      # every point once
    retry = [t for t in done if t.user_attrs.get("retry_of") == failed[0].number]
    assert len(retry) == 1 and retry[0].params["model.optim.lr"] == lost
    assert main(["sweep", str(path), "--storage", storage]) == 0                         # a second resume adds nothing
    assert len(_trials(path, "intr")) == len(trials)


def _postgres_reachable(url: str) -> str | None:
    try:
        import psycopg
    except ImportError:
        return "psycopg is not installed (pip install -e '.[dev]')"
    try:
        psycopg.connect(url, connect_timeout=2).close()
    except Exception as exc:
        return f"no PostgreSQL server at {url} ({str(exc).strip().splitlines()[0]}); start one with .ci/postgres.sh"
    return None


@pytest.mark.timeout(300)
def test_two_workers_share_a_postgresql_study(tmp_path):
    reason = _postgres_reachable(PG_URL)
    if reason:
        pytest.skip(reason)
    import optuna

    study = f"pg-grid-{uuid.uuid4().hex[:8]}"
    space = {"model.optim.lr": {"type": "categorical", "choices": [0.001, 0.002]}, "seed": {"type": "int", "low": 0, "high": 1}}
    path = _spec(tmp_path, "pg", space=space, sampler={"type": "grid"}, trials=4)
    assert main(["sweep", str(path), "--workers", "2", "--storage", PG_URL, "--study", study]) == 0
    trials = optuna.load_study(study_name=study, storage=PG_URL).get_trials()
    done = [t for t in trials if t.state.name == "COMPLETE"]
    assert len(done) == 4 and len(trials) == 4
    assert len({tuple(sorted(t.params.items())) for t in done}) == 4
    assert len({t.user_attrs["worker"]["pid"] for t in done}) == 2      # both workers took trials
    assert main(["sweep", "report", str(path), "--storage", PG_URL, "--study", study]) == 0
    assert (tmp_path / "reports" / study / "report.md").read_text().count("| COMPLETE |") == 4
    optuna.delete_study(study_name=study, storage=PG_URL)


def test_reap_fails_and_requeues_a_trial_started_before_the_machine_booted(tmp_path, monkeypatch):
    """After a reboot the same launch sequence hands out the same pids: a RUNNING trial whose recorded
    worker pid is alive again (here pid 1) is still dead if it started before the boot."""
    import socket

    import optuna
    from optuna.trial import TrialState

    from zoo.sweep import storage as st

    study = optuna.create_study(storage=st.open_storage(str(tmp_path / "s.journal")), study_name="s")
    trial = study.ask({"x": optuna.distributions.FloatDistribution(0, 1)})
    trial.set_user_attr("worker", {"host": socket.gethostname(), "pid": 1})
    started = study.trials[0].datetime_start.timestamp()
    monkeypatch.setattr(st, "boot_time", lambda: started - 60)     # booted before it started: a live worker
    st.reap(study)
    assert [t.state for t in study.get_trials()] == [TrialState.RUNNING]
    monkeypatch.setattr(st, "boot_time", lambda: started + 60)     # booted after it started: its worker is gone
    st.reap(study)
    trials = study.get_trials()
    assert [t.state for t in trials] == [TrialState.FAIL, TrialState.WAITING]
    assert trials[0].user_attrs["error"] == "worker 1 died" and trials[1].user_attrs["retry_of"] == 0
    assert trials[1].system_attrs["fixed_params"] == trials[0].params       # queued with the same point
    monkeypatch.setattr(st, "boot_time", lambda: None)              # unknown boot time: the pid alone decides
    st.reap(study)
    assert len(study.get_trials()) == 2


def test_boot_time_is_in_the_past():
    import time

    from zoo.sweep.storage import boot_time

    b = boot_time()
    assert b is None or 0 < b < time.time()
