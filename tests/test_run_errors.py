"""Runs a user can trust, through the CLI: a resume continues the run's own config (and refuses or
records command-line changes), Ctrl-C stops a fit cleanly and says how to resume, `zoo test` takes
the model and data of the checkpoint's run, and every mistake (a wrong type, a bad checkpoint, a
checkpoint of another thread) is one line with exit status 2 that names the key or file, with
nothing written and nothing lost."""
import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parent.parent
TINY = ["model=ggcnn", "data.n_train=16", "data.n_val=8", "data.n_test=8", "data.batch_size=4", "data.image_size=96",
        "data.num_workers=0", "trainer.max_epochs=1", "trainer.deterministic=true", "callbacks=minimal", "logger=csv", "seed=3"]
TOG_TINY = ["model=tog_v2", "data=synthetic_tog", "data.n_instances_per_class=2", "data.num_points=256", "data.grasps_per_sample=8",
            "data.n_surface_points=512", "data.batch_size=4", "model.npoints=[32,8]", "model.width=8", "trainer.max_epochs=1",
            "+trainer.limit_train_batches=3", "callbacks=minimal", "logger=none"]


def zoo(*args, timeout=300, popen=False):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(ROOT / "tests")]), "OMP_NUM_THREADS": "1",
           "GRASPZOO_ALLOW_TARGETS": "crash_callback"}         # the test callbacks, allowed as a user allows theirs
    cmd = [sys.executable, "-m", "zoo", *map(str, args)]
    if popen:       # Ctrl-C reaches the child even when the suite runs in the background (nohup ... &), where SIGINT is ignored
        return subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    return subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout)


def cli(*args):
    """``zoo ARGS`` in this process (for refusals, which stop before anything heavy is imported)."""
    import io
    from contextlib import redirect_stderr, redirect_stdout

    from zoo.cli import main

    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        rc = main(list(map(str, args)))
    return subprocess.CompletedProcess(args, rc, out.getvalue(), err.getvalue())


def one_error_line(res, verb: str, *named: str) -> str:
    """Exit status 2 and one line on stderr, ``zoo VERB: error: ...``, naming each of ``named``."""
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.returncode == 2, res.stderr[-3000:]
    assert len(lines) == 1, res.stderr[-3000:]
    assert lines[0].startswith(f"zoo {verb}: error:"), lines[0]
    for word in named:
        assert word in lines[0], (word, lines[0])
    assert "weights_only=False" not in lines[0]
    return lines[0]


def snapshot(folder: Path) -> dict:
    """Every file under ``folder`` with its bytes' size and modification time."""
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns) for p in folder.rglob("*") if p.is_file()}


@pytest.fixture(scope="module")
def planar_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("planar") / "run"
    res = zoo("fit", *TINY, f"run_dir={run}")
    assert res.returncode == 0, res.stderr[-3000:]
    return run


@pytest.fixture(scope="module")
def tog_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("tog") / "run"
    res = zoo("fit", *TOG_TINY, f"run_dir={run}")
    assert res.returncode == 0, res.stderr[-3000:]
    return run


def copy_run(run: Path, tmp_path: Path) -> Path:
    """A copy of a run elsewhere (its config.yaml still names the original directory)."""
    dst = tmp_path / "moved" / "run"
    shutil.copytree(run, dst)
    return dst


