"""What a new user trips over: camera frames checked at the door, the TOG sampler on real clouds
(a table under the object, a cloud in the wrong unit, too few points, no candidate) and errors
that name the option."""
import json

import cv2
import lightning as L
import numpy as np
import pytest
import torch
import yaml

import zoo
from fixtures import write_tiny_tog_checkpoint
from test_camera import CAM, TABLE, _oracle, render_frame
from zoo import registry
from zoo.errors import DataError
from zoo.interop.camera import load_camera, predict_frame, read_frame


def _cli(argv, capsys):
    from zoo.cli import main

    rc = main(argv)
    out = capsys.readouterr()
    return rc, out.out, out.err


def _oracle_ckpt(tmp_path, monkeypatch):
    model = _oracle()
    ckpt = tmp_path / "oracle.ckpt"
    torch.save({"state_dict": model.state_dict(), "hyper_parameters": dict(model.hparams),
                "zoo_model": "camera_oracle", "pytorch-lightning_version": L.__version__,
                "zoo_pixel_size": model.pixel_size}, ckpt)
    monkeypatch.setitem(registry.MODELS, "camera_oracle", "test_camera:CameraOracle")
    return ckpt


# -- A. camera frames --------------------------------------------------------------------------------
def test_an_8_bit_depth_image_is_refused_with_the_reason(tmp_path):
    depth_png, _, cam_yaml = render_frame(tmp_path, holes=False)
    mm = cv2.imread(str(depth_png), cv2.IMREAD_UNCHANGED)
    picture = cv2.normalize(mm, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)   # what a viewer saves
    cv2.imwrite(str(tmp_path / "depth8.png"), picture)
    with pytest.raises(DataError, match=r"depth8\.png: an 8-bit image is not a depth frame .* 0\.255 m"):
        read_frame(tmp_path / "depth8.png", load_camera(cam_yaml))


def test_a_wrong_depth_scale_is_refused_from_the_working_distance(tmp_path):
    depth_png, _, _ = render_frame(tmp_path, holes=False)
    (tmp_path / "metres.yaml").write_text(yaml.safe_dump(CAM | {"depth_scale": 1.0}))
    with pytest.raises(DataError, match=r"depth\.png: the median valid depth is 700 m .*depth_scale 1 m of .*metres\.yaml"
                                        r".*depth_range \[0\.1, 10\] m.*depth_scale: 0\.001.* 0\.7 m"):
        read_frame(depth_png, load_camera(tmp_path / "metres.yaml"))
    # a float image in millimetres: read as metres, refused the same way
    np.save(tmp_path / "mm.npy", cv2.imread(str(depth_png), cv2.IMREAD_UNCHANGED).astype(np.float32))
    with pytest.raises(DataError, match=r"mm\.npy: the median valid depth is 700 m \(a float image is read as metres\)"):
        read_frame(tmp_path / "mm.npy", load_camera(tmp_path / "metres.yaml"))
    # the camera file's own range; and distance= outside it
    (tmp_path / "near.yaml").write_text(yaml.safe_dump(CAM | {"depth_range": [0.2, 0.5]}))
    with pytest.raises(DataError, match=r"0\.7 m .*depth_range \[0\.2, 0\.5\] m"):
        read_frame(depth_png, load_camera(tmp_path / "near.yaml"))
    camera = load_camera(tmp_path / "camera.yaml")
    depth, _ = read_frame(depth_png, camera)
    assert camera.depth_range == (0.1, 10.0) and abs(float(np.median(depth)) - TABLE) < 0.01
    with pytest.raises(DataError, match=r"distance: 700 m is outside"):
        predict_frame(_oracle(), depth, camera, distance=700.0)
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(CAM | {"depth_range": [2, 1]}))
    with pytest.raises(DataError, match=r"bad\.yaml: depth_range must be \[near, far\] with near < far"):
        load_camera(tmp_path / "bad.yaml")


def test_camera_that_is_not_a_camera_file_names_camera(tmp_path, capsys):
    depth_png, color_png, _ = render_frame(tmp_path, holes=False)
    (tmp_path / "blob.bin").write_bytes(bytes(range(128, 256)) * 4)
    for camera, reason in ((color_png, "is an image, not a camera file"), (tmp_path / "blob.bin", "not a text file")):
        rc, _, err = _cli(["predict", "ckpt=none.ckpt", f"input={depth_png}", f"camera={camera}"], capsys)
        assert rc == 2 and err.count("\n") == 1, err
        assert err.startswith(f"zoo predict: error: camera: {camera}: {reason}"), err
    with pytest.raises(DataError, match="is an image"):
        load_camera(color_png)


