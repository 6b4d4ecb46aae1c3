"""Seeded procedural task-oriented grasping (TOG) benchmark: part-labelled objects, tasks, 6-DoF grasps.

The synthetic counterpart of TaskGrasp (Murali et al. 2020): the same question — *which of these
stable grasps of this object suits this task?* — on objects whose parts are known exactly, so the
ground truth is a geometric rule instead of a crowd vote.

Objects. Each class (:data:`CLASSES`) is a few labelled parts (:data:`PARTS`) built from simple
solid primitives — closed cylinders and cone frusta, boxes and torus segments (mug handles) —
with random dimensions per instance (:data:`CLASS_SPECS` names the ranges). Surface points are
sampled area-weighted over all primitive faces (vectorised numpy), each with its analytic
outward normal and its part label; points of one primitive that lie inside another (a handle's
ends inside the mug body) are removed, so the cloud is the surface of the union.

Tasks. :data:`TASKS` is the task vocabulary; :data:`TASK_PARTS` gives, for every class, the
part a task-compatible grasp must hold; a (class, task) pair missing there is incompatible
(every grasp is a negative: one does not cut with a mug).

Grasps. Antipodal parallel-jaw grasps in the gripper frame of :mod:`zoo.geometry.poses`: a seed
surface point ``p`` with outward normal ``n`` (seeds drawn evenly over the object's parts so
that small parts such as handles get grasps too); the ray ``p - s n`` is followed through the
cloud to the first surface it leaves the object by (points within ``ray_tol`` of the ray whose
normal faces along it); the pair is antipodal when that point's normal is within
``friction_deg`` of ``-n`` and the opening ``s + 2 clearance <= GRIPPER_WIDTH``. The closing axis
is ``-n``, the approach any direction perpendicular to it (random roll), and the contact centre
sits at ``z = r * depth`` with ``r`` drawn from ``depth_ratio`` (around 0.75). A grasp is
rejected when any object point lies inside the palm box (``|x| <= w/2 + finger_thickness``,
``|y| <= finger_half_width``, ``0 <= z < depth/2``) or inside either finger
(``w/2 < |x| <= w/2 + finger_thickness``, same ``y``, ``depth/2 <= z <= depth``), ``w`` the
pre-grasp opening; every rejection is counted by reason in ``instance.stats``.

Labels. The *held part* of a grasp is the majority part label of the points between its fingers
(``|x| <= w/2``, ``|y| <= finger_half_width``, ``depth/2 <= z <= depth``). For a task the label
is 1 when the (class, task) pair is compatible and the held part is the task's part, else 0 —
so positives are a function of geometry (which part is where) and task only.

Views. ``views="complete"`` gives the whole sampled surface; partial views are rendered with
:func:`render_partial` from cameras on a hemisphere around the object (z-buffer hidden-point
removal on a pinhole image grid plus Gaussian depth noise). Grasps are always those of the
complete object, in the same object-centred frame (the centroid of the complete cloud at the
origin).

Semantic graph (:func:`synthetic_graph`): the benchmark's own generative structure as a
:class:`~datamodules.tog.graph.SemanticGraph`. A task is defined by the part kinds it needs (the
parts :data:`TASK_PARTS` names for it, over every class: ``task --needs--> part``), a class by the
parts it is built of (``class --has_part--> part``) and its super-class (:data:`SUPERCLASSES`,
``class --is_a--> superclass``), so a held-out task shares part-kind nodes with the seen ones. The
graph holds every task and class whatever the split: only grasp labels are withheld, as in
TaskGrasp's protocol.

Splits (:func:`tog_split`) follow TaskGrasp's protocols: held-out instances, tasks or classes,
k-fold, deterministic per seed. Everything is a pure function of ``(seed, class, instance)``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple, Sequence

import numpy as np

from datamodules.splits import _natural_key, make_split
from datamodules.tog.graph import SemanticGraph
from zoo.errors import ConfigError
from zoo.geometry.poses import GRIPPER_DEPTH, GRIPPER_WIDTH, grasp_pose, look_at

__all__ = [
    "CLASSES",
    "TASKS",
    "PARTS",
    "TASK_PARTS",
    "CLASS_SPECS",
    "SUPERCLASSES",
    "class_parts",
    "synthetic_graph",
    "PartialView",
    "TOGInstance",
    "SyntheticTOGGenerator",
    "SyntheticTOGDataset",
    "render_partial",
    "hemisphere_cameras",
    "sample_surface",
    "antipodal_grasps",
    "grasp_regions",
    "held_parts",
    "task_labels",
    "tog_split",
]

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

#: class -> super-class: the synthetic graph's ``is_a`` nodes (what kind of object it is, not how it is grasped)
SUPERCLASSES: dict[str, str] = {"mug": "container", "cup": "container", "bottle": "container",
                                "watering_can": "container", "pan": "cookware", "knife": "utensil",
                                "spatula": "utensil", "brush": "tool", "hammer": "tool"}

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


def _build(cls: str, d: dict[str, float]) -> list[Primitive]:
    """Primitives of an instance of ``cls`` with dimensions ``d`` (object frame: z up, base at z = 0)."""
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
    have = {p.part for p in _build(cls, mid)}
    return [p for p in PARTS if p in have]


def synthetic_graph(classes: Sequence[str] | None = None) -> SemanticGraph:
    """The benchmark's semantic graph (see the module): every task of :data:`TASKS`, the classes
    (all of :data:`CLASSES` by default), the part kinds and super-classes; edges ``needs`` (task ->
    part, from :data:`TASK_PARTS` over those classes), ``has_part`` (class -> part) and ``is_a``
    (class -> super-class). No edge joins a task to a class directly: which classes afford a task is
    what the grasp labels say."""
    classes = list(CLASSES if classes is None else classes)
    rows = [("task", t, "needs", "part", TASK_PARTS[c][t]) for t in TASKS for c in classes if t in TASK_PARTS[c]]
    rows += [("class", c, "has_part", "part", p) for c in classes for p in class_parts(c)]
    rows += [("class", c, "is_a", "superclass", SUPERCLASSES[c]) for c in classes]
    g = SemanticGraph.from_triples(rows)
    # tasks no chosen class affords still are nodes (with no edge)
    missing = [t for t in TASKS if g.index("task", t) < 0]
    return SemanticGraph(missing + g.nodes, ["task"] * len(missing) + g.kinds, g.edges + len(missing), g.edge_types)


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


# -- grasps -----------------------------------------------------------------------------------------
def grasp_regions(points: np.ndarray, poses: np.ndarray, widths: np.ndarray, depth: float = GRIPPER_DEPTH,
                  finger_thickness: float = 0.01, finger_half_width: float = 0.01) -> dict[str, np.ndarray]:
    """Boolean masks ``(G, N)``: which points lie in each grasp's ``palm``, ``fingers`` and ``between`` region.

    ``points (N, 3)`` and ``poses (G, 4, 4)`` in one frame; ``widths (G,)`` pre-grasp openings.
    Regions are boxes of the gripper frame (see the module docstring).
    """
    rot, t = poses[:, :3, :3], poses[:, :3, 3]
    g = len(poses)
    # R^T (p - t) for all grasps in one BLAS call: (N, 3) @ (3, 3G) -> (G, N, 3)
    flat = np.asarray(points, np.float32) @ rot.astype(np.float32).transpose(1, 0, 2).reshape(3, 3 * g)
    off = np.einsum("gj,gji->gi", t, rot).astype(np.float32)
    q = flat.reshape(len(points), g, 3).transpose(1, 0, 2) - off[:, None]
    ax, z = np.abs(q[..., 0]), q[..., 2]
    half = (np.asarray(widths, np.float32) / 2)[:, None]
    in_y = np.abs(q[..., 1]) <= finger_half_width
    upper = (z >= depth / 2) & (z <= depth)
    inner = ax <= half
    outer = ax <= half + finger_thickness
    palm = in_y & outer & (z >= 0) & (z < depth / 2)
    fingers = in_y & outer & ~inner & upper
    between = in_y & inner & upper
    return {"palm": palm, "fingers": fingers, "between": between}


def held_parts(between: np.ndarray, part_labels: np.ndarray, n_parts: int = len(PARTS)) -> np.ndarray:
    """Majority part id ``(G,)`` of the points between the fingers (``-1`` where none)."""
    onehot = (np.asarray(part_labels)[:, None] == np.arange(n_parts)[None]).astype(np.int64)
    counts = between.astype(np.int64) @ onehot          # (G, n_parts)
    return np.where(counts.sum(1) > 0, counts.argmax(1), -1)


def antipodal_grasps(points: np.ndarray, normals: np.ndarray, part_labels: np.ndarray, n_grasps: int,
                     rng: np.random.Generator, *, seeds_per_grasp: int = 4, rolls: int = 2, rounds: int = 3,
                     ray_tol: float = 0.003, friction_deg: float = 15.0, min_opening: float = 0.001,
                     clearance: float = 0.005, width: float = GRIPPER_WIDTH, depth: float = GRIPPER_DEPTH,
                     depth_ratio=(0.6, 0.9), finger_thickness: float = 0.01, finger_half_width: float = 0.01,
                     balance_parts: bool = True, approach_spread_deg: float = 90.0) -> dict:
    """Sample up to ``n_grasps`` collision-free antipodal grasps on a cloud with normals.

    Returns ``poses (G, 4, 4)``, ``widths (G,)`` (pre-grasp openings, ``<= width``),
    ``contacts (G, 2)`` (indices of the two contact points), ``held (G,)`` (majority part id
    between the fingers) and ``stats`` (counts: seeds, no_opposite, not_antipodal, too_wide,
    collision, kept). Each round draws ``seeds_per_grasp * n_grasps`` seeds and ``rolls``
    approach directions per antipodal pair; with ``balance_parts`` the seeds are spread evenly
    over the parts, and a further round (up to ``rounds``) re-seeds only the parts that have
    fewer than their share of collision-free grasps (hard parts such as wide bodies, graspable
    only near their rims).
    """
    pts = np.asarray(points, np.float64)
    nrm = np.asarray(normals, np.float64)
    n = len(pts)
    pts32, nrm32 = pts.astype(np.float32), nrm.astype(np.float32)
    sq = np.sum(pts32**2, -1)[:, None]
    cos_tol = math.cos(math.radians(friction_deg))
    spread = math.radians(approach_spread_deg)
    stats = {"seeds": 0, "no_opposite": 0, "not_antipodal": 0, "too_wide": 0, "collision": 0, "kept": 0}
    m = max(1, int(n_grasps) * int(seeds_per_grasp))
    parts = np.unique(part_labels) if balance_parts else np.array([-1])
    per = {int(k): (np.flatnonzero(part_labels == k) if k >= 0 else np.arange(n)) for k in parts}
    share = int(math.ceil(n_grasps / len(parts)))
    found_per = {int(k): 0 for k in parts}
    acc = {"poses": [], "widths": [], "held": [], "contacts": [], "seed": []}
    next_seed_id = 0
    for _ in range(max(1, int(rounds))):
        todo = [k for k in per if found_per[k] < share]
        if not todo:
            break
        seeds = np.concatenate([rng.choice(per[k], size=int(math.ceil(m / len(parts)))) for k in todo])
        p, u = pts[seeds], -nrm[seeds]                      # inward ray = closing direction
        # (N, M) matrices in float32 (millimetre tolerances on decimetre objects)
        s = pts32 @ u.T.astype(np.float32) - np.sum(p * u, -1).astype(np.float32)[None]   # distance along the ray
        perp2 = sq - 2 * pts32 @ p.T.astype(np.float32) + np.sum(p**2, -1).astype(np.float32)[None] - s**2
        exits = (perp2 < ray_tol**2) & (s > min_opening) & (nrm32 @ u.T.astype(np.float32) > 0)
        s_masked = np.where(exits, s, np.float32(np.inf))
        j = s_masked.argmin(0)
        opening = s_masked[j, np.arange(len(seeds))].astype(np.float64)
        found = np.isfinite(opening)
        aligned = np.einsum("mk,mk->m", nrm[j], u) >= cos_tol
        w = opening + 2 * clearance
        fits = w <= width
        stats["seeds"] += int(len(seeds))
        stats["no_opposite"] += int((~found).sum())
        stats["not_antipodal"] += int((found & ~aligned).sum())
        stats["too_wide"] += int((found & aligned & ~fits).sum())
        ok = found & aligned & fits
        seeds, j, u, w, opening = seeds[ok], j[ok], u[ok], w[ok], opening[ok]
        rep = np.repeat(np.arange(len(seeds)), rolls)
        uu = u[rep]
        helper = np.where(np.abs(uu[:, 2:3]) < 0.9, np.array([[0.0, 0.0, 1.0]]), np.array([[1.0, 0.0, 0.0]]))
        e1 = np.cross(uu, helper)
        e1 /= np.linalg.norm(e1, axis=-1, keepdims=True)
        e2 = np.cross(uu, e1)
        centre = pts[seeds[rep]] + uu * opening[rep, None] / 2
        # roll: uniform within +-approach_spread_deg of the approach towards the centroid (the
        # palm on the object's outer side), which keeps most candidates free of collisions
        inward = -centre                                    # the cloud is centred: centroid at the origin
        pref = np.arctan2(np.sum(inward * e2, -1), np.sum(inward * e1, -1))
        roll = pref + rng.uniform(-spread, spread, len(rep))
        approach = np.cos(roll)[:, None] * e1 + np.sin(roll)[:, None] * e2
        ratio = rng.uniform(depth_ratio[0], depth_ratio[1], len(rep))
        poses = grasp_pose(centre, uu, approach, ratio, depth)
        regions = grasp_regions(pts, poses, w[rep], depth, finger_thickness, finger_half_width)
        free = ~(regions["palm"].any(1) | regions["fingers"].any(1))
        stats["collision"] += int((~free).sum())
        held = held_parts(regions["between"], part_labels)
        keep = free & (held >= 0)
        for k in per:
            hit = keep & ((held == k) if k >= 0 else True)
            found_per[k] += len(np.unique(rep[hit]))
        acc["poses"].append(poses[keep])
        acc["widths"].append(w[rep][keep])
        acc["held"].append(held[keep])
        acc["contacts"].append(np.stack([seeds[rep][keep], j[rep][keep]], -1).reshape(-1, 2))
        acc["seed"].append(rep[keep] + next_seed_id)
        next_seed_id += len(seeds)
    poses, widths, held = (np.concatenate(acc[k]) for k in ("poses", "widths", "held"))
    contacts = np.concatenate(acc["contacts"]).reshape(-1, 2)
    seed_of = np.concatenate(acc["seed"])
    # keep at most one roll per seed first (diversity), then fill; balance over held parts
    order = rng.permutation(len(poses))
    _, first = np.unique(seed_of[order], return_index=True)
    primary = order[np.sort(first)]
    rest = np.setdiff1d(order, primary)
    rest = rest[rng.permutation(len(rest))]
    chosen: list[int] = []
    if balance_parts and len(primary):
        groups = [primary[held[primary] == h] for h in np.unique(held[primary])]
        for r in range(max(len(g) for g in groups)):
            for g in groups:
                if r < len(g) and len(chosen) < n_grasps:
                    chosen.append(int(g[r]))
    else:
        chosen = [int(i) for i in primary[:n_grasps]]
    chosen += [int(i) for i in rest[: max(0, n_grasps - len(chosen))]]
    idx = np.asarray(chosen, dtype=np.int64)
    stats["kept"] = int(len(idx))
    return {"poses": poses[idx], "widths": widths[idx], "held": held[idx], "contacts": contacts[idx], "stats": stats}


def task_labels(class_name: str, task: str, held: np.ndarray) -> np.ndarray:
    """Labels ``(G,)`` float32: 1 where the (class, task) pair is compatible and the grasp holds the task's part."""
    part = TASK_PARTS.get(class_name, {}).get(task)
    if part is None:
        return np.zeros(len(held), dtype=np.float32)
    return (np.asarray(held) == PARTS.index(part)).astype(np.float32)


