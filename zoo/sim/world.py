"""The simulated scene: a table plane, a top-down depth camera and one object at a time.

Camera maths (no PyBullet needed): :class:`SimCamera` is a pinhole camera looking straight down
at the table from ``z`` metres, with the conventions of the synthetic training data
(:class:`datamodules.planar.synthetic.Camera`): pixel ``(row, col)`` has its centre at
``x = col, y = row``; image x is world +x and image y (down) is world -y, so the camera frame
``(X right, Y down, Z forward)`` maps to world ``(x0 + X, y0 - Y, z - Z)``.
:func:`opengl_projection` turns the intrinsics into the OpenGL matrix PyBullet renders with and
:func:`linearise_depth` turns PyBullet's non-linear depth buffer back into metric z-depth.

Objects (:func:`resolve_object`): the aliases of :data:`ALIASES` (``mug``, ``duck``, ``teddy``,
``lego``, ``jenga``, ``cube``, ...) and any ``random_urdfs/NNN`` from ``pybullet_data``; any path
to a ``.urdf`` file; and ``synthetic/SHAPE[/INDEX]``: one of the shape families of
:mod:`datamodules.planar.synthetic` (box, cylinder, ellipse, l_shape, t_shape, stick,
ring_handle, arc, wire) with the generator's own parameter draws, exported as convex OBJ pieces
and a URDF in a temporary folder (:func:`write_synthetic_urdf`); and ``restaurant/CATEGORY[/INDEX]``:
the parametric meshes of the ten restaurant categories of :mod:`datamodules.objects` (bottle,
bowl, flask, fork, knife, mug, plate, spoon, teapot, vase), upright (:func:`write_restaurant_urdf`).

:class:`World` (PyBullet, DIRECT mode, headless) is deterministic: a fixed time step, fixed solver
iterations, deterministic overlapping pairs, and every :meth:`World.reset` starts a fresh
simulation, so the same calls give bit-identical states. :meth:`World.drop` settles an object and
keeps the settled scene in memory (PyBullet's ``saveState``, a :class:`SceneSnapshot`);
:meth:`World.restore` brings it back (``restoreState``: poses, velocities and the contact cache),
so every grasp on one pose starts from the same settled scene without rebuilding and settling it;
:meth:`World.kept` adds a body (the gripper, parked out of the scene) to that saved scene once, so
that no body is loaded or removed per attempt.
"""
from __future__ import annotations

import math
import re
import tempfile
import zlib
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from datamodules.geometry.shapes import EXTRA_SHAPES, SHAPES, draw_shape
from datamodules.objects import OBJECT_CLASSES, object_mesh
from zoo._optional import MissingDependency, import_optional
from zoo.errors import DataError

__all__ = [
    "ALIASES",
    "INSTALL_HINT",
    "ObjectSpec",
    "PhysicsParams",
    "SceneSnapshot",
    "SimCamera",
    "World",
    "linearise_depth",
    "opengl_projection",
    "require_pybullet",
    "resolve_object",
    "synthetic_pieces",
    "synthetic_shape",
    "write_obj",
    "write_synthetic_urdf",
    "restaurant_pieces",
    "write_restaurant_urdf",
]

INSTALL_HINT = 'pip install -e ".[sim]"'
TINY_RENDERER_OFFSET = (0.5, -0.5)  # (columns, rows) TinyRenderer draws off the OpenGL pixel centres

# name -> URDF path inside pybullet_data
ALIASES = {
    "mug": "objects/mug.urdf",
    "duck": "duck_vhacd.urdf",
    "teddy": "teddy_vhacd.urdf",
    "lego": "lego/lego.urdf",
    "jenga": "jenga/jenga.urdf",
    "cube": "cube_small.urdf",
    "sphere": "sphere_small.urdf",
    "block": "block.urdf",
    "domino": "domino/domino.urdf",
}


def require_pybullet():
    """Import and return ``pybullet`` (an optional extra), or raise ``ImportError`` with the fix."""
    try:
        pybullet = import_optional("pybullet")
        import_optional("pybullet_data")  # shipped with pybullet
    except MissingDependency as exc:
        raise ImportError(f"zoo.sim needs PyBullet, which cannot be loaded ({exc.reason}); "
                          f"install it with: {INSTALL_HINT}") from None
    return pybullet