def test_rgb_given_to_a_depth_only_model_is_a_warning(tmp_path, monkeypatch, capsys):
    depth_png, color_png, cam_yaml = render_frame(tmp_path)
    ckpt = _oracle_ckpt(tmp_path, monkeypatch)
    assert zoo.load(ckpt).hparams.input_mode == "depth"
    rc, out, err = _cli(["predict", f"ckpt={ckpt}", f"input={depth_png}", f"rgb={color_png}", f"camera={cam_yaml}",
                         "n=1", "fast=false", f"output={tmp_path / 'o.png'}"], capsys)
    assert rc == 0 and json.loads(out)["grasps"]
    assert f"warning: rgb={color_png} is ignored: the checkpoint's model reads depth only" in err
    rc, out, err = _cli(["predict", f"ckpt={ckpt}", f"input={depth_png}", f"camera={cam_yaml}", "n=1", "fast=false",
                         f"output={tmp_path / 'o.png'}"], capsys)
    assert rc == 0 and "warning" not in err


# -- B. the TOG sampler on real clouds ---------------------------------------------------------------
def duck_surface(n=3000, seed=0):
    """Points and normals area-sampled on pybullet's duck mesh (duck.obj, in the units of the file:
    its URDF scales it by 0.05), y up."""
    import os

    pybullet_data = pytest.importorskip("pybullet_data")
    verts, faces = [], []
    for line in open(os.path.join(pybullet_data.getDataPath(), "duck.obj")):
        t = line.split()
        if t and t[0] == "v":
            verts.append([float(x) for x in t[1:4]])
        elif t and t[0] == "f":
            faces.append([int(x.split("/")[0]) - 1 for x in t[1:4]])
    v, f = np.array(verts), np.array(faces)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    cross = np.cross(b - a, c - a)
    area = np.linalg.norm(cross, axis=1)
    rng = np.random.default_rng(seed)
    k = rng.choice(len(f), n, p=area / area.sum())
    s, r = np.sqrt(rng.random(n)), rng.random(n)
    pts = (1 - s)[:, None] * a[k] + (s * (1 - r))[:, None] * b[k] + (s * r)[:, None] * c[k]
    return pts, cross[k] / area[k, None]


def duck_on_a_table():
    """One view of the duck (5 cm scale, z up) standing on a 40 x 40 cm table, from a camera above
    and to the side: the duck's points facing the camera and the table around it."""
    pts, nrm = duck_surface()
    turn = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0.0]])
    duck, normals = pts @ turn.T * 0.05, nrm @ turn.T
    duck[:, 2] -= duck[:, 2].min()
    seen = np.sum(normals * (np.array([0.3, 0.0, 0.5]) - duck), 1) > 0
    table = np.c_[np.random.default_rng(1).uniform(-0.2, 0.2, (3000, 2)), np.zeros(3000)]
    lo, hi = duck[:, :2].min(0) - 0.01, duck[:, :2].max(0) + 0.01
    table = table[~((table[:, :2] > lo) & (table[:, :2] < hi)).all(1)]      # hidden under the duck
    return np.concatenate([duck[seen], table])


@pytest.fixture
def tog_ckpt(tmp_path):
    return write_tiny_tog_checkpoint(tmp_path / "tog.ckpt")


def test_grasps_on_a_single_view_come_from_the_free_side_of_the_table():
    from zoo.interop.cloud_grasps import predict_cloud
    from zoo.tog.sampler import GripperBoxes, _box_corners

    scene = duck_on_a_table()
    res = predict_cloud(None, scene, "pour", sampler={"n_anchors": 200, "seed": 0})
    assert res["support"] is not None and np.allclose(np.abs(res["support"]["plane"]), [0, 0, 1, 0], atol=1e-3)
    assert res["support"]["points"] > 2000 and (res["points"][:, 2] > 0.004).all()    # the table left out of the object
    poses = res["poses"]
    assert res["candidates"] > 10 and res["counts"]["approach_from_below"] > 0
    assert (poses[:, 2, 2] <= 0.087).all()                      # no approach from below the table
    corners = np.einsum("gij,kj->gki", poses[:, :3, :3], _box_corners(GripperBoxes())) + poses[:, None, :3, 3]
    assert corners[..., 2].min() > -0.003                       # no finger or palm through it
    # an object's own flat face is not taken for a table
    from test_tog_cloud import make_object

    assert predict_cloud(None, make_object(density=8e4)[0], "pour", sampler={"n_anchors": 100})["support"] is None