# -- resume ------------------------------------------------------------------------------------------
def test_resume_restores_the_runs_config_and_refuses_changes(planar_run, tmp_path):
    run = copy_run(planar_run, tmp_path)
    last = run / "checkpoints" / "last.ckpt"
    before = snapshot(run)
    # what the issue reproduced: a different image size and dataset on the command line of a resume
    for form in ([f"ckpt_path={last}"], [f"resume={run}"]):
        res = (zoo if "resume" in form[0] else cli)("fit", *form, "data.image_size=128", "data.n_train=2000")
        line = one_error_line(res, "fit", "data.image_size", "96", "128", "data.n_train", "trainer.max_epochs")
        assert str(run) in line
    one_error_line(cli("fit", f"resume={run}", "model=ggcnn2"), "fit", "model", "GGCNN2")
    one_error_line(cli("fit", f"resume={run}", f"ckpt_path={last}"), "fit", "resume")
    one_error_line(cli("fit", f"resume={tmp_path / 'nowhere'}"), "fit", "resume", "nowhere")
    assert snapshot(run) == before                       # nothing written, nothing lost
    assert not (run / "resume_overrides.yaml").exists()
    # the same values as the run's own are no change; the run has already done its one epoch
    res = zoo("fit", f"ckpt_path={last}", *TINY)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "has finished its 1 epochs" in res.stdout and f"resume={run}" in res.stdout
    assert snapshot(run) == before


def test_an_allowed_override_on_resume_is_recorded_and_the_run_config_kept(planar_run, tmp_path):
    run = copy_run(planar_run, tmp_path)
    config = (run / "config.yaml").read_bytes()
    rows = (run / "logs" / "metrics.csv").read_text().splitlines()
    res = zoo("fit", f"resume={run}", "trainer.max_epochs=2")
    assert res.returncode == 0, res.stderr[-3000:]
    assert "trainer.max_epochs: 1 -> 2" in res.stdout and "resume_overrides.yaml" in res.stdout
    assert (run / "config.yaml").read_bytes() == config                 # never rewritten
    log = __import__("yaml").safe_load((run / "resume_overrides.yaml").read_text())
    assert len(log) == 1 and log[0]["changed"] == {"trainer.max_epochs": [1, 2]}
    assert log[0]["ckpt"] == str(run / "checkpoints" / "last.ckpt")
    last = torch.load(run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    # the run's 16 samples in batches of 4 (not the default 2,000 samples at 300 px): 4 steps per epoch
    assert last["epoch"] == 1 and last["global_step"] == 8
    assert last["hyper_parameters"]["input_mode"] == "depth"
    assert json.loads((run / "fit_summary.json").read_text())["epochs"] == 2
    after = (run / "logs" / "metrics.csv").read_text().splitlines()
    assert after[: len(rows)] == rows and len(after) > len(rows)      # the log is continued, not truncated
    # the next resume starts from the recorded extension (2 epochs), not from config.yaml's 1
    res = zoo("fit", f"resume={run}")
    assert res.returncode == 0 and "has finished its 2 epochs" in res.stdout, res.stderr[-3000:]


def test_ctrl_c_stops_a_fit_cleanly_and_prints_the_resume_command(tmp_path):
    run = tmp_path / "run"
    slow = ["+callbacks.slow._target_=crash_callback.SlowSteps", "+callbacks.slow.seconds=0.4"]
    p = zoo("fit", *TINY, "trainer.max_epochs=4", *slow, f"run_dir={run}", popen=True)
    last = run / "checkpoints" / "last.ckpt"
    deadline = time.time() + 240
    while not last.is_file() and p.poll() is None and time.time() < deadline:
        time.sleep(0.1)
    time.sleep(0.9)                                   # into the second epoch (4 steps of 0.4 s each); two
                                                      # more epochs after it leave slack on a loaded machine
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=120)
    assert p.returncode == 130, err[-3000:]
    assert "Traceback" not in err
    line = err.strip().splitlines()[-1]
    m = re.fullmatch(r"zoo fit: interrupted in epoch (\d) of 4 at step (\d+); (.+) holds epoch (\d) \(step (\d+)\), "
                     r"the last completed one; resume with: (.+)", line)
    assert m, line
    epoch, step, held, held_step = int(m[1]), int(m[2]), int(m[4]), int(m[5])
    assert Path(m[3]) == last and held == epoch - 1 and held_step == 4 * held and step >= held_step
    import zoo as graspzoo

    assert graspzoo.load(last).zoo_name == "ggcnn"                      # loadable, no mid-epoch state
    assert torch.load(last, map_location="cpu", weights_only=True)["epoch"] == held - 1
    cmd = shlex.split(m[6])
    assert cmd[:4] == ["python", "-m", "zoo", "fit"]
    res = zoo(*cmd[3:])                                                 # the printed command, as printed
    assert res.returncode == 0, res.stderr[-3000:]
    assert json.loads((run / "fit_summary.json").read_text())["epochs"] == 4
    assert torch.load(last, map_location="cpu", weights_only=True)["global_step"] == 16


