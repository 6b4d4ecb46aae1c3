"""Reading point clouds: ``.npy`` (``(N, 3+)``), ``.ply`` (ASCII, binary little / big endian) and
``.pcd`` (ASCII, binary; ``binary_compressed`` through open3d when it is installed).

Plain numpy readers, so a cloud loads without open3d; errors name the file and what was wrong.
Only the vertex positions (and, in PLY / PCD, the normals when the file has ``nx, ny, nz`` or
``normal_x, normal_y, normal_z``) are read.

Nothing is accepted in silence: a malformed header line (a count that is not a non-negative
integer, a property without a name or declared twice, an unknown type, ``format`` or ``DATA``
without a value) is a :class:`~zoo.errors.DataError` naming ``file:line``; so is a body shorter or
longer than its header says, and a coordinate beyond :data:`MAX_COORDINATE` metres (what binary
data of the wrong byte order reads as; the message says so). Rows with NaN / infinite
coordinates (the holes of an organised cloud) are dropped with one warning giving their number.
"""
from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np

from zoo._optional import import_open3d
from zoo.errors import DataError

__all__ = ["MAX_COORDINATE", "read_cloud", "write_ply"]

_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
              "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
              "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}
_PLY_FORMATS = ("ascii", "binary_little_endian", "binary_big_endian")
_NORMALS = (("nx", "ny", "nz"), ("normal_x", "normal_y", "normal_z"))
_COUNT = re.compile(r"\d+")

#: the largest plausible |coordinate| of a cloud, in metres: beyond it the file is refused (binary
#: data of the wrong byte order reads as values up to ~1e38; ASCII ones are not in metres)
MAX_COORDINATE = 1e6


def _result(path: Path, cols: dict[str, np.ndarray], hint: str = "") -> tuple[np.ndarray, np.ndarray | None]:
    if not all(k in cols for k in "xyz"):
        raise DataError(f"{path}: no x, y, z vertex properties (has {', '.join(cols) or 'none'})")
    pts = np.stack([cols[k] for k in "xyz"], 1).astype(np.float64)
    normals = None
    for names in _NORMALS:
        if all(k in cols for k in names):
            normals = np.stack([cols[k] for k in names], 1).astype(np.float64)
    keep = np.isfinite(pts).all(1)
    if not keep.any():
        raise DataError(f"{path}: the cloud has no finite point" + (f" ({hint})" if hint and len(pts) else ""))
    far = (np.abs(pts[keep]) > MAX_COORDINATE).any(1)
    if far.any():
        raise DataError(f"{path}: {int(far.sum())} of {len(pts)} points have a coordinate beyond {MAX_COORDINATE:g} m "
                        f"(largest |x| {np.abs(pts[keep]).max():.3g}): {hint or 'are the coordinates in metres?'}")
    if not keep.all():
        warnings.warn(f"{path}: dropped {int((~keep).sum())} of {len(pts)} points with NaN / infinite coordinates",
                      stacklevel=3)
    pts = pts[keep]
    normals = None if normals is None else normals[keep]
    return pts, normals


def _endian_hint(fmt: str) -> str:
    other = "big" if fmt == "binary_little_endian" else "little"
    return (f"the header says {fmt}; values like these come from data written {other} endian "
            f"(fix the format line) or from a corrupt file")


