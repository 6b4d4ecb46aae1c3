"""Run folders and configs a user did not write: a run folder's config.yaml instantiates only
GraspZoo's own targets, a run folder is never overwritten and is locked while a process writes it,
`zoo import` never overwrites a file, a resume that cannot go on writes nothing, and every write
stays inside its root (no `..` names, no writing through a link in a run folder). Each refusal is
one line naming the key, with nothing written."""
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
import yaml

from test_run_errors import ROOT, TINY, cli, one_error_line, snapshot, zoo


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("hostile") / "run"
    res = zoo("fit", *TINY, f"run_dir={run}")
    assert res.returncode == 0, res.stderr[-3000:]
    return run


def copy_of(run: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "copy" / "run"
    shutil.copytree(run, dst, symlinks=True)
    return dst


def edit_config(run: Path, change) -> None:
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    change(cfg)
    (run / "config.yaml").write_text(yaml.safe_dump(cfg))


# -- 1. only GraspZoo's targets are instantiated ----------------------------------------------------------
def test_zoo_test_refuses_a_run_config_whose_data_runs_another_target(finished_run, tmp_path):
    run = copy_of(finished_run, tmp_path)
    planted = tmp_path / "planted"
    edit_config(run, lambda c: c.update(data={"_target_": "os.makedirs", "name": str(planted)}))
    res = cli("test", f"ckpt={run / 'checkpoints' / 'last.ckpt'}", f"runs_root={tmp_path / 'tests'}")
    line = one_error_line(res, "test", "data._target_", "os.makedirs", "GRASPZOO_ALLOW_TARGETS")
    assert "zoo." in line and "datamodules." in line
    assert not planted.exists() and not (tmp_path / "tests").exists()


def test_a_resume_refuses_a_run_config_callback_outside_the_allow_list(finished_run, tmp_path):
    run = copy_of(finished_run, tmp_path)
    planted = tmp_path / "planted"
    edit_config(run, lambda c: c["callbacks"].update(evil={"_target_": "os.makedirs", "name": str(planted)}))
    before = snapshot(run)
    one_error_line(cli("fit", f"resume={run}", "trainer.max_epochs=2"), "fit", "callbacks.evil._target_", "os.makedirs")
    assert not planted.exists()
    assert snapshot(run) == before and not (run / "resume_overrides.yaml").exists()


@pytest.mark.parametrize("target", ["zoo.runs.folders.os.makedirs", "torch.load", "builtins.exec", "zoo.loggers.csv.writer"])
def test_a_name_under_an_allowed_package_that_reaches_elsewhere_is_refused(tmp_path, target):
    planted = tmp_path / "planted"
    res = cli("fit", *TINY, f"+callbacks.evil._target_={target}", f"+callbacks.evil.name={planted}",
              f"runs_root={tmp_path / 'runs'}")
    one_error_line(res, "fit", "callbacks.evil._target_", target)
    assert not planted.exists() and not (tmp_path / "runs").exists()


def test_check_target_allows_graspzoo_lightning_and_what_the_user_allows(monkeypatch):
    from zoo.runs import check_target
    from zoo.errors import ConfigError

    for ok in ("zoo.planar.GGCNN", "datamodules.planar.PlanarGraspDataModule", "zoo.loggers.CSVLogger",
               "lightning.pytorch.Trainer", "lightning.pytorch.callbacks.ModelCheckpoint",
               "lightning.pytorch.loggers.TensorBoardLogger", "zoo.callbacks.EMA"):
        check_target(ok, "x._target_")
    monkeypatch.delenv("GRASPZOO_ALLOW_TARGETS", raising=False)
    for bad in ("crash_callback.SlowSteps", "lightning.pytorch.callbacks.model_checkpoint.torch.load", "zoo.registry.load",
                "lightning.fabric.utilities.cloud_io._load", "${oc.env:X}", "a b", 3):
        with pytest.raises(ConfigError, match=r"^x\._target_: "):
            check_target(bad, "x._target_")
    monkeypatch.setenv("GRASPZOO_ALLOW_TARGETS", "crash_callback, collections.OrderedDict")
    check_target("crash_callback.SlowSteps", "x._target_")
    check_target("collections.OrderedDict", "x._target_")
    with pytest.raises(ConfigError):
        check_target("crash_callback.os.system", "x._target_")      # imported into the allowed module, not its own


# -- 5. a run folder is never overwritten, and is locked while written ---------------------------------------
def test_fit_into_a_finished_run_folder_is_refused_pointing_to_resume(finished_run, tmp_path):
    run = copy_of(finished_run, tmp_path)
    before, rows = snapshot(run), (run / "logs" / "metrics.csv").read_text()
    line = one_error_line(cli("fit", *TINY, f"run_dir={run}"), "fit", "run_dir", str(run), f"resume={run}")
    assert "config.yaml" in line
    assert snapshot(run) == before and (run / "logs" / "metrics.csv").read_text() == rows
    one_error_line(cli("test", f"ckpt={run / 'checkpoints' / 'last.ckpt'}", f"run_dir={run}"), "test", "run_dir", str(run))
    assert snapshot(run) == before


def test_a_locked_run_folder_is_refused_and_a_dead_writers_lock_does_not_block(finished_run, tmp_path):
    run = copy_of(finished_run, tmp_path)
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from zoo.runs import lock_run; "
                               "lock_run(sys.argv[1]); print('locked', flush=True); time.sleep(600)", str(run)],
                              cwd=ROOT, stdout=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        assert holder.stdout.readline().strip() == "locked"
        before = snapshot(run)
        line = one_error_line(cli("fit", f"resume={run}", "trainer.max_epochs=2"), "fit", "resume", str(run),
                              f"pid {holder.pid}")
        assert "another zoo process" in line
        assert snapshot(run) == before and not (run / "resume_overrides.yaml").exists()
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    res = zoo("fit", f"resume={run}", "trainer.max_epochs=2")          # the killed writer's lock is gone with it
    assert res.returncode == 0, res.stderr[-3000:]
    assert torch.load(run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)["epoch"] == 1


