"""Hostile files for the point-cloud, TaskGrasp and Jacquard readers, written by the tests: each is a
one-line DataError naming the file (and line where there is one) and what is wrong, or a row that is
skipped and counted; none is read in silence."""
import warnings

import numpy as np
import pytest

from zoo.errors import DataError

XYZ = "property float x\nproperty float y\nproperty float z\n"
PLY = "ply\nformat ascii 1.0\n"


def _one_line(exc: pytest.ExceptionInfo, path) -> str:
    msg = str(exc.value)
    assert "\n" not in msg and str(path) in msg, msg
    return msg


# -- PLY --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name, text, where, what", [
    ("no_count", PLY + "element vertex\n" + XYZ + "end_header\n0 0 0\n", 3, "element <name> <count>"),
    ("float_count", PLY + "element vertex 1.5\n" + XYZ + "end_header\n0 0 0\n", 3, "non-negative integer, got '1.5'"),
    ("negative_count", PLY + "element vertex -1\n" + XYZ + "end_header\n0 0 0\n1 1 1\n", 3, "non-negative integer, got '-1'"),
    ("no_property_name", PLY + "element vertex 1\nproperty float\nproperty float y\nproperty float z\nend_header\n0 0 0\n",
     4, "property <type> <name>"),
    ("duplicate_property", PLY + "element vertex 1\nproperty float x\n" + XYZ + "end_header\n0 0 0 0\n", 5,
     "duplicate property 'x'"),
    ("format_without_value", "ply\nformat\nelement vertex 1\n" + XYZ + "end_header\n0 0 0\n", 2, "format <ascii"),
    ("truncated_list", PLY + "element vertex 1\n" + XYZ + "element face 0\nproperty list uchar\nend_header\n0 0 0\n", 8,
     "property list <count type> <item type> <name>"),
    ("end_header_without_newline", PLY + "element vertex 0\n" + XYZ + "end_header", 7, "not followed by a newline"),
    ("longer_than_header", PLY + "element vertex 1\n" + XYZ + "end_header\n0 0 0\n1 1 1\n", 9,
     "longer than its header says"),
    ("unknown_type", PLY + "element vertex 1\nproperty float128 x\nproperty float y\nproperty float z\nend_header\n0 0 0\n",
     4, "unknown PLY property type 'float128'"),
])
def test_malformed_ply_headers_name_file_and_line(tmp_path, name, text, where, what):
    from zoo.interop.clouds import read_cloud

    path = tmp_path / f"{name}.ply"
    path.write_text(text)
    with pytest.raises(DataError) as exc:
        read_cloud(path)
    msg = _one_line(exc, path)
    assert f"{path}:{where}:" in msg and what in msg, msg


def _binary_ply(fmt: str, body: bytes, n: int, faces: int = 0) -> bytes:
    head = f"ply\nformat {fmt} 1.0\nelement vertex {n}\n{XYZ}"
    if faces:
        head += f"element face {faces}\nproperty list uchar int vertex_indices\n"
    return (head + "end_header\n").encode() + body


POINTS = np.random.default_rng(0).uniform(-0.1, 0.1, (64, 3)).astype(np.float32)
TRIANGLE = np.uint8(3).tobytes() + np.array([0, 1, 2], "<i4").tobytes()


@pytest.mark.parametrize("fmt, data, what", [
    ("binary_big_endian", POINTS.astype("<f4").tobytes(), "data written little endian"),
    ("binary_little_endian", POINTS.astype(">f4").tobytes(), "data written big endian"),
])
def test_binary_ply_of_the_wrong_byte_order_is_refused(tmp_path, fmt, data, what):
    from zoo.interop.clouds import MAX_COORDINATE, read_cloud

    path = tmp_path / "swapped.ply"
    path.write_bytes(_binary_ply(fmt, data, len(POINTS)))
    with pytest.raises(DataError) as exc:
        read_cloud(path)
    msg = _one_line(exc, path)
    assert f"beyond {MAX_COORDINATE:g} m" in msg and what in msg, msg


