"""Multi-view evaluation of view planners on occluded scenes (GCNGrasp-VP's protocol, Tong et al., 2026).

Per scene (:mod:`zoo.tog.scenes`) and planner:

1. **Initial view** from the scene's camera; the observation holds the seen object points (the
   segmentation is given) and the seen occluder points.
2. **Inference**: the affordance of the observed object points (TOG-v2's head, or the oracle
   field) and the task scores of the *candidate grasps* (TOG-v2's ``score``, or the oracle =
   the ground-truth label).
3. **Plan** the next camera, render it, fuse (``fusion=merge``: the union of everything seen;
   ``replace``: the new view only), infer again; repeat for ``extra_views`` views.
4. After each view the **executed grasp** is the top-scoring candidate; the view **succeeds**
   when that grasp's ground-truth label for the task is 1 and its palm and fingers are clear of
   every occluder point (seen or not). No candidate = failure.

Candidate grasps (the rule): the object's antipodal grasps (from the generator) such that at
least ``visible_contacts`` (default 1) of their two contact points have been observed and none
of the *observed* occluder points lies in their palm or finger boxes (the generator's collision
rule, :func:`zoo.tog.scenes.grasp_collides`): a robot can only pick a grasp on a surface it has
seen and can only avoid obstacles it has seen.

Oracle affordance: ``exp(-d^2 / 2 sigma^2)`` with ``d`` the distance from an observed point to the
nearest point of the task's part on the complete object (``sigma = oracle_sigma``, TOG-v2's 3 cm
target width): where the task part is hidden, the observed points next to it score highest,
as TOG-v2's affordance target does.

Planners (same scenes, same initial view, same number of extra views; every candidate set is
the same gravity-constrained cap of :class:`~zoo.tog.viewplan.AffordanceVP`):

* ``none``: no extra view (the 0-view result).
* ``random``: a uniformly drawn candidate, looking at the observed centroid.
* ``uncertainty``: the candidate that sees the most not-yet-observed voxels of a grid around
  the object (:func:`unknown_voxels_seen`: voxels are occupied where a point was seen, free
  where a past camera saw through them, unknown otherwise; unknown voxels in front of the first
  occupied voxel along each candidate's pixel rays are counted, all candidates in one pass).
* ``affordance_vp``: :meth:`AffordanceVP.plan` with the observed occluder points as obstacles.
* ``oracle``: the best of ``oracle_candidates`` cap positions in hindsight — each one's view is
  rendered and evaluated; success first, then the number of positive candidate grasps, then the
  top score (greedy per extra view).

Latency of each step is split into ``preprocess`` (fusion, candidate filtering, the oracle
field), ``inference`` (model calls) and ``planning`` (choosing the camera).
"""
from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from zoo.errors import ConfigError
from zoo.geometry.poses import look_at
from zoo.tog.scenes import FAMILIES, OccludedScene, SceneView, grasp_collides
from zoo.tog.viewplan import AffordanceVP, hemisphere_positions

__all__ = ["PIPELINE_DEFAULTS", "UNCERTAINTY_DEFAULTS", "PLANNERS", "Observation", "oracle_affordance", "candidate_grasps",
           "voxel_centres", "voxel_states", "unknown_voxels_seen", "check_options", "PlanPipeline", "summarise", "markdown_report",
           "paired_outcomes", "sign_test_p", "view_angle_deg", "views_differ", "summary_rows", "DIFFER_DEG"]

#: two planners "choose different views" when their cameras, seen from the object's centroid, are
#: more than this many degrees apart (the cap's 256 candidates are about 7° apart)
DIFFER_DEG = 45.0

PLANNERS = ("none", "random", "uncertainty", "affordance_vp", "oracle")
#: defaults of the ``pipeline`` block of ``configs/plan.yaml``
PIPELINE_DEFAULTS: dict[str, Any] = {"extra_views": 2, "fusion": "merge", "affordance": "model", "scorer": "model",
                                     "oracle_sigma": 0.03, "visible_contacts": 1, "use_class": True, "oracle_candidates": 24,
                                     "planners": list(PLANNERS)}
#: defaults of the ``uncertainty`` block (voxel grid of the scene-uncertainty baseline)
UNCERTAINTY_DEFAULTS: dict[str, Any] = {"voxel": 0.02, "half_extent": 0.15, "image_size": 64, "fov_deg": 45.0, "splat": 2}


