"""The part-labelled objects of the synthetic task-oriented grasping (TOG) benchmark.

Objects. Each class (:data:`CLASSES`) is a few labelled parts (:data:`PARTS`) built from simple
solid primitives (:class:`Primitive`) — closed cylinders and cone frusta, boxes and torus segments
(mug handles) — with random dimensions per instance (:data:`CLASS_SPECS` names the ranges;
:func:`build_primitives` assembles an instance). Surface points are sampled area-weighted over all
primitive faces (vectorised numpy, :func:`sample_surface`), each with its analytic outward normal
and its part label; points of one primitive that lie inside another (a handle's ends inside the mug
body) are removed, so the cloud is the surface of the union.

Tasks. :data:`TASKS` is the task vocabulary; :data:`TASK_PARTS` gives, for every class, the
part a task-compatible grasp must hold; a (class, task) pair missing there is incompatible
(every grasp is a negative: one does not cut with a mug). :func:`task_labels` labels grasps by
the part they hold (:func:`datamodules.geometry.antipodal.held_parts`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from zoo.errors import ConfigError

__all__ = ["CLASSES", "TASKS", "PARTS", "TASK_PARTS", "CLASS_SPECS", "Primitive", "build_primitives",
           "class_parts", "sample_surface", "task_labels"]

CLASSES: list[str] = ["mug", "cup", "pan", "knife", "spatula", "brush", "hammer", "bottle", "watering_can"]
TASKS: list[str] = ["pour", "drink", "dispense", "brush", "cut", "spread", "handover", "stir", "hammer", "scoop", "flip"]
PARTS: list[str] = ["body", "handle", "blade", "head", "neck", "spout"]

#: class -> {task: part a compatible grasp must hold}; pairs not listed are incompatible
TASK_PARTS: dict[str, dict[str, str]] = {
    "mug": {"pour": "handle", "drink": "handle", "handover": "body"},
    "cup": {"pour": "body", "drink": "body", "scoop": "body", "handover": "body"},
    "pan": {"pour": "handle", "flip": "handle", "scoop": "handle", "handover": "body"},
    "knife": {"cut": "handle", "spread": "handle", "handover": "blade"},
    "spatula": {"flip": "handle", "stir": "handle", "scoop": "handle", "spread": "handle", "handover": "head"},
    "brush": {"brush": "handle", "handover": "head"},
    "hammer": {"hammer": "handle", "handover": "head"},
    "bottle": {"pour": "body", "drink": "body", "dispense": "body", "handover": "neck"},
    "watering_can": {"pour": "handle", "dispense": "handle", "handover": "spout"},
}

#: class -> {dimension: (low, high) metres or degrees}, drawn uniformly per instance
CLASS_SPECS: dict[str, dict[str, tuple[float, float]]] = {
    "mug": {"radius": (0.028, 0.034), "height": (0.08, 0.11), "handle_radius": (0.024, 0.032), "handle_tube": (0.006, 0.009)},
    "cup": {"bottom_radius": (0.022, 0.028), "top_radius": (0.028, 0.034), "height": (0.08, 0.12)},
    "pan": {"radius": (0.08, 0.11), "height": (0.03, 0.045), "handle_length": (0.12, 0.18), "handle_width": (0.02, 0.03),
            "handle_thickness": (0.012, 0.02)},
    "knife": {"blade_length": (0.10, 0.15), "blade_height": (0.02, 0.03), "blade_thickness": (0.002, 0.004),
              "handle_length": (0.08, 0.11), "handle_height": (0.018, 0.024), "handle_thickness": (0.012, 0.018)},
    "spatula": {"head_length": (0.06, 0.09), "head_width": (0.05, 0.075), "head_thickness": (0.003, 0.005),
                "handle_length": (0.12, 0.18), "handle_radius": (0.007, 0.011)},
    "brush": {"head_length": (0.04, 0.06), "head_width": (0.03, 0.05), "head_height": (0.02, 0.03),
              "handle_length": (0.10, 0.15), "handle_radius": (0.008, 0.012)},
    "hammer": {"handle_length": (0.20, 0.28), "handle_radius": (0.010, 0.014), "head_length": (0.08, 0.12),
               "head_width": (0.025, 0.035)},
    "bottle": {"radius": (0.026, 0.032), "height": (0.12, 0.18), "neck_radius": (0.012, 0.016),
               "shoulder": (0.03, 0.05), "neck_length": (0.03, 0.05)},
    "watering_can": {"radius": (0.05, 0.065), "height": (0.10, 0.14), "handle_radius": (0.030, 0.040),
                     "handle_tube": (0.007, 0.010), "spout_base": (0.012, 0.016), "spout_tip": (0.005, 0.008),
                     "spout_length": (0.10, 0.14), "spout_tilt": (35.0, 55.0)},
}


# -- primitives -------------------------------------------------------------------------------------
@dataclass
class Primitive:
    """A closed solid in its own frame, placed in the object by ``pose`` (local -> object).

    ``kind``: ``cylinder`` (radius ``r0``, z in ``[-h/2, h/2]``), ``frustum`` (radius ``r0`` at
    ``z = -h/2`` to ``r1`` at ``+h/2``, closed by two disks), ``box`` (``size``, centred),
    ``torus`` (a tube of radius ``r1`` around the circle of radius ``r0`` in the local xy plane,
    for polar angles ``phi`` in ``[a0, a1]``; open ends, meant to be buried in another part).
    """

    kind: str
    part: str
    pose: np.ndarray
    r0: float = 0.0
    r1: float = 0.0
    h: float = 0.0
    size: tuple = (0.0, 0.0, 0.0)
    a0: float = 0.0
    a1: float = 2 * math.pi

    def faces(self) -> list[tuple[str, float]]:
        """``(face, area)`` of the primitive's surface pieces."""
        if self.kind == "cylinder":
            return [("side", 2 * math.pi * self.r0 * self.h), ("bottom", math.pi * self.r0**2), ("top", math.pi * self.r0**2)]
        if self.kind == "frustum":
            slant = math.hypot(self.h, self.r1 - self.r0)
            return [("side", math.pi * (self.r0 + self.r1) * slant), ("bottom", math.pi * self.r0**2),
                    ("top", math.pi * self.r1**2)]
        if self.kind == "box":
            sx, sy, sz = self.size
            return [(f, a) for f, a in (("x", sy * sz), ("y", sx * sz), ("z", sx * sy)) for _ in (0, 1)]
        if self.kind == "torus":
            return [("tube", 2 * math.pi * self.r0 * self.r1 * (self.a1 - self.a0))]
        raise ValueError(f"unknown primitive {self.kind!r}")

    def sample(self, face: str, n: int, rng: np.random.Generator, sign: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """``n`` uniform points and outward normals on ``face``, in the object frame."""
        u, v = rng.random(n), rng.random(n)
        if self.kind in ("cylinder", "frustum") and face == "side":
            r0, r1 = self.r0, (self.r1 if self.kind == "frustum" else self.r0)
            # area density along the height is proportional to the radius: invert its CDF
            if abs(r1 - r0) < 1e-12:
                t = u
            else:
                a, b = (r1 - r0) / 2, r0
                t = (-b + np.sqrt(b * b + 4 * a * u * (r0 + r1) / 2)) / (2 * a)
            th = 2 * math.pi * v
            r = r0 + (r1 - r0) * t
            p = np.stack([r * np.cos(th), r * np.sin(th), (t - 0.5) * self.h], -1)
            nrm = np.stack([self.h * np.cos(th), self.h * np.sin(th), np.full(n, r0 - r1)], -1)
        elif self.kind in ("cylinder", "frustum"):
            top = face == "top"
            rad = (self.r1 if (top and self.kind == "frustum") else self.r0)
            r, th = rad * np.sqrt(u), 2 * math.pi * v
            z = np.full(n, self.h / 2 if top else -self.h / 2)
            p = np.stack([r * np.cos(th), r * np.sin(th), z], -1)
            nrm = np.zeros((n, 3))
            nrm[:, 2] = 1.0 if top else -1.0
        elif self.kind == "box":
            axis = "xyz".index(face)
            half = np.asarray(self.size) / 2
            p = (rng.random((n, 3)) * 2 - 1) * half
            p[:, axis] = sign * half[axis]
            nrm = np.zeros((n, 3))
            nrm[:, axis] = sign
        else:  # torus: phi uniform, psi with density (R + r cos psi) by rejection
            phi = self.a0 + (self.a1 - self.a0) * u
            psi = np.empty(n)
            todo = np.arange(n)
            while len(todo):
                cand = rng.uniform(0, 2 * math.pi, len(todo))
                ok = rng.random(len(todo)) * (self.r0 + self.r1) <= self.r0 + self.r1 * np.cos(cand)
                psi[todo[ok]] = cand[ok]
                todo = todo[~ok]
            rr = self.r0 + self.r1 * np.cos(psi)
            p = np.stack([rr * np.cos(phi), rr * np.sin(phi), self.r1 * np.sin(psi)], -1)
            nrm = np.stack([np.cos(psi) * np.cos(phi), np.cos(psi) * np.sin(phi), np.sin(psi)], -1)
        nrm = nrm / np.linalg.norm(nrm, axis=-1, keepdims=True)
        rot, t = self.pose[:3, :3], self.pose[:3, 3]
        return p @ rot.T + t, nrm @ rot.T

    def contains(self, pts: np.ndarray, eps: float = 1e-4) -> np.ndarray:
        """Whether object-frame points lie strictly inside the solid (by more than ``eps``)."""
        rot, t = self.pose[:3, :3], self.pose[:3, 3]
        q = (pts - t) @ rot
        if self.kind in ("cylinder", "frustum"):
            r1 = self.r1 if self.kind == "frustum" else self.r0
            tt = q[:, 2] / self.h + 0.5
            rad = self.r0 + (r1 - self.r0) * tt
            return (np.abs(q[:, 2]) < self.h / 2 - eps) & (np.hypot(q[:, 0], q[:, 1]) < rad - eps)
        if self.kind == "box":
            return np.all(np.abs(q) < np.asarray(self.size) / 2 - eps, axis=-1)
        phi = np.mod(np.arctan2(q[:, 1], q[:, 0]) - self.a0, 2 * math.pi)
        d = np.hypot(np.hypot(q[:, 0], q[:, 1]) - self.r0, q[:, 2])
        return (phi < self.a1 - self.a0) & (d < self.r1 - eps)


def _pose(rot: np.ndarray | None = None, t=(0.0, 0.0, 0.0)) -> np.ndarray:
    out = np.eye(4)
    if rot is not None:
        out[:3, :3] = rot
    out[:3, 3] = t
    return out


def _rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=np.float64)


