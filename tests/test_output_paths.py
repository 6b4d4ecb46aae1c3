"""Files a user cannot lose: every writer checks its destination before any work (one line naming
the key and the path, exit status 2, nothing written), `zoo data make` keeps an existing dataset,
paths with spaces and non-ASCII characters work unquoted, and a too-small image is named."""
import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from zoo.cli import main


@pytest.fixture(scope="module")
def ckpt(grasping_ggcnn):
    return grasping_ggcnn[0]


@pytest.fixture
def readonly(tmp_path):
    """A folder nobody can write into (mode 555; for root also the immutable attribute)."""
    d = tmp_path / "readonly"
    d.mkdir()
    d.chmod(0o555)
    immutable = False
    if os.geteuid() == 0:
        immutable = subprocess.run(["chattr", "+i", str(d)], capture_output=True).returncode == 0
    try:
        (d / "probe").touch()
    except OSError:
        pass
    else:
        (d / "probe").unlink()
        d.chmod(0o755)
        pytest.skip("cannot make a read-only folder here (root without chattr)")
    yield d
    if immutable:
        subprocess.run(["chattr", "-i", str(d)], check=True)
    d.chmod(0o755)


def _scene(path: Path, shape=(96, 108)) -> Path:
    d = np.full(shape, 0.7, np.float32)
    h, w = shape
    d[h // 3: 2 * h // 3, w // 3: w // 2] = 0.64
    path.parent.mkdir(parents=True, exist_ok=True)
    np.save(path, d)
    return path


def _one_error(capsys, *names) -> str:
    captured = capsys.readouterr()
    err = [ln for ln in captured.err.splitlines() if ln.strip()]
    assert len(err) == 1 and ": error: " in err[0], err
    for name in names:
        assert str(name) in err[0], (name, err[0])
    assert "overlay" not in captured.out and "written" not in captured.out     # nothing reported as written
    return err[0]


@pytest.mark.parametrize("case", ["readonly", "no_extension", "directory", "under_a_file"])
def test_predict_refuses_an_overlay_it_cannot_write(tmp_path, readonly, ckpt, capsys, case):
    scene = _scene(tmp_path / "scene.npy")
    (tmp_path / "a_file").write_text("x")
    (tmp_path / "a_dir").mkdir()
    out = {"readonly": readonly / "o.png", "no_extension": tmp_path / "overlay", "directory": tmp_path / "a_dir",
           "under_a_file": tmp_path / "a_file" / "o.png"}[case]
    before = sorted(p.name for p in tmp_path.rglob("*"))
    assert main(["predict", f"ckpt={ckpt}", f"input={scene}", f"output={out}"]) == 2
    line = _one_error(capsys, "output", out)
    assert {"no_extension": "no extension", "directory": "is a directory", "readonly": "not writable",
            "under_a_file": "is a file"}[case] in line
    assert sorted(p.name for p in tmp_path.rglob("*")) == before                 # nothing written


def test_default_overlay_next_to_a_read_only_input_is_refused(tmp_path, ckpt, capsys):
    folder = tmp_path / "scans"
    scene = _scene(folder / "scene.npy")
    folder.chmod(0o555)
    immutable = os.geteuid() == 0 and subprocess.run(["chattr", "+i", str(folder)], capture_output=True).returncode == 0
    try:
        if os.geteuid() == 0 and not immutable:
            pytest.skip("cannot make a read-only folder here")
        assert main(["predict", f"ckpt={ckpt}", f"input={scene}"]) == 2
        _one_error(capsys, "output", folder / "scene_grasps.png")
        assert sorted(p.name for p in folder.iterdir()) == ["scene.npy"]
    finally:
        if immutable:
            subprocess.run(["chattr", "-i", str(folder)], check=True)
        folder.chmod(0o755)


def test_predict_never_reports_an_overlay_it_did_not_write(tmp_path, ckpt, capsys, monkeypatch):
    import cv2

    scene = _scene(tmp_path / "scene.npy")
    monkeypatch.setattr(cv2, "imwrite", lambda *a, **k: False)        # e.g. the disk filled up meanwhile
    assert main(["predict", f"ckpt={ckpt}", f"input={scene}", f"output={tmp_path / 'o.png'}"]) == 2
    _one_error(capsys, "output", tmp_path / "o.png")


def test_streaming_output_it_cannot_write_is_refused(tmp_path, readonly, ckpt, capsys):
    scenes = tmp_path / "scenes"
    _scene(scenes / "a.npy")
    _scene(scenes / "b.npy")
    for out in (readonly / "g.jsonl", scenes, tmp_path / "g.json"):
        assert main(["predict", f"ckpt={ckpt}", f"input={scenes}", f"output={out}", "progress=false"]) == 2
        _one_error(capsys, "output", out)
    assert sorted(p.name for p in scenes.iterdir()) == ["a.npy", "b.npy"] and not any(readonly.iterdir())


@pytest.mark.parametrize("arg, key", [("n=abc", "n"), ("n=1.5", "n"), ("n=0", "n"), ("batch_size=abc", "batch_size")])
def test_predict_integer_keys_name_the_key(tmp_path, ckpt, capsys, arg, key):
    scenes = tmp_path / "scenes"
    _scene(scenes / "a.npy")
    target = scenes if key == "batch_size" else scenes / "a.npy"
    assert main(["predict", f"ckpt={ckpt}", f"input={target}", arg]) == 2
    assert _one_error(capsys).startswith(f"zoo predict: error: {key}: ")
    assert sorted(p.name for p in scenes.iterdir()) == ["a.npy"]


def test_export_refuses_a_read_only_folder_or_a_directory(tmp_path, readonly, ckpt, capsys):
    (tmp_path / "taken").mkdir()
    for out in (readonly / "m.onnx", tmp_path / "taken"):
        assert main(["export", f"ckpt={ckpt}", "format=torchscript", f"out={out}", "check=false"]) == 2
        _one_error(capsys, "out", out)
    assert not any(readonly.iterdir()) and not any((tmp_path / "taken").iterdir())
    assert main(["export", f"ckpt={ckpt}", "opset=abc"]) == 2
    assert _one_error(capsys).startswith("zoo export: error: opset: ")


def test_data_make_keeps_an_existing_dataset_unless_forced(tmp_path, readonly, capsys):
    out = tmp_path / "synth"
    args = ["data", "make", "synthetic_planar", "--out", str(out), "--n", "1", "--size", "64x48"]
    assert main(args + ["--seed", "0"]) == 0
    files = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert files
    capsys.readouterr()
    assert main(args + ["--seed", "1"]) == 2
    line = _one_error(capsys, "--out", out, "--force")
    assert "not empty" in line
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == files      # nothing lost
    assert main(args + ["--seed", "1", "--force"]) == 0
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} != files
    capsys.readouterr()
    assert main(["data", "make", "synthetic_planar", "--out", str(readonly / "synth"), "--n", "1"]) == 2
    _one_error(capsys, "--out", readonly)
    (tmp_path / "a_file").write_text("x")
    assert main(["data", "make", "synthetic_planar", "--out", str(tmp_path / "a_file"), "--n", "1"]) == 2
    _one_error(capsys, "--out", "is a file")
    assert main(["data", "make", "synthetic_planar", "--out", str(tmp_path / "new"), "--n", "abc"]) == 2
    _one_error(capsys, "--n")
    assert not (tmp_path / "new").exists()