# -- rendering --------------------------------------------------------------------------------------
class PartialView(NamedTuple):
    """A rendered view: visible ``points (M, 3)`` (input frame, with depth noise), their ``index``
    into the input cloud, and the ``depth`` image (``(H, W)`` z-buffer in metres, 0 = empty)."""

    points: np.ndarray
    index: np.ndarray
    depth: np.ndarray


def render_partial(points: np.ndarray, camera_pose: np.ndarray, *, image_size: tuple[int, int] = (128, 128),
                   fov_deg: float = 45.0, splat: int = 1, depth_tol: float = 0.005, noise_std: float = 0.001,
                   near: float = 0.01, rng: np.random.Generator | None = None) -> PartialView:
    """The points of ``points (N, 3)`` a pinhole camera at ``camera_pose`` sees, with depth noise.

    ``camera_pose`` is camera-to-world (OpenCV axes, as :func:`zoo.geometry.look_at` builds).
    Hidden-point removal by a point z-buffer: every point is projected to the ``image_size``
    (H, W) grid (focal length from the vertical ``fov_deg``) and splatted over a
    ``(2 splat + 1)^2`` pixel neighbourhood (so a surface sampled sparser than the pixel grid
    still occludes what lies behind it); a point is visible when its depth is within
    ``depth_tol`` of the buffer at its own pixel. Any point set works — one object, or a scene
    with occluders (pass the union and keep the indices you care about). Visible points are
    moved along their viewing rays by Gaussian noise of ``noise_std`` metres in depth
    (``rng`` draws it; ``noise_std = 0`` or ``rng=None`` gives exact points).
    """
    pts = np.asarray(points, dtype=np.float64)
    pose = np.asarray(camera_pose, dtype=np.float64)
    h, w = int(image_size[0]), int(image_size[1])
    rot, t = pose[:3, :3], pose[:3, 3]
    pc = (pts - t) @ rot                                   # camera coordinates
    z = pc[:, 2]
    f = (h / 2) / math.tan(math.radians(fov_deg) / 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        col = np.floor(f * pc[:, 0] / z + w / 2).astype(np.int64, copy=False) if len(pts) else np.zeros(0, np.int64)
        row = np.floor(f * pc[:, 1] / z + h / 2).astype(np.int64, copy=False) if len(pts) else np.zeros(0, np.int64)
    front = z > near
    inside = front & (col >= 0) & (col < w) & (row >= 0) & (row < h)
    zbuf = np.full(h * w, np.inf)
    ids = np.flatnonzero(inside)
    offs = np.arange(-int(splat), int(splat) + 1)
    dr, dc = np.meshgrid(offs, offs, indexing="ij")
    rr = (row[ids, None] + dr.ravel()[None]).ravel()
    cc = (col[ids, None] + dc.ravel()[None]).ravel()
    zz = np.repeat(z[ids], dr.size)
    ok = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
    np.minimum.at(zbuf, rr[ok] * w + cc[ok], zz[ok])
    visible = ids[z[ids] <= zbuf[row[ids] * w + col[ids]] + depth_tol]
    out = pc[visible]
    if rng is not None and noise_std > 0 and len(visible):
        dz = rng.normal(0.0, noise_std, len(visible))
        out = out * ((out[:, 2] + dz) / out[:, 2])[:, None]
    depth = np.where(np.isfinite(zbuf), zbuf, 0.0).reshape(h, w)
    return PartialView(out @ rot.T + t, visible, depth)


def hemisphere_cameras(n: int, rng: np.random.Generator, distance=(0.5, 0.7), elevation_deg=(20.0, 70.0),
                       target=(0.0, 0.0, 0.0)) -> np.ndarray:
    """``n`` camera poses ``(n, 4, 4)`` on the upper hemisphere around ``target``, looking at it.

    Azimuths are evenly spaced with a random offset (views that differ), elevation and
    distance uniform in their ranges.
    """
    az = rng.uniform(0, 2 * math.pi) + 2 * math.pi * np.arange(n) / max(n, 1)
    el = np.radians(rng.uniform(elevation_deg[0], elevation_deg[1], n))
    dist = rng.uniform(distance[0], distance[1], n)
    eye = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], -1) * dist[:, None]
    return look_at(eye + np.asarray(target), target)


