"""Object point-cloud datasets of the orthographic thread: ModelNet10, the restaurant objects, synthetic.

The item contract is documented in :mod:`datamodules.objects`; the file readers are in
:mod:`datamodules.objects.readers`, the splits in :mod:`datamodules.objects.splits`.
"""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from datamodules.objects.readers import read_off, read_pcd, sample_surface
from zoo.errors import ConfigError, DataError

__all__ = ["OBJECT_CLASSES", "ObjectDataset", "ModelNet10Dataset", "RestaurantDataset", "SyntheticObjectDataset",
           "object_mesh", "visible_points"]

OBJECT_CLASSES = ("bottle", "bowl", "flask", "fork", "knife", "mug", "plate", "spoon", "teapot", "vase")


# -- datasets -------------------------------------------------------------------------------------------
class ObjectDataset:
    """Base: ``classes``, ``labels`` (n,), ``instance_ids`` (n,), ``paths`` (n,) and ``item(i)``."""

    classes: list[str]
    labels: np.ndarray
    instance_ids: list[str]
    paths: list[str]

    def __init__(self):
        self.skipped: list[tuple[str, str]] = []

    def __len__(self) -> int:
        return len(self.labels)

    def item(self, i: int) -> dict:
        raise NotImplementedError

    def __getitem__(self, i: int) -> dict:
        if not 0 <= i < len(self):
            raise IndexError(i)
        return self.item(i)

    def load(self, on_error: str = "skip", progress: bool = False) -> tuple[list[dict], np.ndarray]:
        """Every item: ``(items, kept indices)``; bad ones skipped and counted in ``self.skipped``."""
        if on_error not in ("skip", "raise"):
            raise ConfigError("on_error", f"must be skip or raise, got {on_error!r}")
        items, kept = [], []
        self.skipped = []
        it = range(len(self))
        if progress:
            from rich.progress import track

            it = track(it, description=f"loading {type(self).__name__}", transient=True)
        for i in it:
            try:
                items.append(self.item(i))
                kept.append(i)
            except DataError as exc:
                if on_error == "raise":
                    raise
                self.skipped.append((self.paths[i], str(exc)))
        if self.skipped:
            warnings.warn(f"{type(self).__name__}: skipped {len(self.skipped)} bad file(s), first: {self.skipped[0][1]}",
                          stacklevel=2)
        return items, np.asarray(kept, dtype=np.int64)

    def fixed_split(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The dataset's own ``(train, test)`` indices, or ``None`` when it has none."""
        return None


def _check_n_points(n_points, key: str, allow_none: bool = False):
    if n_points is None and allow_none:
        return None
    if isinstance(n_points, bool) or not isinstance(n_points, (int, np.integer)) or int(n_points) < 2:
        raise ConfigError(key, f"must be an integer >= 2, got {n_points!r}")
    return int(n_points)


class ModelNet10Dataset(ObjectDataset):
    """ModelNet10 meshes as sampled point clouds (``<root>/<class>/{train,test}/<class>_NNNN.off``).

    Args:
        root: dataset folder.
        n_points: points sampled per mesh (2048, the usual ModelNet point-cloud size).
        seed: sampling seed (item ``i`` uses ``default_rng([seed, i])``, so an item never changes).
        subsets: which of ``train`` / ``test`` to include.
        classes: restrict to these classes (default: every class folder found).
        max_per_class: keep at most this many files per class and subset (for quick runs).
    """

    def __init__(self, root: str | Path, n_points: int = 2048, seed: int = 0, subsets=("train", "test"),
                 classes=None, max_per_class: int | None = None):
        super().__init__()
        self.root = Path(root)
        if not self.root.is_dir():
            raise ConfigError("objects.root", f"ModelNet10 folder not found: {self.root}")
        self.n_points = _check_n_points(n_points, "objects.n_points")
        self.seed = int(seed)
        found = sorted(d.name for d in self.root.iterdir() if d.is_dir() and any((d / s).is_dir() for s in ("train", "test")))
        if classes is not None:
            missing = [c for c in classes if c not in found]
            if missing:
                raise ConfigError("objects.classes", f"not in {self.root}: {missing}; found {found}")
            found = list(classes)
        if not found:
            raise ConfigError("objects.root", f"no <class>/train or <class>/test folders in {self.root}")
        self.classes = found
        paths, labels, subset = [], [], []
        for c, name in enumerate(self.classes):
            for s in subsets:
                files = sorted((self.root / name / s).glob("*.off"))
                if max_per_class is not None:
                    files = files[: int(max_per_class)]
                paths += [str(f) for f in files]
                labels += [c] * len(files)
                subset += [s] * len(files)
        if not paths:
            raise ConfigError("objects.root", f"no .off files under {self.root}")
        self.paths, self.labels, self.subset = paths, np.asarray(labels, dtype=np.int64), subset
        self.instance_ids = [Path(p).stem for p in paths]

    def item(self, i: int) -> dict:
        v, f = read_off(self.paths[i])
        if len(f) == 0:
            raise DataError(f"{self.paths[i]}: mesh has no faces")
        try:
            pts = sample_surface(v, f, self.n_points, np.random.default_rng([self.seed, i]))
        except DataError as exc:
            raise DataError(f"{self.paths[i]}: {exc}") from None
        return {"points": pts.astype(np.float32), "label": int(self.labels[i]), "instance_id": self.instance_ids[i],
                "path": self.paths[i]}

    def fixed_split(self):
        s = np.asarray(self.subset)
        return np.flatnonzero(s == "train"), np.flatnonzero(s == "test")


class RestaurantDataset(ObjectDataset):
    """The restaurant object dataset (``<root>/<Category>/…/*.pcd``); see the module docstring.

    Args:
        root: dataset folder (one sub-folder per category; the published set has 10).
        n_points: subsample each cloud to at most this many points (seeded; ``None`` keeps all).
        seed: subsampling seed.
    """

    def __init__(self, root: str | Path, n_points: int | None = None, seed: int = 0):
        super().__init__()
        self.root = Path(root)
        if not self.root.is_dir():
            raise ConfigError("objects.root", f"restaurant object folder not found: {self.root}")
        self.n_points = _check_n_points(n_points, "objects.n_points", allow_none=True)
        self.seed = int(seed)
        cats = sorted(d.name for d in self.root.iterdir() if d.is_dir() and any(d.rglob("*.pcd")))
        if not cats:
            raise ConfigError("objects.root", f"no <Category>/.../*.pcd files under {self.root}")
        self.classes = cats
        paths, labels, inst = [], [], []
        for c, name in enumerate(cats):
            for f in sorted((self.root / name).rglob("*.pcd")):
                rel = f.relative_to(self.root / name)
                paths.append(str(f))
                labels.append(c)
                inst.append(f"{name}/{rel.parts[0]}" if len(rel.parts) > 1 else f"{name}/{f.stem}")
        self.paths, self.labels, self.instance_ids = paths, np.asarray(labels, dtype=np.int64), inst
        self.dropped_points = 0          # NaN / inf rows removed from the clouds loaded so far

    def item(self, i: int) -> dict:
        pts = read_pcd(self.paths[i])
        ok = np.isfinite(pts).all(1)
        self.dropped_points += int((~ok).sum())
        pts = pts[ok]
        if len(pts) < 2:
            raise DataError(f"{self.paths[i]}: fewer than 2 finite points")
        if self.n_points is not None and len(pts) > self.n_points:
            pts = pts[np.random.default_rng([self.seed, i]).choice(len(pts), self.n_points, replace=False)]
        return {"points": pts.astype(np.float32), "label": int(self.labels[i]), "instance_id": self.instance_ids[i],
                "path": self.paths[i]}


# -- synthetic objects ------------------------------------------------------------------------------------
def _grid_mesh(xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A ``(nu, nv, 3)`` grid of points -> triangles of its quads."""
    nu, nv = xyz.shape[:2]
    i, j = np.meshgrid(np.arange(nu - 1), np.arange(nv - 1), indexing="ij")
    a = (i * nv + j).ravel()
    b, c, d = a + nv, a + nv + 1, a + 1
    return xyz.reshape(-1, 3), np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def _revolve(r, z, segments: int = 32):
    """Surface of revolution about z of the profile ``(r_i, z_i)``."""
    t = np.linspace(0, 2 * np.pi, segments + 1)
    r, z = np.asarray(r, float), np.asarray(z, float)
    xyz = np.stack([r[:, None] * np.cos(t), r[:, None] * np.sin(t), np.broadcast_to(z[:, None], (len(r), len(t)))], -1)
    return _grid_mesh(xyz)


def _box(size, centre=(0.0, 0.0, 0.0)):
    s = np.asarray(size, float) / 2
    v = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float) * s + np.asarray(centre, float)
    f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return v, f


def _ellipsoid(radii, centre=(0.0, 0.0, 0.0), n: int = 16):
    th, ph = np.meshgrid(np.linspace(0, np.pi, n), np.linspace(0, 2 * np.pi, 2 * n), indexing="ij")
    xyz = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1) * np.asarray(radii) + np.asarray(centre)
    return _grid_mesh(xyz)


def _torus_arc(R, r, arc, centre=(0.0, 0.0, 0.0), start: float = 0.0, n: int = 16):
    """Part of a torus in the xz-plane (a handle): ring radius ``R``, tube ``r``, angles ``start..start+arc``."""
    a, b = np.meshgrid(np.linspace(start, start + arc, n), np.linspace(0, 2 * np.pi, n), indexing="ij")
    ring = np.stack([np.cos(a), np.zeros_like(a), np.sin(a)], -1)
    xyz = ring * (R + r * np.cos(b))[..., None] + np.stack([np.zeros_like(b), r * np.sin(b), np.zeros_like(b)], -1)
    return _grid_mesh(xyz + np.asarray(centre))


def _tube(p0, p1, r0, r1, n: int = 16):
    """A truncated cone from ``p0`` (radius ``r0``) to ``p1`` (radius ``r1``)."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    axis = (p1 - p0) / np.linalg.norm(p1 - p0)
    ref = np.array([1.0, 0, 0]) if abs(axis[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = np.cross(axis, ref)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    t = np.linspace(0, 2 * np.pi, n + 1)
    ring = np.cos(t)[:, None] * e1 + np.sin(t)[:, None] * e2
    xyz = np.stack([p0 + r0 * ring, p1 + r1 * ring])
    return _grid_mesh(xyz)


def _merge(*parts):
    verts, faces, off = [], [], 0
    for v, f in parts:
        verts.append(v)
        faces.append(f + off)
        off += len(v)
    return np.concatenate(verts), np.concatenate(faces)


def _shape(name: str, rng: np.random.Generator):
    """A random instance of the parametric class ``name``: ``(vertices, faces)`` in metres, z up."""
    u = lambda lo, hi: float(rng.uniform(lo, hi))  # noqa: E731
    if name == "bottle":
        rb, h, rn = u(0.03, 0.045), u(0.18, 0.3), u(0.01, 0.016)
        hb = h * u(0.55, 0.7)
        return _revolve([0, rb, rb, rn, rn, 0], [0, 0, hb, hb + h * u(0.08, 0.15), h, h])
    if name == "bowl":
        R, depth, t = u(0.06, 0.1), u(0.45, 0.8), 0.004
        th = np.linspace(0, np.arccos(1 - depth), 10)
        r_out, z_out = R * np.sin(th), R * (1 - np.cos(th))
        r_in, z_in = (R - t) * np.sin(th[::-1]), t + (R - t) * (1 - np.cos(th[::-1]))
        return _revolve(np.r_[r_out, r_in], np.r_[z_out, z_in])
    if name == "flask":
        rb, h, rn = u(0.04, 0.07), u(0.14, 0.22), u(0.01, 0.018)
        hc = h * u(0.55, 0.75)
        return _revolve([0, rb, rb, rn, rn], [0, 0, h * 0.08, hc, h])
    if name in ("fork", "knife", "spoon"):
        L, w = u(0.1, 0.13), u(0.012, 0.02)
        handle = _box([L, w, 0.004], [L / 2, 0, 0])
        if name == "knife":
            bl = u(0.09, 0.13)
            return _merge(_box([L, w, u(0.008, 0.012)], [L / 2, 0, 0]), _box([bl, u(0.016, 0.026), 0.0015], [L + bl / 2, 0, 0]))
        if name == "spoon":
            a, b = u(0.022, 0.032), u(0.013, 0.02)
            return _merge(handle, _ellipsoid([a, b, u(0.005, 0.009)], [L + a * 0.9, 0, 0.003]))
        tl, tw = u(0.035, 0.05), u(0.022, 0.03)
        tines = [_box([tl, 0.003, 0.003], [L + 0.012 + tl / 2, y, 0]) for y in np.linspace(-tw / 2, tw / 2, 4)]
        return _merge(handle, _box([0.014, tw + 0.003, 0.004], [L + 0.006, 0, 0]), *tines)
    if name == "mug":
        r, h, t = u(0.035, 0.05), u(0.08, 0.12), 0.004
        body = _revolve([0, r, r, r - t, r - t, 0], [0, 0, h, h, t, t])
        hr = h * u(0.28, 0.38)
        return _merge(body, _torus_arc(hr, u(0.005, 0.008), np.pi, [r, 0, h / 2], start=-np.pi / 2))
    if name == "plate":
        R, h, t = u(0.1, 0.14), u(0.015, 0.025), 0.004
        return _revolve([0, R * 0.6, R, R - t, R * 0.6 - t, 0], [0, 0, h, h, t, t], segments=48)
    if name == "teapot":
        R, hz = u(0.06, 0.085), u(0.75, 1.0)
        body = _ellipsoid([R, R, R * hz], [0, 0, R * hz])
        sp0 = np.array([R * 0.8, 0, R * hz * 0.7])
        spout = _tube(sp0, sp0 + [u(0.05, 0.07), 0, u(0.04, 0.06)], u(0.012, 0.016), u(0.006, 0.009))
        handle = _torus_arc(R * hz * 0.5, u(0.006, 0.009), np.pi, [-R * 0.95, 0, R * hz], start=np.pi / 2)
        knob = _ellipsoid([0.012, 0.012, 0.01], [0, 0, 2 * R * hz + 0.006], n=8)
        return _merge(body, spout, handle, knob)
    if name == "vase":
        r0, h, amp, freq, ph = u(0.035, 0.055), u(0.2, 0.35), u(0.2, 0.45), u(0.6, 1.2), u(0, np.pi)
        z = np.linspace(0, h, 24)
        r = r0 * (1 + amp * np.sin(2 * np.pi * freq * z / h + ph))
        return _revolve(np.r_[0, r], np.r_[0, z])
    raise ConfigError("objects.classes", f"unknown synthetic object class {name!r}; expected some of {', '.join(OBJECT_CLASSES)}")


def object_mesh(name: str, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A random instance of the parametric class ``name`` (one of :data:`OBJECT_CLASSES`), drawn from
    ``rng`` exactly as :class:`SyntheticObjectDataset` draws it: ``(vertices (V, 3) float metres, z up,
    faces (F, 3) int)``. The simulator builds its restaurant objects from it. An unknown ``name``
    raises ``ValueError``.
    """
    if name not in OBJECT_CLASSES:
        raise ValueError(f"unknown object class {name!r}; known: {', '.join(OBJECT_CLASSES)}")
    return _shape(name, rng)


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def visible_points(points: np.ndarray, direction: np.ndarray, resolution: int = 64, tolerance: float = 2.0) -> np.ndarray:
    """Mask of the points a camera looking along ``direction`` sees (a z-buffer of ``resolution²`` cells).

    A point is visible when its depth is within ``tolerance`` cells of the nearest depth of its cell.
    """
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    ref = np.array([1.0, 0, 0]) if abs(d[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = np.cross(d, ref)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(d, e1)
    uv = points @ np.stack([e1, e2], 1)
    depth = points @ d
    lo = uv.min(0)
    cell = max(float(np.ptp(uv, 0).max()) / resolution, 1e-12)
    ij = np.clip(((uv - lo) / cell).astype(np.int64), 0, resolution - 1)
    key = ij[:, 0] * resolution + ij[:, 1]
    zbuf = np.full(resolution * resolution, np.inf)
    np.minimum.at(zbuf, key, depth)
    return depth <= zbuf[key] + tolerance * cell


class SyntheticObjectDataset(ObjectDataset):
    """Parametric objects of the restaurant categories with random dimensions (see the module docstring).

    Args:
        n_per_class: instances per class (10; one instance per class in each fold of a 10-fold study).
        n_points: points per item (1024; partial views keep at most this many).
        seed: generator seed; item ``i`` is drawn from ``default_rng([seed, i])``, so it depends
            only on the seed and its index.
        partial: keep only the side visible from a random viewpoint (an RGB-D view).
        views_per_instance: items per instance (different rotations / viewpoints of one mesh).
        noise: Gaussian noise added to the points (metres).
        classes: the categories (default: all ten).
    """

    def __init__(self, n_per_class: int = 10, n_points: int = 1024, seed: int = 0, partial: bool = False,
                 views_per_instance: int = 1, noise: float = 0.0, classes=None):
        super().__init__()
        if isinstance(n_per_class, bool) or not isinstance(n_per_class, int) or n_per_class < 1:
            raise ConfigError("objects.n_per_class", f"must be an integer >= 1, got {n_per_class!r}")
        if isinstance(views_per_instance, bool) or not isinstance(views_per_instance, int) or views_per_instance < 1:
            raise ConfigError("objects.views_per_instance", f"must be an integer >= 1, got {views_per_instance!r}")
        if not float(noise) >= 0:
            raise ConfigError("objects.noise", f"must be >= 0 metres, got {noise}")
        self.n_points = _check_n_points(n_points, "objects.n_points")
        self.classes = list(classes) if classes is not None else list(OBJECT_CLASSES)
        bad = [c for c in self.classes if c not in OBJECT_CLASSES]
        if bad or not self.classes:
            raise ConfigError("objects.classes", f"unknown classes {bad}; expected some of {', '.join(OBJECT_CLASSES)}")
        self.seed, self.partial, self.views, self.noise = int(seed), bool(partial), views_per_instance, float(noise)
        n_inst = len(self.classes) * n_per_class
        inst = np.arange(n_inst).repeat(views_per_instance)
        self.labels = (inst // n_per_class).astype(np.int64)
        self.instance_ids = [f"{self.classes[i // n_per_class]}_{i % n_per_class:04d}" for i in inst]
        self.paths = [f"synthetic:{s}/view{k % views_per_instance}" for k, s in enumerate(self.instance_ids)]
        self._instance = inst

    def item(self, i: int) -> dict:
        inst = int(self._instance[i])
        name = self.classes[int(self.labels[i])]
        v, f = _shape(name, np.random.default_rng([self.seed, inst]))         # one mesh per instance
        rng = np.random.default_rng([self.seed, inst, i, 1])                    # per view
        n = self.n_points * (3 if self.partial else 1)
        pts = sample_surface(v, f, n, rng)
        pts -= pts.mean(0)
        pts = pts @ _random_rotation(rng).T
        if self.partial:
            keep = visible_points(pts, rng.normal(size=3))
            pts = pts[keep]
            if len(pts) > self.n_points:
                pts = pts[rng.choice(len(pts), self.n_points, replace=False)]
        if self.noise > 0:
            pts = pts + rng.normal(scale=self.noise, size=pts.shape)
        return {"points": pts.astype(np.float32), "label": int(self.labels[i]), "instance_id": self.instance_ids[i],
                "path": self.paths[i]}


