"""``kuka_diverse``: a Jacquard-protocol dataset from PyBullet's 1,000 random objects, labelled by physics.

Objects: ``pybullet_data/random_urdfs/NNN`` (the objects of PyBullet's Kuka diverse-object
grasping environment). Split as the benchmark splits them: an object whose number ends in 0 is a
test object (100), the others training objects (900); PyBullet's named objects
(:data:`NAMED_OBJECTS`: duck, teddy, mug, lego, jenga, cube, domino, block) are a third, unseen
set ``named``. By default a training object gets 2 or 3 scenes (the first 200 by number 3), 2,000
in all; a test object 3 (300); a named object 3.

A scene (:func:`label_scene`): the object is dropped at a pose drawn from ``(seed, object,
scene)`` (centre within ``jitter`` of the camera axis, a uniform random orientation, lowest point
``drop_height`` above the table) and settled until it rests (:meth:`zoo.sim.world.World.drop` with
the full orientation); its settled pose is the scene's record. The scene is rendered top-down by
:class:`~zoo.sim.world.SimCamera` in a fresh world holding the object at the recorded pose (:func:`render_pose`, so a re-render from the record is
the labelled image). Candidate grasps (:func:`candidates`) are rectangles centred on object pixels
(``positions`` drawn from the mask) x ``angles`` x ``openings`` (metres, in pixels at the centre's
depth); an analytic antipodal check on the height map (:func:`antipodal_check`: both fingers can
descend, each closes on a surface whose normal is within ``cone_deg`` of the axis) ranks them, and
``budget`` of them are executed: a seeded draw from those that pass, and a share ``explore`` from
those that fail, so that the check's misses are measured. Every candidate executed starts from the
settled state (:func:`zoo.sim.execute.run_trial`'s restore path: PyBullet ``saveState`` /
``restoreState``): GraspZoo's gripper descends, closes, lifts and holds, then the object is shaken
(:func:`zoo.sim.execute.shake`: ``shake`` metres along x and y, ``shake_cycles`` times at
``shake_speed``); a grasp is positive if the object is still ``success_height`` above the table
after the shake. Positives go to ``*_grasps.txt``, executed negatives to ``*_negatives.txt`` (same
format).

Files (:func:`write_scene`), Jacquard's layout under ``OUT/<split>/<object>/``: ``<i>_<object>_RGB.png``,
``_perfect_depth.tiff`` (float32 z-depth in metres, 0 where nothing was hit), ``_mask.png`` (0 / 255),
``_grasps.txt``, ``_negatives.txt``, ``_camera.json`` (intrinsics, camera-to-world pose in OpenCV
axes, metres per pixel at the table, the settled object pose). The record of a scene is
``OUT/labels/scenes/<split>/<id>.json``; :func:`compile_labels` gathers them into one compressed
``OUT/labels/<split>.npz`` per split (settled poses, camera, settings, positives, negatives: the
compact record a fresh clone renders from, :func:`render_from_labels`). A scene is finished when its
``_grasps.txt`` is in place: its files are written into ``OUT/.partial/`` and moved in with
``os.replace``, the grasp file last, so a crash leaves no readable half scene and a rerun does it
again. :func:`dataset_readme` writes the label statistics.
"""
from __future__ import annotations

import json
import math
import os
import shutil
import time
import zlib
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

from datamodules.planar.jacquard import write_jacquard_grasps
from zoo.errors import ConfigError, DataError
from zoo.sim.execute import SimParams, rects_to_grasp_poses, run_trial, shake
from zoo.sim.gripper import FINGER_SIZE, GripperParams
from zoo.sim.world import PhysicsParams, SimCamera, World, linearise_depth, resolve_object

__all__ = [
    "NAMED_OBJECTS",
    "SPLITS",
    "LabelParams",
    "Scene",
    "antipodal_check",
    "benchmark_scenes",
    "candidates",
    "compile_labels",
    "dataset_readme",
    "label_scene",
    "label_stats",
    "make_kuka_diverse",
    "object_split",
    "parse_objects",
    "read_labels",
    "render_from_labels",
    "render_pose",
    "scene_pose",
]

#: PyBullet's named objects that fit the gripper (aliases of :data:`zoo.sim.world.ALIASES`); the
#: soccer ball (1 m, 10 kg) and the small sphere (it rolls away) are left out
NAMED_OBJECTS = ("duck", "teddy", "mug", "lego", "jenga", "cube", "domino", "block")
SPLITS = ("train", "test", "named")
N_RANDOM = 1000
TRAIN_SCENES, TEST_SCENES, NAMED_SCENES = 2000, 300, 3


# --------------------------------------------------------------------------------------------
# objects, splits, scenes
# --------------------------------------------------------------------------------------------
def object_split(name: str) -> str:
    """``train`` / ``test`` for ``random_urdfs/NNN`` (test when NNN ends in 0), ``named`` for an alias."""
    if name in NAMED_OBJECTS:
        return "named"
    if name.startswith("random_urdfs/") and name[13:].isdigit():
        return "test" if int(name[13:]) % 10 == 0 else "train"
    raise ConfigError("--objects", f"{name!r} is neither random_urdfs/NNN nor one of {', '.join(NAMED_OBJECTS)}")