@pytest.mark.parametrize("n, faces, extra, what", [
    (32, 0, b"", "longer than its header says"),                          # 64 points, header says 32
    (64, 1, TRIANGLE * 2, "longer than its header says"),                 # two faces, header says one
    (64, 3, TRIANGLE * 2, "truncated"),
], ids=["vertices", "faces", "truncated_faces"])
def test_binary_ply_body_must_match_its_header(tmp_path, n, faces, extra, what):
    from zoo.interop.clouds import read_cloud

    path = tmp_path / "counts.ply"
    path.write_bytes(_binary_ply("binary_little_endian", POINTS.astype("<f4").tobytes() + extra, n, faces))
    with pytest.raises(DataError) as exc:
        read_cloud(path)
    assert what in _one_line(exc, path)


def test_binary_ply_with_faces_still_reads(tmp_path):
    from zoo.interop.clouds import read_cloud

    path = tmp_path / "mesh.ply"
    path.write_bytes(_binary_ply("binary_little_endian", POINTS.astype("<f4").tobytes() + TRIANGLE * 2, 64, 2))
    pts, normals = read_cloud(path)
    assert normals is None and np.allclose(pts, POINTS)


def test_non_finite_rows_are_dropped_with_a_count(tmp_path):
    from zoo.interop.clouds import read_cloud

    path = tmp_path / "holes.npy"
    pts = POINTS.astype(np.float64)
    pts[:3, 1] = np.nan
    np.save(path, pts)
    with pytest.warns(UserWarning, match=r"holes\.npy: dropped 3 of 64 points with NaN"):
        out, _ = read_cloud(path)
    assert len(out) == 61


# -- PCD: both readers ------------------------------------------------------------------------------------
PCD = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\nPOINTS {n}\nDATA {kind}\n"


def _pcd(kind="binary", n=1, body=None, **replace) -> bytes:
    head = PCD.format(n=n, kind=kind)
    for old, new in replace.items():
        head = head.replace(old.replace("_", " "), new)
    if body is None:
        body = np.zeros((n, 3), "<f4").tobytes() if kind == "binary" else b"0 0 0\n" * n
    return head.encode() + body


def _readers():
    from datamodules.objects import read_pcd
    from zoo.interop.clouds import read_cloud

    return {"interop": read_cloud, "objects": read_pcd}


@pytest.mark.parametrize("reader", ["interop", "objects"])
@pytest.mark.parametrize("name, content, where, what", [
    ("type_x", _pcd(TYPE_F="TYPE X"), 4, "unsupported TYPE X"),
    ("size_3", _pcd(SIZE_4="SIZE 3"), 4, "unsupported TYPE F with SIZE 3"),
    ("count_1e9", _pcd(COUNT_1="COUNT 1e9"), 5, "COUNT must hold non-negative integers"),
    ("count_huge", _pcd(COUNT_1="COUNT 1000000000"), None, "truncated"),
    ("empty_data", _pcd(DATA_binary="DATA"), 9, "DATA needs a value"),
    ("negative_points", _pcd(n=-1, body=np.zeros((2, 3), "<f4").tobytes()), 6, "must hold non-negative integers"),
    ("ascii_longer", _pcd("ascii", body=b"0 0 0\n1 1 1\n"), 11, "longer than its header says"),
    ("binary_longer", _pcd(body=np.zeros((2, 3), "<f4").tobytes()), None, "longer than its header says"),
    ("big_endian", _pcd(n=64, body=POINTS.astype(">f4").tobytes()), None, "little endian"),
])
def test_malformed_pcd_files_name_file_and_line(tmp_path, reader, name, content, where, what):
    path = tmp_path / f"{name}.pcd"
    path.write_bytes(content)
    with pytest.raises(DataError) as exc:
        _readers()[reader](path)
    msg = _one_line(exc, path)
    assert what in msg, msg
    if where is not None:
        assert f"{path}:{where}:" in msg, msg