# -- observations ---------------------------------------------------------------------------------
@dataclass
class Observation:
    """What has been seen of a scene: per view the object/occluder indices and points and the camera."""

    fusion: str = "merge"
    views: list = field(default_factory=list)

    def add(self, view: SceneView) -> None:
        self.views.append(view)

    def _fused(self, idx_key: str, pts_key: str) -> tuple[np.ndarray, np.ndarray]:
        vs = self.views if self.fusion == "merge" else self.views[-1:]
        idx = np.concatenate([getattr(v, idx_key) for v in vs])
        pts = np.concatenate([getattr(v, pts_key) for v in vs])
        idx, first = np.unique(idx, return_index=True)   # a point seen twice is kept once (first sighting)
        return idx, pts[first]

    def object(self) -> tuple[np.ndarray, np.ndarray]:
        """Fused ``(indices into the object's points, points (M, 3))``."""
        return self._fused("object_index", "object_points")

    def occluders(self) -> tuple[np.ndarray, np.ndarray]:
        return self._fused("occluder_index", "occluder_points")


def oracle_affordance(points: np.ndarray, part_points: np.ndarray, sigma: float) -> np.ndarray:
    """``exp(-d^2 / 2 sigma^2)``, ``d`` = distance from each of ``points (M, 3)`` to the nearest of ``part_points (K, 3)``."""
    if len(part_points) == 0:
        return np.zeros(len(points))
    d2 = ((np.asarray(points)[:, None] - np.asarray(part_points)[None]) ** 2).sum(-1).min(1)
    return np.exp(-d2 / (2.0 * sigma * sigma))


def candidate_grasps(scene: OccludedScene, seen_object: np.ndarray, seen_occluders: np.ndarray, visible_contacts: int = 1) -> np.ndarray:
    """Indices of the candidate grasps (see the module docstring for the rule)."""
    seen = np.zeros(len(scene.object_points), bool)
    seen[np.asarray(seen_object, np.int64)] = True
    visible = seen[scene.contacts].sum(1) >= int(visible_contacts)
    clear = ~grasp_collides(scene.grasps, scene.widths, seen_occluders)
    return np.flatnonzero(visible & clear)


# -- the scene-uncertainty baseline ---------------------------------------------------------------
def voxel_centres(centre, half_extent: float, voxel: float) -> np.ndarray:
    """Centres ``(V, 3)`` of a cubic grid of side ``2 half_extent`` around ``centre``."""
    n = max(1, int(round(2 * half_extent / voxel)))
    ax = (np.arange(n) + 0.5) * voxel - n * voxel / 2
    g = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), -1).reshape(-1, 3)
    return g + np.asarray(centre, np.float64)


