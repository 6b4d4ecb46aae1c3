"""Seeded procedural top-down depth scenes for planar grasp learning, with their ground truth.

:class:`SyntheticPlanarGenerator` renders a table seen straight down by a pinhole depth camera
with one to a few objects on it (boxes, cylinders, ellipses, L and T shapes, sticks and mugs
seen from above) and computes ground-truth grasp rectangles from each object's geometry.
``generator.sample(i)`` depends only on ``(generator.seed, i)``: every call builds a fresh
``numpy.random.Generator`` from that pair, so samples are reproducible whatever the call order,
the worker process or the number of workers. It composes the pieces of this package: the shapes
(:mod:`datamodules.geometry.shapes`), the table, layout and sensor
(:mod:`datamodules.geometry.tabletop`) and the rectangle rules
(:mod:`datamodules.geometry.planar_grasps`); the planar DataModule (``data=synthetic_planar``) and
the Cornell-format writer (:mod:`datamodules.planar.synthetic`) sample it, the simulator and the
orthographic training views (:mod:`zoo.ortho.training_views`) use it as geometry.

Conventions (shared with :mod:`zoo.geometry.rectangles`): pixel ``(row, col)`` has its centre at
``x = col, y = row`` (x right, y down); a grasp is a row ``(cx, cy, angle, width, jaw)`` with the
angle of the grasp axis counter-clockwise on screen, wrapped to ``[-pi/2, pi/2)``, ``width`` the
opening along the axis and ``jaw`` the finger size across it.

Ground-truth rules, per shape (``m`` = ``margin_px`` of finger clearance on each side):

* box - across the short side at several positions along the long axis; across the long side
  only where it fits the gripper;
* cylinder - standing (a disk from above): through the centre at several angles; lying (a
  curved height profile): across the diameter at several positions along its length;
* ellipse - across the minor axis near the centre (chord widths), and across the major axis
  through the centre where it fits;
* l_shape / t_shape - across each rectangular arm, at positions clear of the junction;
* stick - across the stick at several positions along its length;
* ring_handle (a mug) - across the handle bar, across the ring wall (rim grasps: one finger
  inside the mug) and across the whole body, away from the handle.

Two more shapes are not drawn by default (``EXTRA_SHAPES``; name them in ``shapes``):

* arc - a curved bar (a bent tube, a banana seen from above: an annular sector): across the
  bar, radially, at several positions along the curve;
* wire - a thin flat bar only 0.5-1x the usual thinnest part (2-4 px at the default scale):
  across it at several positions along its length.

Clutter options (off by default): ``overlap > 0`` lets an object rest partly on objects placed
before it (it is lifted onto the highest point beneath it and occludes what it covers; each
earlier object keeps at least half of its visible area), and ``debris`` scatters small,
ungraspable bumps on the table (``mask`` -1). With either option on, a grasp is also dropped when
anything but its own object lies between the fingers.

``width = part thickness (px) + 2 m``; a grasp is kept only if ``width <= max_opening_px``, its
centre lies on its own object and each finger (the two ends of the opening, sampled at the middle
and both ends of the jaw) lands inside the image on the table or on its own object well below the
grasped surface (a finger never lands on another object). ``jaw = jaw_ratio * width`` clipped to
``jaw_range_px``. Every scene has at least one positive grasp.

Negatives are a handful of bad grasps: rectangles on empty table, across the long side of a part
too wide for the gripper (opening = ``max_opening_px``), positives turned by 90 degrees (wrong
angle) and, if that gives too few, positives with an opening narrower than the part.
"""
from __future__ import annotations

import math
import numbers
from typing import Sequence

import numpy as np

from datamodules.geometry.planar_grasps import GraspRules, finger_points
from datamodules.geometry.shapes import EXTRA_SHAPES, SHAPES, HalfJaw
from datamodules.geometry.tabletop import Camera, DepthSensor, Tabletop

__all__ = ["SyntheticPlanarGenerator"]


def _is_int(x) -> bool:
    return isinstance(x, numbers.Integral) and not isinstance(x, bool)


def _is_real(x) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool) and math.isfinite(float(x))


def _range_pair(value, name: str, integer: bool) -> tuple:
    """Validate a ``(min, max)`` pair: ints >= 0 (``integer``) or reals > 0, with min <= max."""
    try:
        pair = tuple(value)
    except TypeError:
        pair = ()
    ok = _is_int if integer else _is_real
    if len(pair) != 2 or not all(ok(x) and (x >= 0 if integer else x > 0) for x in pair) or pair[0] > pair[1]:
        rule = "ints with 0 <= min <= max" if integer else "with 0 < min <= max"
        raise ValueError(f"{name} must be (min, max) {rule}, got {value!r}")
    return pair


