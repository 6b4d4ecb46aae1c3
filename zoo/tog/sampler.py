"""Task-agnostic 6-DoF grasp candidates on any point cloud: an antipodal sampler.

For sampled pairs of points ``(p, q)`` whose outward normals oppose each other along the line
between them (each within ``cone_deg`` of it, the friction-cone test of antipodal grasps) and
whose distance fits the gripper's opening, the grasp closes along ``q - p`` at their midpoint;
``approaches`` approach directions are tried around the closing axis. A candidate is kept when
the opened gripper (two fingers and the palm, as boxes in the gripper frame of
:mod:`zoo.geometry.poses`) holds no point of the cloud, and the space between the fingers holds
some. Normals are estimated by PCA over ``k`` neighbours and oriented away from the cloud's
centroid when the file has none.

The candidates are ``(G, 4, 4)`` gripper poses in the cloud's frame, what the TOG models' ``score``
and the view-planning pipeline take.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from zoo.geometry.poses import GRASP_DEPTH_RATIO, GRIPPER_DEPTH, GRIPPER_WIDTH, grasp_pose, invert_pose

__all__ = ["GripperBoxes", "estimate_normals", "gripper_collisions", "sample_antipodal"]


@dataclass(frozen=True)
class GripperBoxes:
    """The opened parallel-jaw gripper as boxes in its frame (metres): fingers of ``finger_thickness``
    (along ``x``) by ``finger_width`` (``y``) from the palm at ``z = depth / 2`` to the tips at
    ``z = depth``, their inner faces at ``x = +-width / 2``; the palm a ``palm_thickness`` slab
    behind them spanning both fingers."""

    width: float = GRIPPER_WIDTH
    depth: float = GRIPPER_DEPTH
    finger_thickness: float = 0.01
    finger_width: float = 0.02
    palm_thickness: float = 0.02

    def boxes(self) -> np.ndarray:
        """``(3, 2, 3)``: ``[lo, hi]`` corners of the two fingers and the palm."""
        w, d, t, fw, pt = self.width / 2, self.depth, self.finger_thickness, self.finger_width / 2, self.palm_thickness
        return np.array([
            [[w, -fw, d / 2], [w + t, fw, d]],
            [[-w - t, -fw, d / 2], [-w, fw, d]],
            [[-w - t, -fw, d / 2 - pt], [w + t, fw, d / 2]],
        ])

    def closing_region(self) -> np.ndarray:
        """``[lo, hi]`` of the space between the fingers."""
        w, d, fw = self.width / 2, self.depth, self.finger_width / 2
        return np.array([[-w, -fw, d / 2], [w, fw, d]])


def estimate_normals(points: np.ndarray, k: int = 16) -> np.ndarray:
    """Unit normals ``(N, 3)``: the smallest principal axis of each point's ``k`` neighbours,
    oriented away from the cloud's centroid."""
    from scipy.spatial import cKDTree

    pts = np.asarray(points, dtype=np.float64)
    k = int(min(max(3, k), len(pts)))
    _, idx = cKDTree(pts).query(pts, k=k)
    nb = pts[idx] - pts[idx].mean(1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nb, nb)
    _, vecs = np.linalg.eigh(cov)
    normals = vecs[:, :, 0]
    out = pts - pts.mean(0)
    normals *= np.where(np.sum(normals * out, 1) < 0, -1.0, 1.0)[:, None]
    return normals


