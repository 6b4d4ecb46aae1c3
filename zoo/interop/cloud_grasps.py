"""Task-oriented grasps on any point cloud: antipodal candidates (:mod:`zoo.tog.sampler`) ranked
by a TOG model's task score, and a picture of the cloud coloured by affordance with the best
grasps drawn.

The TOG models are trained on object-centred clouds (centroid at the origin); the cloud and the
candidates are centred for scoring and the grasps returned in the cloud's own frame.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from zoo.geometry.poses import control_points
from zoo.tog.sampler import sample_antipodal

__all__ = ["predict_cloud", "draw_cloud_grasps"]


def predict_cloud(model, points: np.ndarray, task, object_class=None, normals: np.ndarray | None = None,
                  n: int = 10, sampler: dict | None = None) -> dict:
    """Ranked task-oriented grasps of a cloud.

    Args:
        model: a TOG model (``score``; ``affordance`` when it has an affordance head), or ``None``
            to return the candidates unscored (in sampling order).
        points: ``(N, 3)`` metres; ``normals``: outward normals (estimated when None).
        task, object_class: names or ids of the model's vocabulary (class unknown when None).
        n: grasps returned, best first.
        sampler: keyword arguments of :func:`~zoo.tog.sampler.sample_antipodal`.

    Returns ``{"grasps": [{"pose", "centre", "width", "score"}], "candidates": G, "affordance": (N,)
    or None, "poses": (G, 4, 4) all candidates, "scores": (G,) or None}``.
    """
    pts = np.asarray(points, dtype=np.float64)
    cand = sample_antipodal(pts, normals, **(sampler or {}))
    poses = cand["poses"]
    scores = affordance = None
    if model is not None:
        centroid = pts.mean(0)
        local_pts = (pts - centroid).astype(np.float32)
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
    return {"grasps": grasps, "candidates": int(len(poses)), "affordance": affordance, "poses": poses,
            "scores": scores, "normals": cand["normals"]}


def draw_cloud_grasps(path: str | Path, points: np.ndarray, poses: np.ndarray, colour_values: np.ndarray | None = None,
                      size: int = 640, scores: np.ndarray | None = None) -> Path:
    """Write a PNG: the cloud seen along its smallest principal axis (orthographic), coloured by
    ``colour_values`` in [0, 1] (affordance; grey without), with the grasps drawn as their
    fingers and palm (best first: the first is drawn thickest)."""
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
    if scores is not None and len(scores):
        cv2.putText(img, f"best score {float(np.max(scores)):.3f}", (10, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), img)
    return path