def _ply_header(path: Path, data: bytes) -> tuple[str, list[dict], int]:
    """``(format, elements, offset of the body)``; each element ``{name, count, props, line}``, a
    property ``(name, type)`` or ``(name, "list", count type, item type)``."""
    fmt, elements, current = None, [], None
    pos, lineno = 0, 0
    while True:
        nl = data.find(b"\n", pos)
        lineno += 1
        if nl < 0:
            if data[pos:].strip() == b"end_header":
                raise DataError(f"{path}:{lineno}: end_header is not followed by a newline (the file ends in its header)")
            raise DataError(f"{path}: PLY header has no end_header line")
        line = data[pos:nl].decode("ascii", "replace").strip()
        pos = nl + 1
        where = f"{path}:{lineno}"
        if lineno == 1:
            if line != "ply":
                raise DataError(f"{path}: not a PLY file (no 'ply' magic)")
            continue
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "end_header":
            break
        if words[0] == "format":
            if len(words) != 3 or words[1] not in _PLY_FORMATS:
                raise DataError(f"{where}: expected 'format <{'|'.join(_PLY_FORMATS)}> 1.0', got {line!r}")
            fmt = words[1]
        elif words[0] == "element":
            if len(words) != 3:
                raise DataError(f"{where}: expected 'element <name> <count>', got {line!r}")
            if not _COUNT.fullmatch(words[2]):
                raise DataError(f"{where}: the count of element {words[1]!r} must be a non-negative integer, "
                                f"got {words[2]!r}")
            if any(e["name"] == words[1] for e in elements):
                raise DataError(f"{where}: element {words[1]!r} is declared twice")
            current = {"name": words[1], "count": int(words[2]), "props": [], "line": lineno}
            elements.append(current)
        elif words[0] == "property":
            if current is None:
                raise DataError(f"{where}: property before any element line")
            if len(words) > 1 and words[1] == "list":
                if len(words) != 5:
                    raise DataError(f"{where}: expected 'property list <count type> <item type> <name>', got {line!r}")
                types, prop = words[2:4], (words[4], "list", *(_PLY_TYPES.get(t) for t in words[2:4]))
            else:
                if len(words) != 3:
                    raise DataError(f"{where}: expected 'property <type> <name>', got {line!r}")
                types, prop = words[1:2], (words[2], _PLY_TYPES.get(words[1]))
            for t in types:
                if t not in _PLY_TYPES:
                    raise DataError(f"{where}: unknown PLY property type {t!r}")
            if types[0] in ("float", "float32", "double", "float64") and len(types) == 2:
                raise DataError(f"{where}: the count type of a list property must be an integer type, got {types[0]!r}")
            if any(p[0] == prop[0] for p in current["props"]):
                raise DataError(f"{where}: duplicate property {prop[0]!r} in element {current['name']!r}")
            current["props"].append(prop)
        else:
            raise DataError(f"{where}: unknown PLY header keyword {words[0]!r}")
    if fmt is None:
        raise DataError(f"{path}: PLY header has no format line")
    return fmt, elements, pos


def _binary_end(path: Path, data: bytes, order: str, element: dict, offset: int) -> int:
    """Offset just past the binary data of ``element`` starting at ``offset`` (list properties walked)."""
    n, props = element["count"], element["props"]
    if all(len(p) == 2 for p in props):
        return offset + n * sum(np.dtype(p[1]).itemsize for p in props)
    if len(props) == 1:                      # the usual face element: one list, most often of one length
        ct, it = np.dtype(order + props[0][2]), np.dtype(props[0][3]).itemsize
        if n and len(data) >= offset + ct.itemsize:
            first = int(np.frombuffer(data, ct, 1, offset)[0])
            stride = ct.itemsize + max(first, 0) * it
            if first >= 0 and offset + n * stride <= len(data):
                counts = np.ndarray((n,), ct, data, offset, (stride,))
                if (counts == first).all():
                    return offset + n * stride
    for _ in range(n):
        for p in props:
            if len(p) == 2:
                offset += np.dtype(p[1]).itemsize
                continue
            ct = np.dtype(order + p[2])
            if offset + ct.itemsize > len(data):
                raise DataError(f"{path}: PLY body truncated in element {element['name']!r}")
            k = int(np.frombuffer(data, ct, 1, offset)[0])
            if k < 0:
                raise DataError(f"{path}: negative list length {k} in element {element['name']!r}")
            offset += ct.itemsize + k * np.dtype(p[3]).itemsize
    return offset