def test_of_two_fits_into_one_new_folder_the_second_is_refused(tmp_path):
    from zoo.runs import claim_run_dir

    run = tmp_path / "run"
    with claim_run_dir(run):                        # the first fit has made and locked the folder, nothing else yet
        line = one_error_line(cli("fit", *TINY, f"run_dir={run}"), "fit", "run_dir", "another zoo process",
                              f"pid {os.getpid()}")
        assert "Traceback" not in line
        assert sorted(p.name for p in run.iterdir()) == [".zoo.lock"]
    with claim_run_dir(run):                        # released: the folder (holding only the lock file) is new
        pass


# -- 6. zoo import never overwrites; a resume that cannot go on writes nothing --------------------------------
@pytest.fixture
def foreign_file(tmp_path):
    from test_import import GGCNN

    src = tmp_path / "ggcnn_weights.pt"
    torch.save(GGCNN().state_dict(), src)
    return src


def test_import_refuses_to_overwrite_its_source_or_a_trained_checkpoint(finished_run, tmp_path, foreign_file):
    run = copy_of(finished_run, tmp_path)
    last = run / "checkpoints" / "last.ckpt"
    for out in (last, foreign_file):
        before = out.read_bytes()
        one_error_line(cli("import", foreign_file, f"out={out}"), "import", "out", str(out), "exists")
        assert out.read_bytes() == before
    link = tmp_path / "link.ckpt"
    link.symlink_to(tmp_path / "nowhere" / "x.ckpt")
    one_error_line(cli("import", foreign_file, f"out={link}"), "import", "out", "symbolic link")
    assert not (tmp_path / "nowhere").exists()
    new = tmp_path / "new" / "ggcnn.ckpt"
    res = cli("import", foreign_file, f"out={new}")
    assert res.returncode == 0, res.stderr
    assert f"wrote GraspZoo checkpoint (ggcnn): {new}" in res.stdout
    assert sorted(p.name for p in new.parent.iterdir()) == ["ggcnn.ckpt"]       # no scratch file left
    import zoo as graspzoo

    assert graspzoo.load(new).zoo_name == "ggcnn"


