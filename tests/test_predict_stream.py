"""`zoo predict input=DIR|GLOB`: streaming prediction to JSON lines, bad files skipped and named."""
import json

import cv2
import numpy as np
import pytest



@pytest.fixture(scope="module")
def ckpt(grasping_ggcnn):
    return grasping_ggcnn


def depth_scene(seed, shape=(96, 108)):
    rng = np.random.default_rng(seed)
    d = np.full(shape, 0.7, np.float32) + 0.002 * rng.standard_normal(shape).astype(np.float32)
    y, x = rng.integers(10, 50, 2)
    d[y:y + 30, x:x + 16] = 0.64
    return d


def test_streaming_directory(tmp_path, ckpt, run_zoo):
    path, model = ckpt
    images = tmp_path / "images"
    images.mkdir()
    depths = {"a.npy": depth_scene(0), "b.png": depth_scene(1), "c.tiff": depth_scene(2, (84, 96))}
    np.save(images / "a.npy", depths["a.npy"])
    cv2.imwrite(str(images / "b.png"), np.round(depths["b.png"] * 1000).astype(np.uint16))
    cv2.imwrite(str(images / "c.tiff"), depths["c.tiff"])
    (images / "broken.tiff").write_bytes(b"II*\x00not really a tiff")
    (images / "notes.txt").write_text("not an image")
    out_file = tmp_path / "grasps.jsonl"
    out = run_zoo("predict", f"ckpt={path}", f"input={images}", f"output={out_file}", "batch_size=2", "n=3")
    assert out.returncode == 0, out.stderr[-3000:]
    lines = [json.loads(line) for line in out_file.read_text().splitlines()]
    assert [line["input"] for line in lines] == [str(images / k) for k in ("a.npy", "b.png", "c.tiff")]
    from datamodules.images import read_depth_image

    for line in lines:                          # the same grasps as predict_grasps of that one image
        ref = model.predict_grasps(read_depth_image(line["input"]), n=3)
        got = np.array([[g[k] for k in ("cx", "cy", "angle", "width", "jaw", "quality")] for g in line["grasps"]])
        assert got.shape == ref.shape == (3, 6)
        np.testing.assert_allclose(got, ref, atol=1e-3)
    summary = json.loads(out.stdout)
    assert summary["images"] == 4 and summary["written"] == 3 and summary["skipped"] == 1
    assert summary["skipped_files"][0]["file"] == str(images / "broken.tiff")
    assert "broken.tiff" in out.stderr


def test_streaming_glob_and_errors(tmp_path, ckpt, capsys):
    from zoo.cli import main

    path, _ = ckpt
    for i in range(3):
        np.save(tmp_path / f"scene{i}.npy", depth_scene(i))
    np.save(tmp_path / "other.npy", depth_scene(9))
    (tmp_path / "scene9.npy").write_bytes(b"\x93NUMPY garbage")
    capsys.readouterr()
    assert main(["predict", f"ckpt={path}", f"input={tmp_path / 'scene*.npy'}", "progress=false", "batch_size=8"]) == 0
    captured = capsys.readouterr()
    lines = (tmp_path / "grasps.jsonl").read_text().splitlines()
    assert len(lines) == 3 and all("scene" in json.loads(line)["input"] for line in lines)
    summary = json.loads(captured.out)
    assert summary["skipped"] == 1 and summary["skipped_files"][0]["file"].endswith("scene9.npy")
    assert "scene9.npy" in captured.err
    assert main(["predict", f"ckpt={path}", f"input={tmp_path / 'nothing*.tiff'}"]) == 2
    assert "input" in capsys.readouterr().err
    assert main(["predict", f"ckpt={path}", f"input={tmp_path}", f"output={tmp_path / 'x.png'}"]) == 2
    assert "output" in capsys.readouterr().err