def _rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=np.float64)


_ALONG_X = _rot_y(math.pi / 2)   # maps local +z to object +x


def build_primitives(cls: str, d: dict[str, float]) -> list[Primitive]:
    """Primitives of an instance of ``cls`` with dimensions ``d`` (names of :data:`CLASS_SPECS`; object
    frame: z up, base at z = 0)."""
    if cls == "mug":
        r, h, hr, ht = d["radius"], d["height"], d["handle_radius"], d["handle_tube"]
        return [Primitive("cylinder", "body", _pose(t=(0, 0, h / 2)), r0=r, h=h),
                Primitive("torus", "handle", _pose(_rot_x(math.pi / 2), (r, 0, h / 2)), r0=hr, r1=ht,
                          a0=-math.radians(120), a1=math.radians(120))]
    if cls == "cup":
        return [Primitive("frustum", "body", _pose(t=(0, 0, d["height"] / 2)), r0=d["bottom_radius"], r1=d["top_radius"],
                          h=d["height"])]
    if cls == "pan":
        r, h, L, w, th = d["radius"], d["height"], d["handle_length"], d["handle_width"], d["handle_thickness"]
        return [Primitive("cylinder", "body", _pose(t=(0, 0, h / 2)), r0=r, h=h),
                Primitive("box", "handle", _pose(t=(r + L / 2 - 0.01, 0, h - th / 2)), size=(L + 0.02, w, th))]
    if cls == "knife":
        bl, bh, bt = d["blade_length"], d["blade_height"], d["blade_thickness"]
        hl, hh, ht = d["handle_length"], d["handle_height"], d["handle_thickness"]
        return [Primitive("box", "blade", _pose(t=(bl / 2 - 0.005, 0, ht / 2)), size=(bl + 0.01, bt, bh)),
                Primitive("box", "handle", _pose(t=(-hl / 2, 0, ht / 2)), size=(hl, ht, hh))]
    if cls == "spatula":
        hl, hw, th, L, r = d["head_length"], d["head_width"], d["head_thickness"], d["handle_length"], d["handle_radius"]
        return [Primitive("box", "head", _pose(t=(hl / 2, 0, r)), size=(hl, hw, th)),
                Primitive("cylinder", "handle", _pose(_ALONG_X, (-L / 2 + 0.005, 0, r)), r0=r, h=L + 0.01)]
    if cls == "brush":
        hl, hw, hh, L, r = d["head_length"], d["head_width"], d["head_height"], d["handle_length"], d["handle_radius"]
        return [Primitive("box", "head", _pose(t=(hl / 2, 0, hh / 2)), size=(hl, hw, hh)),
                Primitive("cylinder", "handle", _pose(_ALONG_X, (-L / 2 + 0.005, 0, hh / 2)), r0=r, h=L + 0.01)]
    if cls == "hammer":
        L, r, hl, hw = d["handle_length"], d["handle_radius"], d["head_length"], d["head_width"]
        return [Primitive("cylinder", "handle", _pose(t=(0, 0, L / 2)), r0=r, h=L),
                Primitive("box", "head", _pose(t=(0, 0, L + hw / 2 - 0.005)), size=(hl, hw, hw))]
    if cls == "bottle":
        r, h, nr, sh, nl = d["radius"], d["height"], d["neck_radius"], d["shoulder"], d["neck_length"]
        return [Primitive("cylinder", "body", _pose(t=(0, 0, h / 2)), r0=r, h=h),
                Primitive("frustum", "neck", _pose(t=(0, 0, h + sh / 2 - 0.002)), r0=r * 0.95, r1=nr, h=sh + 0.004),
                Primitive("cylinder", "neck", _pose(t=(0, 0, h + sh + nl / 2 - 0.002)), r0=nr, h=nl + 0.004)]
    if cls == "watering_can":
        r, h, hr, ht = d["radius"], d["height"], d["handle_radius"], d["handle_tube"]
        sb, st, sl, tilt = d["spout_base"], d["spout_tip"], d["spout_length"], math.radians(d["spout_tilt"])
        # spout axis: from inside the body wall outward (-x) and up, tilted `tilt` from vertical
        axis = np.array([-math.sin(tilt), 0.0, math.cos(tilt)])
        base = np.array([-(r - 0.01), 0.0, h * 0.35])
        rot = _rot_y(-tilt)   # local +z -> axis
        return [Primitive("cylinder", "body", _pose(t=(0, 0, h / 2)), r0=r, h=h),
                Primitive("torus", "handle", _pose(_rot_x(math.pi / 2), (0, 0, h - 0.2 * hr)), r0=hr, r1=ht,
                          a0=-math.radians(5), a1=math.radians(185)),
                Primitive("frustum", "spout", _pose(rot, base + axis * sl / 2), r0=sb, r1=st, h=sl)]
    raise ConfigError("data.classes", f"unknown class {cls!r}; expected some of {CLASSES}")


