"""TOG on any point cloud: cloud readers, the antipodal sampler and `zoo tog predict`.

The synthetic object: a 12 x 12 x 10 cm body (too wide for the 8 cm gripper), a rod (radius 1.2 cm)
sticking 10 cm out of its +x side and a knob (radius 1.5 cm, 3 cm tall) on its top: the rod and
the knob are its graspable parts.
"""
import json
import math

import numpy as np
import pytest

from fixtures import write_tiny_tog_checkpoint
from zoo.errors import DataError
from zoo.interop.clouds import read_cloud, write_ply
from zoo.tog.sampler import GripperBoxes, estimate_normals, sample_antipodal


def _box_surface(lo, hi, density, rng):
    lo, hi = np.array(lo, float), np.array(hi, float)
    size = hi - lo
    pts, nrm = [], []
    for ax in range(3):
        o = [a for a in range(3) if a != ax]
        k = int(math.ceil(size[o[0]] * size[o[1]] * density))
        for side in (0, 1):
            p = lo + rng.random((k, 3)) * size
            p[:, ax] = (lo, hi)[side][ax]
            n = np.zeros((k, 3))
            n[:, ax] = (-1, 1)[side]
            pts.append(p)
            nrm.append(n)
    return np.concatenate(pts), np.concatenate(nrm)


