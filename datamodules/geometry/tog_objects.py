"""The instances of the synthetic task-oriented grasping (TOG) benchmark: a pure function of ``(seed, class, k)``.

:class:`SyntheticTOGObjects` draws instance ``k`` of a class: its dimensions and primitives
(:mod:`datamodules.geometry.parts`), ``n_points`` surface points with normals and part labels,
object-centred (the centroid of the complete cloud at the origin), its antipodal grasps and their
held parts (:mod:`datamodules.geometry.antipodal`) and ``n_views`` partial views from cameras on a
hemisphere around it (:mod:`datamodules.geometry.views`), each from its own random stream. Grasps
are always those of the complete object, in the same object-centred frame.

The TOG DataModule's synthetic source (:class:`datamodules.tog.synthetic.SyntheticTOGGenerator`, a
subclass that also draws the tasks of every instance and indexes the samples) and the occluded
view-planning scenes (:mod:`zoo.tog.scenes`) are made of these instances.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from datamodules.geometry.antipodal import antipodal_grasps
from datamodules.geometry.parts import CLASS_SPECS, CLASSES, build_primitives, sample_surface, task_labels
from datamodules.geometry.views import hemisphere_cameras, render_partial
from zoo.errors import ConfigError

__all__ = ["TOGInstance", "SyntheticTOGObjects"]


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


class SyntheticTOGObjects:
    """Seeded part-labelled objects with grasps and views; ``instance(cls, k)`` is a pure function of ``(seed, cls, k)``.

    Args (defaults sized for a CPU run: a few hundred samples per epoch):
        seed: base seed.
        n_instances_per_class: instances per class (8; TaskGrasp has 1-15 per class), listed by
            :meth:`instance_ids` (``instance(cls, k)`` draws any ``k``).
        classes: the classes to draw (all of :data:`~datamodules.geometry.parts.CLASSES`).
        n_points: surface points of the complete cloud (2048: enough for 1024-point samples and
            for the 3 mm ray tolerance of the antipodal search on handles).
        grasps_per_instance: grasps kept per instance (32, the contract's default ``G``).
        n_views: partial views rendered per instance (2).
        render: keyword arguments of :func:`~datamodules.geometry.views.render_partial` (image
            size, fov, noise, ...).
        cameras: keyword arguments of :func:`~datamodules.geometry.views.hemisphere_cameras`
            (distance, elevation range).
        grasping: keyword arguments of :func:`~datamodules.geometry.antipodal.antipodal_grasps`
            (tolerances, clearance, ...).

    Bad values are a :class:`~zoo.errors.ConfigError` naming the TOG DataModule's key (``data.*``).
    """

    def __init__(self, seed: int = 0, n_instances_per_class: int = 8, classes: Sequence[str] | None = None,
                 n_points: int = 2048, grasps_per_instance: int = 32, n_views: int = 2,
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
        self.n_instances_per_class = int(n_instances_per_class)
        self.n_points = int(n_points)
        self.grasps_per_instance = int(grasps_per_instance)
        self.n_views = int(n_views)
        self.render = dict(render or {})
        self.cameras = dict(cameras or {})
        self.grasping = dict(grasping or {})
        self._cache: dict[tuple[str, int], TOGInstance] = {}

    def _rng(self, cls: str, k: int, stream: int) -> np.random.Generator:
        """Stream ``stream`` of instance ``k`` of ``cls``: 0 the object, 1 its grasps, 2 its views
        (3: the tasks the DataModule's source draws for it)."""
        return np.random.default_rng([self.seed, CLASSES.index(cls), int(k), stream])

    def instance_ids(self) -> list[str]:
        return [f"{k}_{c}" for c in self.classes for k in range(self.n_instances_per_class)]

    def instance(self, cls: str, k: int) -> TOGInstance:
        """Instance ``k`` of class ``cls`` (drawn once, then cached)."""
        key = (cls, int(k))
        if key in self._cache:
            return self._cache[key]
        rng = self._rng(cls, k, 0)
        dims = {name: float(rng.uniform(lo, hi)) for name, (lo, hi) in CLASS_SPECS[cls].items()}
        prims = build_primitives(cls, dims)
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