def _project(centres: np.ndarray, poses: np.ndarray, image_size: int, fov_deg: float):
    """Voxel centres ``(V, 3)`` in cameras ``(C, 4, 4)`` -> depth ``(C, V)``, row, col (int) and in-image mask."""
    rot, t = poses[:, :3, :3], poses[:, :3, 3]
    pc = np.einsum("cvk,ckj->cvj", centres[None] - t[:, None], rot)
    z = pc[..., 2]
    f = (image_size / 2) / math.tan(math.radians(fov_deg) / 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        col = np.floor(f * pc[..., 0] / z + image_size / 2)
        row = np.floor(f * pc[..., 1] / z + image_size / 2)
    ok = (z > 0.01) & (col >= 0) & (col < image_size) & (row >= 0) & (row < image_size)
    return z, np.where(ok, row, 0).astype(np.int64), np.where(ok, col, 0).astype(np.int64), ok


def voxel_states(centres: np.ndarray, voxel: float, seen_points: np.ndarray, views: list, fov_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """``(occupied (V,), free (V,))``: occupied where a seen point falls in the voxel; free where a
    past view's depth image shows the voxel's centre in front of the first surface on its pixel
    (or an empty pixel: the ray met nothing)."""
    lo = centres.min(0) - voxel / 2
    n = int(round(len(centres) ** (1 / 3)))
    occupied = np.zeros(len(centres), bool)
    if len(seen_points):
        ijk = np.floor((seen_points - lo) / voxel).astype(np.int64)
        inside = ((ijk >= 0) & (ijk < n)).all(1)
        occupied[np.ravel_multi_index(ijk[inside].T, (n, n, n))] = True
    free = np.zeros(len(centres), bool)
    for v in views:                                  # a few past views; vectorised over voxels
        h, w = v.depth.shape
        z, row, col, ok = _project(centres, v.camera[None], w, fov_deg)
        d = v.depth[row[0], col[0]]
        free |= ok[0] & ((d == 0) | (z[0] < d - voxel / 2))
    return occupied, free & ~occupied


def unknown_voxels_seen(eyes: np.ndarray, look: np.ndarray, centres: np.ndarray, occupied: np.ndarray, unknown: np.ndarray,
                        voxel: float, image_size: int = 64, fov_deg: float = 45.0, splat: int = 1) -> np.ndarray:
    """``(C,)``: for cameras at ``eyes (C, 3)`` looking at ``look``, the number of unknown voxels
    in front of the first occupied voxel along their pixel rays (a z-buffer of the occupied
    voxels per candidate, all candidates in one flattened buffer)."""
    poses = look_at(eyes, look)
    c = len(eyes)
    z, row, col, ok = _project(centres, poses, image_size, fov_deg)
    hw = image_size * image_size
    zbuf = np.full(c * hw, np.inf)
    occ = np.flatnonzero(occupied)
    if len(occ):
        offs = np.arange(-splat, splat + 1)
        dr, dc = (a.ravel() for a in np.meshgrid(offs, offs, indexing="ij"))
        oz, orow, ocol, ook = z[:, occ], row[:, occ], col[:, occ], ok[:, occ]
        cc = np.broadcast_to(np.arange(c)[:, None], oz.shape)
        rr = orow[..., None] + dr
        kk = ocol[..., None] + dc
        valid = ook[..., None] & (rr >= 0) & (rr < image_size) & (kk >= 0) & (kk < image_size)
        flat = (cc[..., None] * hw + rr * image_size + kk)[valid]
        np.minimum.at(zbuf, flat, np.broadcast_to(oz[..., None], valid.shape)[valid])
    unk = np.flatnonzero(unknown)
    if len(unk) == 0:
        return np.zeros(c, np.int64)
    uz, urow, ucol, uok = z[:, unk], row[:, unk], col[:, unk], ok[:, unk]
    front = zbuf[np.arange(c)[:, None] * hw + urow * image_size + ucol]
    return (uok & (uz < front - voxel / 2)).sum(1)


def check_options(options: dict, uncertainty: dict | None = None) -> tuple[dict, dict]:
    """Pipeline options and uncertainty-grid settings with defaults filled in; ``ConfigError`` naming
    ``pipeline.<key>`` / ``uncertainty.<key>`` for an unknown key or a bad value."""
    unknown = sorted(set(options) - set(PIPELINE_DEFAULTS))
    if unknown:
        raise ConfigError(f"pipeline.{unknown[0]}", f"unknown option; expected one of {', '.join(PIPELINE_DEFAULTS)}")
    o = {**PIPELINE_DEFAULTS, **options}
    if o["fusion"] not in ("merge", "replace"):
        raise ConfigError("pipeline.fusion", f"must be merge or replace, got {o['fusion']!r}")
    for key in ("affordance", "scorer"):
        if o[key] not in ("model", "oracle"):
            raise ConfigError(f"pipeline.{key}", f"must be model or oracle, got {o[key]!r}")
    if not (isinstance(o["extra_views"], int) and 0 <= o["extra_views"] <= 5):
        raise ConfigError("pipeline.extra_views", f"must be an int in [0, 5], got {o['extra_views']!r}")
    if o["visible_contacts"] not in (0, 1, 2):
        raise ConfigError("pipeline.visible_contacts", f"must be 0, 1 or 2, got {o['visible_contacts']!r}")
    if not float(o["oracle_sigma"]) > 0:
        raise ConfigError("pipeline.oracle_sigma", f"must be > 0 metres, got {o['oracle_sigma']}")
    if not (isinstance(o["oracle_candidates"], int) and o["oracle_candidates"] >= 1):
        raise ConfigError("pipeline.oracle_candidates", f"must be an int >= 1, got {o['oracle_candidates']!r}")
    bad = [p for p in o["planners"] if p not in PLANNERS]
    if bad or not o["planners"]:
        raise ConfigError("pipeline.planners", f"unknown planners {bad}; expected some of {list(PLANNERS)}")
    u = {**UNCERTAINTY_DEFAULTS, **(uncertainty or {})}
    bad_u = sorted(set(u) - set(UNCERTAINTY_DEFAULTS))
    if bad_u:
        raise ConfigError(f"uncertainty.{bad_u[0]}", f"unknown option; expected one of {', '.join(UNCERTAINTY_DEFAULTS)}")
    for key in ("voxel", "half_extent", "fov_deg"):
        if not float(u[key]) > 0:
            raise ConfigError(f"uncertainty.{key}", f"must be > 0, got {u[key]}")
    if int(u["image_size"]) < 8 or int(u["splat"]) < 0:
        raise ConfigError("uncertainty.image_size" if int(u["image_size"]) < 8 else "uncertainty.splat", "out of range")
    return o, u


# -- the pipeline ---------------------------------------------------------------------------------
class PlanPipeline:
    """Runs every planner on scenes (see the module docstring).

    Args:
        planner: the :class:`AffordanceVP` (its cap is also every baseline's candidate set).
        model: a TOG model with ``score`` (and ``affordance`` for ``affordance="model"``), or None
            when both ``affordance`` and ``scorer`` are ``oracle``.
        seed: seeds the depth noise and the random planner per scene.
        **options: :data:`PIPELINE_DEFAULTS` keys (errors name ``pipeline.<key>``) and
            ``uncertainty`` (a dict of :data:`UNCERTAINTY_DEFAULTS` keys).
    """

    def __init__(self, planner: AffordanceVP, model=None, seed: int = 0, uncertainty: dict | None = None, **options: Any):
        o, u = check_options(options, uncertainty)
        needs_model = o["affordance"] == "model" or o["scorer"] == "model"
        if needs_model and model is None:
            raise ConfigError("ckpt", "affordance=model or scorer=model needs a TOG checkpoint (ckpt=PATH); "
                                      "or use pipeline.affordance=oracle pipeline.scorer=oracle")
        if o["affordance"] == "model" and not hasattr(model, "affordance_head"):
            raise ConfigError("pipeline.affordance", "the model has no affordance head (TOG-v2 has one); use pipeline.affordance=oracle")
        self.planner, self.model, self.seed = planner, model, int(seed)
        self.options, self.uncertainty = o, u
        self.planners = [p for p in PLANNERS if p in o["planners"]]

    # -- inference --------------------------------------------------------------------------------
    def _infer(self, scene: OccludedScene, obs: Observation, need_affordance: bool) -> dict:
        o = self.options
        t0 = time.perf_counter()
        idx, pts = obs.object()
        occ_idx, occ_pts = obs.occluders()
        cand = candidate_grasps(scene, idx, occ_pts, o["visible_contacts"])
        aff = None
        if need_affordance and o["affordance"] == "oracle":
            aff = oracle_affordance(pts, scene.object_points[scene.task_mask], o["oracle_sigma"])
        t1 = time.perf_counter()
        cls = scene.class_name if o["use_class"] else None
        if need_affordance and o["affordance"] == "model":
            aff = np.asarray(self.model.affordance(pts.astype(np.float32), scene.task, object_class=cls), np.float64) if len(pts) else np.zeros(0)
        if len(cand) == 0 or len(pts) == 0:
            scores = np.zeros(0)
        elif o["scorer"] == "oracle":
            scores = scene.labels[cand].astype(np.float64)
        else:
            scores = np.asarray(self.model.score(pts.astype(np.float32), scene.task, scene.grasps[cand].astype(np.float32),
                                                 object_class=cls), np.float64)
        t2 = time.perf_counter()
        top = int(cand[int(np.argmax(scores))]) if len(scores) else -1
        hits = bool(top >= 0 and scene.labels[top] == 1 and not grasp_collides(scene.grasps[top:top + 1], scene.widths[top:top + 1],
                                                                                scene.occluder_points)[0])
        return {"points": pts, "index": idx, "occluders": occ_pts, "affordance": aff, "candidates": cand, "scores": scores,
                "top": top, "top_score": float(scores.max()) if len(scores) else None, "success": hits,
                "n_candidates": int(len(cand)), "n_positive": int(scene.labels[cand].sum()) if len(cand) else 0,
                "n_points": int(len(pts)), "part_visibility": scene.part_visibility(idx),
                "latency": {"preprocess": t1 - t0, "inference": t2 - t1}}

    # -- planners ---------------------------------------------------------------------------------
    def _cap(self, centre: np.ndarray, n: int | None = None) -> np.ndarray:
        p = self.planner
        return hemisphere_positions(n or p.n_candidates, centre, p.radius, p.min_elevation_deg, p.max_elevation_deg)

    def _next_view(self, name: str, scene: OccludedScene, obs: Observation, state: dict, rng: np.random.Generator,
                   view_rng: Callable[[], np.random.Generator]) -> tuple[np.ndarray, dict]:
        pts = state["points"]
        centre = pts.mean(0) if len(pts) else np.zeros(3)
        if name == "random":
            eyes = self._cap(centre)
            return look_at(eyes[int(rng.integers(len(eyes)))], centre, self.planner.up), {}
        if name == "uncertainty":
            u = self.uncertainty
            centres = voxel_centres(centre, u["half_extent"], u["voxel"])
            seen = np.concatenate([state["points"], state["occluders"]])
            occupied, free = voxel_states(centres, u["voxel"], seen, obs.views, u["fov_deg"])
            eyes = self._cap(centre)
            counts = unknown_voxels_seen(eyes, centre, centres, occupied, ~occupied & ~free, u["voxel"], int(u["image_size"]),
                                         u["fov_deg"], int(u["splat"]))
            best = int(np.argmax(counts))
            return look_at(eyes[best], centre, self.planner.up), {"unknown_seen": int(counts[best])}
        if name == "affordance_vp":
            if len(pts) == 0:   # nothing of the object seen: no field to follow; look from the cap's first position
                warnings.warn("AffordanceVP: no object point observed; looking at the scene centre", RuntimeWarning)
                return look_at(self._cap(centre)[0], centre, self.planner.up), {"fallback": "no object points"}
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                pose, det = self.planner.plan(pts, state["affordance"], obstacles=state["occluders"])
            return pose, {"details": det, "fallback": det["fallback"], "warnings": [str(w.message) for w in caught]}
        if name == "oracle":
            eyes = self._cap(centre, self.options["oracle_candidates"])
            best, best_key, best_view = None, None, None
            for k, eye in enumerate(eyes):   # hindsight needs each candidate's outcome: one render + inference each
                pose = look_at(eye, centre, self.planner.up)
                view = scene.view(pose, view_rng())
                res = self._infer(scene, Observation(obs.fusion, [*obs.views, view]), need_affordance=False)
                key = (res["success"], res["n_positive"], res["top_score"] or 0.0)
                if best_key is None or key > best_key:
                    best, best_key, best_view = pose, key, view
            return best, {"oracle_key": list(best_key), "view": best_view}   # the very view it judged is executed
        raise ValueError(name)

    def run_scene(self, scene: OccludedScene, scene_index: int) -> dict:
        """All planners on one scene -> ``{"scene": ..., "planners": {name: [step results]}}``."""
        o = self.options
        view0 = scene.view(scene.initial_camera, np.random.default_rng([self.seed, scene_index, 0]))
        out: dict[str, Any] = {"scene": {"id": scene.scene_id, "class": scene.class_name, "task": scene.task,
                                         "instance": scene.instance_id, "blocking": scene.blocking,
                                         "family": getattr(scene, "family", "default"),
                                         "n_grasps": int(len(scene.grasps)), "n_positive": int(scene.labels.sum())},
                               "planners": {}, "extras": {}}
        obs0 = Observation(o["fusion"], [view0])
        state0 = self._infer(scene, obs0, "affordance_vp" in self.planners)   # the initial view is shared by all planners
        for pi, name in enumerate(self.planners):
            obs = Observation(o["fusion"], [view0])
            need_aff = name == "affordance_vp"
            state = state0
            steps = [_public(state, None, 0.0)]
            n_extra = 0 if name == "none" else o["extra_views"]
            rng = np.random.default_rng([self.seed, scene_index, 1000 + pi])
            counter = [0]

            def view_rng():
                counter[0] += 1
                return np.random.default_rng([self.seed, scene_index, 2000 + pi, counter[0]])

            for step in range(1, n_extra + 1):
                t0 = time.perf_counter()
                pose, info = self._next_view(name, scene, obs, state, rng, view_rng)
                planning = time.perf_counter() - t0
                view = info.pop("view", None)
                obs.add(view if view is not None else scene.view(pose, np.random.default_rng([self.seed, scene_index, 3000 + pi, step])))
                if name == "affordance_vp" and step == 1:
                    out["extras"]["affordance_vp"] = {"points": state["points"], "affordance": state["affordance"],
                                                      "occluders": state["occluders"], "details": info.get("details")}
                state = self._infer(scene, obs, need_aff)
                steps.append(_public(state, pose, planning, info))
            out["planners"][name] = steps
        return out


def _public(state: dict, pose, planning: float, info: dict | None = None) -> dict:
    info = info or {}
    rec = {k: state[k] for k in ("top", "top_score", "success", "n_candidates", "n_positive", "n_points", "part_visibility")}
    rec["latency"] = {**state["latency"], "planning": planning}
    rec["camera"] = None if pose is None else np.round(np.asarray(pose)[:3, 3], 5).tolist()
    if info.get("fallback"):
        rec["fallback"] = info["fallback"]
    if "unknown_seen" in info:
        rec["unknown_seen"] = info["unknown_seen"]
    if "oracle_key" in info:
        rec["oracle_key"] = [bool(info["oracle_key"][0]), int(info["oracle_key"][1]), float(info["oracle_key"][2])]
    return rec


# -- report ---------------------------------------------------------------------------------------
def sign_test_p(wins: int, losses: int) -> float:
    """Two-sided exact sign test (``scipy.stats.binomtest``, p = 1/2) of ``wins`` against ``losses``
    (ties left out); 1.0 when there is no untied pair."""
    n = int(wins) + int(losses)
    if n == 0:
        return 1.0
    from scipy.stats import binomtest

    return float(binomtest(int(wins), n, 0.5, alternative="two-sided").pvalue)


def _step(r: dict, name: str, k: int) -> dict:
    steps = r["planners"][name]
    return steps[min(k, len(steps) - 1)]


def view_angle_deg(a, b, centre=(0.0, 0.0, 0.0)) -> float:
    """Angle (degrees) between two camera positions seen from ``centre`` (the scene frame's origin is
    the object's centroid)."""
    u, v = np.asarray(a, np.float64) - centre, np.asarray(b, np.float64) - centre
    return float(np.degrees(np.arccos(np.clip(u @ v / max(np.linalg.norm(u) * np.linalg.norm(v), 1e-12), -1.0, 1.0))))


def views_differ(results: list[dict], a: str = "uncertainty", b: str = "affordance_vp", k: int = 1,
                 differ_deg: float = DIFFER_DEG) -> dict:
    """How often planners ``a`` and ``b`` choose different views at extra view ``k``: the share of
    scenes whose two cameras are more than ``differ_deg`` apart (as seen from the object), the mean
    angle, and each planner's mean share of the task part seen in that view's fused observation."""
    angles, vis_a, vis_b = [], [], []
    for r in results:
        if a not in r["planners"] or b not in r["planners"] or len(r["planners"][a]) <= k or len(r["planners"][b]) <= k:
            continue
        sa, sb = r["planners"][a][k], r["planners"][b][k]
        if sa.get("camera") is None or sb.get("camera") is None:
            continue
        angles.append(view_angle_deg(sa["camera"], sb["camera"]))
        vis_a.append(sa.get("part_visibility", float("nan")))
        vis_b.append(sb.get("part_visibility", float("nan")))
    n = len(angles)
    return {"n": n, "differ": float(np.mean(np.asarray(angles) > differ_deg)) if n else None,
            "mean_angle_deg": float(np.mean(angles)) if n else None,
            f"part_visibility_{a}": float(np.mean(vis_a)) if n else None,
            f"part_visibility_{b}": float(np.mean(vis_b)) if n else None, "differ_deg": float(differ_deg)}


def _pairs_table(results: list[dict], planners: list[str], extra_views: int) -> dict:
    pairs = sorted({(r["scene"]["class"], r["scene"]["task"]) for r in results})

    def rate(rows, name, k):
        vals = [_step(r, name, k)["success"] for r in rows if name in r["planners"]]
        return float(np.mean(vals)) if vals else None

    table: dict[str, Any] = {}
    for cls, task in pairs + [("overall", "")]:
        rows = [r for r in results if cls == "overall" or (r["scene"]["class"], r["scene"]["task"]) == (cls, task)]
        key = "overall" if cls == "overall" else f"{cls}-{task}"
        table[key] = {"n": len(rows), **{f"{p}@{k}": rate(rows, p, k) for p in planners
                                         for k in range(0, (0 if p == "none" else extra_views) + 1)}}
    return table


def _family_summary(results: list[dict], planners: list[str], extra_views: int, differ_deg: float) -> dict:
    """Per object-task pair (and overall): success table, how often uncertainty and Affordance-VP
    differ, and the sign tests of every pair of planners after each number of extra views."""
    pairs = sorted({f"{r['scene']['class']}-{r['scene']['task']}" for r in results})
    groups = {key: [r for r in results if f"{r['scene']['class']}-{r['scene']['task']}" == key] for key in pairs}
    groups["overall"] = results
    differ, tests = {}, {}
    for key, rows in groups.items():
        if "uncertainty" in planners and "affordance_vp" in planners:
            differ[key] = {f"@{k}": views_differ(rows, "uncertainty", "affordance_vp", k, differ_deg)
                           for k in range(1, extra_views + 1)}
        tests[key] = {}
        for i, a in enumerate(planners):
            for b in planners[i + 1:]:
                for k in range(1, extra_views + 1):
                    tests[key][f"{a}|{b}@{k}"] = paired_outcomes(rows, a, b, k)
    return {"pairs": _pairs_table(results, planners, extra_views), "views_differ": differ, "sign_tests": tests,
            "scenes": len(results), "blocked_scenes": sum(bool(r["scene"].get("blocking")) for r in results)}


def summarise(results: list[dict], extra_views: int, differ_deg: float = DIFFER_DEG) -> dict:
    """Success rates per (class, task) pair, planner and number of extra views, plus overall and latency;
    ``families``: the same per scene family with how often uncertainty and Affordance-VP choose
    different views (:func:`views_differ`) and sign tests between every two planners."""
    planners = [p for p in PLANNERS if any(p in r["planners"] for r in results)]
    table = _pairs_table(results, planners, extra_views)
    latency = {}
    for p in planners:
        steps = [s for r in results if p in r["planners"] for s in r["planners"][p][1:]]
        first = [r["planners"][p][0] for r in results if p in r["planners"]]
        if first:
            lat = {k: 1000 * float(np.mean([s["latency"][k] for s in first + steps])) for k in ("preprocess", "inference")}
            lat["planning"] = 1000 * float(np.mean([s["latency"]["planning"] for s in steps])) if steps else 0.0
            latency[p] = lat
    fallbacks = sum(1 for r in results for s in r["planners"].get("affordance_vp", []) if s.get("fallback"))
    paired = {}
    if "affordance_vp" in planners:
        for p in planners:
            if p not in ("none", "affordance_vp"):
                for k in range(1, extra_views + 1):
                    paired[f"{p}@{k}"] = paired_outcomes(results, "affordance_vp", p, k)
    families = {}
    for fam in sorted({r["scene"].get("family", "default") for r in results}, key=_family_order):
        rows = [r for r in results if r["scene"].get("family", "default") == fam]
        families[fam] = _family_summary(rows, planners, extra_views, differ_deg)
    return {"planners": planners, "extra_views": extra_views, "pairs": table, "latency_ms": latency, "paired_vs_affordance_vp": paired,
            "scenes": len(results), "affordance_vp_fallbacks": fallbacks,
            "blocked_scenes": sum(bool(r["scene"]["blocking"]) for r in results), "families": families}


def _family_order(name: str):
    return (FAMILIES.index(name) if name in FAMILIES else len(FAMILIES), name)


def paired_outcomes(results: list[dict], a: str, b: str, k: int) -> dict:
    """Scenes where only planner ``a`` or only ``b`` succeeds after ``k`` extra views, and the two-sided
    sign-test p-value (exact binomial, ties left out: :func:`sign_test_p`) of ``a`` and ``b`` being equally good."""
    only_a = only_b = 0
    for r in results:
        if a in r["planners"] and b in r["planners"]:
            sa = _step(r, a, k)["success"]
            sb = _step(r, b, k)["success"]
            only_a += int(sa and not sb)
            only_b += int(sb and not sa)
    return {"only_" + a: only_a, "only_" + b: only_b, "sign_test_p": sign_test_p(only_a, only_b)}


def summary_rows(summary: dict) -> tuple[list[dict], list[dict]]:
    """Flat rows for CSV files: ``(success rows, sign-test rows)``.

    Success rows: family, pair, n, planner, extra_views, success, and for Affordance-VP and the
    uncertainty baseline at k >= 1 the share of scenes where the two chose different views, the
    mean angle between them and the task-part share each one's observation holds. Sign-test rows:
    family, pair, planner_a, planner_b, extra_views, only_a, only_b, p.
    """
    succ, tests = [], []
    for fam, fs in summary.get("families", {}).items():
        for pair, row in fs["pairs"].items():
            for col, val in row.items():
                if col == "n":
                    continue
                planner, k = col.rsplit("@", 1)
                d = fs["views_differ"].get(pair, {}).get(f"@{k}") if planner in ("uncertainty", "affordance_vp") else None
                succ.append({"family": fam, "pair": pair, "n": row["n"], "planner": planner, "extra_views": int(k),
                             "success": val,
                             "views_differ_uncertainty_vs_affordance_vp": None if d is None else d["differ"],
                             "mean_angle_deg": None if d is None else d["mean_angle_deg"],
                             "part_visibility": None if d is None else d.get(f"part_visibility_{planner}")})
        for pair, row in fs["sign_tests"].items():
            for key, t in row.items():
                ab, k = key.rsplit("@", 1)
                a, b = ab.split("|")
                tests.append({"family": fam, "pair": pair, "planner_a": a, "planner_b": b, "extra_views": int(k),
                              "only_a": t["only_" + a], "only_b": t["only_" + b], "sign_test_p": t["sign_test_p"]})
    return succ, tests


def markdown_report(summary: dict, header: str = "") -> str:
    """The success table (rows = object-task pairs + overall; columns = planner @ extra views)."""
    # every planner starts from the same initial view: its @0 column is none@0, shown once
    cols = [c for c in next(iter(summary["pairs"].values())) if c != "n" and (c == "none@0" or not c.endswith("@0"))]
    lines = [header, "", "TOG success of the executed (top-scoring) grasp; `planner@k` = after k extra views "
             "(`none@0` = the initial view only, shared by every planner).", "",
             "| object-task | n | " + " | ".join(cols) + " |", "|---|---:|" + "---:|" * len(cols)]
    for key, row in summary["pairs"].items():
        cells = ["" if row[c] is None else f"{row[c]:.2f}" for c in cols]
        name = f"**{key}**" if key == "overall" else key
        lines.append(f"| {name} | {row['n']} | " + " | ".join(cells) + " |")
    lines += ["", "Latency per view (ms, mean): preprocessing / inference / planning", "",
              "| planner | preprocess | inference | planning |", "|---|---:|---:|---:|"]
    for p, lat in summary["latency_ms"].items():
        lines.append(f"| {p} | {lat['preprocess']:.1f} | {lat['inference']:.1f} | {lat['planning']:.1f} |")
    if summary.get("paired_vs_affordance_vp"):
        lines += ["", "Paired outcomes, Affordance-VP against each planner (scenes only one of the two solves; "
                  "two-sided sign test):", "", "| planner@k | only affordance_vp | only the other | p |", "|---|---:|---:|---:|"]
        for key, row in summary["paired_vs_affordance_vp"].items():
            other = [v for n, v in row.items() if n.startswith("only_") and n != "only_affordance_vp"][0]
            lines.append(f"| {key} | {row['only_affordance_vp']} | {other} | {row['sign_test_p']:.3f} |")
    lines += ["", f"Scenes: {summary['scenes']} ({summary['blocked_scenes']} with a blocking occluder); "
              f"Affordance-VP fallbacks (DBSCAN noise only): {summary['affordance_vp_fallbacks']}."]
    fams = summary.get("families") or {}
    if len(fams) > 1 or (fams and next(iter(fams)) != "default"):
        lines += family_markdown(summary)
    return "\n".join(lines) + "\n"


def family_markdown(summary: dict) -> list[str]:
    """Per scene family: the success table per object-task pair, how often the uncertainty baseline
    and Affordance-VP choose different views, and sign tests of Affordance-VP against the others."""
    lines: list[str] = []
    for fam, fs in summary["families"].items():
        cols = [c for c in next(iter(fs["pairs"].values())) if c != "n" and (c == "none@0" or not c.endswith("@0"))]
        lines += ["", f"## Scene family `{fam}` ({fs['scenes']} scenes)", "",
                  "| object-task | n | " + " | ".join(cols) + " |", "|---|---:|" + "---:|" * len(cols)]
        for key, row in fs["pairs"].items():
            cells = ["" if row[c] is None else f"{row[c]:.2f}" for c in cols]
            lines.append(f"| {'**overall**' if key == 'overall' else key} | {row['n']} | " + " | ".join(cells) + " |")
        if fs["views_differ"]:
            ks = list(next(iter(fs["views_differ"].values())))
            deg = next(iter(next(iter(fs["views_differ"].values())).values()))["differ_deg"]
            lines += ["", f"Uncertainty vs Affordance-VP: share of scenes whose cameras are more than {deg:g}° apart "
                          "(mean angle), and the share of the task part each observation holds after that view:", "",
                      "| object-task | " + " | ".join(f"differ{k} | angle{k} | task seen{k} unc / avp" for k in ks) + " |",
                      "|---|" + "---:|---:|---:|" * len(ks)]
            for key, row in fs["views_differ"].items():
                cells = []
                for k in ks:
                    d = row[k]
                    if d["n"] == 0:
                        cells += ["", "", ""]
                        continue
                    cells += [f"{d['differ']:.2f}", f"{d['mean_angle_deg']:.0f}°",
                              f"{d['part_visibility_uncertainty']:.2f} / {d['part_visibility_affordance_vp']:.2f}"]
                lines.append(f"| {key} | " + " | ".join(cells) + " |")
        avp = [key for key in next(iter(fs["sign_tests"].values())) if "affordance_vp" in key.split("@")[0].split("|")]
        if avp:
            lines += ["", "Sign tests, Affordance-VP against each planner (wins / losses of Affordance-VP, two-sided p):", "",
                      "| object-task | " + " | ".join("vs " + [n for n in k.split("@")[0].split("|") if n != "affordance_vp"][0]
                                                      + "@" + k.split("@")[1] for k in avp) + " |", "|---|" + "---:|" * len(avp)]
            for key, row in fs["sign_tests"].items():
                cells = []
                for k in avp:
                    t = row[k]
                    other = [n for n in t if n.startswith("only_") and n != "only_affordance_vp"][0]
                    cells.append(f"{t['only_affordance_vp']}/{t[other]} p={t['sign_test_p']:.3f}")
                lines.append(f"| {key} | " + " | ".join(cells) + " |")
    return lines