def test_run_folders_of_classify_and_plan_are_checked_first(tmp_path, readonly, capsys):
    assert main(["classify", f"run_dir={readonly / 'run'}", "objects.n_per_class=2"]) == 2
    _one_error(capsys, "run_dir", readonly)
    assert main(["plan", f"runs_root={readonly}", "pipeline.affordance=oracle", "pipeline.scorer=oracle"]) == 2
    _one_error(capsys, "runs_root", readonly)
    assert not any(readonly.iterdir())


def test_paths_with_spaces_and_non_ascii_work_unquoted(tmp_path, ckpt, capsys):
    folder = tmp_path / "my scans" / "é"
    scene = _scene(folder / "scène (1) it's.npy")
    out = tmp_path / "my scans" / "overlay ü.png"
    assert main(["predict", f"ckpt={ckpt}", f"input={scene}", f"output={out}", "n=2"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["input"] == str(scene) and result["overlay"] == str(out) and out.read_bytes()[:4] == b"\x89PNG"
    assert len(result["grasps"]) == 2
    jsonl = tmp_path / "my scans" / "grasps, ü.jsonl"           # a comma would otherwise be a Hydra sweep
    assert main(["predict", f"ckpt={ckpt}", f"input={folder}", f"output={jsonl}", "progress=false"]) == 0
    assert json.loads(capsys.readouterr().out)["written"] == 1
    assert json.loads(jsonl.read_text().splitlines()[0])["input"] == str(scene)


def test_a_value_hydra_cannot_read_says_how_to_quote_it(tmp_path, capsys):
    assert main(["fit", "name=café", f"runs_root={tmp_path}"]) == 2
    line = _one_error(capsys, "name")
    assert "quote it" in line and "name='café'" in line
    assert not any(tmp_path.iterdir())


def test_a_too_small_image_is_named_with_the_model_minimum(tmp_path, ckpt, capsys):
    tiny = _scene(tmp_path / "tiny.npy", (5, 5))
    assert main(["predict", f"ckpt={ckpt}", f"input={tiny}", f"output={tmp_path / 'o.png'}"]) == 0
    captured = capsys.readouterr()
    err = [ln for ln in captured.err.splitlines() if ln.strip()]
    assert len(err) == 1 and "warning" in err[0] and "tiny.npy" in err[0] and "5x5" in err[0], err
    assert "21x21" in err[0] and "ggcnn" in err[0]                 # GG-CNN's minimum: its 21-pixel NMS window
    assert isinstance(json.loads(captured.out)["grasps"], list)
    big = _scene(tmp_path / "big.npy")
    assert main(["predict", f"ckpt={ckpt}", f"input={big}", f"output={tmp_path / 'o2.png'}"]) == 0
    assert "warning" not in capsys.readouterr().err