def _in_boxes(local: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """``local`` ``(..., 3)``, ``boxes`` ``(B, 2, 3)`` -> ``(..., B)`` inside flags."""
    lo, hi = boxes[:, 0], boxes[:, 1]
    return ((local[..., None, :] >= lo) & (local[..., None, :] <= hi)).all(-1)


def gripper_collisions(poses: np.ndarray, points: np.ndarray, gripper: GripperBoxes = GripperBoxes(),
                       tree=None, margin: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """``(collides (G,), points_between_fingers (G,))`` of gripper poses ``(G, 4, 4)`` against a cloud.

    The gripper's boxes are grown by ``margin`` on every side (a cloud samples its surface: a
    finger can pass between the points of a surface it cuts). Only the points within the
    gripper's bounding sphere are tested (found with a k-d tree of the cloud; pass ``tree`` to
    reuse one).
    """
    from scipy.spatial import cKDTree

    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    pts = np.asarray(points, dtype=np.float64)
    boxes, between = gripper.boxes(), gripper.closing_region()[None]
    boxes = boxes + np.array([-margin, margin])[None, :, None]
    corners = np.concatenate([boxes.reshape(-1, 3), between.reshape(-1, 3)])
    mid = (corners.min(0) + corners.max(0)) / 2
    radius = float(np.linalg.norm(corners.max(0) - corners.min(0)) / 2) + 1e-9
    tree = cKDTree(pts) if tree is None else tree
    world_mid = np.einsum("gij,j->gi", poses[:, :3, :3], mid) + poses[:, :3, 3]
    near = tree.query_ball_point(world_mid, radius)
    inv = invert_pose(poses)
    collides = np.zeros(len(poses), bool)
    held = np.zeros(len(poses), np.int64)
    for g, idx in enumerate(near):
        if not idx:
            continue
        local = pts[idx] @ inv[g, :3, :3].T + inv[g, :3, 3]
        collides[g] = _in_boxes(local, boxes).any()
        held[g] = int(_in_boxes(local, between).sum())
    return collides, held


def sample_antipodal(points: np.ndarray, normals: np.ndarray | None = None, n_grasps: int = 200,
                     n_anchors: int = 400, approaches: int = 8, cone_deg: float = 20.0,
                     gripper: GripperBoxes = GripperBoxes(), min_width: float = 0.002, seed: int = 0,
                     collision_points: np.ndarray | None = None, margin: float | None = None) -> dict:
    """Antipodal, collision-free grasp candidates on a cloud.

    Args:
        points: ``(N, 3)`` cloud, metres. ``normals``: ``(N, 3)`` outward normals (estimated when None).
        n_grasps: at most this many candidates are returned (spread over the anchors).
        n_anchors: points tried as the first contact.
        approaches: approach directions tried around each closing axis (evenly spaced).
        cone_deg: half-angle of the friction cone each contact normal must lie in.
        gripper: the gripper's geometry (its ``width`` is the largest opening).
        min_width: pairs closer than this are not grasps.
        collision_points: the cloud to check collisions against (default ``points``).
        margin: growth of the gripper's boxes in the collision check (default: 1.5 times the
            cloud's median nearest-neighbour spacing).

    Returns ``{"poses": (G, 4, 4), "centres": (G, 3), "widths": (G,), "contacts": (G, 2) indices,
    "normals": (N, 3)}``, candidates in the order they were found (anchors shuffled by ``seed``).
    """
    from scipy.spatial import cKDTree

    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 4:
        raise ValueError(f"points must be an (N, 3) array with N >= 4, got shape {pts.shape}")
    nrm = estimate_normals(pts) if normals is None else np.asarray(normals, dtype=np.float64)
    nrm = nrm / np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
    rng = np.random.default_rng(seed)
    tree = cKDTree(pts)
    cos_cone = np.cos(np.radians(cone_deg))
    max_open = gripper.width * 0.95
    anchors = rng.permutation(len(pts))[:n_anchors]
    centres, closings, widths, contacts = [], [], [], []
    for i in anchors:
        cand = np.asarray(tree.query_ball_point(pts[i], max_open), dtype=np.intp)
        if len(cand) == 0:
            continue
        d = pts[cand] - pts[i]
        dist = np.linalg.norm(d, axis=1)
        ok = dist >= min_width
        cand, d, dist = cand[ok], d[ok], dist[ok]
        if len(cand) == 0:
            continue
        u = d / dist[:, None]
        # outward normal at p opposes the line into the object, at q it follows it
        good = (u @ -nrm[i] >= cos_cone) & (np.sum(nrm[cand] * u, 1) >= cos_cone)
        if not good.any():
            continue
        j = cand[good][np.argmax((u[good] @ -nrm[i]) + np.sum(nrm[cand[good]] * u[good], 1))]
        centres.append((pts[i] + pts[j]) / 2)
        closings.append((pts[j] - pts[i]) / np.linalg.norm(pts[j] - pts[i]))
        widths.append(float(np.linalg.norm(pts[j] - pts[i])))
        contacts.append((int(i), int(j)))
    empty = {"poses": np.zeros((0, 4, 4)), "centres": np.zeros((0, 3)), "widths": np.zeros(0),
             "contacts": np.zeros((0, 2), np.int64), "normals": nrm}
    if not centres:
        return empty
    c, x = np.array(centres), np.array(closings)
    # approach directions around each closing axis
    ref = np.where(np.abs(x[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    e1 = np.cross(x, ref)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(x, e1)
    angles = np.arange(approaches) * (2 * np.pi / approaches)
    a = np.cos(angles)[None, :, None] * e1[:, None] + np.sin(angles)[None, :, None] * e2[:, None]
    poses = grasp_pose(np.repeat(c[:, None], approaches, 1), np.repeat(x[:, None], approaches, 1), a,
                       depth_ratio=GRASP_DEPTH_RATIO, depth=gripper.depth).reshape(-1, 4, 4)
    target = pts if collision_points is None else np.asarray(collision_points, dtype=np.float64)
    target_tree = tree if collision_points is None else cKDTree(target)
    if margin is None:
        margin = 1.5 * float(np.median(target_tree.query(target, k=2)[0][:, 1]))
    collide, held = gripper_collisions(poses, target, gripper, tree=target_tree, margin=margin)
    keep = ~collide & (held > 0)
    pair = np.repeat(np.arange(len(c)), approaches)[keep]
    poses = poses[keep]
    if len(poses) > n_grasps:
        # spread over the contact pairs: every pair's first approach before any pair's second
        rank = np.arange(len(pair)) - np.searchsorted(pair, pair)
        order = np.lexsort((rng.random(len(pair)), rank))
        sel = np.sort(order[:n_grasps])
        poses, pair = poses[sel], pair[sel]
    return {"poses": poses, "centres": c[pair], "widths": np.array(widths)[pair],
            "contacts": np.array(contacts, np.int64)[pair], "normals": nrm}