def _read_ply(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    data = path.read_bytes()
    if not data.startswith(b"ply"):
        raise DataError(f"{path}: not a PLY file (no 'ply' magic)")
    fmt, elements, body_start = _ply_header(path, data)
    vertex_at = [i for i, e in enumerate(elements) if e["name"] == "vertex"]
    if not vertex_at:
        raise DataError(f"{path}: PLY file has no vertex element")
    for e in elements[:vertex_at[0]]:
        if e["count"]:
            raise DataError(f"{path}: PLY elements before 'vertex' ({e['name']}) are not supported")
    vertex = elements[vertex_at[0]]
    if any(len(p) != 2 for p in vertex["props"]):
        raise DataError(f"{path}:{vertex['line']}: list properties in the vertex element are not supported")
    n, width = vertex["count"], len(vertex["props"])
    declared = ", ".join(f"{e['count']} {e['name']}" for e in elements)
    if fmt == "ascii":
        text = data[body_start:].decode("ascii", "replace").split("\n")
        first = data[:body_start].count(b"\n") + 1           # line number of the body's first line
        rows = [(first + i, ln) for i, ln in enumerate(text) if ln.strip()]
        total = sum(e["count"] for e in elements)
        if len(rows) > total:
            raise DataError(f"{path}:{rows[total][0]}: the file is longer than its header says ({declared}: "
                            f"{total} data line{'s' * (total != 1)}; the file has {len(rows)})")
        if len(rows) < total:
            raise DataError(f"{path}: truncated: the header declares {declared} ({total} data lines), "
                            f"the file has {len(rows)}")
        table = np.empty((n, width))
        for i, (k, ln) in enumerate(rows[:n]):
            tok = ln.split()
            if len(tok) != width:
                raise DataError(f"{path}:{k}: expected {width} vertex values, got {len(tok)}")
            try:
                table[i] = [float(x) for x in tok]
            except ValueError:
                raise DataError(f"{path}:{k}: malformed PLY vertex line {ln.strip()[:60]!r}") from None
        cols = {name: table[:, i] for i, (name, _) in enumerate(vertex["props"])}
        return _result(path, cols)
    order = "<" if fmt == "binary_little_endian" else ">"
    dtype = np.dtype([(name, order + t) for name, t in vertex["props"]])
    need = n * dtype.itemsize
    if len(data) - body_start < need:
        raise DataError(f"{path}: truncated: the PLY body holds {len(data) - body_start} bytes, {n} vertices need {need}")
    end = body_start + need
    for e in elements[vertex_at[0] + 1:]:
        end = _binary_end(path, data, order, e, end)
    if end > len(data):
        raise DataError(f"{path}: truncated: the header declares {declared} ({end - body_start} bytes of data), "
                        f"the file has {len(data) - body_start}")
    if data[end:].strip():
        raise DataError(f"{path}: the file is longer than its header says ({declared}: {end - body_start} bytes "
                        f"of data, the file has {len(data) - body_start})")
    rec = np.frombuffer(data, dtype=dtype, count=n, offset=body_start)
    cols = {name: rec[name].astype(np.float64) for name, _ in vertex["props"]}
    return _result(path, cols, _endian_hint(fmt))


_PCD_KINDS = {("F", 4), ("F", 8), *((t, s) for t in "IU" for s in (1, 2, 4, 8))}


def _read_pcd(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    data = path.read_bytes()
    header: dict[str, tuple[int, list[str]]] = {}
    pos, lineno = 0, 0
    while True:
        nl = data.find(b"\n", pos)
        lineno += 1
        if nl < 0:
            raise DataError(f"{path}: PCD header has no DATA line")
        line = data[pos:nl].decode("ascii", "replace").strip()
        pos = nl + 1
        if not line or line.startswith("#"):
            continue
        key, *vals = line.split()
        header[key.upper()] = (lineno, vals)
        if key.upper() == "DATA":
            break

    def where(key: str) -> str:
        return f"{path}:{header[key][0]}" if key in header else str(path)

    if "FIELDS" not in header or not header["FIELDS"][1]:
        raise DataError(f"{where('FIELDS')}: PCD header has no FIELDS")
    fields = header["FIELDS"][1]
    if len(set(fields)) != len(fields):
        raise DataError(f"{where('FIELDS')}: duplicate field in FIELDS {' '.join(fields)!r}")
    defaults = {"COUNT": ["1"] * len(fields), "HEIGHT": ["1"]}
    values: dict[str, list[str]] = {}
    for key in ("SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "POINTS"):
        if key in header:
            values[key] = header[key][1]
        elif key in defaults:
            values[key] = defaults[key]
        elif key not in ("POINTS", "WIDTH") or ("POINTS" not in header and "WIDTH" not in header):
            raise DataError(f"{path}: PCD header has no {key} line")
    for key in ("SIZE", "TYPE", "COUNT"):
        if len(values[key]) != len(fields):
            raise DataError(f"{where(key)}: {key} has {len(values[key])} entries for {len(fields)} FIELDS")
    for key in ("SIZE", "COUNT", "WIDTH", "HEIGHT", "POINTS"):
        if key in values and (not values[key] or not all(_COUNT.fullmatch(v) for v in values[key])):
            raise DataError(f"{where(key)}: {key} must hold non-negative integers, got {' '.join(values[key])!r}")
    sizes = [int(s) for s in values["SIZE"]]
    counts = [int(c) for c in values["COUNT"]]
    types = [t.upper() for t in values["TYPE"]]
    for f, t, s, c in zip(fields, types, sizes, counts):
        if (t, s) not in _PCD_KINDS:
            raise DataError(f"{where('TYPE')}: unsupported TYPE {t} with SIZE {s} for field {f!r} "
                            "(F takes SIZE 4 or 8, I and U 1, 2, 4 or 8)")
        if c < 1:
            raise DataError(f"{where('COUNT')}: COUNT of field {f!r} must be >= 1, got {c}")
    if "POINTS" in values and "WIDTH" in values and int(values["POINTS"][0]) != int(values["WIDTH"][0]) * int(values["HEIGHT"][0]):
        raise DataError(f"{where('POINTS')}: POINTS {values['POINTS'][0]} != WIDTH {values['WIDTH'][0]} x "
                        f"HEIGHT {values['HEIGHT'][0]}")
    n = int(values["POINTS"][0]) if "POINTS" in values else int(values["WIDTH"][0]) * int(values["HEIGHT"][0])
    if not header["DATA"][1]:
        raise DataError(f"{where('DATA')}: DATA needs a value (ascii, binary or binary_compressed)")
    kind = header["DATA"][1][0].lower()
    if kind == "ascii":
        text = data[pos:].decode("ascii", "replace").split("\n")
        rows = [(lineno + 1 + i, ln) for i, ln in enumerate(text) if ln.strip()]
        if len(rows) > n:
            raise DataError(f"{path}:{rows[n][0]}: the file is longer than its header says (POINTS {n}, "
                            f"{len(rows)} data lines)")
        if len(rows) < n:
            raise DataError(f"{path}: truncated: POINTS says {n}, found {len(rows)} data lines")
        width = sum(counts)
        table = np.empty((n, width))
        for i, (k, ln) in enumerate(rows):
            tok = ln.split()
            if len(tok) != width:
                raise DataError(f"{path}:{k}: expected {width} values per point, got {len(tok)}")
            try:
                table[i] = [float(x) for x in tok]
            except ValueError:
                raise DataError(f"{path}:{k}: malformed PCD data line {ln.strip()[:60]!r}") from None
        starts = np.cumsum([0] + counts[:-1])
        cols = {f: table[:, s] for f, s, c in zip(fields, starts, counts) if c == 1}
        return _result(path, cols)
    if kind == "binary":
        itemsize = sum(s * c for s, c in zip(sizes, counts))
        body = len(data) - pos
        if body < n * itemsize:
            raise DataError(f"{path}: truncated: the PCD body holds {body} bytes, {n} points need {n * itemsize}")
        if data[pos + n * itemsize:].strip():
            raise DataError(f"{path}: the file is longer than its header says (POINTS {n} of {itemsize} bytes: "
                            f"{n * itemsize} bytes of data, the file has {body})")
        kinds = {"F": "f", "I": "i", "U": "u"}
        dtype = np.dtype([(f, f"<{kinds[t]}{s}", (c,)) if c > 1 else (f, f"<{kinds[t]}{s}")
                          for f, s, t, c in zip(fields, sizes, types, counts)])
        rec = np.frombuffer(data, dtype=dtype, count=n, offset=pos)
        cols = {f: rec[f].astype(np.float64) for f in fields if rec[f].ndim == 1}
        return _result(path, cols, "PCD binary data is little endian; values like these come from a big-endian "
                                   "writer or a corrupt file")
    if kind == "binary_compressed":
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
    raise DataError(f"{where('DATA')}: unsupported PCD DATA kind {kind!r} (expected ascii, binary or binary_compressed)")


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
