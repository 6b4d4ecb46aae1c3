"""Task-oriented grasps on any point cloud: antipodal candidates (:mod:`zoo.tog.sampler`) ranked
by a TOG model's task score, and a picture of the cloud coloured by affordance with the best
grasps drawn.

The TOG models are trained on object-centred clouds (centroid at the origin); the cloud and the
candidates are centred for scoring and the grasps returned in the cloud's own frame. A table the
object stands on (a single view of a scene) is found and left out of the object; grasps come from
its free side. A cloud too small, or of an object no gripper-sized thing could be in metres, is
refused naming the cloud.
"""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from zoo.errors import DataError
from zoo.geometry.poses import control_points
from zoo.interop.clouds import MAX_COORDINATE
from zoo.tog.sampler import GripperBoxes, sample_antipodal, support_plane
from zoo.viz import LabelPlacer

__all__ = ["predict_cloud", "draw_cloud_grasps", "MIN_POINTS", "MIN_OBJECT_SIZE", "MAX_OBJECT_SIZE"]

#: the fewest points of a cloud (on the object) that grasps are sampled on
MIN_POINTS = 10
#: the sizes (largest extent, metres) of an object a parallel-jaw gripper of GraspZoo's scale
#: grasps; outside them the cloud is taken for one in another unit
MIN_OBJECT_SIZE, MAX_OBJECT_SIZE = 0.005, 1.0