# -- one error path -------------------------------------------------------------------------------
@pytest.mark.parametrize("override, key", [
    ("data.batch_size=1.5", "data.batch_size"),
    ("trainer.max_epochs=abc", "trainer.max_epochs"),
    ("model.optim.lr=abc", "model.optim.lr"),
    ("data.batch_size=abc", "data.batch_size"),
])
def test_wrong_types_are_one_line_naming_the_key_before_anything_runs(override, key, tmp_path):
    run = zoo if key == "trainer.max_epochs" else cli         # one through a fresh process
    line = one_error_line(run("fit", *TINY, override, f"runs_root={tmp_path}"), "fit", key)
    assert "must be" in line
    assert not any(tmp_path.iterdir())


def test_wrong_types_on_resume_and_test(planar_run, tmp_path):
    run = copy_run(planar_run, tmp_path)
    before = snapshot(run)
    one_error_line(cli("fit", f"resume={run}", "trainer.max_epochs=abc"), "fit", "trainer.max_epochs", "integer")
    assert snapshot(run) == before
    res = zoo("test", f"ckpt={run / 'checkpoints' / 'last.ckpt'}", "data.batch_size=1.5", f"runs_root={tmp_path / 'tests'}")
    one_error_line(res, "test", "data.batch_size", "1.5")
    assert not (tmp_path / "tests").exists()


@pytest.fixture
def bad_checkpoints(tmp_path):
    from test_checkpoint_errors import _bad_files

    folder = tmp_path / "bad"
    folder.mkdir()
    reasons = _bad_files(folder)
    return {name: (folder / f"{name}.ckpt", reason) for name, reason in reasons.items()
            if name in ("empty", "random", "dict", "truncated")}


def test_bad_checkpoints_are_named_with_the_reason_in_every_verb(bad_checkpoints, tmp_path):
    import numpy as np

    depth = tmp_path / "d.npy"
    np.save(depth, np.full((64, 64), 0.7, np.float32))
    out = tmp_path / "out"
    verbs = {
        "test": lambda p: ["test", f"ckpt={p}", f"runs_root={out}"],
        "predict": lambda p: ["predict", f"ckpt={p}", f"input={depth}", f"output={out / 'o.png'}"],
        "export": lambda p: ["export", f"ckpt={p}", f"out={out / 'm.onnx'}"],
        "classify": lambda p: ["classify", "model.feature=ggcnn", f"ckpt={p}", f"runs_root={out}"],
        "fit": lambda p: ["fit", f"ckpt_path={p}", f"runs_root={out}"],
    }
    for name, (path, reason) in bad_checkpoints.items():
        for verb, args in verbs.items():
            res = zoo(*args(path)) if name == "truncated" and verb == "fit" else None
            if res is not None:                 # one through a fresh process as well
                one_error_line(res, verb, path.name, reason)
                continue
            line = one_error_line(cli(*args(path)), verb, path.name, reason)
            assert "Traceback" not in line
    assert not out.exists()                                             # nothing written


