"""Affordance-VP: one-step, affordance-guided view planning (GraspZoo's version of the view
planner of GCNGrasp-VP, Tong et al., 2026).

Instead of reconstructing the scene or maximising an information gain, the camera is moved once
to see the part of the object that the task's affordance field points at:

1. **Affordance on the cloud.** A per-point affordance ``a_i in [0, 1]`` (TOG-v2's affordance
   head, or the ground-truth "oracle" field) is brought to every point of the observed cloud:
   given on the same points it is used as is; given on a subset (``affordance_points``) it is
   interpolated by :func:`upsample_affordance` (k-NN inverse-distance weights, k = 3 as
   PointNet++'s feature propagation; k = 1 is nearest neighbour).
2. **Target region.** Points with ``a_i >= percentile_q(a)`` are kept and clustered with DBSCAN
   (Ester et al. 1996; open3d's ``PointCloud.cluster_dbscan``, imported lazily, or scikit-learn's
   ``DBSCAN``, which gives the same clusters: see :func:`dbscan_labels`); the cluster with
   the highest summed affordance is the target region and its affordance-weighted centre the
   target ``t``. DBSCAN that finds only noise (or too few kept points) falls back to the
   affordance-weighted centroid of the kept points, with a warning and ``details["fallback"]``.
3. **Candidates.** ``n_candidates`` camera positions ``e_c`` on a gravity-constrained spherical
   cap of radius ``radius`` around the object centroid ``o`` (elevation in
   ``[min_elevation_deg, max_elevation_deg]``, a Fibonacci lattice: near-uniform, deterministic);
   every camera looks at ``t`` with the world ``up`` vector (:func:`zoo.geometry.poses.look_at`).
4. **Task-aware loss** per candidate (:func:`candidate_losses`, all candidates in one vectorised
   pass), ``L_c = w_o L_orient + w_occ L_occ + w_e L_elev``:

   * ``L_orient = angle(v_c, -d) / pi`` with ``v_c = (t - e_c)/|t - e_c|`` the view direction and
     ``d = (t - o)/|t - o|`` the direction from the centroid to the target: 0 for a camera on the
     target's side looking straight at it, 1 for one behind the object (0 for all when ``t = o``).
   * ``L_occ = 1 - exp(-sum_j k_j / occlusion_points)`` over obstacle points ``q_j`` with
     ``k_j = exp(-alpha_j^2 / 2 sigma^2) * s(u_j) * s(|t - e_c| - margin - u_j)``:
     ``alpha_j`` the angle between the ray ``e_c -> t`` and ``e_c -> q_j``, ``sigma =
     occlusion_angle_deg``, ``u_j = (q_j - e_c) . v_c`` the projected distance along the ray and
     ``s`` a logistic step of width ``occlusion_softness`` metres: points near the ray and between
     the camera and the target cost, points behind the target or the camera do not. The angular
     kernel is cut at ``6 sigma`` (``k_j = 0`` beyond: a weight below ``1.5e-8``), so only the
     candidate-point pairs inside it are evaluated.
   * ``L_elev = (phi_c - phi_min) / (phi_max - phi_min)`` with ``phi_c`` the elevation: higher
     views cost more (a higher arm pose, a flatter view of a table-top object).

   The chosen view is ``argmin_c L_c``.
"""
from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np

from zoo._optional import MissingDependency, import_open3d, import_optional
from zoo.errors import ConfigError
from zoo.geometry.poses import look_at

__all__ = ["AffordanceVP", "upsample_affordance", "hemisphere_positions", "candidate_losses", "dbscan_labels",
           "resolve_cluster_backend", "CLUSTER_BACKENDS",
           "PLANNER_DEFAULTS"]

#: defaults of :class:`AffordanceVP` (also ``configs/plan.yaml``'s ``planner`` block)
PLANNER_DEFAULTS: dict[str, Any] = {
    "percentile": 90.0, "eps": 0.02, "min_points": 4, "radius": 0.5, "n_candidates": 256,
    "min_elevation_deg": 15.0, "max_elevation_deg": 80.0, "w_orientation": 1.0, "w_occlusion": 1.0,
    "w_elevation": 0.1, "occlusion_angle_deg": 5.0, "occlusion_points": 20.0, "occlusion_margin": 0.03,
    "occlusion_softness": 0.01, "upsample_k": 3, "up": (0.0, 0.0, 1.0), "cluster_backend": "auto",
    "chunk_pairs": 65_536,
}