@pytest.mark.parametrize("reader", ["interop", "objects"])
def test_valid_pcd_still_reads(tmp_path, reader):
    path = tmp_path / "ok.pcd"
    path.write_bytes(_pcd(n=64, body=POINTS.astype("<f4").tobytes() + b"\n"))   # a trailing newline is fine
    out = _readers()[reader](path)
    assert np.allclose(out[0] if isinstance(out, tuple) else out, POINTS)


# -- TOG scoring of a cloud with a point at 1e30 ------------------------------------------------------------
def test_cloud_with_a_point_at_1e30_is_a_data_error():
    from zoo.interop.cloud_grasps import predict_cloud

    pts = np.random.default_rng(0).normal(size=(300, 3)) * 0.03
    pts[5] = 1e30
    with pytest.raises(DataError, match=r"points: 1 of 300 have a coordinate beyond 1e\+06 m"):
        predict_cloud(None, pts, 0)


def test_contact_kernels_refuse_non_finite_features_instead_of_dividing_by_zero():
    import torch

    from zoo.tog import contact
    from zoo.tog.v2 import TOGv2

    if not contact.available():
        pytest.skip("the compiled contact kernels need numba")
    torch.manual_seed(0)
    model = TOGv2(num_points=512)
    pts = (np.random.default_rng(0).normal(size=(600, 3)) * 0.03).astype(np.float32)
    pts[5] = 1e30
    with pytest.raises(DataError, match="non-finite features"):
        model.score(pts, 0, np.tile(np.eye(4, dtype=np.float32), (4, 1, 1)))


# -- TaskGrasp ----------------------------------------------------------------------------------------------
def _taskgrasp(root, obj="0_mug", grasps=None, cloud=None, lines=None):
    grasps = {0: np.eye(4)} if grasps is None else grasps
    scan = root / "scans" / obj
    scan.mkdir(parents=True)
    if cloud is None:
        cloud = np.concatenate([np.random.default_rng(0).normal(size=(64, 3)) * 0.03, np.zeros((64, 3))], 1)
    np.save(scan / "fused_pc_clean.npy", cloud)
    for gid, g in grasps.items():
        (scan / "grasps" / str(gid)).mkdir(parents=True)
        np.save(scan / "grasps" / str(gid) / "grasp.npy", g)
    (root / "task2_results.txt").write_text("".join(lines or [f"{obj}-{gid}-pour:1\n" for gid in grasps]))
    return scan


@pytest.mark.parametrize("which", ["cloud", "grasp"])
def test_taskgrasp_npz_named_npy_is_a_data_error(tmp_path, which):
    from datamodules.tog.taskgrasp import TaskGraspDataset

    scan = _taskgrasp(tmp_path)
    path = scan / "fused_pc_clean.npy" if which == "cloud" else scan / "grasps" / "0" / "grasp.npy"
    data = np.load(path)
    with open(path, "wb") as fh:
        np.savez(fh, data=data)
    with pytest.raises(DataError, match=r"an \.npz archive \(arrays data\)") as exc:
        TaskGraspDataset(tmp_path, stage2="off")
    _one_line(exc, path)


def test_taskgrasp_string_cloud_is_a_data_error(tmp_path):
    from datamodules.tog.taskgrasp import TaskGraspDataset

    scan = _taskgrasp(tmp_path, cloud=np.array([["0.1", "0.2", "0.3", "a", "b", "c"]] * 4))
    with pytest.raises(DataError, match="expected a numeric point cloud array, got dtype <U3") as exc:
        TaskGraspDataset(tmp_path, stage2="off")
    _one_line(exc, scan / "fused_pc_clean.npy")


@pytest.mark.parametrize("obj", ["../0_mug", "0_mug/../../1_mug", "..\\0_mug"])
def test_taskgrasp_object_names_cannot_leave_the_root(tmp_path, obj):
    from datamodules.tog.taskgrasp import TaskGraspDataset

    root = tmp_path / "tg"
    root.mkdir()
    _taskgrasp(tmp_path / "outside")                      # a readable object next to the root
    (root / "task2_results.txt").write_text(f"{obj}-0-pour:1\n")
    with pytest.raises(DataError) as exc:
        TaskGraspDataset(root, stage2="off")
    msg = _one_line(exc, root / "task2_results.txt:1")
    assert repr(obj) in msg and "not a folder name under data.root/scans" in msg


