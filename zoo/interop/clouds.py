"""Reading point clouds: ``.npy`` (``(N, 3+)``), ``.ply`` (ASCII, binary little / big endian) and
``.pcd`` (ASCII, binary; ``binary_compressed`` through open3d when it is installed).

Plain numpy readers, so a cloud loads without open3d; errors name the file and what was wrong.
Only the vertex positions (and, in PLY / PCD, the normals when the file has ``nx, ny, nz`` or
``normal_x, normal_y, normal_z``) are read.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from zoo._optional import import_open3d
from zoo.errors import DataError

__all__ = ["read_cloud", "write_ply"]

_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
              "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
              "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}
_NORMALS = (("nx", "ny", "nz"), ("normal_x", "normal_y", "normal_z"))


def _result(path: Path, cols: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray | None]:
    if not all(k in cols for k in "xyz"):
        raise DataError(f"{path}: no x, y, z vertex properties (has {', '.join(cols) or 'none'})")
    pts = np.stack([cols[k] for k in "xyz"], 1).astype(np.float64)
    normals = None
    for names in _NORMALS:
        if all(k in cols for k in names):
            normals = np.stack([cols[k] for k in names], 1).astype(np.float64)
    keep = np.isfinite(pts).all(1)
    if not keep.any():
        raise DataError(f"{path}: the cloud has no finite point")
    pts = pts[keep]
    normals = None if normals is None else normals[keep]
    return pts, normals


def _read_ply(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    data = path.read_bytes()
    if not data.startswith(b"ply"):
        raise DataError(f"{path}: not a PLY file (no 'ply' magic)")
    end = data.find(b"end_header")
    if end < 0:
        raise DataError(f"{path}: PLY header has no end_header")
    body_start = data.index(b"\n", end) + 1
    header = data[:end].decode("ascii", "replace").splitlines()
    fmt, elements, current = None, [], None
    for line in header[1:]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format":
            fmt = words[1]
        elif words[0] == "element":
            current = {"name": words[1], "count": int(words[2]), "props": []}
            elements.append(current)
        elif words[0] == "property" and current is not None:
            if words[1] == "list":
                current["props"].append((words[4], "list", words[2], words[3]))
            else:
                if words[1] not in _PLY_TYPES:
                    raise DataError(f"{path}: unknown PLY property type {words[1]!r}")
                current["props"].append((words[2], _PLY_TYPES[words[1]]))
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise DataError(f"{path}: unsupported PLY format {fmt!r}")
    vertex_at = [i for i, e in enumerate(elements) if e["name"] == "vertex"]
    if not vertex_at:
        raise DataError(f"{path}: PLY file has no vertex element")
    for e in elements[:vertex_at[0]]:
        if e["count"]:
            raise DataError(f"{path}: PLY elements before 'vertex' ({e['name']}) are not supported")
    vertex = elements[vertex_at[0]]
    if any(len(p) != 2 for p in vertex["props"]):
        raise DataError(f"{path}: list properties in the vertex element are not supported")
    n = vertex["count"]
    if fmt == "ascii":
        lines = data[body_start:].decode("ascii", "replace").split("\n")[:n]
        try:
            table = np.array([[float(x) for x in ln.split()[:len(vertex["props"])]] for ln in lines], dtype=np.float64)
        except ValueError as exc:
            raise DataError(f"{path}: malformed PLY vertex line ({exc})") from None
        if table.shape != (n, len(vertex["props"])):
            raise DataError(f"{path}: expected {n} vertex lines of {len(vertex['props'])} values")
        cols = {name: table[:, i] for i, (name, _) in enumerate(vertex["props"])}
    else:
        order = "<" if fmt == "binary_little_endian" else ">"
        dtype = np.dtype([(name, order + t) for name, t in vertex["props"]])
        need = n * dtype.itemsize
        if len(data) - body_start < need:
            raise DataError(f"{path}: PLY body holds {len(data) - body_start} bytes, {n} vertices need {need}")
        rec = np.frombuffer(data, dtype=dtype, count=n, offset=body_start)
        cols = {name: rec[name].astype(np.float64) for name, _ in vertex["props"]}
    return _result(path, cols)


def _read_pcd(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    data = path.read_bytes()
    header: dict[str, list[str]] = {}
    pos = 0
    while True:
        nl = data.find(b"\n", pos)
        if nl < 0:
            raise DataError(f"{path}: PCD header has no DATA line")
        line = data[pos:nl].decode("ascii", "replace").strip()
        pos = nl + 1
        if not line or line.startswith("#"):
            continue
        key, *vals = line.split()
        header[key.upper()] = vals
        if key.upper() == "DATA":
            break
    try:
        fields = header["FIELDS"]
        sizes = [int(s) for s in header.get("SIZE", [])]
        types = header.get("TYPE", [])
        counts = [int(c) for c in header.get("COUNT", ["1"] * len(fields))]
        n = int(header.get("POINTS", [header.get("WIDTH", ["0"])[0]])[0])
    except (KeyError, ValueError) as exc:
        raise DataError(f"{path}: malformed PCD header ({exc})") from None
    kind = header["DATA"][0].lower()
    if not (len(sizes) == len(types) == len(counts) == len(fields)):
        raise DataError(f"{path}: PCD FIELDS, SIZE, TYPE and COUNT differ in length")
    if kind == "ascii":
        lines = [ln for ln in data[pos:].decode("ascii", "replace").split("\n") if ln.strip()][:n]
        width = sum(counts)
        try:
            table = np.array([[float(x) for x in ln.split()[:width]] for ln in lines], dtype=np.float64)
        except ValueError as exc:
            raise DataError(f"{path}: malformed PCD data line ({exc})") from None
        if table.shape != (n, width):
            raise DataError(f"{path}: expected {n} PCD data lines of {width} values")
        starts = np.cumsum([0] + counts[:-1])
        cols = {f: table[:, s] for f, s in zip(fields, starts)}
    elif kind == "binary":
        kinds = {"F": "f", "I": "i", "U": "u"}
        dtype = np.dtype([(f, f"<{kinds[t]}{s}", (c,)) if c > 1 else (f, f"<{kinds[t]}{s}")
                          for f, s, t, c in zip(fields, sizes, types, counts)])
        if len(data) - pos < n * dtype.itemsize:
            raise DataError(f"{path}: PCD body holds {len(data) - pos} bytes, {n} points need {n * dtype.itemsize}")
        rec = np.frombuffer(data, dtype=dtype, count=n, offset=pos)
        cols = {f: rec[f].astype(np.float64) for f in fields if rec[f].ndim == 1}
    elif kind == "binary_compressed":
        try:
            o3d = import_open3d()
        except ImportError:
            try:
                import open3d as o3d
            except Exception as exc:   # open3d missing, or failing to load its libraries
                raise DataError(f"{path}: binary_compressed PCD needs open3d ({type(exc).__name__}: {exc}); "
                                "save it as ascii or binary") from None
        pc = o3d.io.read_point_cloud(str(path))
        pts = np.asarray(pc.points, dtype=np.float64)
        normals = np.asarray(pc.normals, dtype=np.float64) if pc.has_normals() else None
        return _result(path, {"x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2],
                              **({} if normals is None else {"nx": normals[:, 0], "ny": normals[:, 1], "nz": normals[:, 2]})})
    else:
        raise DataError(f"{path}: unsupported PCD DATA kind {kind!r}")
    return _result(path, cols)


def read_cloud(path: str | Path) -> tuple[np.ndarray, np.ndarray | None]:
    """``(points (N, 3) float64, normals (N, 3) or None)`` of a ``.npy``, ``.ply`` or ``.pcd`` file.

    A ``.npy`` array ``(N, 6)`` is read as points and normals, ``(N, 3)`` as points.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: point cloud not found")
    suffix = path.suffix.lower()
    if suffix == ".npy":
        try:
            a = np.load(path, allow_pickle=False)
        except Exception as exc:
            raise DataError(f"{path}: not a readable .npy array ({exc})") from None
        if a.ndim != 2 or a.shape[1] not in (3, 6) or not np.issubdtype(a.dtype, np.number):
            raise DataError(f"{path}: expected an (N, 3) or (N, 6) numeric array, got {a.dtype} {a.shape}")
        cols = {k: a[:, i] for i, k in enumerate("xyz")}
        if a.shape[1] == 6:
            cols.update({k: a[:, 3 + i] for i, k in enumerate(("nx", "ny", "nz"))})
        return _result(path, cols)
    if suffix == ".ply":
        return _read_ply(path)
    if suffix == ".pcd":
        return _read_pcd(path)
    raise DataError(f"{path}: unsupported point cloud format {suffix!r}; expected .ply, .pcd or .npy")


def write_ply(path: str | Path, points: np.ndarray, normals: np.ndarray | None = None, binary: bool = True) -> None:
    """Write points (and normals) as a PLY file (binary little endian, or ASCII)."""
    pts = np.asarray(points, dtype=np.float32)
    cols = [pts] if normals is None else [pts, np.asarray(normals, dtype=np.float32)]
    table = np.concatenate(cols, 1)
    names = ["x", "y", "z"] + ([] if normals is None else ["nx", "ny", "nz"])
    head = ["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0", f"element vertex {len(pts)}",
            *[f"property float {n}" for n in names], "end_header"]
    with open(path, "wb") as fh:
        fh.write(("\n".join(head) + "\n").encode())
        if binary:
            fh.write(table.astype("<f4").tobytes())
        else:
            fh.write("".join(" ".join(f"{v:.6f}" for v in row) + "\n" for row in table).encode())