def test_a_checkpoint_of_another_thread_names_the_verbs_that_take_it(tog_run, planar_run, tmp_path):
    tog = next((tog_run / "checkpoints").glob("best-*.ckpt"))
    out = tmp_path / "out"
    for verb, args in {"predict": [f"input={tmp_path / 'x.npy'}"], "export": [f"out={out / 'm.onnx'}"],
                       "classify": ["model.feature=ggcnn", f"runs_root={out}"]}.items():
        res = (zoo if verb == "predict" else cli)(verb, f"ckpt={tog}", *args)
        one_error_line(res, verb, tog.name, "tog_v2", f"zoo {verb} needs a planar model", "zoo plan", "zoo test")
    res = cli("plan", f"ckpt={planar_run / 'checkpoints' / 'last.ckpt'}")
    one_error_line(res, "plan", "last.ckpt", "ggcnn", "zoo plan needs a tog model", "zoo predict")
    assert not out.exists()


# -- zoo test takes the model and data of the checkpoint's run ---------------------------------------
def test_test_of_a_tog_run_as_the_readme_writes_it(tog_run, tmp_path):
    best = next((tog_run / "checkpoints").glob("best-*.ckpt"))
    res = zoo("test", f"ckpt={best}", "data=synthetic_tog", f"runs_root={tmp_path}")      # README: zoo test ckpt=BEST data=synthetic_tog
    assert res.returncode == 0, res.stderr[-3000:]
    assert f"zoo test: model tog_v2 and data synthetic (TOGDataModule) from {tog_run / 'config.yaml'}" in res.stdout
    assert "test/instance_map" in res.stdout and "test/task_map" in res.stdout
    metrics = json.loads(next(tmp_path.rglob("test_metrics.json")).read_text())["test"]
    assert 0.0 <= metrics["test/instance_map"] <= 1.0
    # the run's data: its 2 instances per class and 256 points, not synthetic_tog's defaults
    import yaml

    used = yaml.safe_load(next(tmp_path.rglob("test_config.yaml")).read_text())
    assert used["data"]["n_instances_per_class"] == 2 and used["data"]["num_points"] == 256
    assert used["model"]["width"] == 8
    # and without data= at all
    res = zoo("test", f"ckpt={best}", f"runs_root={tmp_path / 'b'}")
    assert res.returncode == 0 and "test/instance_map" in res.stdout, res.stderr[-3000:]


def test_test_uses_the_training_image_size_and_refuses_another_model(planar_run, tmp_path):
    import yaml

    last = planar_run / "checkpoints" / "last.ckpt"
    res = zoo("test", f"ckpt={last}", f"runs_root={tmp_path / 'a'}")
    assert res.returncode == 0, res.stderr[-3000:]
    assert "image_size=96" in res.stdout and str(planar_run / "config.yaml") in res.stdout
    used = yaml.safe_load(next((tmp_path / "a").rglob("test_config.yaml")).read_text())
    assert used["data"]["image_size"] == 96 and used["data"]["n_test"] == 8 and used["data"]["seed"] == 3
    res = zoo("test", f"ckpt={last}", "data.image_size=128", f"runs_root={tmp_path / 'b'}")
    assert res.returncode == 0 and "image_size=128 (given)" in res.stdout, res.stderr[-3000:]
    assert yaml.safe_load(next((tmp_path / "b").rglob("test_config.yaml")).read_text())["data"]["image_size"] == 128
    one_error_line(cli("test", f"ckpt={last}", "model=tog_v2", f"runs_root={tmp_path / 'c'}"), "test", "model", "ggcnn", "tog_v2")
    one_error_line(cli("test", f"ckpt={last}", "model.optim.lr=0.5", f"runs_root={tmp_path / 'c'}"), "test", "model.optim.lr")
    assert not (tmp_path / "c").exists()
    # a checkpoint outside any run directory: the model from its hyper-parameters, said so
    bare = tmp_path / "bare.ckpt"
    shutil.copy(last, bare)
    res = zoo("test", f"ckpt={bare}", *TINY[1:7], f"runs_root={tmp_path / 'd'}")
    assert res.returncode == 0, res.stderr[-3000:]
    assert "not in a run directory" in res.stdout and "hyper-parameters" in res.stdout
