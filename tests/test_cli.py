import json
from pathlib import Path

import cv2
import numpy as np
import pytest


TINY = ["trainer=debug", "callbacks=minimal", "data.n_train=4", "data.n_val=2", "data.n_test=2",
        "data.batch_size=2", "data.num_workers=0", "data.image_size=96"]


@pytest.mark.parametrize("override,key", [
    ("trainer.foo=1", "trainer.foo"),
    ("model=nope", "model"),
    ("model.optim.lr=-1", "model.optim.lr"),
    ("model.lr=-1", "model.optim.lr"),             # the flat key of earlier versions, put in its group
    ("data.batch_size=0", "data.batch_size"),
    ("data.input=ir", "data.input"),
])
def test_bad_override_is_a_one_line_error_naming_the_key(override, key, tmp_path, run_zoo):
    out = run_zoo("fit", *TINY, override, f"runs_root={tmp_path}")
    assert out.returncode == 2
    lines = [ln for ln in out.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, out.stderr
    assert lines[0].startswith("zoo fit: error:") and key in lines[0]
    assert not any(tmp_path.iterdir())       # a refused config leaves no run directory behind


def test_cfg_job_prints_the_composed_config(run_zoo):
    out = run_zoo("fit", "model=ggcnn2", "trainer.max_epochs=3", "+foo=1", "--cfg", "job")
    assert out.returncode == 0, out.stderr
    assert "zoo.planar.GGCNN2" in out.stdout and "max_epochs: 3" in out.stdout and "foo: 1" in out.stdout


def test_unknown_verb_and_models_table(run_zoo):
    assert run_zoo("frobnicate").returncode == 2
    out = run_zoo("models")
    assert out.returncode == 0
    assert "ggcnn" in out.stdout and "62,420" in out.stdout and "66,676" in out.stdout


def test_fit_resume_test_predict(tmp_path, run_zoo):
    run = tmp_path / "run"
    out = run_zoo("fit", *TINY, f"run_dir={run}")
    assert out.returncode == 0, out.stderr[-3000:]
    assert (run / "config.yaml").is_file() and (run / "logs" / "metrics.csv").is_file()
    last = run / "checkpoints" / "last.ckpt"
    assert last.is_file() and list((run / "checkpoints").glob("best-*.ckpt"))
    assert json.loads((run / "fit_summary.json").read_text())["epochs"] == 1

    # resume: the run directory of the checkpoint is reused and training goes on to epoch 2
    out = run_zoo("fit", *TINY, f"ckpt_path={last}", "trainer.max_epochs=2", f"runs_root={tmp_path / 'other'}")
    assert out.returncode == 0, out.stderr[-3000:]
    assert json.loads((run / "fit_summary.json").read_text())["epochs"] == 2
    assert not (tmp_path / "other").exists()

    out = run_zoo("test", f"ckpt={last}", *TINY, f"runs_root={tmp_path / 'tests'}")
    assert out.returncode == 0, out.stderr[-3000:]
    metrics = json.loads(next((tmp_path / "tests").rglob("test_metrics.json")).read_text())["test"]
    assert {"test/acc_iou25", "test/acc_iou45", "test/acc_iou25_ang15"} <= set(metrics)
    assert all(0.0 <= v <= 1.0 for k, v in metrics.items() if "acc" in k)

    depth = np.full((120, 140), 0.7, np.float32)
    depth[40:80, 50:70] = 0.64
    np.save(tmp_path / "d.npy", depth)
    cv2.imwrite(str(tmp_path / "d.png"), (depth * 1000).astype(np.uint16))
    for name in ("d.npy", "d.png"):
        out = run_zoo("predict", f"ckpt={last}", f"input={tmp_path / name}", "n=3")
        assert out.returncode == 0, out.stderr[-3000:]
        result = json.loads(out.stdout)
        assert len(result["grasps"]) <= 3 and Path(result["overlay"]).is_file()
        assert set(result["grasps"][0]) == {"cx", "cy", "angle", "width", "jaw", "quality"} if result["grasps"] else True


def test_predict_errors_name_the_problem(tmp_path, run_zoo):
    out = run_zoo("predict", "input=x.tiff")
    assert out.returncode == 2 and "ckpt" in out.stderr
    bad = tmp_path / "corrupt.tiff"
    bad.write_bytes(b"II*\x00garbage")
    out = run_zoo("predict", f"ckpt={tmp_path / 'missing.ckpt'}", f"input={bad}")
    assert out.returncode == 2 and "missing.ckpt" in out.stderr