def class_parts(cls: str) -> list[str]:
    """The part kinds an instance of ``cls`` is built of, in :data:`PARTS` order."""
    mid = {name: (lo + hi) / 2 for name, (lo, hi) in CLASS_SPECS[cls].items()}
    have = {p.part for p in build_primitives(cls, mid)}
    return [p for p in PARTS if p in have]


def sample_surface(prims: Sequence[Primitive], n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` area-weighted surface points of the union of ``prims``: ``(points, normals, part ids)``.

    Points of a primitive lying inside another primitive are interior to the union and are
    dropped (and replaced by fresh draws), so the result is the union's outer surface.
    """
    faces = [(k, f, a, s) for k, p in enumerate(prims) for (f, a), s in zip(p.faces(), (1, -1) * 3)]
    areas = np.array([a for _, _, a, _ in faces])
    pts, nrm, lab = [], [], []
    have = 0
    for _ in range(20):
        want = int(math.ceil((n - have) * 1.25)) + 16
        counts = rng.multinomial(want, areas / areas.sum())
        for (k, f, _, s), c in zip(faces, counts):
            if c == 0:
                continue
            p, q = prims[k].sample(f, int(c), rng, sign=s)
            outside = np.ones(len(p), dtype=bool)
            for j, other in enumerate(prims):
                if j != k:
                    outside &= ~other.contains(p)
            pts.append(p[outside])
            nrm.append(q[outside])
            lab.append(np.full(int(outside.sum()), PARTS.index(prims[k].part), dtype=np.int64))
            have += int(outside.sum())
        if have >= n:
            break
    pts, nrm, lab = np.concatenate(pts), np.concatenate(nrm), np.concatenate(lab)
    keep = rng.choice(len(pts), size=n, replace=False)
    return pts[keep], nrm[keep], lab[keep]


def task_labels(class_name: str, task: str, held: np.ndarray) -> np.ndarray:
    """Labels ``(G,)`` float32: 1 where the (class, task) pair is compatible and the grasp holds the task's part."""
    part = TASK_PARTS.get(class_name, {}).get(task)
    if part is None:
        return np.zeros(len(held), dtype=np.float32)
    return (np.asarray(held) == PARTS.index(part)).astype(np.float32)