def predict_cloud(model, points: np.ndarray, task, object_class=None, normals: np.ndarray | None = None,
                  n: int = 10, sampler: dict | None = None, source: str = "points", support: bool = True) -> dict:
    """Ranked task-oriented grasps of a cloud.

    Args:
        model: a TOG model (``score``; ``affordance`` when it has an affordance head), or ``None``
            to return the candidates unscored (in sampling order).
        points: ``(N, 3)`` metres; ``normals``: outward normals (estimated when None).
        task, object_class: names or ids of the model's vocabulary (class unknown when None).
        n: grasps returned, best first.
        sampler: keyword arguments of :func:`~zoo.tog.sampler.sample_antipodal`.
        source: what the points are (the cloud file), named in errors.
        support: look for the table under the object (:func:`~zoo.tog.sampler.support_plane`); when
            there is one, its points are left out of the object (and of the model's input), kept
            for the collision check, and grasps come from its free side only.

    Returns ``{"grasps": [{"pose", "centre", "width", "score"}], "candidates": G, "affordance": (M,)
    or None, "poses": (G, 4, 4) all candidates, "scores": (G,) or None, "points": (M, 3) the
    object's points, "support": {"plane", "points"} or None, "counts": the sampler's counts}``.
    Points that are not a finite ``(N, 3)`` array within :data:`~zoo.interop.clouds.MAX_COORDINATE`
    metres, fewer than :data:`MIN_POINTS` points, and an object whose size cannot be in metres
    for the gripper (larger than :data:`MAX_OBJECT_SIZE`, smaller than :data:`MIN_OBJECT_SIZE`)
    are a :class:`~zoo.errors.DataError` naming ``source``; an object over twice the gripper's
    opening along every axis is a warning.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or not len(pts):
        raise DataError(f"{source}: expected a non-empty (N, 3) array of points, got shape {pts.shape}")
    if not np.isfinite(pts).all():
        raise DataError(f"{source}: {int((~np.isfinite(pts)).any(1).sum())} of {len(pts)} rows are not finite")
    if np.abs(pts).max() > MAX_COORDINATE:
        raise DataError(f"{source}: {int((np.abs(pts) > MAX_COORDINATE).any(1).sum())} of {len(pts)} have a coordinate "
                        f"beyond {MAX_COORDINATE:g} m (largest |x| {np.abs(pts).max():.3g}): are they in metres?")
    if len(pts) < MIN_POINTS:
        raise DataError(f"{source}: {len(pts)} point{'s' if len(pts) != 1 else ''}; grasp sampling needs a cloud of at "
                        f"least {MIN_POINTS} points on the object's surface")
    opts = dict(sampler or {})
    gripper = opts.get("gripper", GripperBoxes())
    found = support_plane(pts, seed=int(opts.get("seed", 0))) if support else None
    obj, obj_normals = pts, normals
    if found is not None:
        obj = pts[~found["inliers"]]
        obj_normals = None if normals is None else np.asarray(normals)[~found["inliers"]]
        if len(obj) < MIN_POINTS:
            raise DataError(f"{source}: {len(obj)} points above the support plane; grasp sampling needs at least "
                            f"{MIN_POINTS} on the object")
    _check_size(obj, gripper.width, source)
    cand = sample_antipodal(obj, obj_normals, **opts, collision_points=pts if found is not None else None,
                            plane=None if found is None else found["plane"])
    poses = cand["poses"]
    scores = affordance = None
    if model is not None:
        centroid = obj.mean(0)
        local_pts = (obj - centroid).astype(np.float32)
        local = poses.copy()
        local[:, :3, 3] -= centroid
        scores = np.asarray(model.score(local_pts, task, local.astype(np.float32), object_class=object_class),
                            dtype=np.float64) if len(poses) else np.zeros(0)
        try:
            affordance = np.asarray(model.affordance(local_pts, task, object_class=object_class), dtype=np.float64)
        except NotImplementedError:
            affordance = None
        order = np.argsort(-scores, kind="stable")
    else:
        order = np.arange(len(poses))
    grasps = [{"pose": poses[i].tolist(), "centre": cand["centres"][i].tolist(), "width": float(cand["widths"][i]),
               "score": None if scores is None else float(scores[i])} for i in order[:n]]
    plane = None if found is None else {"plane": found["plane"].tolist(), "points": int(found["inliers"].sum())}
    return {"grasps": grasps, "candidates": int(len(poses)), "affordance": affordance, "poses": poses,
            "scores": scores, "normals": cand["normals"], "points": obj, "support": plane, "counts": cand["counts"]}


def _check_size(obj: np.ndarray, opening: float, source: str) -> None:
    """The object's extents (along its principal axes) against the gripper's opening."""
    centred = obj - obj.mean(0)
    axes = np.linalg.svd(centred, full_matrices=False)[2]
    proj = centred @ axes.T
    extent = proj.max(0) - proj.min(0)
    largest = float(extent.max())
    if not MIN_OBJECT_SIZE <= largest <= MAX_OBJECT_SIZE:
        raise DataError(f"{source}: the object is {largest:.3g} m across ({largest / opening:.3g} times the gripper's "
                        f"{opening:g} m opening), not a size in metres for this gripper (from {MIN_OBJECT_SIZE:g} to "
                        f"{MAX_OBJECT_SIZE:g} m): give cloud_scale= (0.001 for millimetres, 0.01 for centimetres; "
                        f"cloud_scale={0.1 / largest:.2g} makes it 10 cm across)")
    if float(extent.min()) > 2 * opening:
        warnings.warn(f"{source}: the object is {extent.min():.3g} m to {largest:.3g} m across, over twice the gripper's "
                      f"{opening:g} m opening in every direction: only parts thinner than the opening can be grasped "
                      "(is the cloud in metres? cloud_scale= rescales it)", stacklevel=3)


def draw_cloud_grasps(path: str | Path, points: np.ndarray, poses: np.ndarray, colour_values: np.ndarray | None = None,
                      size: int = 640, scores: np.ndarray | None = None) -> Path:
    """Write a PNG: the cloud seen along its smallest principal axis (orthographic), coloured by
    ``colour_values`` in [0, 1] (affordance; grey without), with the grasps drawn as their
    fingers and palm (best first: the first is drawn thickest), each numbered by its rank beside
    the middle of its fingertips (labels never overlap: :class:`zoo.viz.LabelPlacer`)."""
    import cv2

    pts = np.asarray(points, dtype=np.float64)
    centre = pts.mean(0)
    _, _, vt = np.linalg.svd(pts - centre, full_matrices=False)
    axes = vt[:2]                       # view plane: the two largest principal axes
    uv = (pts - centre) @ axes.T
    cps = control_points(np.asarray(poses, dtype=np.float64)) if len(poses) else np.zeros((0, 6, 3))
    guv = (cps - centre) @ axes.T if len(cps) else np.zeros((0, 6, 2))
    every = np.concatenate([uv, guv.reshape(-1, 2)]) if len(guv) else uv
    lo, hi = every.min(0), every.max(0)
    scale = 0.9 * size / max(float((hi - lo).max()), 1e-9)
    off = size / 2 - scale * (lo + hi) / 2

    def pix(a):
        q = a * scale + off
        return np.stack([q[..., 0], size - 1 - q[..., 1]], -1)

    img = np.full((size, size, 3), 255, np.uint8)
    p = np.rint(pix(uv)).astype(int)
    depth_order = np.argsort((pts - centre) @ vt[2])
    if colour_values is None:
        colours = np.full((len(pts), 3), 150, np.uint8)
    else:
        v = np.clip(np.asarray(colour_values, dtype=np.float64), 0, 1)
        colours = cv2.applyColorMap(np.rint(v * 255).astype(np.uint8)[:, None], cv2.COLORMAP_JET)[:, 0]
    for i in depth_order:
        cv2.circle(img, (int(p[i, 0]), int(p[i, 1])), 2, tuple(int(c) for c in colours[i]), -1)
    for k in range(len(guv) - 1, -1, -1):
        q = np.rint(pix(guv[k])).astype(int)
        colour = (0, 160, 0) if k == 0 else (40, 40, 40)
        thick = 3 if k == 0 else 1
        for a, b in ((0, 1), (2, 3), (2, 4), (3, 5)):       # wrist-palm, palm bar, fingers
            cv2.line(img, tuple(map(int, q[a])), tuple(map(int, q[b])), colour, thick, cv2.LINE_AA)
    placer = LabelPlacer(img.shape, scale=0.45)
    if scores is not None and len(scores):
        title = f"best score {float(np.max(scores)):.3f}"
        (tw, th), base = cv2.getTextSize(title, cv2.FONT_HERSHEY_SIMPLEX, 0.6, 1)
        placer.block((10, 24 - th - 1, 10 + tw + 1, 24 + base + 1))
        cv2.putText(img, title, (10, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1)
    placer.draw_all(img, [(str(k + 1), pix((guv[k, 4] + guv[k, 5]) / 2), (0, 120, 0) if k == 0 else (0, 0, 0))
                          for k in range(len(guv))], background=(255, 255, 255))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), img)
    return path