def _cylinder_surface(base, axis, radius, length, density, rng):
    axis = np.asarray(axis, float)
    ref = np.array([1.0, 0, 0]) if abs(axis[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = np.cross(axis, ref)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    k = int(math.ceil(2 * math.pi * radius * length * density))
    t, a = rng.random(k) * length, rng.random(k) * 2 * math.pi
    radial = np.cos(a)[:, None] * e1 + np.sin(a)[:, None] * e2
    side = np.asarray(base) + t[:, None] * axis + radius * radial
    kc = int(math.ceil(math.pi * radius ** 2 * density))
    r, b = radius * np.sqrt(rng.random(kc)), rng.random(kc) * 2 * math.pi
    cap = np.asarray(base) + length * axis + (np.cos(b)[:, None] * e1 + np.sin(b)[:, None] * e2) * r[:, None]
    return np.concatenate([side, cap]), np.concatenate([radial, np.repeat(axis[None], kc, 0)])


def make_object(density=1.5e5, seed=0):
    rng = np.random.default_rng(seed)
    b, bn = _box_surface([-0.06, -0.06, 0.0], [0.06, 0.06, 0.10], density, rng)
    r, rn = _cylinder_surface([0.06, 0, 0.05], [1, 0, 0], 0.012, 0.10, density, rng)
    k, kn = _cylinder_surface([0, 0, 0.10], [0, 0, 1], 0.015, 0.03, density, rng)
    hidden = ((np.abs(b[:, 0] - 0.06) < 1e-12) & (np.hypot(b[:, 1], b[:, 2] - 0.05) < 0.012)) | \
             ((np.abs(b[:, 2] - 0.10) < 1e-12) & (np.hypot(b[:, 0], b[:, 1]) < 0.015))
    return np.concatenate([b[~hidden], r, k]), np.concatenate([bn[~hidden], rn, kn])


def _parts(c):
    rod = (c[:, 0] > 0.06) & (np.abs(c[:, 1]) < 0.013) & (np.abs(c[:, 2] - 0.05) < 0.013)
    knob = (c[:, 2] > 0.10) & (np.hypot(c[:, 0], c[:, 1]) < 0.016)
    return rod, knob


@pytest.fixture(scope="module")
def sampled():
    pts, _ = make_object()
    return pts, sample_antipodal(pts, None, n_grasps=300, n_anchors=600, seed=0)


def test_estimated_normals_point_outwards():
    pts, nrm = make_object(density=8e4)
    est = estimate_normals(pts)
    body = (np.abs(pts[:, 0]) < 0.05) & (np.abs(pts[:, 1]) < 0.05) & (np.abs(pts[:, 2] - 0.05) < 0.045)   # face interiors
    agree = np.sum(est * nrm, 1)
    assert np.median(agree) > 0.99 and (agree[~body] > 0.9).mean() > 0.9


def test_sampler_covers_the_graspable_parts_and_collides_with_nothing(sampled):
    pts, res = sampled
    poses, c = res["poses"], res["centres"]
    assert len(poses) >= 50
    rod, knob = _parts(c)
    assert (rod | knob).all(), c[~(rod | knob)][:5]                 # nothing on the too-wide body
    assert rod.sum() >= 20 and knob.sum() >= 5
    assert np.ptp(c[rod, 0]) > 0.05                                   # along the rod, not one spot
    # closing across the rod (perpendicular to its axis), opening within the gripper's
    x = poses[:, :3, 0]
    assert (np.abs(x[rod, 0]) < 0.35).all()
    assert (res["widths"] <= GripperBoxes().width).all()
    # no collision with an independent, denser sampling of the same surface
    dense, _ = make_object(density=6e5, seed=1)
    boxes = GripperBoxes().boxes()
    for pose in poses:
        inv = np.linalg.inv(pose)
        local = dense @ inv[:3, :3].T + inv[:3, 3]
        inside = ((local[:, None] >= boxes[:, 0] + 1e-4) & (local[:, None] <= boxes[:, 1] - 1e-4)).all(-1)
        assert not inside.any()
    # the gripper frame is a rigid pose holding the centre between the fingers
    assert np.allclose(np.einsum("gij,gkj->gik", poses[:, :3, :3], poses[:, :3, :3]), np.eye(3), atol=1e-9)


def test_cloud_readers_ply_pcd_npy(tmp_path):
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(50, 3))
    nrm = rng.normal(size=(50, 3))
    for binary in (True, False):
        write_ply(tmp_path / "c.ply", pts, nrm, binary=binary)
        p, n = read_cloud(tmp_path / "c.ply")
        assert np.allclose(p, pts, atol=1e-5) and np.allclose(n, nrm, atol=1e-5)
    head = "VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 50\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 50\n"
    (tmp_path / "a.pcd").write_text(head + "DATA ascii\n" + "".join(f"{a:.6f} {b:.6f} {c:.6f}\n" for a, b, c in pts))
    (tmp_path / "b.pcd").write_bytes((head + "DATA binary\n").encode() + pts.astype("<f4").tobytes())
    for name in ("a.pcd", "b.pcd"):
        p, n = read_cloud(tmp_path / name)
        assert n is None and np.allclose(p, pts, atol=1e-5)
    np.save(tmp_path / "c.npy", np.concatenate([pts, nrm], 1))
    assert np.allclose(read_cloud(tmp_path / "c.npy")[1], nrm)
    (tmp_path / "bad.ply").write_text("ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nend_header\n1\n2\n")
    with pytest.raises(DataError, match="bad.ply: no x, y, z"):
        read_cloud(tmp_path / "bad.ply")
    with pytest.raises(DataError, match="unsupported point cloud format"):
        read_cloud(tmp_path / "c.xyz") if (tmp_path / "c.xyz").write_text("1 2 3") else None


def test_zoo_tog_predict_on_ply_and_pcd(tmp_path, capsys):
    from zoo.cli import main

    ckpt = write_tiny_tog_checkpoint(tmp_path / "tog.ckpt")
    pts, _ = make_object(density=8e4)
    write_ply(tmp_path / "obj.ply", pts)
    head = (f"VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {len(pts)}\nHEIGHT 1\n"
            f"POINTS {len(pts)}\nDATA binary\n")
    (tmp_path / "obj.pcd").write_bytes(head.encode() + pts.astype("<f4").tobytes())
    for cloud in ("obj.ply", "obj.pcd"):
        out = tmp_path / f"{cloud}.json"
        rc = main(["tog", "predict", f"ckpt={ckpt}", f"cloud={tmp_path / cloud}", "task=pour", "object_class=mug",
                   "n=5", f"output={out}", "anchors=200"])
        assert rc == 0
        summary = json.loads(capsys.readouterr().out)
        assert summary["candidates"] > 0 and summary["normals"] == "estimated"
        record = json.loads(out.read_text())
        scores = [g["score"] for g in record["grasps"]]
        assert len(scores) == 5 and scores == sorted(scores, reverse=True) and all(0 <= s <= 1 for s in scores)
        assert np.array(record["grasps"][0]["pose"]).shape == (4, 4)
        import cv2

        picture = cv2.imread(record["picture"])
        assert picture is not None and picture.shape[:2] == (640, 640) and (picture != 255).any()
    rc = main(["tog", "predict", f"ckpt={ckpt}", f"cloud={tmp_path / 'obj.ply'}", "task=juggle"])
    assert rc == 2 and "unknown task 'juggle'" in capsys.readouterr().err
