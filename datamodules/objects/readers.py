"""Readers of object files: OFF meshes (ModelNet) and PCD point clouds (the restaurant objects), and
area-weighted surface sampling of a mesh. Malformed files raise :class:`~zoo.errors.DataError`
naming the file and line.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from zoo.errors import DataError

__all__ = ["MAX_COORDINATE", "PCD_KEYS", "read_off", "read_pcd", "sample_surface"]


def _content_lines(path: Path, text: str) -> list[tuple[int, str]]:
    """(line number, text) of the lines that are not blank or comments (``#`` to the end)."""
    out = []
    for n, ln in enumerate(text.splitlines(), 1):
        ln = ln.split("#", 1)[0].strip()
        if ln:
            out.append((n, ln))
    return out


def _numbers(path: Path, n: int, line: str, kind=float) -> list:
    try:
        return [kind(t) for t in line.split()]
    except ValueError:
        raise DataError(f"{path}:{n}: expected numbers, got {line[:60]!r}") from None


def read_off(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """An OFF mesh -> ``(vertices (V, 3) float64, faces (F, 3) int64)``; polygons are fan-triangulated.

    The header may be ``OFF`` alone with the counts ``V F E`` on the next line, on the same line
    (``OFF 490 518 0``), or joined to it (``OFF490 518 0``). A missing or truncated block, a bad
    number or a vertex index out of range is a :class:`DataError` naming the file and line.
    """
    path = Path(path)
    try:
        text = path.read_text(errors="strict")
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: cannot read OFF file ({type(exc).__name__})") from None
    lines = _content_lines(path, text)
    if not lines or not lines[0][1].startswith("OFF"):
        raise DataError(f"{path}:{lines[0][0] if lines else 1}: expected the OFF header, got "
                        f"{lines[0][1][:40] if lines else 'an empty file'!r}")
    rest = lines[0][1][3:].strip()
    pos = 1
    if rest:
        cn, counts_line = lines[0][0], rest
    else:
        if len(lines) < 2:
            raise DataError(f"{path}:{lines[0][0]}: the counts line 'V F E' is missing after the header")
        cn, counts_line = lines[1]
        pos = 2
    counts = _numbers(path, cn, counts_line, int) if re.fullmatch(r"[\d\s]+", counts_line) else None
    if not counts or len(counts) < 2:
        raise DataError(f"{path}:{cn}: expected the counts 'V F E', got {counts_line[:40]!r}")
    nv, nf = counts[0], counts[1]
    vlines = lines[pos:pos + nv]
    if len(vlines) < nv:
        last = lines[-1][0] if lines else 1
        raise DataError(f"{path}:{last}: truncated: expected {nv} vertices, the file ends after {len(vlines)}")
    verts = np.empty((nv, 3))
    for i, (n, ln) in enumerate(vlines):
        vals = _numbers(path, n, ln)
        if len(vals) < 3:
            raise DataError(f"{path}:{n}: expected a vertex 'x y z', got {ln[:60]!r}")
        verts[i] = vals[:3]
    flines = lines[pos + nv:pos + nv + nf]
    if len(flines) < nf:
        last = lines[-1][0] if lines else 1
        raise DataError(f"{path}:{last}: truncated: expected {nf} faces, the file ends after {len(flines)}")
    tris = []
    for n, ln in flines:
        tok = ln.split()
        k = int(tok[0]) if tok[0].isdigit() else 0
        if k < 3 or len(tok) < k + 1 or not all(t.isdigit() for t in tok[1:k + 1]):
            raise DataError(f"{path}:{n}: expected a face 'k i1 .. ik' with k >= 3, got {ln[:60]!r}")
        idx = [int(t) for t in tok[1:k + 1]]
        if min(idx) < 0 or max(idx) >= nv:
            raise DataError(f"{path}:{n}: vertex index out of range [0, {nv}) in {ln[:60]!r}")
        tris.extend((idx[0], idx[j], idx[j + 1]) for j in range(1, k - 1))
    if not np.isfinite(verts).all():
        raise DataError(f"{path}: vertices contain NaN or infinite values")
    return verts, np.asarray(tris, dtype=np.int64).reshape(-1, 3)


PCD_KEYS = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT", "POINTS", "DATA")
_PCD_TYPES = {("F", 4): "<f4", ("F", 8): "<f8", ("I", 1): "i1", ("I", 2): "<i2", ("I", 4): "<i4", ("I", 8): "<i8",
              ("U", 1): "u1", ("U", 2): "<u2", ("U", 4): "<u4", ("U", 8): "<u8"}


#: the largest plausible |coordinate| of a cloud, in metres (as :data:`zoo.interop.clouds.MAX_COORDINATE`):
#: binary data of the wrong byte order reads as values up to ~1e38
MAX_COORDINATE = 1e6


def _plausible(path: Path, xyz: np.ndarray, hint: str) -> np.ndarray:
    """``xyz`` unless a finite coordinate is beyond :data:`MAX_COORDINATE` (a DataError giving ``hint``)."""
    big = np.where(np.isfinite(xyz), np.abs(xyz), 0.0)
    far = (big > MAX_COORDINATE).any(1)
    if far.any():
        raise DataError(f"{path}: {int(far.sum())} of {len(xyz)} points have a coordinate beyond {MAX_COORDINATE:g} m "
                        f"(largest |x| {big.max():.3g}): {hint}")
    return xyz


def read_pcd(path: str | Path) -> np.ndarray:
    """A PCD point cloud (``DATA ascii`` or ``binary``) -> its ``x y z`` as ``(N, 3)`` float64.

    The header is validated (known keywords, ``SIZE``/``TYPE``/``COUNT`` one per field, ``x y z``
    present, ``POINTS = WIDTH · HEIGHT``, counts non-negative integers, the data neither shorter nor
    longer than they say, no coordinate beyond :data:`MAX_COORDINATE` metres, which is what
    binary data of the wrong byte order gives); other fields (``rgb``, normals, ...) are read past.
    Rows holding NaN (the holes of an organised cloud) are kept; :class:`RestaurantDataset` drops
    and counts them. ``binary_compressed`` is refused with a message (convert it with PCL or
    open3d first). Every problem is a :class:`DataError` naming the file and line.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise DataError(f"{path}: cannot read PCD file ({exc.strerror})") from None
    header: dict[str, tuple[int, list[str]]] = {}
    offset, lineno = 0, 0
    while True:
        end = raw.find(b"\n", offset)
        if end < 0:
            raise DataError(f"{path}:{lineno + 1}: header ends before a DATA line")
        lineno += 1
        line = raw[offset:end].decode("ascii", errors="replace").strip()
        offset = end + 1
        if not line or line.startswith("#"):
            continue
        key, *vals = line.split()
        if key not in PCD_KEYS:
            raise DataError(f"{path}:{lineno}: unknown PCD header keyword {key!r} (expected one of {', '.join(PCD_KEYS)})")
        header[key] = (lineno, vals)
        if key == "DATA":
            break
    data_line = header["DATA"][0]

    def need(key):
        if key not in header:
            raise DataError(f"{path}: PCD header has no {key} line")
        return header[key]

    fields = need("FIELDS")[1]
    n_f = len(fields)
    for key in ("SIZE", "TYPE", "COUNT"):
        if key in header and len(header[key][1]) != n_f:
            raise DataError(f"{path}:{header[key][0]}: {key} has {len(header[key][1])} entries for {n_f} FIELDS")
    for key in ("SIZE", "COUNT", "WIDTH", "HEIGHT", "POINTS"):
        if key in header and not all(re.fullmatch(r"\d+", v) for v in header[key][1] or ["?"]):
            raise DataError(f"{path}:{header[key][0]}: {key} must hold non-negative integers, got {' '.join(header[key][1])!r}")
    try:
        sizes = [int(s) for s in need("SIZE")[1]]
        counts = [int(c) for c in header.get("COUNT", (0, ["1"] * n_f))[1]]
        width = int(need("WIDTH")[1][0])
        height = int(header.get("HEIGHT", (0, ["1"]))[1][0])
        points = int(header.get("POINTS", (0, [str(width * height)]))[1][0])
    except DataError:       # a missing line, named by need()
        raise
    except (ValueError, IndexError):
        bad = next((k for k in ("SIZE", "COUNT", "WIDTH", "HEIGHT", "POINTS") if k in header and
                    not all(re.fullmatch(r"\d+", v) for v in header[k][1] or ["?"])), "WIDTH")
        raise DataError(f"{path}:{header[bad][0]}: {bad} must hold non-negative integers, got {' '.join(header[bad][1])!r}") from None
    types = need("TYPE")[1]
    for f in ("x", "y", "z"):
        if f not in fields:
            raise DataError(f"{path}:{header['FIELDS'][0]}: FIELDS must include x y z, got {' '.join(fields)!r}")
    if points != width * height:
        raise DataError(f"{path}:{header.get('POINTS', header['WIDTH'])[0]}: POINTS {points} != WIDTH {width} x HEIGHT {height}")
    dtype = []
    for i, (f, t, s, c) in enumerate(zip(fields, types, sizes, counts)):
        code = _PCD_TYPES.get((t.upper(), s))
        if code is None:
            raise DataError(f"{path}:{header['TYPE'][0]}: unsupported TYPE {t} with SIZE {s} for field {f!r}")
        if c < 1:
            raise DataError(f"{path}:{header.get('COUNT', header['FIELDS'])[0]}: COUNT of field {f!r} must be >= 1, got {c}")
        name = f if f != "_" else f"_pad{i}"
        dtype.append((name, code) if c == 1 else (name, code, (c,)))
    if not header["DATA"][1]:
        raise DataError(f"{path}:{data_line}: DATA needs a value (ascii or binary)")
    mode = header["DATA"][1][0].lower()
    xyz_cols = [sum(counts[:fields.index(f)]) for f in ("x", "y", "z")]
    if mode == "ascii":
        text = raw[offset:].decode("ascii", errors="replace").splitlines()
        rows = [(data_line + k + 1, ln) for k, ln in enumerate(text) if ln.strip()]
        if len(rows) < points:
            raise DataError(f"{path}:{data_line + len(text)}: truncated: POINTS says {points}, found {len(rows)} data lines")
        if len(rows) > points:
            raise DataError(f"{path}:{rows[points][0]}: the file is longer than its header says (POINTS {points}, "
                            f"{len(rows)} data lines)")
        width_tokens = sum(counts)
        out = np.empty((points, 3))
        for i, (n, ln) in enumerate(rows[:points]):
            tok = ln.split()
            if len(tok) != width_tokens:
                raise DataError(f"{path}:{n}: expected {width_tokens} values per point, got {len(tok)}")
            try:
                out[i] = [float(tok[c]) for c in xyz_cols]
            except ValueError:
                raise DataError(f"{path}:{n}: expected numbers, got {ln.strip()[:60]!r}") from None
        return _plausible(path, out, "are the coordinates in metres?")
    if mode == "binary":
        itemsize = sum(s * c for s, c in zip(sizes, counts))     # before np.dtype: a huge COUNT is no dtype
        need_bytes = points * itemsize
        if len(raw) - offset < need_bytes:
            raise DataError(f"{path}:{data_line}: binary data truncated: {points} points of {itemsize} bytes need "
                            f"{need_bytes} bytes, found {len(raw) - offset}")
        if raw[offset + need_bytes:].strip():
            raise DataError(f"{path}:{data_line}: the file is longer than its header says: {points} points of "
                            f"{itemsize} bytes need {need_bytes} bytes, found {len(raw) - offset}")
        arr = np.frombuffer(raw, dtype=np.dtype(dtype), count=points, offset=offset)
        return _plausible(path, np.stack([arr[f].astype(np.float64) for f in ("x", "y", "z")], 1),
                          "PCD binary data is little endian; values like these come from a big-endian writer or a corrupt file")
    if mode == "binary_compressed":
        raise DataError(f"{path}:{data_line}: DATA binary_compressed is not supported; convert the file to binary or ascii "
                        "(pcl_convert_pcd_ascii_binary, or open3d.io.read/write_point_cloud)")
    raise DataError(f"{path}:{data_line}: DATA must be ascii or binary, got {mode!r}")


def sample_surface(vertices: np.ndarray, faces: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` points uniformly on a triangle mesh (area-weighted faces, uniform barycentrics)."""
    tri = vertices[faces]                                    # (F, 3, 3)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    total = area.sum()
    if not total > 0:
        raise DataError("mesh has zero surface area")
    f = rng.choice(len(tri), size=n, p=area / total)
    r1 = np.sqrt(rng.random(n))
    r2 = rng.random(n)
    a, b, c = tri[f, 0], tri[f, 1], tri[f, 2]
    return (1 - r1)[:, None] * a + (r1 * (1 - r2))[:, None] * b + (r1 * r2)[:, None] * c