def _rot(deg):
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    g = np.eye(4)
    g[:2, :2] = [[c, -s], [s, c]]
    return g


@pytest.mark.parametrize("name, pose", [
    ("scaled", np.diag([2.0, 2.0, 2.0, 1.0])),
    ("reflection", np.diag([1.0, 1.0, -1.0, 1.0])),
    ("shear", _rot(30) + np.pad([[0, 0.2, 0], [0, 0, 0], [0, 0, 0]], ((0, 1), (0, 1)))),
    ("last_row", np.vstack([_rot(30)[:3], [0.0, 0.0, 0.1, 1.0]])),
    ("zeros", np.zeros((4, 4))),
])
def test_taskgrasp_non_rigid_grasps_are_skipped_and_counted(tmp_path, name, pose):
    from datamodules.tog.taskgrasp import TaskGraspDataset

    scan = _taskgrasp(tmp_path, grasps={0: _rot(30), 1: pose, 2: _rot(-10)})
    with pytest.warns(UserWarning, match="non-rigid grasp"):
        ds = TaskGraspDataset(tmp_path, stage2="off")
    assert ds.skipped == {f"{scan / 'grasps' / '1' / 'grasp.npy'}: non-rigid grasp": 1}
    assert [it["grasp_ids"] for it in ds.items] == [[0, 2]]


def test_taskgrasp_rigid_float32_grasps_are_kept(tmp_path):
    from datamodules.tog.taskgrasp import TaskGraspDataset

    _taskgrasp(tmp_path, grasps={0: _rot(33.3).astype(np.float32), 1: _rot(-71).astype(np.float32)})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds = TaskGraspDataset(tmp_path, stage2="off")
    assert ds.skipped == {} and [it["grasp_ids"] for it in ds.items] == [[0, 1]]


# -- Jacquard -----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("row", ["100;90;15;-35;10", "100;90;15;35;-10", "100;90;15;0;10", "100;90;15;1e39;10",
                                 "1e39;90;15;35;10", "100;90;15;35;-1e39"])
def test_jacquard_rows_without_a_rectangle_are_skipped_and_counted(tmp_path, row):
    from datamodules.planar.jacquard import read_jacquard_grasps

    path = tmp_path / "0_obj_grasps.txt"
    path.write_text(f"120.5;80.2;-30.0;40.0;12.0\n{row}\n100;90;15;35;10\n")
    rects, skipped = read_jacquard_grasps(path, return_skipped=True, warn=False)
    assert skipped == 1 and len(rects) == 2 and np.isfinite(rects).all() and (rects[:, 3:5] > 0).all()
    with pytest.warns(UserWarning, match=r"0_obj_grasps\.txt: skipped 1 of 3 grasps with non-finite values, values "
                                         r"beyond float32 or an opening / jaw <= 0"):
        read_jacquard_grasps(path)


def test_jacquard_dataset_counts_negative_openings(tmp_path):
    from datamodules.planar.jacquard import JacquardDataset
    from fixtures import write_jacquard_sample

    depth = np.full((32, 32), 0.6, np.float32)
    depth[10:20, 10:20] = 0.55
    sid = write_jacquard_sample(tmp_path, "obj", 0, depth, np.zeros((32, 32, 3), np.uint8),
                                np.array([[16, 16, 0.3, 8, 3], [15, 14, -0.2, 6, 2]], np.float32))
    g = tmp_path / "obj" / f"{sid}_grasps.txt"
    lines = g.read_text().splitlines()
    g.write_text("\n".join(lines + ["100;90;15;-35;10", "100;90;15;4e38;10"]) + "\n")
    with pytest.warns(UserWarning, match=r"skipped 2 grasps with non-finite values, values beyond float32 or an "
                                         r"opening / jaw <= 0 in 1 files"):
        ds = JacquardDataset(tmp_path, input="depth")
    assert ds.skipped == {str(g): 2}
    assert len(ds.samples[0]["grasps"]) == len(lines)