# -- pieces ---------------------------------------------------------------------------------------
def upsample_affordance(points: np.ndarray, sub_points: np.ndarray, sub_values: np.ndarray, k: int = 3,
                        chunk: int = 4096) -> np.ndarray:
    """Affordance at ``points (N, 3)`` from values ``(M,)`` at ``sub_points (M, 3)``: k-NN
    inverse-distance interpolation (PointNet++ Eq. 2 with ``p = 2``; ``k = 1`` = nearest
    neighbour). A point that coincides with a subset point takes its value exactly."""
    pts = np.asarray(points, np.float64)
    sub = np.asarray(sub_points, np.float64)
    val = np.asarray(sub_values, np.float64).reshape(-1)
    if sub.ndim != 2 or sub.shape[1] != 3 or len(sub) != len(val) or len(sub) == 0:
        raise ValueError(f"affordance_points must be (M, 3) with M = len(affordance) > 0, got {sub.shape} and {val.shape}")
    k = max(1, min(int(k), len(sub)))
    out = np.empty(len(pts))
    for s in range(0, len(pts), chunk):            # chunks over points bound memory only
        d2 = ((pts[s:s + chunk, None, :] - sub[None]) ** 2).sum(-1)
        idx = np.argpartition(d2, k - 1, axis=1)[:, :k] if k < len(sub) else np.broadcast_to(np.arange(len(sub)), d2.shape)
        dk = np.take_along_axis(d2, idx, 1)
        w = 1.0 / np.maximum(dk, 1e-16)
        out[s:s + chunk] = (w * val[idx]).sum(1) / w.sum(1)
    return out


def hemisphere_positions(n: int, centre, radius: float, min_elevation_deg: float, max_elevation_deg: float) -> np.ndarray:
    """``n`` points ``(n, 3)`` on the spherical cap ``elevation in [min, max]`` of radius ``radius``
    around ``centre``: a Fibonacci lattice, uniform in area (``sin(elevation)`` uniform) and deterministic."""
    i = np.arange(n) + 0.5
    s0, s1 = math.sin(math.radians(min_elevation_deg)), math.sin(math.radians(max_elevation_deg))
    z = s0 + (s1 - s0) * i / n
    az = i * math.pi * (3.0 - math.sqrt(5.0))
    r = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
    return np.asarray(centre, np.float64) + radius * np.stack([r * np.cos(az), r * np.sin(az), z], -1)


#: the angular kernel is cut at this many sigma (exp(-18) = 1.5e-8 of a point's weight beyond it)
KERNEL_CUT = 6.0


def _logistic(x: np.ndarray, width: float) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(x / (2.0 * width)))