# -- the generator ----------------------------------------------------------------------------------
@dataclass
class TOGInstance:
    """One object instance: complete cloud, part labels, grasps and rendered views (object-centred)."""

    instance_id: str
    class_name: str
    dims: dict
    points: np.ndarray          # (N, 3) float32, centroid at the origin
    normals: np.ndarray         # (N, 3) float32
    part_labels: np.ndarray     # (N,) int64 ids into PARTS
    grasps: np.ndarray          # (G, 4, 4) float32
    widths: np.ndarray          # (G,) pre-grasp openings
    contacts: np.ndarray        # (G, 2) indices into points
    held: np.ndarray            # (G,) part id held between the fingers
    stats: dict
    views: list = field(default_factory=list)   # [(camera_pose (4, 4), visible index (M,), noisy points (M, 3))]

    def labels(self, task: str) -> np.ndarray:
        return task_labels(self.class_name, task, self.held)


class SyntheticTOGGenerator:
    """Seeded part-labelled objects with grasps and views; ``instance(cls, k)`` is a pure function of ``(seed, cls, k)``.

    Args (defaults sized for a CPU run: a few hundred samples per epoch):
        seed: base seed.
        n_instances_per_class: instances per class (8; TaskGrasp has 1-15 per class).
        classes: the classes to draw (all of :data:`CLASSES`).
        n_points: surface points of the complete cloud (2048: enough for 1024-point samples and
            for the 3 mm ray tolerance of the antipodal search on handles).
        grasps_per_instance: grasps kept per instance (32, the contract's default ``G``).
        n_views: partial views rendered per instance (2).
        n_incompatible_tasks: incompatible tasks added per instance as all-negative samples (1;
            TaskGrasp too annotates tasks an object does not afford).
        render: keyword arguments of :func:`render_partial` (image size, fov, noise, ...).
        cameras: keyword arguments of :func:`hemisphere_cameras` (distance, elevation range).
        grasping: keyword arguments of :func:`antipodal_grasps` (tolerances, clearance, ...).
    """

    def __init__(self, seed: int = 0, n_instances_per_class: int = 8, classes: Sequence[str] | None = None,
                 n_points: int = 2048, grasps_per_instance: int = 32, n_views: int = 2, n_incompatible_tasks: int = 1,
                 render: dict | None = None, cameras: dict | None = None, grasping: dict | None = None):
        self.seed = int(seed)
        self.classes = list(classes) if classes is not None else list(CLASSES)
        unknown = [c for c in self.classes if c not in CLASSES]
        if unknown:
            raise ConfigError("data.classes", f"unknown classes {unknown}; expected some of {CLASSES}")
        if int(n_instances_per_class) < 1:
            raise ConfigError("data.n_instances_per_class", f"must be >= 1, got {n_instances_per_class}")
        if int(n_points) < 64:
            raise ConfigError("data.n_surface_points", f"must be >= 64, got {n_points}")
        if int(grasps_per_instance) < 1:
            raise ConfigError("data.grasps_per_sample", f"must be >= 1, got {grasps_per_instance}")
        if int(n_views) < 0:
            raise ConfigError("data.n_views", f"must be >= 0, got {n_views}")
        if not 0 <= int(n_incompatible_tasks) <= len(TASKS):
            raise ConfigError("data.n_incompatible_tasks", f"must be in [0, {len(TASKS)}], got {n_incompatible_tasks}")
        self.n_instances_per_class = int(n_instances_per_class)
        self.n_points = int(n_points)
        self.grasps_per_instance = int(grasps_per_instance)
        self.n_views = int(n_views)
        self.n_incompatible_tasks = int(n_incompatible_tasks)
        self.render = dict(render or {})
        self.cameras = dict(cameras or {})
        self.grasping = dict(grasping or {})
        self._cache: dict[tuple[str, int], TOGInstance] = {}

    def _rng(self, cls: str, k: int, stream: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, CLASSES.index(cls), int(k), stream])

    def instance_ids(self) -> list[str]:
        return [f"{k}_{c}" for c in self.classes for k in range(self.n_instances_per_class)]

    def instance(self, cls: str, k: int) -> TOGInstance:
        key = (cls, int(k))
        if key in self._cache:
            return self._cache[key]
        rng = self._rng(cls, k, 0)
        dims = {name: float(rng.uniform(lo, hi)) for name, (lo, hi) in CLASS_SPECS[cls].items()}
        prims = _build(cls, dims)
        pts, nrm, lab = sample_surface(prims, self.n_points, rng)
        pts = pts - pts.mean(0)
        try:
            g = antipodal_grasps(pts, nrm, lab, self.grasps_per_instance, self._rng(cls, k, 1), **self.grasping)
        except TypeError as exc:
            raise ConfigError("data.grasping", str(exc)) from None
        inst = TOGInstance(f"{k}_{cls}", cls, dims, pts.astype(np.float32), nrm.astype(np.float32), lab,
                           g["poses"].astype(np.float32), g["widths"], g["contacts"], g["held"], g["stats"])
        vrng = self._rng(cls, k, 2)
        if self.n_views:
            try:
                cams = hemisphere_cameras(self.n_views, vrng, **self.cameras)
            except TypeError as exc:
                raise ConfigError("data.cameras", str(exc)) from None
            for cam in cams:
                try:
                    view = render_partial(pts, cam, rng=vrng, **self.render)
                except TypeError as exc:
                    raise ConfigError("data.render", str(exc)) from None
                inst.views.append((cam, view.index, view.points.astype(np.float32)))
        self._cache[key] = inst
        return inst

    def tasks_of(self, cls: str, k: int) -> list[str]:
        """Tasks sampled for instance ``k``: every compatible task, plus ``n_incompatible_tasks`` others."""
        compatible = [t for t in TASKS if t in TASK_PARTS[cls]]
        others = [t for t in TASKS if t not in TASK_PARTS[cls]]
        rng = self._rng(cls, k, 3)
        extra = list(rng.choice(others, size=min(self.n_incompatible_tasks, len(others)), replace=False)) if others else []
        return [t for t in TASKS if t in compatible or t in extra]

    def samples(self, views: str = "complete") -> list[dict]:
        """Index of samples: one per (instance, view, task); ``view = -1`` for the complete cloud."""
        if views not in ("complete", "partial"):
            raise ConfigError("data.views", f"must be complete or partial, got {views!r}")
        if views == "partial" and self.n_views < 1:
            raise ConfigError("data.n_views", "views=partial needs n_views >= 1")
        out = []
        view_ids = [-1] if views == "complete" else list(range(self.n_views))
        for cls in self.classes:
            for k in range(self.n_instances_per_class):
                for v in view_ids:
                    for task in self.tasks_of(cls, k):
                        out.append({"class_name": cls, "k": k, "instance_id": f"{k}_{cls}", "view": v, "task": task})
        return out