# --------------------------------------------------------------------------------------------
# camera maths (pure)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SimCamera:
    """A pinhole depth camera looking straight down at the table (z = 0) from height ``z``.

    ``fx, fy, cx, cy`` in pixels (pixel centres at integer coordinates), ``x, y`` the camera's
    position over the table, ``near, far`` the clipping planes of the renderer (metres).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    z: float
    x: float = 0.0
    y: float = 0.0
    near: float = 0.05
    far: float = 2.0

    @classmethod
    def from_fov(cls, size: tuple[int, int], height: float, fov_metres: float, near: float = 0.05,
                 far: float = 2.0) -> "SimCamera":
        """The camera of :meth:`datamodules.planar.synthetic.Camera.from_fov`: an image of ``size``
        = (H, W) spanning ``fov_metres`` of table across its width, from ``height`` metres."""
        h, w = int(size[0]), int(size[1])
        f = w * float(height) / float(fov_metres)
        return cls(width=w, height=h, fx=f, fy=f, cx=(w - 1) / 2.0, cy=(h - 1) / 2.0, z=float(height),
                   near=float(near), far=float(far))

    def to_dict(self) -> dict:
        return asdict(self)

    def view_matrix(self) -> tuple:
        """Column-major 4x4 OpenGL view matrix: eye over ``(x, y)`` at ``z``, image up = world +y."""
        # camera axes in world: right = +x, up = +y, backward (OpenGL +z) = +z
        m = np.array([[1.0, 0.0, 0.0, -self.x],
                      [0.0, 1.0, 0.0, -self.y],
                      [0.0, 0.0, 1.0, -self.z],
                      [0.0, 0.0, 0.0, 1.0]])
        return tuple(m.T.ravel().tolist())

    def projection_matrix(self) -> tuple:
        """The OpenGL projection that makes PyBullet's TinyRenderer draw a point where the pinhole model
        puts it: TinyRenderer rasterises with a half-pixel offset from OpenGL's pixel centres (a
        point lands ``+0.5`` column and ``-0.5`` row off, measured with a thin plate, see
        ``tests/test_sim.py``), so the principal point handed to :func:`opengl_projection` is
        moved by :data:`TINY_RENDERER_OFFSET` the other way."""
        du, dv = TINY_RENDERER_OFFSET
        return opengl_projection(self.fx, self.fy, self.cx - du, self.cy - dv, self.width, self.height,
                                 self.near, self.far)


def opengl_projection(fx: float, fy: float, cx: float, cy: float, width: int, height: int,
                      near: float, far: float) -> tuple:
    """Pinhole intrinsics -> column-major OpenGL projection matrix (16 floats).

    With pixel centres at integer coordinates, pixel ``u`` covers NDC ``2 (u + 0.5) / W - 1``
    (and rows go down while NDC y goes up), so ``P00 = 2 fx / W``, ``P02 = 1 - 2 (cx + 0.5) / W``,
    ``P11 = 2 fy / H``, ``P12 = 2 (cy + 0.5) / H - 1`` (sign for OpenGL's y up, z backwards:
    ``y_ndc = 1 - 2 (v + 0.5) / H``), and the usual depth rows
    ``P22 = -(f + n) / (f - n)``, ``P23 = -2 f n / (f - n)``, ``P32 = -1``.
    """
    if not (0 < near < far):
        raise ValueError(f"need 0 < near < far, got near={near}, far={far}")
    p = np.zeros((4, 4))
    p[0, 0] = 2.0 * fx / width
    p[0, 2] = 1.0 - 2.0 * (cx + 0.5) / width
    p[1, 1] = 2.0 * fy / height
    p[1, 2] = 2.0 * (cy + 0.5) / height - 1.0
    p[2, 2] = -(far + near) / (far - near)
    p[2, 3] = -2.0 * far * near / (far - near)
    p[3, 2] = -1.0
    return tuple(p.T.ravel().tolist())


def linearise_depth(buffer: np.ndarray, near: float, far: float) -> np.ndarray:
    """OpenGL depth-buffer values ``d`` in [0, 1] -> metric z-depth (distance along the optical axis).

    The perspective divide stores ``z_ndc = 2 d - 1 = (f + n)/(f - n) - 2 f n / ((f - n) Z)``;
    solved for Z: ``Z = f n / (f - (f - n) d)`` (``d = 0`` -> near, ``d = 1`` -> far). Pixels at
    the far plane (nothing hit) come back as 0, the "no depth" value of the training data.
    """
    d = np.asarray(buffer, dtype=np.float64)
    z = far * near / (far - (far - near) * d)
    return np.where(d >= 1.0 - 1e-7, 0.0, z)


# --------------------------------------------------------------------------------------------
# synthetic shapes as meshes (pure numpy + scipy)
# --------------------------------------------------------------------------------------------
def _ring(rx: float, ry: float, n: int, z: float, ox: float = 0.0, oy: float = 0.0) -> np.ndarray:
    t = np.arange(n) * (2 * math.pi / n)
    return np.stack([ox + rx * np.cos(t), oy + ry * np.sin(t), np.full(n, z)], -1)


def _box(x0: float, x1: float, y0: float, y1: float, z0: float, z1: float) -> np.ndarray:
    return np.array([[x, y, z] for x in (x0, x1) for y in (y0, y1) for z in (z0, z1)], np.float64)


def _lying_cylinder(x0: float, x1: float, r: float, n: int = 20) -> np.ndarray:
    t = np.arange(n) * (2 * math.pi / n)
    yz = np.stack([r * np.cos(t), r + r * np.sin(t)], -1)
    return np.concatenate([np.c_[np.full(n, x), yz] for x in (x0, x1)])


def synthetic_shape(shape: str, index: int = 0, min_part: float = 0.006):
    """The :func:`datamodules.planar.shapes.draw_shape` object of ``synthetic/SHAPE/INDEX`` and the
    random stream after its draws, ``(shape, rng)``: its dimensions come from a generator seeded with
    ``(index, crc32(shape))``; the stream goes on to draw the shape's ground-truth grasp positions
    (:mod:`zoo.sim.false_positives`). An unknown shape is a ``DataError``."""
    if shape not in SHAPES + EXTRA_SHAPES:
        raise DataError(f"synthetic object: unknown shape {shape!r}; known: {', '.join(SHAPES + EXTRA_SHAPES)}")
    rng = np.random.default_rng([int(index), zlib.crc32(shape.encode())])
    return draw_shape(shape, rng, min_part), rng


def synthetic_pieces(shape: str, index: int = 0, min_part: float = 0.006) -> list[np.ndarray]:
    """Convex pieces (each a point set whose hull is the piece) of synthetic shape ``shape``.

    The dimensions are the draws of :func:`datamodules.planar.shapes.draw_shape` from a
    generator seeded with ``(index, crc32(shape))``, so ``synthetic/box/3`` is always the same box;
    the local frame is the generator's (u along the main axis = x, v = y, table at z = 0). Pieces
    of non-convex shapes (L, T, the mug's ring, the arc) are unions of convex parts, as PyBullet
    collides each mesh by its convex hull.
    """
    s, _ = synthetic_shape(shape, index, min_part)
    if shape == "box":
        return [_box(-s.L / 2, s.L / 2, -s.Wd / 2, s.Wd / 2, 0.0, s.top)]
    if shape == "wire":
        return [_box(-s.L / 2, s.L / 2, -s.d / 2, s.d / 2, 0.0, s.top)]
    if shape == "cylinder":
        if s.standing:
            return [np.concatenate([_ring(s.R, s.R, 32, 0.0), _ring(s.R, s.R, 32, s.top)])]
        return [_lying_cylinder(-s.L / 2, s.L / 2, s.r)]
    if shape == "stick":
        return [_lying_cylinder(-s.L / 2, s.L / 2, s.d / 2)]
    if shape == "ellipse":  # a dome: height top * (0.6 + 0.4 sqrt(1 - rho^2)) - a convex solid
        rings = [_ring(s.a, s.b, 32, 0.0)]
        for rho in (1.0, 0.9, 0.75, 0.55, 0.3):
            rings.append(_ring(s.a * rho, s.b * rho, 32, s.top * (0.6 + 0.4 * math.sqrt(1 - rho * rho))))
        rings.append(np.array([[0.0, 0.0, s.top]]))
        return [np.concatenate(rings)]
    if shape == "l_shape":
        ou, ov = s.ou, s.ov
        return [_box(-ou, s.L1 - ou, -ov, s.tA - ov, 0.0, s.top), _box(-ou, s.tB - ou, -ov, s.L2 - ov, 0.0, s.top)]
    if shape == "t_shape":
        ov = s.ov  # q = v + ov
        bar = _box(-s.Lb / 2, s.Lb / 2, -s.tb / 2 - ov, s.tb / 2 - ov, 0.0, s.top)
        stem = _box(-s.ts / 2, s.ts / 2, -s.tb / 2 - s.Ls - ov, -ov, 0.0, s.top)
        return [bar, stem]
    if shape == "ring_handle":  # bottom disk, wall in 12 annular sectors, handle bar along +u
        pieces = [np.concatenate([_ring(s.R, s.R, 32, 0.0), _ring(s.R, s.R, 32, s.bottom)])]
        k = 12
        for i in range(k):
            t = np.linspace(i, i + 1, 3) * (2 * math.pi / k)
            pts = [[r * math.cos(a), r * math.sin(a), z] for r in (s.R - s.t, s.R) for a in t for z in (0.0, s.top)]
            pieces.append(np.array(pts))
        pieces.append(_box(s.R - s.t / 2, s.R + s.p, -s.th / 2, s.th / 2, 0.0, s.hh))
        return pieces
    if shape == "arc":  # a bent tube: 8 segments of its centre-line circle
        r, k = s.t / 2, 8
        beta = np.arange(12) * (2 * math.pi / 12)
        pieces = []
        for i in range(k):
            psi = -s.phi / 2 + np.array([i, i + 1]) * (s.phi / k)
            pts = [[(s.Rc + r * math.cos(b)) * math.cos(a) - s.xm, (s.Rc + r * math.cos(b)) * math.sin(a), r + r * math.sin(b)]
                   for a in psi for b in beta]
            pieces.append(np.array(pts))
        return pieces
    raise DataError(f"synthetic object: no mesh export for shape {shape!r}")  # pragma: no cover


def restaurant_pieces(category: str, index: int = 0) -> list[np.ndarray]:
    """Convex pieces of ``restaurant/CATEGORY/INDEX``: a mesh of one of the restaurant categories of
    :mod:`datamodules.objects` (bottle, bowl, flask, fork, knife, mug, plate, spoon, teapot, vase)
    with its own dimension draws from a generator seeded with ``(index, crc32(category))``, standing
    upright (z up, base at z = 0). Each connected part of the mesh (a mug's body and handle, a
    fork's handle and tines, a teapot's body, spout, handle and knob) becomes the convex hull of its
    vertices: a solid of its outline (a bowl or a mug is filled to its rim), as PyBullet collides a
    moving mesh by its convex hull; the camera sees the same pieces.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    if category not in OBJECT_CLASSES:
        raise DataError(f"restaurant object: unknown category {category!r}; known: {', '.join(OBJECT_CLASSES)}")
    v, f = object_mesh(category, np.random.default_rng([int(index), zlib.crc32(category.encode())]))
    v = v - [0.0, 0.0, v[:, 2].min()]
    edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(len(v), len(v)))
    n, label = connected_components(graph, directed=False)
    used = np.zeros(len(v), bool)
    used[f.ravel()] = True
    pieces = []
    for k in range(n):
        pts = np.unique(np.round(v[(label == k) & used], 9), axis=0)
        if len(pts) >= 4 and np.linalg.matrix_rank(pts - pts.mean(0), tol=1e-7) == 3:
            pieces.append(pts)
    return pieces


