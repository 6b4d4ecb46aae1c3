"""zoo sweep against badly timed kills and hostile specs: a worker SIGKILLed between any two storage
writes of a trial's life (or of the reaper's) loses no grid point and runs none twice; a live
worker of another container that shares the hostname and pid is not reaped; SIGTERM to
``zoo sweep --workers N`` stops its workers; grids, steps and ranges that would exhaust memory or
divide by zero are refused at load, naming the key.

Trials are `zoo classify` evaluations of a tiny synthetic object set (a second or two each)."""
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from test_sweep_concurrency import ENV, _spec, _study
from zoo.errors import ConfigError

POINTS = [0.3, 0.4, 0.5]
GRID = {"eval.test_fraction": {"type": "categorical", "choices": POINTS}}


def _worker(path: Path, storage: str, kill_at: str | None):
    env = {**ENV, "GRASPZOO_SWEEP_KILL_AT": kill_at} if kill_at else ENV
    return subprocess.run([sys.executable, "-m", "zoo", "sweep", str(path), "--storage", storage, "--worker", "0"], env=env,
                          capture_output=True, text=True, timeout=240)


# the kill point of each successive run of one study: every storage write of a trial's life (ask,
# record, run, tell) and of the reaper's (error, fail, queue again) is interrupted at least once, a
# retry popped from the queue included ("ask" and "record" after a reaped trial)
KILLS = ["ask", "record", "run", "reap-error", "run", "reap-fail", "run", "reap-enqueue", "ask", "run", "record"]


@pytest.mark.timeout(900)
def test_a_worker_killed_at_every_point_then_resumed_runs_every_grid_point_exactly_once(tmp_path):
    from zoo.cli import main

    path = _spec(tmp_path, "kill", sampler={"type": "grid"}, space=GRID, trials=3)
    storage = str(tmp_path / "kill.journal")
    for point in KILLS:
        res = _worker(path, storage, point)
        assert res.returncode == -signal.SIGKILL, (point, res.returncode, res.stderr[-1500:])    # killed there
    assert not [t for t in _study(storage, "kill").trials if t.state.name == "COMPLETE"]
    assert main(["sweep", str(path), "--storage", storage]) == 0
    trials = _study(storage, "kill").trials
    done = [t for t in trials if t.state.name == "COMPLETE"]
    assert sorted(t.params["eval.test_fraction"] for t in done) == POINTS, [(t.state.name, t.params, t.user_attrs) for t in trials]
    assert {t.state.name for t in trials} <= {"COMPLETE", "FAIL"}
    failed = [t for t in trials if t.state.name == "FAIL"]
    assert len(failed) == sum(p in ("ask", "record", "run") for p in KILLS)          # one per killed trial
    assert all("died" in t.user_attrs["error"] for t in failed)
    # each failed trial was queued again once, with its own point (when it had one)
    retries = [t.user_attrs["retry_of"] for t in trials if "retry_of" in t.user_attrs]
    assert len(retries) == len(set(retries)) and set(retries) <= {t.number for t in failed}
    assert main(["sweep", str(path), "--storage", storage]) == 0          # a further resume adds nothing
    assert len(_study(storage, "kill").trials) == len(trials)


def _running(study, worker: dict, beat: float | None):
    import optuna

    trial = study.ask({"x": optuna.distributions.FloatDistribution(0, 1)})
    if beat is not None:
        trial.set_user_attr("heartbeat", beat)
    trial.set_user_attr("worker", worker)
    return trial.number


def _dead_pid() -> int:
    pid = 4_000_000
    while Path(f"/proc/{pid}").exists():
        pid += 1
    return pid