def test_zoo_tog_predict_checks_the_scale_and_scales_the_cloud(tmp_path, tog_ckpt, capsys):
    from zoo.interop.clouds import write_ply

    pts, _ = duck_surface()
    write_ply(tmp_path / "duck.ply", pts)                       # duck.obj as it is: 1.87 m along its longest axis
    base = ["tog", "predict", f"ckpt={tog_ckpt}", "task=pour", "anchors=200"]
    rc, _, err = _cli(base + [f"cloud={tmp_path / 'duck.ply'}"], capsys)
    assert rc == 2 and err.count("\n") == 1, err
    assert err.startswith(f"zoo tog: error: {tmp_path / 'duck.ply'}: the object is 1.87 m across") and "cloud_scale=" in err
    # a cloud 2.5 times the gripper's opening in every direction: a warning, not silence
    from zoo.interop.cloud_grasps import predict_cloud

    with pytest.warns(UserWarning, match=r"big\.ply: the object is 0\.2 m to .* over twice the gripper's 0\.08 m"):
        predict_cloud(None, pts / np.ptp(pts, 0).min() * 0.2, "pour", source="big.ply", sampler={"n_anchors": 20})
    rc, out, err = _cli(base + [f"cloud={tmp_path / 'duck.ply'}", "cloud_scale=0.05", f"output={tmp_path / 'g.json'}"], capsys)
    assert rc == 0, err
    record = json.loads((tmp_path / "g.json").read_text())
    assert record["candidates"] > 0 and record["cloud_scale"] == 0.05 and len(record["grasps"]) == 10
    centres = np.array([g["centre"] for g in record["grasps"]])
    assert (np.abs(centres) < 0.1).all()                        # in the scaled (metre) frame
    rc, _, err = _cli(base + [f"cloud={tmp_path / 'duck.ply'}", "cloud_scale=-1"], capsys)
    assert rc == 2 and "cloud_scale: must be > 0" in err


def test_zoo_tog_predict_without_a_candidate_and_on_a_tiny_cloud(tmp_path, tog_ckpt, capsys):
    from zoo.interop.clouds import write_ply

    base = ["tog", "predict", f"ckpt={tog_ckpt}", "task=pour", "anchors=100"]
    sheet = np.c_[np.random.default_rng(0).uniform(0, 0.1, (800, 2)), np.zeros(800)]      # nothing to close on
    write_ply(tmp_path / "sheet.ply", sheet)
    rc, out, err = _cli(base + [f"cloud={tmp_path / 'sheet.ply'}"], capsys)
    assert rc == 1 and json.loads(out)["candidates"] == 0
    assert f"no grasp candidate survived on {tmp_path / 'sheet.ply'} (anchors 100, not antipodal 100)" in err
    write_ply(tmp_path / "one.ply", np.array([[0.0, 0.0, 0.5]]))
    rc, _, err = _cli(base + [f"cloud={tmp_path / 'one.ply'}"], capsys)
    assert rc == 2 and err.startswith(f"zoo tog: error: {tmp_path / 'one.ply'}: 1 point;"), err
    assert "task" not in err


# -- C. errors that name the option -------------------------------------------------------------------
def test_unwritable_destinations_name_the_option(tmp_path, tog_ckpt, capsys):
    from test_tog_cloud import make_object
    from zoo.interop.clouds import write_ply

    write_ply(tmp_path / "obj.ply", make_object(density=8e4)[0])
    rc, _, err = _cli(["tog", "predict", f"ckpt={tog_ckpt}", f"cloud={tmp_path / 'obj.ply'}", "task=pour",
                       "output=/proc/nope/g.json"], capsys)
    assert rc == 2 and err.startswith("zoo tog: error: output: cannot write /proc/nope/g.json"), err
    rc, _, err = _cli(["import", f"source={tog_ckpt}", "out=/proc/nope/x.ckpt"], capsys)
    assert rc == 2 and err.startswith("zoo import: error: out: cannot write /proc/nope/x.ckpt"), err


def test_an_unwritable_runs_root_names_the_option():
    from test_run_errors import TINY, cli, one_error_line

    line = one_error_line(cli("fit", *TINY, "runs_root=/proc/nope/runs"), "fit")
    assert line.startswith("zoo fit: error: runs_root: cannot write"), line