def _hull(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Convex hull -> ``(vertices, triangles with outward winding, volume)``."""
    from scipy.spatial import ConvexHull

    h = ConvexHull(points)
    used = np.unique(h.simplices)
    remap = np.full(len(points), -1)
    remap[used] = np.arange(len(used))
    v = points[used]
    tri = remap[h.simplices]
    a, b, c = v[tri[:, 0]], v[tri[:, 1]], v[tri[:, 2]]
    outward = np.einsum("ij,ij->i", np.cross(b - a, c - a), a - v.mean(0)) >= 0
    tri = np.where(outward[:, None], tri, tri[:, ::-1])
    return v, tri, float(h.volume)


def write_obj(path: Path, vertices: np.ndarray, triangles: np.ndarray) -> None:
    """A Wavefront OBJ: ``v x y z`` lines and 1-based ``f i j k`` lines."""
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in vertices]
    lines += [f"f {i + 1} {j + 1} {k + 1}" for i, j, k in triangles]
    Path(path).write_text("\n".join(lines) + "\n")


def write_synthetic_urdf(shape: str, index: int, out_dir: Path, density: float = 400.0,
                         friction: float = 1.0) -> Path:
    """Export ``synthetic/shape/index`` as OBJ pieces + a URDF in ``out_dir``; returns the URDF path.

    Mass = ``density`` x the summed piece volumes (400 kg/m^3, a light wood or plastic), clipped to
    [0.02, 0.5] kg; PyBullet derives the inertia from the collision shapes.
    """
    return _write_pieces_urdf(f"synthetic_{shape}_{int(index)}", synthetic_pieces(shape, index), out_dir, density, friction)


def write_restaurant_urdf(category: str, index: int, out_dir: Path, density: float = 400.0,
                          friction: float = 1.0) -> Path:
    """Export ``restaurant/category/index`` (:func:`restaurant_pieces`) as OBJ pieces + a URDF, as
    :func:`write_synthetic_urdf` does; returns the URDF path."""
    return _write_pieces_urdf(f"restaurant_{category}_{int(index)}", restaurant_pieces(category, index), out_dir,
                              density, friction)


def _write_pieces_urdf(stem: str, pieces, out_dir: Path, density: float, friction: float) -> Path:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    elems, volume = [], 0.0
    for k, pts in enumerate(pieces):
        v, tri, vol = _hull(pts)
        volume += vol
        mesh = f"{stem}_{k}.obj"
        write_obj(out_dir / mesh, v, tri)
        geom = f'<geometry><mesh filename="{mesh}" scale="1 1 1"/></geometry>'
        elems.append(f'    <visual><origin xyz="0 0 0"/>{geom}<material name="m"><color rgba="0.8 0.5 0.2 1"/></material></visual>')
        elems.append(f'    <collision><origin xyz="0 0 0"/>{geom}</collision>')
    mass = float(np.clip(density * volume, 0.02, 0.5))
    urdf = (f'<?xml version="1.0"?>\n<robot name="{stem}">\n  <link name="base">\n'
            f'    <contact><lateral_friction value="{friction}"/></contact>\n'
            f'    <inertial><origin xyz="0 0 0"/><mass value="{mass:.4f}"/>'
            f'<inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>\n'
            + "\n".join(elems) + "\n  </link>\n</robot>\n")
    path = out_dir / f"{stem}.urdf"
    path.write_text(urdf)
    return path


# --------------------------------------------------------------------------------------------
# objects
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ObjectSpec:
    """A resolved object: its ``name`` as given and the URDF file to load."""

    name: str
    urdf: Path
    source: str  # "pybullet_data" | "file" | "synthetic" | "restaurant"


def _pybullet_data_dir() -> Path:
    require_pybullet()
    import pybullet_data

    return Path(pybullet_data.getDataPath())


_RANDOM = re.compile(r"random_urdfs/(\d{3,4})(?:/\1\.urdf)?")
_SYNTH = re.compile(r"synthetic/([a-z_]+)(?:/(\d+))?")
_REST = re.compile(r"restaurant/([a-z_]+)(?:/(\d+))?")


def resolve_object(name: str, cache_dir: Path | None = None) -> ObjectSpec:
    """Object name -> :class:`ObjectSpec`; a missing URDF is a ``DataError`` naming the path.

    ``name`` is an alias (:data:`ALIASES`), ``random_urdfs/NNN`` (``pybullet_data``), a path to a
    ``.urdf`` file (absolute, relative to the working directory, or inside ``pybullet_data``) or
    ``synthetic/SHAPE[/INDEX]`` or ``restaurant/CATEGORY[/INDEX]`` (written to ``cache_dir``, a
    temporary folder by default).
    """
    name = str(name).strip()
    m = _SYNTH.fullmatch(name)
    if m:
        folder = Path(cache_dir) if cache_dir is not None else Path(tempfile.mkdtemp(prefix="graspzoo-sim-"))
        return ObjectSpec(name, write_synthetic_urdf(m.group(1), int(m.group(2) or 0), folder), "synthetic")
    m = _REST.fullmatch(name)
    if m:
        folder = Path(cache_dir) if cache_dir is not None else Path(tempfile.mkdtemp(prefix="graspzoo-sim-"))
        return ObjectSpec(name, write_restaurant_urdf(m.group(1), int(m.group(2) or 0), folder), "restaurant")
    if name in ALIASES:
        path, source = _pybullet_data_dir() / ALIASES[name], "pybullet_data"
    elif _RANDOM.fullmatch(name):
        num = _RANDOM.fullmatch(name).group(1)
        path, source = _pybullet_data_dir() / "random_urdfs" / num / f"{num}.urdf", "pybullet_data"
    elif name.endswith(".urdf"):
        path, source = Path(name).expanduser(), "file"
        if not path.is_absolute() and not path.is_file():
            inside = _pybullet_data_dir() / name
            path, source = (inside, "pybullet_data") if inside.is_file() else (path.resolve(), "file")
    else:
        raise DataError(f"object {name!r}: not a known object; expected one of {', '.join(ALIASES)}, "
                        f"random_urdfs/NNN, synthetic/SHAPE[/INDEX], restaurant/CATEGORY[/INDEX] or a path to a .urdf file")
    if not path.is_file():
        raise DataError(f"object {name!r}: URDF not found: {path}")
    return ObjectSpec(name, path, source)


# --------------------------------------------------------------------------------------------
# the PyBullet world
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PhysicsParams:
    """Simulation settings (defaults: PyBullet's 240 Hz step, 100 solver iterations for stiff grasps).

    ``settle_steps`` lets a dropped object come to rest (0.5 s); ``drop_clearance`` is the gap
    between the table and the object's lowest point when it is placed; ``friction`` the lateral
    friction of the table; ``table_rgba`` its plain colour in the camera's RGB image (``None``:
    the checkered texture of PyBullet's sample plane, whose tile edges a network trained on real
    tables reads as object edges).
    """

    time_step: float = 1.0 / 240.0
    solver_iterations: int = 100
    gravity: float = 9.81
    settle_steps: int = 120
    drop_clearance: float = 0.002
    friction: float = 1.0
    table_rgba: tuple | None = (0.9, 0.9, 0.9, 1.0)


@dataclass(frozen=True)
class SceneSnapshot:
    """A settled scene kept in memory by :meth:`World.drop`: the object ``spec`` dropped at ``(x, y,
    yaw)``, PyBullet's saved ``state`` of the scene, the object's body id and its settled
    ``position`` / ``orientation``. Valid until the next :meth:`World.drop` or :meth:`World.reset`
    of the same world. ``drop_orientation``, ``clearance`` and ``max_settle_steps`` are the drop's
    options (``None``: the defaults, see :meth:`World.drop`), kept so that a rebuild repeats it;
    ``settle_steps`` the steps settled and ``speed`` the object's ``(linear, angular)`` speed at the end.
    """

    spec: ObjectSpec
    x: float
    y: float
    yaw: float
    state: int
    object_id: int
    position: tuple
    orientation: tuple
    drop_orientation: tuple | None = None
    clearance: float | None = None
    max_settle_steps: int | None = None
    settle_steps: int = 0
    speed: tuple = ()


class World:
    """A headless PyBullet world: table plane, one object, the depth camera.

    Args:
        camera: the :class:`SimCamera`.
        physics: :class:`PhysicsParams`.
    """

    def __init__(self, camera: SimCamera, physics: PhysicsParams | None = None):
        pybullet = require_pybullet()
        from pybullet_utils import bullet_client

        self.pb = pybullet
        self.p = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
        self.client = self.p._client  # for pybullet's module functions in the hot loops (physicsClientId)
        self.camera = camera
        self.physics = physics or PhysicsParams()
        self.data_dir = _pybullet_data_dir()
        self.object_id: int | None = None
        self.plane_id: int | None = None
        self._state: int | None = None  # the saved state of the last drop()
        self._snapshot: SceneSnapshot | None = None
        self._kept = None                 # kept(): the body parked in the saved scene, and that scene
        self._kept_state: int | None = None
        self._view = camera.view_matrix()
        self._proj = camera.projection_matrix()

    def reset(self) -> None:
        """A fresh simulation holding only the table."""
        p, ph = self.p, self.physics
        if self._state is not None:
            p.removeState(self._state)
            self._state, self._snapshot = None, None
        if self._kept_state is not None:
            p.removeState(self._kept_state)
        self._kept, self._kept_state = None, None
        p.resetSimulation()
        p.setPhysicsEngineParameter(fixedTimeStep=ph.time_step, numSolverIterations=int(ph.solver_iterations),
                                    numSubSteps=0, deterministicOverlappingPairs=1)
        p.setGravity(0, 0, -ph.gravity)
        self.plane_id = p.loadURDF(str(self.data_dir / "plane.urdf"), useFixedBase=True)
        p.changeDynamics(self.plane_id, -1, lateralFriction=ph.friction)
        if ph.table_rgba is not None:
            p.changeVisualShape(self.plane_id, -1, textureUniqueId=-1, rgbaColor=[float(c) for c in ph.table_rgba])
        self.object_id = None

    def add_object(self, spec: ObjectSpec, x: float, y: float, yaw: float, orientation=None,
                   clearance: float | None = None) -> int:
        """Place ``spec`` with its bounding-box centre over ``(x, y)``, turned by ``yaw`` (or in the full
        ``orientation``, an ``(x, y, z, w)`` quaternion, where given), its lowest point ``clearance``
        above the table (``None``: :attr:`PhysicsParams.drop_clearance`)."""
        p = self.p
        orn = p.getQuaternionFromEuler([0.0, 0.0, float(yaw)]) if orientation is None else \
            [float(v) for v in orientation]
        gap = self.physics.drop_clearance if clearance is None else float(clearance)
        try:
            body = p.loadURDF(str(spec.urdf), [0.0, 0.0, 0.5], orn)
        except self.pb.error as exc:
            raise DataError(f"object {spec.name!r}: PyBullet could not load {spec.urdf}: {exc}") from None
        lo, hi = (np.array(v) for v in p.getAABB(body))
        pos, _ = p.getBasePositionAndOrientation(body)
        shift = np.array([x - (lo[0] + hi[0]) / 2, y - (lo[1] + hi[1]) / 2, gap - lo[2]])
        p.resetBasePositionAndOrientation(body, (np.array(pos) + shift).tolist(), orn)
        self.object_id = body
        return body

    def drop(self, spec: ObjectSpec, x: float, y: float, yaw: float = 0.0, orientation=None,
             clearance: float | None = None, max_settle_steps: int | None = None) -> SceneSnapshot:
        """A fresh scene with ``spec`` placed (:meth:`add_object`) and settled, saved in memory: the
        :class:`SceneSnapshot` that :meth:`restore` brings back before each grasp on this pose.

        ``orientation`` (an ``(x, y, z, w)`` quaternion) replaces ``yaw``; ``clearance`` the
        table gap of :attr:`PhysicsParams.drop_clearance`. The object settles for
        :attr:`PhysicsParams.settle_steps`; with ``max_settle_steps`` it settles on, in chunks of
        24 steps, until it rests (below 1 mm/s and 0.01 rad/s) or ``max_settle_steps`` have run."""
        if orientation is not None:
            orientation = tuple(float(v) for v in orientation)
        self.reset()
        steps, speed = self.place_and_settle(spec, x, y, yaw, orientation, clearance, max_settle_steps)
        self._state = self.p.saveState()
        pos, orn = self.p.getBasePositionAndOrientation(self.object_id)
        self._snapshot = SceneSnapshot(spec, float(x), float(y), float(yaw), self._state, self.object_id, tuple(pos),
                                       tuple(orn), orientation, None if clearance is None else float(clearance),
                                       None if max_settle_steps is None else int(max_settle_steps), steps, speed)
        return self._snapshot

    def place_and_settle(self, spec: ObjectSpec, x: float, y: float, yaw: float = 0.0, orientation=None,
                         clearance: float | None = None, max_settle_steps: int | None = None) -> tuple[int, tuple]:
        """:meth:`add_object` and the settling of :meth:`drop` (no reset, nothing saved); returns
        ``(steps settled, (linear, angular) speed at the end)``."""
        body = self.add_object(spec, x, y, yaw, orientation, clearance)
        if max_settle_steps is None:
            self.settle()
            steps = int(self.physics.settle_steps)
        else:
            steps, chunk, limit = 0, 24, int(max_settle_steps)
            while steps < limit:
                self.step(chunk)
                steps += chunk
                lin, ang = self._speed(body)
                if steps >= self.physics.settle_steps and lin < 1e-3 and ang < 1e-2:
                    break
        lin, ang = self._speed(body)
        return steps, (lin, ang)

    def _speed(self, body: int) -> tuple[float, float]:
        v, w = self.p.getBaseVelocity(body)
        return float(np.linalg.norm(v)), float(np.linalg.norm(w))

    def restore(self, snapshot: SceneSnapshot) -> None:
        """Bring back the settled scene of ``snapshot`` (PyBullet's ``restoreState``); the bodies added
        since (a gripper) must have been removed. A snapshot of an earlier drop is a ``ValueError``."""
        if snapshot is not self._snapshot or self._state is None:
            raise ValueError("this snapshot's scene is gone: restore only the snapshot of the world's last drop()")
        self.p.restoreState(snapshot.state if self._kept_state is None else self._kept_state)
        self.object_id = snapshot.object_id

    def kept(self, make):
        """The body kept in the settled scene of the last :meth:`drop`, made by ``make()`` on the first call
        (e.g. a gripper, parked out of the scene: it must touch nothing and be seen by no camera).

        Call it right after :meth:`restore` (nothing stepped since): the first call saves the scene again
        with the new body in it, so that every later :meth:`restore` brings back the settled scene with
        the body where ``make`` left it, and no body need be loaded or removed per attempt. Returns
        what ``make`` returned; the next :meth:`drop` or :meth:`reset` drops it."""
        if self._state is None:
            raise ValueError("kept(): no settled scene; drop() an object first")
        if self._kept is None:
            self._kept = make()
            self._kept_state = self.p.saveState()
        return self._kept

    def step(self, n: int = 1) -> None:
        pb, client = self.pb, self.client
        for _ in range(int(n)):
            pb.stepSimulation(physicsClientId=client)

    def settle(self) -> None:
        self.step(self.physics.settle_steps)

    def object_pose(self) -> tuple[np.ndarray, np.ndarray]:
        pos, orn = self.p.getBasePositionAndOrientation(self.object_id)
        return np.array(pos), np.array(orn)

    def object_bottom(self) -> float:
        """Lowest point of the object's bounding box (metres above the table)."""
        return float(self.p.getAABB(self.object_id)[0][2])

    def render(self) -> tuple[np.ndarray, np.ndarray]:
        """``(depth, rgb)``: float32 (H, W) metric z-depth (0 where nothing was hit), uint8 (H, W, 3)."""
        cam = self.camera
        _, _, rgba, buf, _ = self.p.getCameraImage(cam.width, cam.height, self._view, self._proj,
                                                   renderer=self.pb.ER_TINY_RENDERER,
                                                   flags=self.pb.ER_NO_SEGMENTATION_MASK)
        buf = np.asarray(buf, np.float64).reshape(cam.height, cam.width)
        rgb = np.asarray(rgba, np.uint8).reshape(cam.height, cam.width, 4)[..., :3]
        return linearise_depth(buf, cam.near, cam.far).astype(np.float32), np.ascontiguousarray(rgb)

    def close(self) -> None:
        try:
            self.p.disconnect()
        except Exception:  # already gone
            pass

    def __enter__(self) -> "World":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
