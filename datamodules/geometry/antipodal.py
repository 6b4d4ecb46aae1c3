"""Antipodal parallel-jaw grasps on a part-labelled cloud with normals, and the part each one holds.

Grasps. Antipodal parallel-jaw grasps in the gripper frame of :mod:`zoo.geometry.poses`
(:func:`antipodal_grasps`): a seed surface point ``p`` with outward normal ``n`` (seeds drawn
evenly over the object's parts so that small parts such as handles get grasps too); the ray
``p - s n`` is followed through the cloud to the first surface it leaves the object by (points
within ``ray_tol`` of the ray whose normal faces along it); the pair is antipodal when that
point's normal is within ``friction_deg`` of ``-n`` and the opening ``s + 2 clearance <=
GRIPPER_WIDTH``. The closing axis is ``-n``, the approach any direction perpendicular to it (random
roll), and the contact centre sits at ``z = r * depth`` with ``r`` drawn from ``depth_ratio``
(around 0.75). A grasp is rejected when any object point lies inside the palm box (``|x| <= w/2 +
finger_thickness``, ``|y| <= finger_half_width``, ``0 <= z < depth/2``) or inside either finger
(``w/2 < |x| <= w/2 + finger_thickness``, same ``y``, ``depth/2 <= z <= depth``), ``w`` the
pre-grasp opening (:func:`grasp_regions`); every rejection is counted by reason in ``stats``.

Held part. The *held part* of a grasp is the majority part label of the points between its
fingers (``|x| <= w/2``, ``|y| <= finger_half_width``, ``depth/2 <= z <= depth``;
:func:`held_parts`). For a task the label is 1 when the (class, task) pair is compatible and the
held part is the task's part, else 0 (:func:`datamodules.geometry.parts.task_labels`) — so
positives are a function of geometry (which part is where) and task only.
"""
from __future__ import annotations

import math

import numpy as np

from datamodules.geometry.parts import PARTS
from zoo.geometry.poses import GRIPPER_DEPTH, GRIPPER_WIDTH, grasp_pose

__all__ = ["grasp_regions", "held_parts", "antipodal_grasps"]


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
