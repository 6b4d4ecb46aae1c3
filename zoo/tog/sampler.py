"""Task-agnostic 6-DoF grasp candidates on any point cloud: an antipodal sampler.

For sampled pairs of points ``(p, q)`` whose outward normals oppose each other along the line
between them (each within ``cone_deg`` of it, the friction-cone test of antipodal grasps) and
whose distance fits the gripper's opening, the grasp closes along ``q - p`` at their midpoint;
``approaches`` approach directions are tried around the closing axis. A candidate is kept when
the opened gripper (two fingers and the palm, as boxes in the gripper frame of
:mod:`zoo.geometry.poses`) holds no point of the cloud, and the space between the fingers holds
some; a pose whose palm hits the object is backed off towards the finger tips (``depth_ratios``).
Given a support plane (:func:`support_plane`, the table under the object), candidates that approach
from below it or reach through it are rejected. Normals are estimated by PCA over ``k`` neighbours
and oriented away from the cloud's centroid when the file has none.

The candidates are ``(G, 4, 4)`` gripper poses in the cloud's frame, what the TOG models' ``score``
and the view-planning pipeline take.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from zoo._optional import MissingDependency, import_open3d
from zoo.geometry.poses import GRASP_DEPTH_RATIO, GRIPPER_DEPTH, GRIPPER_WIDTH, grasp_pose, invert_pose

__all__ = ["GripperBoxes", "estimate_normals", "gripper_collisions", "sample_antipodal", "support_plane"]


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


#: a candidate whose approach direction rises above the support plane by more than this sine (about 5 degrees)
#: comes from below it
_FROM_BELOW = 0.087


def support_plane(points: np.ndarray, threshold: float = 0.005, min_fraction: float = 0.15, seed: int = 0,
                  iterations: int = 500) -> dict | None:
    """The table an object stands on, or ``None`` when the cloud shows none.

    The largest plane (RANSAC: open3d's ``segment_plane`` when open3d loads, else the same search in
    numpy) within ``threshold`` metres is a support when it holds at least ``min_fraction`` of the
    points, at least 95% of the other points lie on one side of it (that side is the free side,
    ``normal`` points into it), and it extends beyond the object: the bounding box of its inliers
    in the plane covers at least 1.5 times the area of the object's projection (an object's own
    flat face is no wider than the object).

    Returns ``{"plane": (4,) [n, d] with n.x + d = 0 and n towards the object, "inliers": (N,) bool}``.
    """
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) < 10:
        return None
    try:
        o3d = import_open3d()
        o3d.utility.random.seed(int(seed))
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
        model, idx = cloud.segment_plane(distance_threshold=float(threshold), ransac_n=3, num_iterations=int(iterations))
        plane = np.asarray(model, dtype=np.float64)
        inliers = np.zeros(len(pts), bool)
        inliers[np.asarray(idx, dtype=np.intp)] = True
    except MissingDependency:
        plane, inliers = _ransac_plane(pts, threshold, seed, iterations)
    norm = np.linalg.norm(plane[:3])
    if not norm > 0 or inliers.sum() < max(min_fraction * len(pts), 3):
        return None
    plane = plane / norm
    rest = pts[~inliers]
    if len(rest) < 4:
        return None
    side = rest @ plane[:3] + plane[3]
    up = float(np.mean(side > 0))
    if max(up, 1 - up) < 0.95:
        return None
    if up < 0.5:
        plane = -plane
    # in-plane axes: the extent of the inliers against the object's projection
    e1 = np.cross(plane[:3], [1.0, 0, 0] if abs(plane[0]) < 0.9 else [0, 1.0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(plane[:3], e1)
    axes = np.stack([e1, e2], 1)

    def area(q):
        uv = q @ axes
        return float(np.prod(uv.max(0) - uv.min(0)))

    if area(pts[inliers]) < 1.5 * area(rest):
        return None
    return {"plane": plane, "inliers": inliers}


def _ransac_plane(pts: np.ndarray, threshold: float, seed: int, iterations: int) -> tuple[np.ndarray, np.ndarray]:
    """The plane through three sampled points with the most points within ``threshold``, refitted by
    least squares to its inliers."""
    rng = np.random.default_rng(seed)
    best, best_count = np.zeros(4), -1
    for _ in range(int(iterations)):
        a, b, c = pts[rng.choice(len(pts), 3, replace=False)]
        n = np.cross(b - a, c - a)
        norm = np.linalg.norm(n)
        if norm < 1e-12:
            continue
        n /= norm
        count = int((np.abs(pts @ n - n @ a) <= threshold).sum())
        if count > best_count:
            best, best_count = np.append(n, -n @ a), count
    inliers = np.abs(pts @ best[:3] + best[3]) <= threshold
    if inliers.sum() >= 3:
        q = pts[inliers]
        centre = q.mean(0)
        n = np.linalg.svd(q - centre, full_matrices=False)[2][2]
        refit = np.abs((pts - centre) @ n) <= threshold
        if refit.sum() >= inliers.sum():
            best, inliers = np.append(n, -n @ centre), refit
    return best, inliers


def _box_corners(gripper: GripperBoxes) -> np.ndarray:
    """``(24, 3)`` corners of the gripper's three boxes, in its frame."""
    boxes = gripper.boxes()
    pick = np.array(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij")).reshape(3, -1).T     # (8, 3) lo/hi choice
    return np.concatenate([np.take_along_axis(box, pick, 0) for box in boxes])


def sample_antipodal(points: np.ndarray, normals: np.ndarray | None = None, n_grasps: int = 200,
                     n_anchors: int = 400, approaches: int = 8, cone_deg: float = 20.0,
                     gripper: GripperBoxes = GripperBoxes(), min_width: float = 0.002, seed: int = 0,
                     collision_points: np.ndarray | None = None, margin: float | None = None,
                     depth_ratios: tuple[float, ...] = (GRASP_DEPTH_RATIO, 0.85, 0.95),
                     plane: np.ndarray | None = None) -> dict:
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
        depth_ratios: where the grasp centre may sit along the fingers (fractions of the gripper's
            depth from the palm), tried in turn: a pose whose palm hits the object at the first is
            backed off towards the finger tips.
        plane: ``(4,)`` support plane ``n.x + d = 0`` with ``n`` towards the free side
            (:func:`support_plane`): candidates approaching from below it, or with a part of the
            gripper below it, are rejected.

    Returns ``{"poses": (G, 4, 4), "centres": (G, 3), "widths": (G,), "contacts": (G, 2) indices,
    "normals": (N, 3), "counts": {...}}``, candidates in the order they were found (anchors
    shuffled by ``seed``). ``counts`` says where the candidates went: ``anchors`` tried,
    ``no_partner`` (no point within the opening), ``not_antipodal`` (no partner in the friction
    cones), ``pairs``, ``poses`` (pairs x approaches), then per pose the reason it was dropped
    (``approach_from_below``, ``penetrates_support``, ``collides``, ``empty_between_fingers``,
    judged at the last depth tried) and ``kept``.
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
    counts = dict.fromkeys(("anchors", "no_partner", "not_antipodal", "pairs", "poses", "approach_from_below",
                            "penetrates_support", "collides", "empty_between_fingers", "kept"), 0)
    counts["anchors"] = int(len(anchors))
    centres, closings, widths, contacts = [], [], [], []
    for i in anchors:
        cand = np.asarray(tree.query_ball_point(pts[i], max_open), dtype=np.intp)
        d = pts[cand] - pts[i]
        dist = np.linalg.norm(d, axis=1)
        ok = dist >= min_width
        cand, d, dist = cand[ok], d[ok], dist[ok]
        if len(cand) == 0:
            counts["no_partner"] += 1
            continue
        u = d / dist[:, None]
        # outward normal at p opposes the line into the object, at q it follows it
        good = (u @ -nrm[i] >= cos_cone) & (np.sum(nrm[cand] * u, 1) >= cos_cone)
        if not good.any():
            counts["not_antipodal"] += 1
            continue
        j = cand[good][np.argmax((u[good] @ -nrm[i]) + np.sum(nrm[cand[good]] * u[good], 1))]
        centres.append((pts[i] + pts[j]) / 2)
        closings.append((pts[j] - pts[i]) / np.linalg.norm(pts[j] - pts[i]))
        widths.append(float(np.linalg.norm(pts[j] - pts[i])))
        contacts.append((int(i), int(j)))
    counts["pairs"] = len(centres)
    empty = {"poses": np.zeros((0, 4, 4)), "centres": np.zeros((0, 3)), "widths": np.zeros(0),
             "contacts": np.zeros((0, 2), np.int64), "normals": nrm, "counts": counts}
    if not centres:
        return empty
    c, x = np.array(centres), np.array(closings)
    # approach directions around each closing axis
    ref = np.where(np.abs(x[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    e1 = np.cross(x, ref)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(x, e1)
    angles = np.arange(approaches) * (2 * np.pi / approaches)
    a = (np.cos(angles)[None, :, None] * e1[:, None] + np.sin(angles)[None, :, None] * e2[:, None]).reshape(-1, 3)
    cs, xs = np.repeat(c, approaches, 0), np.repeat(x, approaches, 0)
    counts["poses"] = len(a)
    target = pts if collision_points is None else np.asarray(collision_points, dtype=np.float64)
    target_tree = tree if collision_points is None else cKDTree(target)
    if margin is None:
        margin = 1.5 * float(np.median(target_tree.query(target, k=2)[0][:, 1]))
    pending = np.ones(len(a), bool)
    if plane is not None:
        plane = np.asarray(plane, dtype=np.float64)
        below = a @ plane[:3] > _FROM_BELOW            # the approach (palm -> object) rises: the palm is below
        counts["approach_from_below"] = int(below.sum())
        pending &= ~below
    corners = _box_corners(gripper)
    reason = np.full(len(a), "", dtype=object)
    found = np.zeros((len(a), 4, 4))
    for ratio in depth_ratios:
        idx = np.flatnonzero(pending)
        if not len(idx):
            break
        poses = grasp_pose(cs[idx], xs[idx], a[idx], depth_ratio=ratio, depth=gripper.depth)
        ok = np.ones(len(idx), bool)
        if plane is not None:
            world = np.einsum("gij,kj->gki", poses[:, :3, :3], corners) + poses[:, None, :3, 3]
            low = (world @ plane[:3] + plane[3]).min(1) < -margin
            reason[idx[low]] = "penetrates_support"
            ok &= ~low
        sub, poses = idx[ok], poses[ok]
        collide, held = gripper_collisions(poses, target, gripper, tree=target_tree, margin=margin)
        reason[sub[collide]] = "collides"
        reason[sub[~collide & (held == 0)]] = "empty_between_fingers"
        good = ~collide & (held > 0)
        found[sub[good]] = poses[good]
        pending[sub[good]] = False
        reason[sub[good]] = "kept"
    for key in ("penetrates_support", "collides", "empty_between_fingers", "kept"):
        counts[key] = int((reason == key).sum())
    keep = reason == "kept"
    pair = np.repeat(np.arange(len(c)), approaches)[keep]
    poses = found[keep]
    if len(poses) > n_grasps:
        # spread over the contact pairs: every pair's first approach before any pair's second
        rank = np.arange(len(pair)) - np.searchsorted(pair, pair)
        order = np.lexsort((rng.random(len(pair)), rank))
        sel = np.sort(order[:n_grasps])
        poses, pair = poses[sel], pair[sel]
    return {"poses": poses, "centres": c[pair], "widths": np.array(widths)[pair],
            "contacts": np.array(contacts, np.int64)[pair], "normals": nrm, "counts": counts}