def parse_objects(text: str | None) -> list[str]:
    """``--objects``: comma-separated numbers (``1,2,10``), ranges (``0-99``) and named objects
    (``duck``); ``None``: all 1,000 random objects and the named ones."""
    if text is None:
        return [f"random_urdfs/{i:03d}" for i in range(N_RANDOM)] + list(NAMED_OBJECTS)
    out: list[str] = []
    for tok in (t.strip() for t in str(text).split(",")):
        if not tok:
            continue
        if tok in NAMED_OBJECTS:
            out.append(tok)
            continue
        lo, _, hi = tok.partition("-")
        if not lo.isdigit() or (hi and not hi.isdigit()):
            raise ConfigError("--objects", f"expected numbers 0-{N_RANDOM - 1}, ranges A-B or named objects "
                                           f"({', '.join(NAMED_OBJECTS)}), got {tok!r}")
        a, b = int(lo), int(hi or lo)
        if not 0 <= a <= b < N_RANDOM:
            raise ConfigError("--objects", f"object numbers run 0-{N_RANDOM - 1}, got {tok!r}")
        out.extend(f"random_urdfs/{i:03d}" for i in range(a, b + 1))
    if not out:
        raise ConfigError("--objects", "names no object")
    return list(dict.fromkeys(out))


def folder_name(name: str) -> str:
    """The object folder (Jacquard's object id): ``random_urdfs/012`` -> ``random_012``, aliases as they are."""
    return name.replace("random_urdfs/", "random_")