def test_a_live_worker_of_another_container_with_the_same_host_and_pid_is_not_reaped(tmp_path):
    import optuna
    from optuna.trial import TrialState

    from zoo.sweep import storage as st

    study = optuna.create_study(storage=st.open_storage(str(tmp_path / "s.journal")), study_name="s")
    boot_id = Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    me = {"host": socket.gethostname(), "pid": os.getpid(), "boot_id": boot_id, "pidns": os.readlink("/proc/self/ns/pid")}
    # two containers of this machine, one hostname, each with its own pid namespace; the pid is
    # not one of this namespace's, so a pid check would call both dead
    other = {**me, "pid": _dead_pid(), "pidns": "pid:[1]"}
    now = time.time()
    alive = _running(study, other, now - 5)
    dead = _running(study, other, now - 3600)           # beyond any grace period
    st.reap(study)
    trials = {t.number: t for t in study.get_trials()}
    assert trials[alive].state == TrialState.RUNNING
    assert trials[dead].state == TrialState.FAIL and "no heartbeat for" in trials[dead].user_attrs["error"]
    retry = [t for t in trials.values() if t.user_attrs.get("retry_of") == dead]
    assert len(retry) == 1 and retry[0].state == TrialState.WAITING and retry[0].system_attrs["fixed_params"] == trials[dead].params
    assert st.worker_record() == me
    # in this pid namespace the pid says it at once, whatever the heartbeat
    here = _running(study, {**me, "pid": _dead_pid()}, time.time())
    st.reap(study)
    assert study.get_trials()[here].state == TrialState.FAIL
    assert study.get_trials()[alive].state == TrialState.RUNNING


def test_a_trial_asked_but_never_recorded_is_dead_to_the_holder_of_the_study_lock(tmp_path):
    import optuna
    from optuna.trial import TrialState

    from zoo.sweep import storage as st

    study = optuna.create_study(storage=st.open_storage(str(tmp_path / "s.journal")), study_name="s",
                                sampler=optuna.samplers.GridSampler({"x": [1, 2]}))
    trial = study.ask()                    # the grid sampler gives it a point; no suggestion, no record
    st.reap(study)                         # without the lock: it may be a worker about to record it
    assert study.get_trials()[0].state == TrialState.RUNNING
    st.reap(study, exclusive=True)         # under the lock that asks and records: its asker died
    failed, retry = study.get_trials()
    assert failed.state == TrialState.FAIL and retry.user_attrs["retry_of"] == trial.number
    again = study.ask()                    # the retry runs the failed trial's grid point ...
    assert again.number == retry.number
    first = again.suggest_categorical("x", [1, 2])
    study.tell(again, 0.0)
    other = study.ask().suggest_categorical("x", [1, 2])
    assert {first, other} == {1, 2}        # ... which the grid counts as visited: the next trial runs the other