def test_a_resume_from_an_imported_checkpoint_writes_nothing(finished_run, tmp_path, foreign_file):
    run = copy_of(finished_run, tmp_path)
    imported = tmp_path / "imported.ckpt"
    assert cli("import", foreign_file, f"out={imported}").returncode == 0
    shutil.copyfile(imported, run / "checkpoints" / "last.ckpt")       # what `zoo import out=RUN/...` used to do
    before = snapshot(run)
    rows = (run / "logs" / "metrics.csv").read_text()
    res = zoo("fit", f"resume={run}", "trainer.max_epochs=2")
    one_error_line(res, "fit", "resume", "last.ckpt", "optimizer_states")
    assert snapshot(run) == before and (run / "logs" / "metrics.csv").read_text() == rows
    assert not (run / "resume_overrides.yaml").exists()


# -- 13. every write inside its root --------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["../../escaped", "ABSOLUTE", ".."])
def test_a_run_name_cannot_leave_runs_root(tmp_path, name):
    root = tmp_path / "a" / "runs"
    name = str(tmp_path / "abs-run-name") if name == "ABSOLUTE" else name     # an absolute name of this test's own
    target = Path(os.path.normpath(root / name)) if not name.startswith("/") else Path(name)
    res = cli("fit", *TINY, f"runs_root={root}", f"name={name}")
    one_error_line(res, "fit", "name", "outside")
    assert not root.exists() and not (tmp_path / "escaped").exists()
    assert not target.exists()


def test_a_link_inside_a_run_folder_is_not_written_through(finished_run, tmp_path):
    run = copy_of(finished_run, tmp_path)
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    (run / "fit_summary.json").unlink()
    (run / "fit_summary.json").symlink_to(victim)
    before = snapshot(run)
    line = one_error_line(cli("fit", f"resume={run}", "trainer.max_epochs=2"), "fit", "resume", "fit_summary.json",
                          "symbolic link")
    assert str(victim) in line
    assert victim.read_text() == "keep me" and snapshot(run) == before


def test_a_resume_whose_config_writes_outside_the_run_is_refused(finished_run, tmp_path):
    run = copy_of(finished_run, tmp_path)
    elsewhere = tmp_path / "elsewhere"
    edit_config(run, lambda c: c["callbacks"]["last_checkpoint"].update(dirpath=str(elsewhere)))
    before = snapshot(run)
    one_error_line(cli("fit", f"resume={run}", "trainer.max_epochs=2"), "fit", "callbacks.last_checkpoint.dirpath",
                   str(elsewhere), "outside")
    assert not elsewhere.exists() and snapshot(run) == before


@pytest.mark.parametrize("study", ["..", "."])
def test_a_study_name_of_dots_is_refused(tmp_path, study):
    from zoo.errors import ConfigError
    from zoo.sweep.spec import load_spec

    spec = tmp_path / "s.yaml"
    text = (ROOT / "sweeps" / "angle_bins.yaml").read_text()
    spec.write_text(text.replace("study: angle_bins", f"study: {study!r}"))
    with pytest.raises(ConfigError, match=r"^spec\.study: expected a name"):
        load_spec(spec)
    spec.write_text(text)
    assert load_spec(spec).study == "angle_bins"
    with pytest.raises(ConfigError, match=r"^spec\.study: expected a name"):
        load_spec(spec, study=study)


@pytest.mark.parametrize("study", ["..", "../elsewhere", "/abs"])
def test_a_report_of_a_study_named_on_the_command_line_stays_in_sweeps(tmp_path, study):
    """`zoo sweep report NAME --storage URL` with no spec file names its report folder after NAME."""
    res = subprocess.run([sys.executable, "-m", "zoo", "sweep", "report", study, "--storage",
                          str(tmp_path / "s.journal")], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    one_error_line(res, "sweep", "study", "expected a name")
    assert not (tmp_path / "sweeps").exists() and not (tmp_path / "elsewhere").exists()