class SyntheticPlanarGenerator:
    """Seeded procedural generator of top-down depth scenes with ground-truth grasp rectangles.

    Args:
        size: image size ``(H, W)`` (an int for a square image). Cornell's 640 x 480 images are
            ``CORNELL_SIZE = (480, 640)``.
        min_objects, max_objects: number of objects per scene (fewer if they do not fit).
        shapes: shape names to draw from (uniformly; repeat a name to weight it), see ``SHAPES``
            and ``EXTRA_SHAPES``.
        camera_height: camera-to-table distance, metres.
        fov_metres: width of table seen across the image width at the table, metres.
        noise_std: standard deviation of the Gaussian depth noise, metres.
        hole_prob: probability that a pixel at a depth edge returns nothing.
        hole_blobs: ``(min, max)`` number of random missing-depth blobs per image.
        max_opening_px: widest gripper opening; wider grasps are dropped.
        margin_px: finger clearance added to each side of the grasped part.
        jaw_ratio: jaw (finger size) as a fraction of the grasp width ...
        jaw_range_px: ... clipped to this range of pixels.
        tilt: largest table slope (dZ/dX, dZ/dY), drawn uniformly per scene.
        min_gap_px: minimum free gap between objects (when they may not overlap).
        overlap: largest fraction of a new object's footprint that may lie on objects placed
            before it (0: objects never touch); see the module docstring.
        debris: ``(min, max)`` number of small ungraspable bumps on the table per scene.
        seed: non-negative int; ``sample(i)`` depends only on ``(seed, i)``.
    """

    def __init__(
        self,
        size: int | Sequence[int] = (300, 300),
        min_objects: int = 1,
        max_objects: int = 3,
        shapes: Sequence[str] = SHAPES,
        camera_height: float = 0.65,
        fov_metres: float = 0.45,
        noise_std: float = 0.001,
        hole_prob: float = 0.35,
        max_opening_px: float = 150,
        margin_px: float = 6.0,
        jaw_ratio: float = 0.5,
        seed: int = 0,
        hole_blobs: Sequence[int] = (1, 6),
        jaw_range_px: Sequence[float] = (4.0, 80.0),
        tilt: float = 0.02,
        min_gap_px: int = 3,
        overlap: float = 0.0,
        debris: Sequence[int] = (0, 0),
    ):
        if _is_int(size):
            size = (size, size)
        try:
            size = tuple(size)
        except TypeError:
            raise ValueError(f"size must be (H, W) positive ints, got {size!r}") from None
        if len(size) != 2 or not all(_is_int(s) and s > 0 for s in size):
            raise ValueError(f"size must be (H, W) positive ints, got {size!r}")
        if not (_is_int(min_objects) and min_objects >= 1):
            raise ValueError(f"min_objects must be an int >= 1, got {min_objects!r}")
        if not (_is_int(max_objects) and max_objects >= 1):
            raise ValueError(f"max_objects must be an int >= 1, got {max_objects!r}")
        if min_objects > max_objects:
            raise ValueError(f"min_objects ({min_objects!r}) must be <= max_objects ({max_objects!r})")
        if isinstance(shapes, str):
            shapes = (shapes,)
        shapes = tuple(shapes)
        if not shapes:
            raise ValueError(f"shapes must name at least one shape of {SHAPES}, got {shapes!r}")
        for s in shapes:
            if s not in SHAPES + EXTRA_SHAPES:
                raise ValueError(f"shapes: unknown shape name {s!r}; known: {SHAPES + EXTRA_SHAPES}")
        for name, val in (("camera_height", camera_height), ("fov_metres", fov_metres)):
            if not (_is_real(val) and val > 0):
                raise ValueError(f"{name} must be a positive number, got {val!r}")
        if not (_is_real(noise_std) and noise_std >= 0):
            raise ValueError(f"noise_std must be >= 0, got {noise_std!r}")
        if not (_is_real(hole_prob) and 0 <= hole_prob <= 1):
            raise ValueError(f"hole_prob must be in [0, 1], got {hole_prob!r}")
        hb = _range_pair(hole_blobs, "hole_blobs", integer=True)
        if not (_is_real(margin_px) and margin_px >= 0):
            raise ValueError(f"margin_px must be >= 0, got {margin_px!r}")
        if not (_is_real(max_opening_px) and max_opening_px > 2 * margin_px):
            raise ValueError(
                f"max_opening_px must be a number > 2 * margin_px ({2 * margin_px!r}), got {max_opening_px!r}")
        if not (_is_real(jaw_ratio) and jaw_ratio > 0):
            raise ValueError(f"jaw_ratio must be > 0, got {jaw_ratio!r}")
        jr = _range_pair(jaw_range_px, "jaw_range_px", integer=False)
        if not (_is_real(tilt) and 0 <= tilt < 0.3):
            raise ValueError(f"tilt must be in [0, 0.3), got {tilt!r}")
        if not (_is_int(min_gap_px) and min_gap_px >= 0):
            raise ValueError(f"min_gap_px must be an int >= 0, got {min_gap_px!r}")
        if not (_is_int(seed) and seed >= 0):
            raise ValueError(f"seed must be a non-negative int, got {seed!r}")
        if not (_is_real(overlap) and 0 <= overlap <= 0.9):
            raise ValueError(f"overlap must be in [0, 0.9], got {overlap!r}")
        db = _range_pair(debris, "debris", integer=True)

        self.size = (int(size[0]), int(size[1]))
        self.min_objects, self.max_objects = int(min_objects), int(max_objects)
        self.shapes = shapes
        self.camera_height = float(camera_height)
        self.fov_metres = float(fov_metres)
        self.noise_std = float(noise_std)
        self.hole_prob = float(hole_prob)
        self.hole_blobs = (int(hb[0]), int(hb[1]))
        self.max_opening_px = float(max_opening_px)
        self.margin_px = float(margin_px)
        self.jaw_ratio = float(jaw_ratio)
        self.jaw_range_px = (float(jr[0]), float(jr[1]))
        self.tilt = float(tilt)
        self.min_gap_px = int(min_gap_px)
        self.overlap = float(overlap)
        self.debris = (int(db[0]), int(db[1]))
        self.seed = int(seed)

        self._camera = Camera.from_fov(self.size, self.camera_height, self.fov_metres)
        # the pieces a scene is made of (each a function of its inputs and the scene's stream)
        self.tabletop = Tabletop(self.size, self._camera, self.margin_px, self.min_gap_px, self.overlap)
        self.sensor = DepthSensor(self.size, self.seed, self.noise_std, self.hole_prob, self.hole_blobs)
        self.rules = GraspRules(self.size, self.max_opening_px, self.margin_px, self.jaw_ratio, self.jaw_range_px,
                                exclusive=bool(self.overlap or self.debris[1]))

    @property
    def camera(self) -> Camera:
        return self._camera

    def __repr__(self) -> str:
        return (f"SyntheticPlanarGenerator(size={self.size}, objects={self.min_objects}..{self.max_objects}, "
                f"shapes={self.shapes}, seed={self.seed})")

    # ---------------------------------------------------------------------------------------
    def sample(self, index: int) -> dict:
        """Scene number ``index`` (deterministic in ``(seed, index)``).

        Returns a dict with ``depth`` float32 (H, W) z-depth in metres (0 = no return), ``rgb``
        uint8 (H, W, 3), ``grasps`` float32 (G, 5) with G >= 1, ``negatives`` float32 (M, 5),
        ``mask`` int16 (H, W) object ids (0 = table), ``shapes`` list of str (object i + 1 in
        ``mask``), and ``grasp_object`` int16 (G,) the object id of each grasp.
        """
        if not (_is_int(index) and index >= 0):
            raise ValueError(f"index must be a non-negative int, got {index!r}")
        rng = np.random.default_rng([self.seed, int(index)])
        for _ in range(64):
            scene = self._scene(rng)
            if scene is not None:
                return scene
        raise RuntimeError(f"could not generate a scene with a feasible grasp for index {index} "
                           f"(check max_opening_px={self.max_opening_px}, size={self.size})")

    # ---------------------------------------------------------------------------------------
    def _scene(self, rng: np.random.Generator):
        gx, gy = rng.uniform(-self.tilt, self.tilt, 2)
        table = self.tabletop.table_depth(gx, gy)
        n_obj = int(rng.integers(self.min_objects, self.max_objects + 1))
        objects, height, mask = self.tabletop.place(rng, self.shapes, n_obj, table)
        if not objects:
            return None
        if self.debris[1]:
            self.tabletop.scatter_debris(rng, mask, height, self.debris)

        grasps, gobj, rot_ok = self.rules.positives(rng, objects, mask, height)
        if len(grasps) == 0:
            return None
        negatives = self.rules.negatives(rng, objects, grasps, rot_ok, mask)

        depth = self.sensor.depth(rng, table - height)
        rgb = self.sensor.colour(rng, objects, mask, height, debris=bool(self.debris[1]))
        return {
            "depth": depth,
            "rgb": rgb,
            "grasps": grasps,
            "negatives": negatives,
            "mask": mask,
            "shapes": [o.shape.name for o in objects],
            "grasp_object": gobj,
        }

    # ---------------------------------------------------------------------------------------
    def object_grasps(self, shape, cx: float, cy: float, theta: float, s: float,
                      rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Ground-truth rectangles of one object alone on a flat table, by this generator's rules
        (:meth:`GraspRules.object_grasps <datamodules.geometry.planar_grasps.GraspRules.object_grasps>`
        of :attr:`rules`): ``(rects (G, 5) float32, mask (H, W) int16 with the object as 1,
        height (H, W) float32)``."""
        return self.rules.object_grasps(shape, cx, cy, theta, s, rng)

    def half_jaw(self, s: float) -> HalfJaw:
        """The half finger size (metres) the shapes keep clear of a part's ends, at ``s`` pixels per metre."""
        return self.rules.half_jaw(s)

    finger_points = staticmethod(finger_points)