def candidate_losses(eyes: np.ndarray, target: np.ndarray, centroid: np.ndarray, obstacles: np.ndarray | None, *,
                     min_elevation_deg: float, max_elevation_deg: float, occlusion_angle_deg: float,
                     occlusion_points: float, occlusion_margin: float, occlusion_softness: float,
                     up=(0.0, 0.0, 1.0), chunk_pairs: int = 65_536) -> dict[str, np.ndarray]:
    """The three loss terms ``(C,)`` of candidate camera positions ``eyes (C, 3)`` (see the module
    docstring for the equations); one vectorised pass over candidates (and obstacle points),
    split into blocks of ``chunk_pairs`` candidate-point pairs (cache and memory only)."""
    eyes = np.asarray(eyes, np.float64).reshape(-1, 3)
    t = np.asarray(target, np.float64)
    o = np.asarray(centroid, np.float64)
    upv = np.asarray(up, np.float64)
    upv = upv / np.linalg.norm(upv)
    ray = t - eyes
    length = np.linalg.norm(ray, axis=1)
    v = ray / np.maximum(length, 1e-12)[:, None]
    d = t - o
    dn = np.linalg.norm(d)
    if dn > 1e-9:
        cos = np.clip(v @ (-d / dn), -1.0, 1.0)
        orient = np.arccos(cos) / math.pi
    else:
        orient = np.zeros(len(eyes))
    rel = eyes - o
    el = np.arcsin(np.clip((rel @ upv) / np.maximum(np.linalg.norm(rel, axis=1), 1e-12), -1.0, 1.0))
    lo, hi = math.radians(min_elevation_deg), math.radians(max_elevation_deg)
    elev = np.clip((el - lo) / max(hi - lo, 1e-12), 0.0, 1.0)
    occ = np.zeros(len(eyes))
    if obstacles is not None and len(obstacles):
        q = np.asarray(obstacles, np.float64).reshape(-1, 3)
        sig = math.radians(occlusion_angle_deg)
        cos_cut = math.cos(min(KERNEL_CUT * sig, math.pi))
        qq = (q * q).sum(1)
        block = max(1, int(chunk_pairs) // max(len(q), 1))
        for s in range(0, len(eyes), block):
            e, vv, ln = eyes[s:s + block], v[s:s + block], length[s:s + block]
            # |q - e|^2 and (q - e) . v for every pair by two matrix products (no (C, P, 3) array)
            dist = np.sqrt(np.maximum((e * e).sum(1)[:, None] - 2.0 * (e @ q.T) + qq[None], 1e-24))
            u = vv @ q.T - (e * vv).sum(1)[:, None]
            cos = u / dist
            ci, pj = np.nonzero(cos > cos_cut)                      # only pairs inside the kernel's support
            uu = u[ci, pj]
            alpha = np.arccos(np.clip(cos[ci, pj], -1.0, 1.0))
            k = np.exp(-0.5 * (alpha / sig) ** 2) * _logistic(uu, occlusion_softness) \
                * _logistic(ln[ci] - occlusion_margin - uu, occlusion_softness)
            occ[s:s + block] = 1.0 - np.exp(-np.bincount(ci, k, minlength=len(e)) / occlusion_points)
    return {"orientation": orient, "occlusion": occ, "elevation": elev, "elevation_deg": np.degrees(el)}


CLUSTER_BACKENDS = ("auto", "open3d", "sklearn")
_auto_backend: list[str] = []        # the backend "auto" resolved to, once per process


def resolve_cluster_backend(backend: str) -> str:
    """The DBSCAN implementation that ``backend`` means here: ``open3d`` or ``sklearn`` as asked,
    and for ``auto`` open3d when it loads, else scikit-learn (said once per process, with why).

    Asking for ``open3d`` when it cannot load raises a one-line :class:`ConfigError` naming
    ``planner.cluster_backend`` and the fix.
    """
    if backend not in CLUSTER_BACKENDS:
        raise ConfigError("planner.cluster_backend", f"must be one of {', '.join(CLUSTER_BACKENDS)}, got {backend!r}")
    if backend == "open3d":
        try:
            import_open3d()
        except MissingDependency as err:
            raise ConfigError("planner.cluster_backend",
                              f"open3d was asked for but cannot be loaded ({err.reason}); install GraspZoo's '3d' "
                              "extra (pip install -e '.[3d]') or set planner.cluster_backend=sklearn "
                              "(the same clusters)") from None
        return backend
    if backend == "sklearn":
        return backend
    if not _auto_backend:
        try:
            import_open3d()
            _auto_backend.append("open3d")
        except MissingDependency as err:
            warnings.warn(f"planner.cluster_backend=auto: open3d cannot be loaded ({err.reason}); "
                          "clustering with scikit-learn's DBSCAN, which gives the same clusters", stacklevel=3)
            _auto_backend.append("sklearn")
    return _auto_backend[0]


def dbscan_labels(points: np.ndarray, eps: float, min_points: int, backend: str = "auto") -> np.ndarray:
    """DBSCAN cluster labels ``(K,)`` (−1 = noise) of ``points (K, 3)``: open3d's
    ``cluster_dbscan`` (imported on first use: open3d is heavy) or scikit-learn's DBSCAN, the same
    definition (a core point has ``min_points`` neighbours within ``eps``, counting itself).
    ``backend`` is ``auto`` (open3d when it loads, else scikit-learn), ``open3d`` or ``sklearn``;
    see :func:`resolve_cluster_backend`."""
    backend = resolve_cluster_backend(backend)
    pts = np.ascontiguousarray(points, np.float64)
    if len(pts) == 0:
        return np.zeros(0, np.int64)
    if backend == "open3d":
        o3d = import_open3d()
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
        return np.asarray(pc.cluster_dbscan(eps=float(eps), min_points=int(min_points), print_progress=False), np.int64)
    try:
        cluster = import_optional("sklearn.cluster")
    except MissingDependency as err:
        raise ConfigError("planner.cluster_backend", f"scikit-learn cannot be loaded ({err.reason}); "
                                                     "install GraspZoo's '3d' extra: pip install -e '.[3d]'") from None
    return cluster.DBSCAN(eps=float(eps), min_samples=int(min_points)).fit_predict(pts).astype(np.int64)


# -- the planner ----------------------------------------------------------------------------------
class AffordanceVP:
    """One-step affordance-guided view planner (see the module docstring for every step).

    Args (defaults in :data:`PLANNER_DEFAULTS`; errors name ``planner.<key>``):
        percentile: affordance percentile above which points form the target candidates (90:
            the top tenth of a cloud — about one part of a hand-held object).
        eps: DBSCAN neighbourhood radius, metres (0.02: twice the ~1 cm spacing of a
            1-2 k-point hand-held object cloud).
        min_points: DBSCAN core-point count (4); when fewer points pass the percentile, the
            ``min_points`` highest-affordance points are kept instead (a sparse partial view).
        radius: camera distance from the object centroid, metres (0.5: the synthetic views' 0.5-0.7 m).
        n_candidates: candidate positions on the cap (256: planning stays in milliseconds;
            the benchmark goes to 10,000).
        min_elevation_deg, max_elevation_deg: the gravity-constrained cap (15-80°: above the
            table, short of the singular top-down view).
        w_orientation, w_occlusion, w_elevation: loss weights (1, 1, 0.1: seeing the part matters
            most, a gentle preference for lower views).
        occlusion_angle_deg: σ of the angular kernel (5°: about a 4 cm wide corridor at 0.5 m,
            the size of a handle).
        occlusion_points: obstacle-point mass that makes ``L_occ = 1 - 1/e`` (20 points).
        occlusion_margin: obstacle points within this distance (metres) in front of the target
            do not count (0.03: the target region's own extent).
        occlusion_softness: width of the logistic steps along the ray, metres (0.01).
        upsample_k: neighbours of the affordance upsampling (3; 1 = nearest neighbour).
        up: world up vector (gravity opposite), default +z.
        cluster_backend: ``auto`` (default: open3d when it loads, else scikit-learn, said once),
            ``open3d`` (an error naming this key when open3d cannot load) or ``sklearn``.
        chunk_pairs: candidate-obstacle pairs per vectorised block (65,536: the block's arrays stay in
            cache, 2-5x faster than one 4 M-pair block at 10,000 candidates; results do not depend on it).
    """

    def __init__(self, **kwargs: Any):
        unknown = sorted(set(kwargs) - set(PLANNER_DEFAULTS))
        if unknown:
            raise ConfigError(f"planner.{unknown[0]}", f"unknown option; expected one of {', '.join(PLANNER_DEFAULTS)}")
        cfg = {**PLANNER_DEFAULTS, **kwargs}

        def num(key, lo=None, hi=None, lo_open=False, integer=False):
            val = cfg[key]
            if isinstance(val, bool) or not isinstance(val, (int, float, np.integer, np.floating)):
                raise ConfigError(f"planner.{key}", f"must be a number, got {val!r}")
            if integer and int(val) != val:
                raise ConfigError(f"planner.{key}", f"must be an integer, got {val!r}")
            bad = (lo is not None and (val <= lo if lo_open else val < lo)) or (hi is not None and val > hi)
            if bad or not math.isfinite(val):
                rng = f"{'(' if lo_open else '['}{lo}, {hi if hi is not None else 'inf'}]"
                raise ConfigError(f"planner.{key}", f"must be in {rng}, got {val!r}")
            return int(val) if integer else float(val)

        self.percentile = num("percentile", 0.0, 100.0)
        self.eps = num("eps", 0.0, lo_open=True)
        self.min_points = num("min_points", 1, integer=True)
        self.radius = num("radius", 0.0, lo_open=True)
        self.n_candidates = num("n_candidates", 1, integer=True)
        self.min_elevation_deg = num("min_elevation_deg", -90.0, 90.0)
        self.max_elevation_deg = num("max_elevation_deg", -90.0, 90.0)
        if self.max_elevation_deg <= self.min_elevation_deg:
            raise ConfigError("planner.max_elevation_deg", f"must exceed min_elevation_deg={self.min_elevation_deg}, "
                                                           f"got {self.max_elevation_deg}")
        self.w_orientation, self.w_occlusion, self.w_elevation = (num(k, 0.0) for k in ("w_orientation", "w_occlusion", "w_elevation"))
        self.occlusion_angle_deg = num("occlusion_angle_deg", 0.0, 180.0, lo_open=True)
        self.occlusion_points = num("occlusion_points", 0.0, lo_open=True)
        self.occlusion_margin = num("occlusion_margin", 0.0)
        self.occlusion_softness = num("occlusion_softness", 0.0, lo_open=True)
        self.upsample_k = num("upsample_k", 1, integer=True)
        self.chunk_pairs = num("chunk_pairs", 1, integer=True)
        up = np.asarray(cfg["up"], np.float64).reshape(-1)
        if up.shape != (3,) or not np.isfinite(up).all() or np.linalg.norm(up) < 1e-9:
            raise ConfigError("planner.up", f"must be a non-zero 3-vector, got {cfg['up']!r}")
        self.up = up / np.linalg.norm(up)
        if cfg["cluster_backend"] not in CLUSTER_BACKENDS:
            raise ConfigError("planner.cluster_backend",
                              f"must be one of {', '.join(CLUSTER_BACKENDS)}, got {cfg['cluster_backend']!r}")
        if cfg["cluster_backend"] == "open3d":
            resolve_cluster_backend("open3d")           # fail here, before any work, when it cannot load
        self.cluster_backend = cfg["cluster_backend"]

    def config(self) -> dict[str, Any]:
        """The planner's settings as plain values."""
        return {k: (self.up.tolist() if k == "up" else getattr(self, k)) for k in PLANNER_DEFAULTS}

    # -- steps ----------------------------------------------------------------------------------
    def full_affordance(self, points: np.ndarray, affordance, affordance_points=None) -> np.ndarray:
        """Step 1: affordance ``(N,)`` on every point (same length: as is; else upsampled from ``affordance_points``)."""
        a = np.asarray(affordance, np.float64).reshape(-1)
        if affordance_points is None:
            if len(a) != len(points):
                raise ValueError(f"affordance has {len(a)} values for {len(points)} points; pass affordance_points "
                                 "(the points it was computed on) to upsample it")
            return a
        return upsample_affordance(points, affordance_points, a, self.upsample_k)

    def target(self, points: np.ndarray, affordance: np.ndarray) -> tuple[np.ndarray, dict]:
        """Step 2: target centre ``(3,)`` and cluster info (kept indices, labels, per-cluster sums, fallback)."""
        thr = float(np.percentile(affordance, self.percentile))
        kept = np.flatnonzero(affordance >= thr)
        if len(kept) < self.min_points:   # a sparse view: keep the min_points best points instead
            kept = np.sort(np.argsort(-affordance, kind="stable")[: min(self.min_points, len(affordance))])
        labels = dbscan_labels(points[kept], self.eps, self.min_points, self.cluster_backend)
        info: dict[str, Any] = {"threshold": thr, "kept_index": kept, "labels": labels, "fallback": None}
        ids = np.unique(labels[labels >= 0])
        w = np.maximum(affordance[kept], 0.0)
        if len(ids) == 0:
            reason = (f"DBSCAN (eps={self.eps}, min_points={self.min_points}) found only noise among the {len(kept)} "
                      f"points above the {self.percentile:g}th affordance percentile; target = their affordance-weighted centroid")
            warnings.warn(f"AffordanceVP: {reason}", RuntimeWarning, stacklevel=3)
            info.update(fallback=reason, n_clusters=0, cluster_sums=[], cluster_sizes=[], best_cluster=-1,
                        target_index=kept)
            ww = w if w.sum() > 0 else np.ones(len(kept))
            return (points[kept] * ww[:, None]).sum(0) / ww.sum(), info
        sums = np.bincount(labels[labels >= 0], weights=w[labels >= 0], minlength=int(ids.max()) + 1)[ids]
        best = int(ids[int(np.argmax(sums))])
        members = labels == best
        ww = w[members] if w[members].sum() > 0 else np.ones(int(members.sum()))
        centre = (points[kept][members] * ww[:, None]).sum(0) / ww.sum()
        info.update(n_clusters=int(len(ids)), cluster_sums=sums.tolist(), cluster_sizes=np.bincount(labels[labels >= 0])[ids].tolist(),
                    best_cluster=best, target_index=kept[members])
        return centre, info

    def candidates(self, centroid: np.ndarray) -> np.ndarray:
        """Step 3: candidate camera positions ``(C, 3)`` around the object centroid."""
        return hemisphere_positions(self.n_candidates, centroid, self.radius, self.min_elevation_deg, self.max_elevation_deg)

    def losses(self, eyes: np.ndarray, target: np.ndarray, centroid: np.ndarray, obstacles=None) -> dict[str, np.ndarray]:
        """Step 4: the three terms and the weighted ``total`` ``(C,)``."""
        terms = candidate_losses(eyes, target, centroid, obstacles, min_elevation_deg=self.min_elevation_deg,
                                 max_elevation_deg=self.max_elevation_deg, occlusion_angle_deg=self.occlusion_angle_deg,
                                 occlusion_points=self.occlusion_points, occlusion_margin=self.occlusion_margin,
                                 occlusion_softness=self.occlusion_softness, up=self.up, chunk_pairs=self.chunk_pairs)
        terms["total"] = (self.w_orientation * terms["orientation"] + self.w_occlusion * terms["occlusion"]
                          + self.w_elevation * terms["elevation"])
        return terms

    def plan(self, points, affordance, obstacles=None, affordance_points=None, candidates=None) -> tuple[np.ndarray, dict]:
        """Choose the next camera.

        Args:
            points: ``(N, 3)`` observed object points (the frame of the returned pose).
            affordance: ``(N,)`` per-point affordance, or ``(M,)`` on ``affordance_points (M, 3)``.
            obstacles: ``(P, 3)`` observed points of other objects (optional).
            candidates: ``(C, 3)`` camera positions to choose from instead of the cap (optional).

        Returns:
            ``(pose, details)``: the camera-to-world pose ``(4, 4)`` (OpenCV axes: it looks along
            its ``+z`` at the target, ``up`` upward in the image) and a dict with ``positions (C, 3)``,
            ``poses (C, 4, 4)``, ``loss (C,)``, ``orientation``/``occlusion``/``elevation (C,)``,
            ``chosen`` (index), ``target (3,)``, ``centroid (3,)``, ``affordance (N,)`` (on every
            point), ``cluster`` (threshold, kept indices, labels, sizes and summed affordance per
            cluster, the best one, the target's point indices) and ``fallback`` (None or the reason).
        """
        pts = np.asarray(points, np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
            raise ValueError(f"points must be a non-empty (N, 3) array, got shape {pts.shape}")
        aff = self.full_affordance(pts, affordance, affordance_points)
        if not np.isfinite(aff).all():
            raise ValueError(f"affordance holds {int((~np.isfinite(aff)).sum())} non-finite values")
        centroid = pts.mean(0)
        target, cluster = self.target(pts, aff)
        eyes = self.candidates(centroid) if candidates is None else np.asarray(candidates, np.float64).reshape(-1, 3)
        obs = None if obstacles is None else np.asarray(obstacles, np.float64).reshape(-1, 3)
        terms = self.losses(eyes, target, centroid, obs)
        chosen = int(np.argmin(terms["total"]))
        poses = look_at(eyes, target, self.up)
        details = {"positions": eyes, "poses": poses, "loss": terms["total"], "orientation": terms["orientation"],
                   "occlusion": terms["occlusion"], "elevation": terms["elevation"], "elevation_deg": terms["elevation_deg"],
                   "chosen": chosen, "target": target, "centroid": centroid, "affordance": aff, "cluster": cluster,
                   "fallback": cluster["fallback"]}
        return poses[chosen], details
