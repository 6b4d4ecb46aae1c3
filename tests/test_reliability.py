"""Crash safety and determinism: a killed run resumes to the same result; same seed, same metrics."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parent.parent
TINY = ["model=ggcnn", "data.n_train=16", "data.n_val=8", "data.n_test=8", "data.batch_size=4", "data.image_size=96",
        "data.num_workers=0", "trainer.max_epochs=3", "trainer.deterministic=true", "callbacks=minimal", "logger=csv", "seed=3"]


def _fit(run_dir: Path, *extra: str, check: bool = True):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(ROOT / "tests")]),
           "GRASPZOO_ALLOW_TARGETS": "crash_callback"}         # the test callbacks, allowed as a user allows theirs
    res = subprocess.run([sys.executable, "-m", "zoo", "fit", *TINY, f"run_dir={run_dir}", *extra], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=300)
    if check:
        assert res.returncode == 0, res.stderr[-2000:]
    return res


def _weights(ckpt: Path) -> dict:
    return torch.load(ckpt, map_location="cpu", weights_only=True)["state_dict"]


def _csv_rows(run_dir: Path) -> list[dict]:
    import csv

    with open(run_dir / "logs" / "metrics.csv", newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.timeout(600)
@pytest.mark.parametrize("workers", [0, 1])
def test_run_killed_mid_epoch_resumes_to_the_uninterrupted_result(tmp_path, workers):
    """Exact with and without DataLoader workers (the augmentation seed comes with each index from
    the main process), and the resumed run's metrics.csv holds every row, once."""
    w = f"data.num_workers={workers}", "+logger.csv.flush_logs_every_n_steps=1"
    _fit(tmp_path / "straight", *w, "trainer.log_every_n_steps=1")
    # 4 steps per epoch: step 6 is the middle of the second epoch; last.ckpt is from the first
    res = _fit(tmp_path / "crashed", *w, "trainer.log_every_n_steps=1", "+callbacks.kill._target_=crash_callback.KillAtStep",
               "+callbacks.kill.step=6", check=False)
    assert res.returncode == -9
    last = tmp_path / "crashed" / "checkpoints" / "last.ckpt"
    assert torch.load(last, map_location="cpu", weights_only=True)["epoch"] == 0
    before = _csv_rows(tmp_path / "crashed")
    assert any(r["epoch"] == "1" for r in before)          # the killed epoch had logged rows
    _fit(tmp_path / "crashed", *w, "trainer.log_every_n_steps=1", f"ckpt_path={last}")
    straight, resumed = _csv_rows(tmp_path / "straight"), _csv_rows(tmp_path / "crashed")
    assert [(r["epoch"], r["step"]) for r in resumed] == [(r["epoch"], r["step"]) for r in straight]
    assert resumed == straight                                          # every logged value, exactly
    a = json.loads((tmp_path / "straight" / "fit_summary.json").read_text())
    b = json.loads((tmp_path / "crashed" / "fit_summary.json").read_text())
    assert a["epochs"] == b["epochs"] == 3
    assert a["val"] == b["val"]                                        # every validation metric, exactly
    wa, wb = _weights(tmp_path / "straight" / "checkpoints" / "last.ckpt"), _weights(last)
    assert all(torch.equal(wa[k], wb[k]) for k in wa)


@pytest.mark.timeout(400)
def test_same_seed_same_metrics_and_another_seed_differs(tmp_path):
    _fit(tmp_path / "a", "trainer.max_epochs=1")
    _fit(tmp_path / "b", "trainer.max_epochs=1")
    _fit(tmp_path / "c", "trainer.max_epochs=1", "seed=4")
    a, b, c = (json.loads((tmp_path / k / "fit_summary.json").read_text())["val"] for k in "abc")
    assert a == b
    assert a["val/loss"] != c["val/loss"]


KILL_SAVER = r"""
import sys, torch
from lightning.fabric.utilities.cloud_io import _atomic_save
path = sys.argv[1]
big = {"w": torch.randn(2_000_000)}
print("ready", flush=True)
i = 0
while True:
    big["i"] = i
    _atomic_save(big, path)
    i += 1
"""


@pytest.mark.timeout(400)
def test_checkpoint_killed_during_save_is_never_corrupt(tmp_path):
    """Lightning writes checkpoints through a filesystem transaction (temporary file, then move):
    a process killed at any moment leaves the previous complete checkpoint, never a torn one."""
    import signal
    import time

    import numpy as np

    path = tmp_path / "last.ckpt"
    rng = np.random.default_rng(0)
    for _ in range(4):
        p = subprocess.Popen([sys.executable, "-c", KILL_SAVER, str(path)], stdout=subprocess.PIPE, text=True)
        assert p.stdout.readline().strip() == "ready"
        time.sleep(float(rng.uniform(0.1, 0.8)))
        p.send_signal(signal.SIGKILL)
        p.wait()
        if path.exists():
            ckpt = torch.load(path, map_location="cpu", weights_only=True)
            assert ckpt["w"].numel() == 2_000_000
    assert path.exists()


TOG_TINY = ["model=tog_v2", "data=synthetic_tog", "data.n_instances_per_class=2", "data.num_points=256", "data.grasps_per_sample=8",
            "data.n_surface_points=512", "data.batch_size=4", "model.npoints=[32,8]", "model.width=8", "trainer.max_epochs=1",
            "+trainer.limit_train_batches=3", "trainer.deterministic=true", "callbacks=minimal", "logger=none"]


@pytest.mark.timeout(400)
def test_tog_same_seed_same_metrics(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    vals = []
    for k in ("a", "b"):
        res = subprocess.run([sys.executable, "-m", "zoo", "fit", *TOG_TINY, f"run_dir={tmp_path / k}"], cwd=ROOT, env=env,
                             capture_output=True, text=True, timeout=300)
        assert res.returncode == 0, res.stderr[-2000:]
        vals.append(json.loads((tmp_path / k / "fit_summary.json").read_text())["val"])
    assert "val/instance_map" in vals[0] and "val/loss" in vals[0]
    assert vals[0] == vals[1]