def benchmark_scenes(name: str) -> int:
    """Scenes of ``name`` in the full set: 2,000 training scenes over the 900 training objects (the
    first 200 by number get 3, the others 2), 3 per test object (300) and per named object."""
    split = object_split(name)
    if split != "train":
        return TEST_SCENES // (N_RANDOM // 10) if split == "test" else NAMED_SCENES
    num = int(name[13:])
    rank = num - num // 10 - 1  # training objects before this one
    extra = TRAIN_SCENES - 2 * (N_RANDOM - N_RANDOM // 10)
    return 3 if rank < extra else 2


@dataclass(frozen=True)
class Scene:
    """One scene to label: ``object`` (a :func:`zoo.sim.world.resolve_object` name), its ``index``."""

    object: str
    index: int

    @property
    def split(self) -> str:
        return object_split(self.object)

    @property
    def sid(self) -> str:
        return f"{self.index}_{folder_name(self.object)}"


# --------------------------------------------------------------------------------------------
# settings
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LabelParams:
    """What a scene is and how it is labelled (the defaults make the published set).

    Camera: ``image_size`` square pixels (Jacquard's 1024) spanning ``fov`` metres of table from
    ``camera_height``. Scene: centre within ``jitter`` of the axis, dropped from ``drop_height``,
    settled at most ``settle_time`` seconds (until its speed is below 1 mm/s and 0.01 rad/s).
    Candidates: ``positions`` object pixels x ``angles`` (evenly over 180 degrees) x
    ``openings`` (metres); ``budget`` executed per scene, ``explore`` of them drawn from the
    candidates the antipodal check rejects (``cone_deg``: the friction cone's half-angle).
    Shake: ``shake`` metres along x then y, ``shake_cycles`` times, at ``shake_speed`` m/s.
    """

    seed: int = 0
    image_size: int = 1024
    fov: float = 0.3
    camera_height: float = 0.6
    jitter: float = 0.03
    drop_height: float = 0.03
    settle_time: float = 4.0
    positions: int = 40
    angles: int = 12
    openings: tuple = (0.05, 0.08, 0.11)
    budget: int = 40
    explore: float = 0.1
    cone_deg: float = 45.0
    shake: float = 0.03
    shake_cycles: int = 1
    shake_speed: float = 0.5

    def validate(self) -> "LabelParams":
        for key in ("image_size", "positions", "angles", "budget"):
            if int(getattr(self, key)) < 1:
                raise ConfigError(f"--{key.replace('_', '-')}", f"must be >= 1, got {getattr(self, key)}")
        for key in ("fov", "camera_height", "settle_time", "shake_speed"):
            if not getattr(self, key) > 0:
                raise ConfigError(f"--{key.replace('_', '-')}", f"must be > 0, got {getattr(self, key)}")
        if not self.openings or any(not 0 < w <= GripperParams().max_opening for w in self.openings):
            raise ConfigError("--openings", f"must be metres in (0, {GripperParams().max_opening}], got {list(self.openings)}")
        if not 0 <= self.explore <= 1:
            raise ConfigError("--explore", f"must be in [0, 1], got {self.explore}")
        if not 0 < self.cone_deg <= 90:
            raise ConfigError("--cone-deg", f"must be in (0, 90], got {self.cone_deg}")
        if self.shake < 0 or self.shake_cycles < 0 or self.jitter < 0 or self.drop_height < 0:
            raise ConfigError("--shake", "shake, shake-cycles, jitter and drop-height must be >= 0")
        return self

    def camera(self) -> SimCamera:
        return SimCamera.from_fov((self.image_size, self.image_size), self.camera_height, self.fov)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["openings"] = [float(w) for w in self.openings]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "LabelParams":
        d = dict(d)
        d["openings"] = tuple(float(w) for w in d["openings"])
        return cls(**d)


def scene_pose(scene: Scene, params: LabelParams) -> tuple[float, float, tuple]:
    """Seeded drop pose ``(x, y, quaternion)`` of ``scene`` (a uniform random orientation)."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng([int(params.seed), zlib.crc32(scene.object.encode()), int(scene.index)])
    x, y = rng.uniform(-params.jitter, params.jitter, 2) if params.jitter > 0 else (0.0, 0.0)
    q = Rotation.random(random_state=rng).as_quat()
    return float(x), float(y), tuple(float(v) for v in q)


def camera_record(camera: SimCamera) -> dict:
    """The camera beside each scene: intrinsics, camera-to-world pose (OpenCV axes: x right, y down,
    z forward), metres per pixel on the table."""
    pose = [[1.0, 0.0, 0.0, camera.x], [0.0, -1.0, 0.0, camera.y], [0.0, 0.0, -1.0, camera.z], [0.0, 0.0, 0.0, 1.0]]
    return {"width": camera.width, "height": camera.height, "fx": camera.fx, "fy": camera.fy, "cx": camera.cx,
            "cy": camera.cy, "camera_to_world": pose, "table_distance": camera.z,
            "pixel_size_at_table": camera.z / camera.fx, "near": camera.near, "far": camera.far,
            "depth": "float32 z-depth in metres along the optical axis, 0 where nothing was hit"}


# --------------------------------------------------------------------------------------------
# worlds: placement, settling, rendering
# --------------------------------------------------------------------------------------------
def _load(world: World, spec, position, orientation) -> int:
    p = world.p
    try:
        body = p.loadURDF(str(spec.urdf), [0.0, 0.0, 0.5], list(orientation))
    except world.pb.error as exc:
        raise DataError(f"object {spec.name!r}: PyBullet could not load {spec.urdf}: {exc}") from None
    p.resetBasePositionAndOrientation(body, list(position), list(orientation))
    world.object_id = body
    return body


def render_pose(world: World, spec, position, orientation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(depth, rgb, mask)`` of ``spec`` alone at ``position`` / ``orientation`` in a fresh ``world``:
    float32 z-depth (0 where nothing was hit), uint8 RGB, bool object mask. The labelled images and
    the re-rendered ones both come from here."""
    world.reset()
    body = _load(world, spec, position, orientation)
    cam = world.camera
    _, _, rgba, buf, seg = world.p.getCameraImage(cam.width, cam.height, cam.view_matrix(), cam.projection_matrix(),
                                                  renderer=world.pb.ER_TINY_RENDERER)
    buf = np.asarray(buf, np.float64).reshape(cam.height, cam.width)
    rgb = np.asarray(rgba, np.uint8).reshape(cam.height, cam.width, 4)[..., :3]
    seg = np.asarray(seg, np.int64).reshape(cam.height, cam.width)
    mask = (seg >= 0) & ((seg & ((1 << 24) - 1)) == body)
    return linearise_depth(buf, cam.near, cam.far).astype(np.float32), np.ascontiguousarray(rgb), mask


# --------------------------------------------------------------------------------------------
# candidates and the antipodal check (pure numpy / OpenCV)
# --------------------------------------------------------------------------------------------
def candidates(mask: np.ndarray, depth: np.ndarray, camera: SimCamera, params: LabelParams, rng) -> tuple[np.ndarray, np.ndarray]:
    """``(rects (n, 5) float32, openings_m (n,) float32)``: ``positions`` mask pixels drawn by ``rng``
    x ``angles`` x ``openings``; widths and jaws (the finger's size) in pixels at the centre's depth."""
    rows, cols = np.nonzero(mask & (depth > 0))
    if len(rows) == 0:
        return np.zeros((0, 5), np.float32), np.zeros(0, np.float32)
    pick = rng.choice(len(rows), size=min(params.positions, len(rows)), replace=False)
    angles = -math.pi / 2 + np.arange(params.angles) * (math.pi / params.angles)
    out, widths = [], []
    for k in pick:
        u, v = float(cols[k]), float(rows[k])
        z = float(np.median(_window(depth, int(v), int(u), 2)))
        for a in angles:
            for w in params.openings:
                out.append([u, v, a, w * camera.fx / z, FINGER_SIZE[1] * camera.fx / z])
                widths.append(w)
    return np.asarray(out, np.float32), np.asarray(widths, np.float32)


def _window(depth: np.ndarray, r: int, c: int, half: int) -> np.ndarray:
    patch = depth[max(0, r - half):r + half + 1, max(0, c - half):c + half + 1]
    return patch[patch > 0]


def antipodal_check(rects: np.ndarray, depth: np.ndarray, camera: SimCamera, sim: SimParams, cone_deg: float) -> np.ndarray:
    """Score in [0, 1] per rectangle (0: rejected) from the height map alone.

    The fingertips go ``sim.grasp_depth`` below the surface at the centre (not below
    ``sim.table_clearance``); a rectangle passes if each finger's footprint (its thickness beyond the
    opening, across the jaw) lies below the fingertips, so it can descend, and closing from each side
    meets a surface above them whose outward normal (the smoothed height map's gradient) is within
    ``cone_deg`` of the closing axis. The score is the smaller cosine of the two normals to the axis.
    """
    rects = np.asarray(rects, np.float64)
    rects = rects.reshape(0, 5) if rects.size == 0 else rects[:, :5]
    height = np.where(depth > 0, camera.z - depth, 0.0).astype(np.float32)
    smooth = cv2.GaussianBlur(height, (0, 0), 2.0)
    gx = cv2.Sobel(smooth, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(smooth, cv2.CV_32F, 0, 1, ksize=3)
    cos_min = math.cos(math.radians(cone_deg))
    out = np.zeros(len(rects), np.float32)
    if not len(rects):
        return out
    u, v, a, w, j = rects.T
    # the depth at each centre: the median of the valid depths in its 5 x 5 window (once per pixel)
    keys = np.stack([np.rint(v), np.rint(u)], 1).astype(np.int64)
    uniq, inv = np.unique(keys, axis=0, return_inverse=True)
    zu = np.zeros(len(uniq))
    for i, (r, c) in enumerate(uniq):
        z = _window(depth, int(r), int(c), 2)
        zu[i] = float(np.median(z)) if z.size else 0.0
    zc = zu[inv.reshape(-1)]
    keep = zc > 0
    if not keep.any():
        return out
    for lo in range(0, int(keep.sum()), _CHECK_CHUNK):   # bounded memory: (chunk, 3, samples) arrays
        rows = np.nonzero(keep)[0][lo:lo + _CHECK_CHUNK]
        out[rows] = _check_rows(rects[rows], zc[rows], height, gx, gy, camera, sim, cos_min)
    return out


_CHECK_CHUNK = 256


def _check_rows(rects, zc, height, gx, gy, camera, sim, cos_min) -> np.ndarray:
    """:func:`antipodal_check` of rectangles whose centre depth ``zc`` is known (> 0), all at once; the
    arithmetic is that of the per-rectangle check it replaced (same samples, roundings and float32
    comparisons), so that the scores are identical."""
    h_img, w_img = height.shape
    out = np.zeros(len(rects), np.float32)
    u, v, a, w, j = rects.T
    tip = np.maximum(camera.z - zc - sim.grasp_depth, sim.table_clearance)
    t = FINGER_SIZE[0] * camera.fx / zc
    ua, ia = np.unique(a, return_inverse=True)   # math's cos / sin, per angle
    ca = np.array([math.cos(x) for x in ua])[ia.reshape(-1)]
    sa = np.array([math.sin(x) for x in ua])[ia.reshape(-1)]
    d0, d1, n0, n1 = ca, -sa, sa, ca               # closing axis d, jaw axis n
    # samples along the closing axis, laid out as np.arange(-(w/2 + t), w/2 + t + 1e-9, 1.0) lays them
    start = -(w / 2 + t)
    stop = w / 2 + t + 1e-9
    length = np.ceil(stop - start).astype(np.int64)
    second = start + 1.0
    k = np.arange(max(int(length.max()), 2))
    s = start[:, None] + k[None, :] * (second - start)[:, None]
    s[:, 0], s[:, 1] = start, second
    valid = k[None, :] < length[:, None]                                     # (R, S)
    q = np.stack([-j / 2, np.zeros_like(j), j / 2], 1)                       # (R, 3): across the jaw
    px = (u[:, None, None] + s[:, None, :] * d0[:, None, None]) + q[:, :, None] * n0[:, None, None]
    py = (v[:, None, None] + s[:, None, :] * d1[:, None, None]) + q[:, :, None] * n1[:, None, None]
    ix, iy = np.rint(px).astype(np.int64), np.rint(py).astype(np.int64)     # (R, 3, S)
    inside = (ix >= 0) & (ix < w_img) & (iy >= 0) & (iy < h_img)
    prof = np.where(inside, height[iy.clip(0, h_img - 1), ix.clip(0, w_img - 1)], 0.0).max(1)   # (R, S)
    foot = (np.abs(s) >= (w / 2)[:, None]) & valid
    # the heights are float32 and compared in float32 (as against a Python float)
    lands = (foot & (prof > tip.astype(np.float32)[:, None])).any(1)   # a finger would land on the object
    solid = (prof > (tip + 0.003).astype(np.float32)[:, None]) & ~foot & valid
    rows = np.nonzero(~lands & solid.any(1))[0]
    if not len(rows):
        return out
    S = solid.shape[1]
    contact = np.stack([S - 1 - np.argmax(solid[rows, ::-1], axis=1), np.argmax(solid[rows], axis=1)], 1)  # +, -
    cx = ix[rows[:, None], 1, contact].clip(0, w_img - 1)
    cy = iy[rows[:, None], 1, contact].clip(0, h_img - 1)
    normals = -np.stack([gx[cy, cx], gy[cy, cx]], -1).astype(np.float64)   # (n, 2 contacts, 2): outward normals
    for r, g2 in zip(rows, normals):
        d = np.array([d0[r], d1[r]])
        cos = []
        for g, sign in zip(g2, (1.0, -1.0)):
            norm = float(np.linalg.norm(g))
            cos.append(float(np.dot(g, d) * sign / norm) if norm > 1e-9 else 0.0)
        c = min(cos)
        if c >= cos_min:
            out[r] = c
    return out


# --------------------------------------------------------------------------------------------
# one scene
# --------------------------------------------------------------------------------------------
@dataclass
class _Worlds:
    """The two worlds of a worker process: physics (labelling) and rendering."""

    camera: SimCamera
    physics: World = field(init=False)
    render: World = field(init=False)

    def __post_init__(self):
        self.physics = World(self.camera, PhysicsParams())
        self.render = World(self.camera, PhysicsParams())

    def close(self):
        self.physics.close()
        self.render.close()


_WORLDS: dict = {}


def _worlds(camera: SimCamera) -> _Worlds:
    key = tuple(sorted(camera.to_dict().items()))
    if key not in _WORLDS:
        _WORLDS[key] = _Worlds(camera)
    return _WORLDS[key]


def trial_settings(params: LabelParams) -> tuple[SimParams, GripperParams, object]:
    """``(sim, gripper, after_lift)`` of a labelling trial: the default trial and gripper, the shake of
    ``params`` after the lift (``None`` without one). A re-execution of a label uses the same."""
    after_lift = shake(params.shake, params.shake_cycles, params.shake_speed) if params.shake > 0 else None
    return SimParams(), GripperParams(), after_lift


def label_poses(rects, depth: np.ndarray, camera: SimCamera, sim: SimParams, gripper: GripperParams) -> list:
    """The grasp pose of each labelled rectangle ``(k, 5)`` on ``depth`` (``None`` where none fits)."""
    return rects_to_grasp_poses(np.asarray(rects, np.float64), depth, camera, sim.grasp_depth, sim.table_clearance,
                                gripper.max_opening, sim.depth_window)


def label_scene(scene: Scene, params: LabelParams, cache_dir: Path | None = None) -> tuple[dict, tuple]:
    """Label ``scene``: ``(record, (depth, rgb, mask))``; the record is JSON-ready (see the module
    docstring) with float32 rectangles ``positives`` / ``negatives`` and their openings in metres;
    ``seconds`` is the CPU time of this process for the scene (PyBullet runs in it)."""
    t0 = time.process_time()
    camera = params.camera()
    worlds = _worlds(camera)
    spec = resolve_object(scene.object, cache_dir)
    sim, gripper, after_lift = trial_settings(params)
    x, y, q = scene_pose(scene, params)
    world = worlds.physics
    snap = world.drop(spec, x, y, orientation=q, clearance=params.drop_height,
                      max_settle_steps=int(round(params.settle_time / world.physics.time_step)))
    settled = {"position": [float(v) for v in snap.position], "orientation": [float(v) for v in snap.orientation]}
    images = render_pose(worlds.render, spec, settled["position"], settled["orientation"])
    depth, _, mask = images
    rng = np.random.default_rng([int(params.seed), zlib.crc32(scene.object.encode()), int(scene.index), 1])
    rects, widths = candidates(mask, depth, camera, params, rng)
    score = antipodal_check(rects, depth, camera, sim, params.cone_deg)
    passed, failed = np.nonzero(score > 0)[0], np.nonzero(score <= 0)[0]
    n_fail = min(len(failed), int(round(params.budget * params.explore)))
    n_pass = min(len(passed), params.budget - n_fail)
    chosen = np.concatenate([rng.permutation(passed)[:n_pass], rng.permutation(failed)[:n_fail]]).astype(int)
    chosen.sort()
    pos, neg, reasons = [], [], {}
    pass_pos = fail_pos = 0
    poses = label_poses(rects[chosen], depth, camera, sim, gripper)
    for k, pose in zip(chosen, poses):
        if pose is None:
            continue
        out = run_trial(world, snap, pose, gripper, sim, after_lift=after_lift)
        reasons[out["reason"]] = reasons.get(out["reason"], 0) + 1
        (pos if out["success"] else neg).append(k)
        if out["success"]:
            pass_pos += int(score[k] > 0)
            fail_pos += int(score[k] <= 0)
    record = {
        "sid": scene.sid, "object": scene.object, "scene": scene.index, "split": scene.split,
        "drop": [x, y, *q], "position": settled["position"], "orientation": settled["orientation"],
        "settle_steps": int(snap.settle_steps), "residual_speed": [float(v) for v in snap.speed],
        "candidates": int(len(rects)), "passed_check": int(len(passed)), "executed": int(len(pos) + len(neg)),
        "executed_passed": int(n_pass), "positives_passed": int(pass_pos), "positives_failed_check": int(fail_pos),
        "reasons": dict(sorted(reasons.items())),
        "positives": rects[pos].tolist(), "positive_openings": widths[pos].tolist(),
        "negatives": rects[neg].tolist(), "negative_openings": widths[neg].tolist(),
        "seconds": time.process_time() - t0,
    }
    return record, images


# --------------------------------------------------------------------------------------------
# files
# --------------------------------------------------------------------------------------------
def scene_files(out: Path, record: dict) -> dict[str, Path]:
    folder = Path(out) / record["split"] / folder_name(record["object"])
    sid = record["sid"]
    names = ("RGB.png", "perfect_depth.tiff", "mask.png", "camera.json", "negatives.txt", "grasps.txt")
    files = {n: folder / f"{sid}_{n}" for n in names}
    files["record"] = Path(out) / "labels" / "scenes" / record["split"] / f"{sid}.json"
    return files


def scene_done(out: Path, scene: Scene) -> bool:
    rec = {"split": scene.split, "object": scene.object, "sid": scene.sid}
    f = scene_files(out, rec)
    return f["grasps.txt"].is_file() and f["record"].is_file()


def write_scene(out: Path, record: dict, images: tuple, camera: SimCamera) -> None:
    """Write a scene's files (module docstring) into ``out/.partial/`` and move them in, the grasp file last."""
    depth, rgb, mask = images
    files = scene_files(out, record)
    tmp = Path(out) / ".partial" / f"{record['split']}-{record['sid']}-{os.getpid()}"
    tmp.mkdir(parents=True, exist_ok=True)
    staged = {k: tmp / p.name for k, p in files.items()}
    for name, img in ((staged["RGB.png"], np.ascontiguousarray(rgb[..., ::-1])),
                      (staged["perfect_depth.tiff"], np.asarray(depth, np.float32)),
                      (staged["mask.png"], mask.astype(np.uint8) * 255)):
        if not cv2.imwrite(str(name), img):
            raise OSError(f"could not write {name}")
    cam = camera_record(camera)
    cam["object"] = {"name": record["object"], "position": record["position"], "orientation": record["orientation"]}
    staged["camera.json"].write_text(json.dumps(cam, indent=1) + "\n")
    write_jacquard_grasps(staged["negatives.txt"], np.asarray(record["negatives"], np.float32).reshape(-1, 5))
    write_jacquard_grasps(staged["grasps.txt"], np.asarray(record["positives"], np.float32).reshape(-1, 5))
    staged["record"].write_text(json.dumps(record) + "\n")
    for key in ("RGB.png", "perfect_depth.tiff", "mask.png", "camera.json", "negatives.txt", "record", "grasps.txt"):
        files[key].parent.mkdir(parents=True, exist_ok=True)
        os.replace(staged[key], files[key])
    tmp.rmdir()


def read_records(out: Path, split: str | None = None) -> list[dict]:
    root = Path(out) / "labels" / "scenes"
    paths = sorted((root / split).glob("*.json") if split else root.glob("*/*.json"))
    return [json.loads(p.read_text()) for p in paths]


_REC_FIELDS = ("positives", "negatives")


def compile_labels(out: Path, params: LabelParams) -> dict[str, Path]:
    """Gather the scene records into ``out/labels/<split>.npz`` (compressed, no pickles); returns the files."""
    written = {}
    for split in SPLITS:
        recs = sorted(read_records(out, split), key=lambda r: (r["object"], r["scene"]))
        if not recs:
            continue
        arrays = {
            "settings": np.array(json.dumps(params.to_dict())), "camera": np.array(json.dumps(camera_record(params.camera()))),
            "sid": np.array([r["sid"] for r in recs]), "object": np.array([r["object"] for r in recs]),
            "scene": np.array([r["scene"] for r in recs], np.int32),
            "position": np.array([r["position"] for r in recs], np.float64),
            "orientation": np.array([r["orientation"] for r in recs], np.float64),
            "drop": np.array([r["drop"] for r in recs], np.float64),
            "candidates": np.array([r["candidates"] for r in recs], np.int32),
            "passed_check": np.array([r["passed_check"] for r in recs], np.int32),
            "executed_passed": np.array([r["executed_passed"] for r in recs], np.int32),
            "positives_failed_check": np.array([r["positives_failed_check"] for r in recs], np.int32),
            "seconds": np.array([r["seconds"] for r in recs], np.float32),
        }
        for key in _REC_FIELDS:
            counts = [len(r[key]) for r in recs]
            arrays[f"{key}_offsets"] = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
            arrays[key] = np.array([g for r in recs for g in r[key]], np.float32).reshape(-1, 5)
            arrays[f"{key[:-1]}_openings"] = np.array([w for r in recs for w in r[f"{key[:-1]}_openings"]], np.float32)
        path = Path(out) / "labels" / f"{split}.npz"
        tmp = path.with_name(f".{split}.{os.getpid()}.npz")
        np.savez_compressed(tmp, **arrays)
        os.replace(tmp, path)
        written[split] = path
    return written


def read_labels(path: Path) -> tuple[LabelParams, list[dict]]:
    """A labels file of :func:`compile_labels` -> ``(settings, scene records)``."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: labels file not found")
    try:
        z = np.load(path, allow_pickle=False)
        params = LabelParams.from_dict(json.loads(str(z["settings"])))
        recs = []
        for i, sid in enumerate(z["sid"]):
            name = str(z["object"][i])
            r = {"sid": str(sid), "object": name, "scene": int(z["scene"][i]), "split": object_split(name),
                 "position": z["position"][i].tolist(), "orientation": z["orientation"][i].tolist(),
                 "drop": z["drop"][i].tolist(), "candidates": int(z["candidates"][i]),
                 "passed_check": int(z["passed_check"][i]), "executed_passed": int(z["executed_passed"][i]),
                 "positives_failed_check": int(z["positives_failed_check"][i]), "seconds": float(z["seconds"][i])}
            for key in _REC_FIELDS:
                a, b = z[f"{key}_offsets"][i], z[f"{key}_offsets"][i + 1]
                r[key] = z[key][a:b].tolist()
                r[f"{key[:-1]}_openings"] = z[f"{key[:-1]}_openings"][a:b].tolist()
            r["executed"] = len(r["positives"]) + len(r["negatives"])
            recs.append(r)
    except (KeyError, ValueError, OSError) as exc:
        raise DataError(f"{path}: not a kuka_diverse labels file ({exc})") from None
    return params, recs


# --------------------------------------------------------------------------------------------
# statistics and README
# --------------------------------------------------------------------------------------------
def label_stats(records: list[dict]) -> dict:
    """Positives per scene (mean, median, min, max), and positives / executed per angle and per opening."""
    pos = np.array([len(r["positives"]) for r in records], float)
    exe = np.array([r["executed"] for r in records], float)
    angle: dict = {}
    opening: dict = {}
    for r in records:
        for key, hit in (("positives", 1), ("negatives", 0)):
            for g, w in zip(r[key], r[f"{key[:-1]}_openings"]):
                a = round(-math.degrees(g[2]) + 0.0, 1)  # Jacquard's theta (clockwise on screen)
                a = 90.0 if a <= -90.0 else a
                angle.setdefault(a, [0, 0])
                angle[a][0] += hit
                angle[a][1] += 1
                o = round(float(w), 3)
                opening.setdefault(o, [0, 0])
                opening[o][0] += hit
                opening[o][1] += 1
    return {"scenes": len(records), "positives": int(pos.sum()), "executed": int(exe.sum()),
            "per_scene": {"mean": float(pos.mean()) if len(pos) else 0.0, "median": float(np.median(pos)) if len(pos) else 0.0,
                          "min": int(pos.min()) if len(pos) else 0, "max": int(pos.max()) if len(pos) else 0,
                          "without_positive": int((pos == 0).sum())},
            "executed_per_scene": float(exe.mean()) if len(exe) else 0.0,
            "seconds_per_scene": float(np.mean([r["seconds"] for r in records])) if records else 0.0,
            "per_angle": {k: angle[k] for k in sorted(angle)}, "per_opening": {k: opening[k] for k in sorted(opening)}}


def dataset_readme(out: Path, params: LabelParams) -> Path:
    """Write ``out/README.md``: what the folder holds, how it was made, the label statistics per split."""
    lines = ["# kuka_diverse", "",
             "A Jacquard-protocol grasp dataset from PyBullet's random objects (`pybullet_data/random_urdfs`),",
             "labelled by executing each candidate grasp with GraspZoo's simulated parallel-jaw gripper",
             "(`zoo data make kuka_diverse`, `zoo/sim/labelling.py`). A grasp is positive if the object was lifted",
             f"and held through a shake ({params.shake} m along x and y, {params.shake_cycles} times).", "",
             "Layout: `<split>/<object>/<i>_<object>_{RGB.png, perfect_depth.tiff, mask.png, grasps.txt,",
             "negatives.txt, camera.json}` (Jacquard's files; no stereo depth). Depth is float32 z-depth in metres,",
             "grasp lines are `x;y;theta;opening;jaw` in pixels, theta in degrees clockwise on screen. Read a split",
             "with `data=jacquard data.root=<this folder>/<split> data.split=object`. Splits: `train` (objects whose",
             "number does not end in 0), `test` (ending in 0), `named` (PyBullet's named objects, unseen).",
             "`labels/<split>.npz` is the compact record (settled poses, camera, settings, positives, negatives);",
             "`zoo data make kuka_diverse --out DIR --from-labels labels/` re-renders the images from it.", "",
             "Settings: `" + json.dumps(params.to_dict()) + "`", ""]
    for split in SPLITS:
        recs = read_records(out, split)
        if not recs:
            continue
        s = label_stats(recs)
        ps = s["per_scene"]
        lines += [f"## {split}: {s['scenes']} scenes, {s['positives']} positives of {s['executed']} executed grasps", "",
                  f"Positives per scene: mean {ps['mean']:.1f}, median {ps['median']:.1f}, min {ps['min']}, max {ps['max']}; "
                  f"{ps['without_positive']} scenes without a positive. Executed per scene: {s['executed_per_scene']:.1f}.", "",
                  "| theta (deg) | positives | executed | rate |", "|---:|---:|---:|---:|"]
        lines += [f"| {a:g} | {p} | {n} | {p / n:.1%} |" for a, (p, n) in s["per_angle"].items()]
        lines += ["", "| opening (m) | positives | executed | rate |", "|---:|---:|---:|---:|"]
        lines += [f"| {o:g} | {p} | {n} | {p / n:.1%} |" for o, (p, n) in s["per_opening"].items()]
        lines.append("")
    path = Path(out) / "README.md"
    path.write_text("\n".join(lines))
    return path


# --------------------------------------------------------------------------------------------
# drivers
# --------------------------------------------------------------------------------------------
def _label_job(args) -> dict:
    scene, params_d, out, cache = args
    params = LabelParams.from_dict(params_d)
    record, images = label_scene(scene, params, Path(cache))
    t0 = time.process_time()
    write_scene(Path(out), record, images, params.camera())
    # seconds: the worker's CPU time for the scene, labelling (the record's) and writing its files
    return {k: record[k] for k in ("sid", "split", "executed")} | {
        "positives": len(record["positives"]), "seconds": record["seconds"] + time.process_time() - t0}


def _render_job(args) -> dict:
    record, params_d, out, cache = args
    params = LabelParams.from_dict(params_d)
    camera = params.camera()
    t0 = time.process_time()
    spec = resolve_object(record["object"], Path(cache))
    images = render_pose(_worlds(camera).render, spec, record["position"], record["orientation"])
    write_scene(Path(out), record, images, camera)
    return {"sid": record["sid"], "split": record["split"], "executed": record["executed"],
            "positives": len(record["positives"]), "seconds": time.process_time() - t0}


def _run_jobs(fn, jobs: list, workers: int, what: str, progress: bool) -> list[dict]:
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    results = []
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
               TextColumn("ETA"), TimeRemainingColumn())
    with Progress(*columns, disable=not progress) as bar:
        task = bar.add_task(what, total=len(jobs))
        if workers <= 1:
            for job in jobs:
                results.append(fn(job))
                bar.advance(task)
        else:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor, as_completed

            with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
                for fut in as_completed([pool.submit(fn, job) for job in jobs]):
                    results.append(fut.result())
                    bar.advance(task)
    return results


def _prepare(out: Path, params: LabelParams) -> None:
    """Check ``out/labels/settings.json`` against ``params`` (a resumed folder keeps its settings)."""
    settings = Path(out) / "labels" / "settings.json"
    if settings.is_file():
        old = json.loads(settings.read_text())
        if old != params.to_dict():
            diff = sorted(k for k in set(old) | set(params.to_dict()) if old.get(k) != params.to_dict().get(k))
            raise ConfigError("--out", f"{out} was labelled with other settings ({', '.join(diff)} differ); "
                                       f"resume with the same settings or give a new folder")
    settings.parent.mkdir(parents=True, exist_ok=True)
    settings.write_text(json.dumps(params.to_dict(), indent=1) + "\n")
    shutil.rmtree(Path(out) / ".partial", ignore_errors=True)   # half-written scenes of an interrupted run


def make_kuka_diverse(out: Path, objects: list[str], params: LabelParams, scenes_per_object: int | None = None,
                      workers: int = 1, progress: bool = True, cache_dir: Path | None = None) -> dict:
    """Label the scenes of ``objects`` into ``out`` (finished scenes skipped), compile the labels
    files and write the README; returns ``{"done", "skipped", "labelled": [summaries], "files"}``."""
    params = params.validate()
    for name in objects:
        resolve_object(name)   # a missing URDF fails before any simulation
    scenes = [Scene(o, i) for o in objects for i in range(scenes_per_object or benchmark_scenes(o))]
    return _write_scenes(Path(out), params, scenes, lambda s: s, _label_job, "labelling scenes", workers, progress,
                         cache_dir)


def _write_scenes(out: Path, params, items: list, scene_of, job, what: str, workers: int, progress: bool,
                  cache_dir) -> dict:
    """The scenes of ``items`` not yet in ``out`` (``scene_of(item)`` is an item's :class:`Scene`) written
    by ``job`` over ``workers`` processes, then the per-split labels files and the dataset README."""
    import tempfile

    _prepare(out, params)
    todo = [it for it in items if not scene_done(out, scene_of(it))]
    cache = str(cache_dir or tempfile.mkdtemp(prefix="graspzoo-kuka-"))
    results = _run_jobs(job, [(it, params.to_dict(), str(out), cache) for it in todo], workers, what, progress)
    files = compile_labels(out, params)
    dataset_readme(out, params)
    return {"done": len(items), "skipped": len(items) - len(todo), "labelled": results, "files": files}


def render_from_labels(out: Path, labels: list[Path], workers: int = 1, progress: bool = True,
                       cache_dir: Path | None = None) -> dict:
    """Write the scenes of the labels files into ``out`` from their records, rendering without physics."""
    recs, params = [], None
    for path in labels:
        p, r = read_labels(path)
        if params is not None and p != params:
            raise DataError(f"{path}: labelled with other settings than {labels[0]}")
        params = p
        recs += r
    if params is None:
        raise ConfigError("--from-labels", "no labels file given")
    return _write_scenes(Path(out), params, recs, lambda r: Scene(r["object"], r["scene"]), _render_job,
                         "rendering scenes", workers, progress, cache_dir)