class SyntheticTOGDataset:
    """Raw TOG records of a :class:`SyntheticTOGGenerator` (see :mod:`datamodules.tog` for the record keys)."""

    tasks = TASKS
    classes = CLASSES

    def __init__(self, generator: SyntheticTOGGenerator, views: str = "complete"):
        self.generator = generator
        self.views = views
        self.items = generator.samples(views)

    def __len__(self) -> int:
        return len(self.items)

    def record(self, i: int) -> dict:
        it = self.items[i]
        inst = self.generator.instance(it["class_name"], it["k"])
        if it["view"] < 0:
            pts, parts, cam = inst.points, inst.part_labels, None
        else:
            cam, idx, pts = inst.views[it["view"]]
            parts = inst.part_labels[idx]
        part = TASK_PARTS[it["class_name"]].get(it["task"])
        return {"points": pts, "part_labels": parts, "grasps": inst.grasps, "labels": inst.labels(it["task"]),
                "task": it["task"], "class_name": it["class_name"], "instance_id": it["instance_id"],
                "view": int(it["view"]), "camera_pose": cam, "task_part": -1 if part is None else PARTS.index(part)}


# -- splits -----------------------------------------------------------------------------------------
def tog_split(keys: Sequence[str], folds: int = 4, fold: int = 0, val_fraction: float = 0.1, seed: int = 0,
              what: str = "instance", val_seed: int | None = None) -> dict[str, list[int]]:
    """Indices of ``train``/``val``/``test`` for samples grouped by ``keys`` (instance id, task or class).

    The groups are cut into ``folds`` folds after a seeded shuffle; fold ``fold`` is the test
    part and ``val_fraction`` of the other groups the validation part, so no group is in two
    parts and the test parts of all folds cover every group once (TaskGrasp's held-out
    instance / task / class cross-validation). ``folds = 1`` holds out 10 % for test.

    ``val_seed`` (``None``: ``seed``) redraws which of the non-test groups are validation ones,
    leaving the test part, a function of ``seed`` alone, as it is; ``val_seed == seed`` gives
    exactly the split of ``val_seed=None``.
    """
    keys = [str(k) for k in keys]
    try:
        parts = make_split(keys, objects=keys, mode="object", folds=int(folds), fold=int(fold),
                           val_fraction=val_fraction, test_fraction=0.1, seed=int(seed))
    except ConfigError as exc:
        msg = str(exc).split(": ", 1)[-1].replace("objects", f"{what} groups").replace("split=object", f"split={what}")
        raise ConfigError(exc.key, msg) from None
    if val_seed is None or int(val_seed) == int(seed):
        return parts
    # the same number of validation groups as the split above, drawn from the non-test groups by val_seed
    rest = sorted({keys[i] for i in parts["train"] + parts["val"]}, key=_natural_key)
    n_val = len({keys[i] for i in parts["val"]})
    order = np.random.default_rng([int(val_seed), int(fold)]).permutation(len(rest))
    val = {rest[k] for k in order[:n_val]}
    train_val = sorted(parts["train"] + parts["val"])
    return {"train": [i for i in train_val if keys[i] not in val], "val": [i for i in train_val if keys[i] in val],
            "test": parts["test"]}