def test_the_heartbeat_thread_refreshes_a_running_trial(tmp_path):
    import optuna

    from zoo.sweep import storage as st

    storage = st.open_storage(str(tmp_path / "s.journal"))
    study = optuna.create_study(storage=storage, study_name="s")
    trial = study.ask()
    with st.heartbeat(trial, storage, interval=0.05):
        first = study.get_trials()[0].user_attrs["heartbeat"]
        time.sleep(0.5)
        assert study.get_trials()[0].user_attrs["heartbeat"] > first
    study.tell(trial, 1.0)


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _gone(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return True


@pytest.mark.timeout(400)
def test_sigterm_to_zoo_sweep_workers_stops_every_worker(tmp_path):
    space = {"eval.test_fraction": {"type": "float", "low": 0.3, "high": 0.6, "step": 0.01}}
    path = _spec(tmp_path, "term", sampler={"type": "grid"}, space=space, trials=31)
    parent = subprocess.Popen([sys.executable, "-m", "zoo", "sweep", str(path), "--workers", "2"], env=ENV,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    workers = []
    try:
        deadline = time.time() + 240
        while time.time() < deadline:
            workers = [p for p in _children(parent.pid) if "--worker" in Path(f"/proc/{p}/cmdline").read_bytes().decode(errors="replace")]
            journal = tmp_path / "term.journal"
            if len(workers) == 2 and journal.exists() and "RUNNING" in {t.state.name for t in _study(str(journal), "term").trials}:
                break
            assert parent.poll() is None, parent.communicate()[1][-2000:]
            time.sleep(0.3)
        else:
            pytest.fail("two workers were not running trials within 240 s")
        parent.send_signal(signal.SIGTERM)
        out, err = parent.communicate(timeout=200)
        assert all(_gone(p) for p in workers), "workers outlived zoo sweep"
        assert parent.returncode == 130, err[-2000:]
        assert "Traceback" not in err and err.strip().splitlines()[-1].startswith("zoo sweep: stopped by SIGTERM"), err[-2000:]
        trials = _study(str(tmp_path / "term.journal"), "term").trials
        assert "RUNNING" not in {t.state.name for t in trials}                  # each worker recorded its trial
        assert all(t.user_attrs.get("error") == "interrupted" for t in trials if t.state.name == "FAIL")
    finally:
        for p in workers + [parent.pid]:
            if not _gone(p):
                os.kill(p, signal.SIGKILL)
        parent.wait()


def test_workers_is_bounded():
    from zoo.cli.common import UsageError
    from zoo.cli.sweep import MAX_WORKERS, parse

    assert parse(["s.yaml", "--workers", str(MAX_WORKERS)])["workers"] == MAX_WORKERS
    with pytest.raises(UsageError, match=f"--workers must be <= {MAX_WORKERS}, got 100000"):
        parse(["s.yaml", "--workers", "100000"])


@pytest.mark.parametrize("sampler,param,key", [
    ("grid", {"type": "float", "low": 0.0, "high": 1.0, "step": 1e-12}, "spec.space.eval.test_fraction.step"),
    ("grid", {"type": "float", "low": 0.0, "high": 1.0, "step": 5e-324}, "spec.space.eval.test_fraction.step"),
    ("tpe", {"type": "int", "low": 1, "high": 5, "step": 0.5}, "spec.space.eval.test_fraction.step"),
    ("grid", {"type": "int", "low": 1, "high": 5, "step": 0.5}, "spec.space.eval.test_fraction.step"),
    ("tpe", {"type": "float", "low": -1e308, "high": 1e308}, "spec.space.eval.test_fraction.high"),
    ("tpe", {"type": "float", "low": float("-inf"), "high": 1.0}, "spec.space.eval.test_fraction.low"),
    ("tpe", {"type": "float", "low": 0.0, "high": float("nan")}, "spec.space.eval.test_fraction.high"),
    ("tpe", {"type": "float", "low": 0.0, "high": 1.0, "step": float("inf")}, "spec.space.eval.test_fraction.step"),
    ("grid", {"type": "int", "low": 0, "high": 10**9}, "spec.space.eval.test_fraction.step"),
])
def test_specs_that_would_exhaust_memory_or_divide_by_zero_are_refused_naming_the_key(tmp_path, sampler, param, key):
    from zoo.sweep import load_spec

    path = _spec(tmp_path, "hostile", sampler={"type": sampler}, space={"eval.test_fraction": param})
    with pytest.raises(ConfigError) as exc:
        load_spec(path)
    assert exc.value.key == key and len(str(exc.value).splitlines()) == 1, str(exc.value)


def test_a_grid_of_too_many_points_in_all_is_refused_and_a_large_one_loads(tmp_path):
    from zoo.sweep import load_spec
    from zoo.sweep.spec import MAX_GRID

    space = {f"k{i}": {"type": "int", "low": 1, "high": 100} for i in range(3)}      # 10^6 points
    with pytest.raises(ConfigError) as exc:
        load_spec(_spec(tmp_path, "big", sampler={"type": "grid"}, space=space))
    assert exc.value.key == "spec.space" and "100 x 100 x 100" in str(exc.value)
    space = {"a": {"type": "int", "low": 0, "high": MAX_GRID // 10 - 1}, "b": {"type": "categorical", "choices": list(range(10))}}
    spec = load_spec(_spec(tmp_path, "ok", sampler={"type": "grid"}, space=space, trials=MAX_GRID))     # exactly the bound
    assert spec.n_target() == MAX_GRID and len(spec.grid()["a"]) == MAX_GRID // 10


def test_planar_image_size_has_an_upper_bound_naming_the_key():
    from datamodules.planar.datamodule import MAX_IMAGE_SIZE, PlanarGraspDataModule

    with pytest.raises(ConfigError) as exc:
        PlanarGraspDataModule(image_size=200000)
    assert exc.value.key == "data.image_size" and str(MAX_IMAGE_SIZE) in str(exc.value)
    assert PlanarGraspDataModule(image_size=MAX_IMAGE_SIZE).image_size == MAX_IMAGE_SIZE
