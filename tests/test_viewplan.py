"""Affordance-VP (zoo/tog/viewplan.py): target region, the three loss terms, fallback, vectorisation."""
import math
import warnings

import numpy as np
import pytest

from zoo.errors import ConfigError
from zoo.geometry.poses import look_at
from zoo.tog.viewplan import AffordanceVP, candidate_losses, dbscan_labels, hemisphere_positions, upsample_affordance


def sphere_cloud(n=1500, r=0.05, seed=0):
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 3))
    return p / np.linalg.norm(p, axis=1, keepdims=True) * r


def blob_field(points, centre, sigma=0.015, amp=1.0):
    return amp * np.exp(-((points - np.asarray(centre)) ** 2).sum(1) / (2 * sigma * sigma))


def eye_at(az_deg, el_deg, r=0.5, centre=(0, 0, 0)):
    az, el = math.radians(az_deg), math.radians(el_deg)
    return np.asarray(centre) + r * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])


TERMS = dict(min_elevation_deg=15.0, max_elevation_deg=80.0, occlusion_angle_deg=5.0, occlusion_points=20.0,
             occlusion_margin=0.03, occlusion_softness=0.01)


def test_target_is_where_the_high_scores_are():
    pts = sphere_cloud()
    hot = pts[np.argmax(pts[:, 0])]                     # the +x pole
    warm = pts[np.argmax(pts[:, 1])]                    # the +y pole: a weaker, smaller region
    aff = np.clip(blob_field(pts, hot) + blob_field(pts, warm, sigma=0.01, amp=0.8), 0, 1)
    pose, det = AffordanceVP(percentile=85).plan(pts, aff)
    c = det["cluster"]
    assert det["fallback"] is None and c["n_clusters"] >= 2
    assert np.linalg.norm(det["target"] - hot) < 0.012 < np.linalg.norm(det["target"] - warm)
    assert c["cluster_sums"][list(np.unique(c["labels"][c["labels"] >= 0])).index(c["best_cluster"])] == max(c["cluster_sums"])
    tp = pts[c["target_index"]]
    assert (np.linalg.norm(tp - hot, axis=1) < 0.04).all()    # the target region is the hot blob only
    # the chosen camera looks along its +z at the target, from the target's side, above the table
    fwd = det["target"] - pose[:3, 3]
    np.testing.assert_allclose(pose[:3, 2], fwd / np.linalg.norm(fwd), atol=1e-9)
    assert pose[0, 3] > 0.3 and det["elevation_deg"][det["chosen"]] >= 15.0 - 1e-6
    np.testing.assert_allclose(np.linalg.norm(det["positions"] - det["centroid"], axis=1), 0.5)


def test_affordance_on_a_subset_is_upsampled():
    pts = sphere_cloud(800)
    aff = blob_field(pts, pts[0])
    sub = np.arange(0, 800, 4)
    up = upsample_affordance(pts, pts[sub], aff[sub], k=3)
    np.testing.assert_allclose(up[sub], aff[sub], atol=1e-9)            # coincident points keep their values
    nn = upsample_affordance(pts, pts[sub], aff[sub], k=1)
    d = ((pts[:, None] - pts[sub][None]) ** 2).sum(-1)
    np.testing.assert_allclose(nn, aff[sub][d.argmin(1)])               # k = 1 is nearest neighbour
    vp = AffordanceVP()
    _, full = vp.plan(pts, aff)
    _, subd = vp.plan(pts, aff[sub], affordance_points=pts[sub])
    assert subd["affordance"].shape == (800,)
    assert np.linalg.norm(full["target"] - subd["target"]) < 0.01
    with pytest.raises(ValueError, match="affordance_points"):
        vp.plan(pts, aff[sub])


def test_facing_the_target_beats_the_view_from_behind():
    pts = sphere_cloud()
    aff = blob_field(pts, pts[np.argmax(pts[:, 0])])
    front, behind = eye_at(0, 30), eye_at(180, 30)
    _, det = AffordanceVP().plan(pts, aff, candidates=np.stack([behind, front]))
    assert det["orientation"][1] < 0.25 < 0.75 < det["orientation"][0]   # 30° elevation: about 30° off the ideal
    assert det["chosen"] == 1
    # on the full cap the orientation term falls monotonically with the azimuth towards the target
    eyes = np.stack([eye_at(a, 30) for a in (180, 135, 90, 45, 0)])
    t = candidate_losses(eyes, det["target"], det["centroid"], None, **TERMS)["orientation"]
    assert np.all(np.diff(t) < 0)


def test_an_occluder_on_the_line_of_sight_raises_that_candidates_cost():
    pts = sphere_cloud()
    aff = blob_field(pts, pts[np.argmax(pts[:, 2])])     # top of the object: two symmetric side views
    a, b = eye_at(0, 45), eye_at(180, 45)
    vp = AffordanceVP()
    _, free = vp.plan(pts, aff, candidates=np.stack([a, b]))
    assert free["orientation"][0] == pytest.approx(free["orientation"][1], abs=0.02)
    target = free["target"]
    rng = np.random.default_rng(1)
    wall = target + (a - target) * 0.5 + rng.uniform(-0.02, 0.02, (200, 3))   # a box half-way to camera a
    _, det = vp.plan(pts, aff, obstacles=wall, candidates=np.stack([a, b]))
    assert det["occlusion"][0] > 0.9 and det["occlusion"][1] < 1e-3
    assert det["chosen"] == 1
    # the same box behind the target (beyond it, seen from a) costs nothing
    behind = target + (target - a) * 0.3 + rng.uniform(-0.02, 0.02, (200, 3))
    _, det2 = vp.plan(pts, aff, obstacles=behind, candidates=np.stack([a, b]))
    assert det2["occlusion"][0] < 1e-3
    # cost grows as the box moves towards the ray
    costs = [candidate_losses(a[None], target, free["centroid"], wall + np.cross(a - target, [0, 0, 1]) / 0.5 * s, **TERMS)["occlusion"][0]
             for s in (0.0, 0.02, 0.05, 0.2)]
    assert costs[0] > costs[1] > costs[2] > costs[3]


def test_higher_elevation_is_penalised_as_configured():
    pts = sphere_cloud()
    aff = np.ones(len(pts))        # flat field: target at the centroid, orientation 0 everywhere
    low, high = eye_at(30, 20), eye_at(30, 70)
    _, det = AffordanceVP(w_elevation=0.5).plan(pts, aff, candidates=np.stack([high, low]))
    assert det["elevation"][0] > det["elevation"][1] and det["chosen"] == 1
    assert det["loss"][0] - det["loss"][1] == pytest.approx(0.5 * (det["elevation"][0] - det["elevation"][1]))
    _, det0 = AffordanceVP(w_elevation=0.0).plan(pts, aff, candidates=np.stack([high, low]))
    assert det0["loss"][0] == pytest.approx(det0["loss"][1], abs=1e-6)
    np.testing.assert_allclose(det["elevation_deg"], [70, 20], atol=1.0)       # measured from the cloud's centroid
    np.testing.assert_allclose(det["elevation"], (det["elevation_deg"] - 15) / (80 - 15), atol=1e-9)


def test_noise_only_dbscan_falls_back_with_a_message():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.1, 0.1, (300, 3))
    aff = rng.random(300)
    vp = AffordanceVP(eps=1e-4, min_points=3, percentile=90)
    with pytest.warns(RuntimeWarning, match="only noise"):
        pose, det = vp.plan(pts, aff)
    assert "only noise" in det["fallback"] and det["cluster"]["n_clusters"] == 0
    kept = det["cluster"]["kept_index"]
    assert len(kept) == 30
    expect = (pts[kept] * aff[kept, None]).sum(0) / aff[kept].sum()
    np.testing.assert_allclose(det["target"], expect)
    assert np.isfinite(pose).all()
    # a clustered field gives no warning
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        AffordanceVP().plan(sphere_cloud(), blob_field(sphere_cloud(), [0.05, 0, 0]))


def reference_losses(eyes, target, centroid, obstacles, t):
    """Per-candidate, per-point loop over the documented equations."""
    out = {"orientation": [], "occlusion": [], "elevation": []}
    d = (target - centroid) / np.linalg.norm(target - centroid)
    for e in eyes:
        v = (target - e) / np.linalg.norm(target - e)
        out["orientation"].append(math.acos(max(-1, min(1, float(v @ -d)))) / math.pi)
        rel = e - centroid
        el = math.asin(rel[2] / np.linalg.norm(rel))
        lo, hi = math.radians(t["min_elevation_deg"]), math.radians(t["max_elevation_deg"])
        out["elevation"].append(min(1, max(0, (el - lo) / (hi - lo))))
        total = 0.0
        for q in obstacles:
            w = q - e
            u = float(w @ v)
            alpha = math.acos(max(-1, min(1, u / np.linalg.norm(w))))
            if alpha > 6 * math.radians(t["occlusion_angle_deg"]):     # the kernel's documented 6-sigma support
                continue
            s = t["occlusion_softness"]
            step = lambda x: 1 / (1 + math.exp(-x / s))
            total += math.exp(-0.5 * (alpha / math.radians(t["occlusion_angle_deg"])) ** 2) * step(u) * \
                step(np.linalg.norm(target - e) - t["occlusion_margin"] - u)
        out["occlusion"].append(1 - math.exp(-total / t["occlusion_points"]))
    return {k: np.array(v) for k, v in out.items()}


def test_vectorised_scoring_equals_a_per_candidate_loop():
    rng = np.random.default_rng(3)
    eyes = hemisphere_positions(40, [0.01, 0.0, 0.0], 0.5, 15, 80)
    target, centroid = np.array([0.04, 0.02, 0.03]), np.array([0.01, 0.0, 0.0])
    obstacles = rng.normal(0, 0.12, (60, 3)) + [0, 0, 0.1]
    ref = reference_losses(eyes, target, centroid, obstacles, TERMS)
    for chunk in (4_000_000, 7 * 60):           # one block, and blocks of 7 candidates
        got = candidate_losses(eyes, target, centroid, obstacles, chunk_pairs=chunk, **TERMS)
        for k in ref:
            np.testing.assert_allclose(got[k], ref[k], atol=1e-9, err_msg=k)
    vp = AffordanceVP(n_candidates=40)
    tot = vp.w_orientation * ref["orientation"] + vp.w_occlusion * ref["occlusion"] + vp.w_elevation * ref["elevation"]
    np.testing.assert_allclose(vp.losses(eyes, target, centroid, obstacles)["total"], tot, atol=1e-9)


def test_cap_dbscan_backends_and_config_errors():
    eyes = hemisphere_positions(500, [0, 0, 0], 0.5, 15, 80)
    el = np.degrees(np.arcsin(eyes[:, 2] / 0.5))
    assert el.min() >= 15 and el.max() <= 80
    # evenly spread: azimuths cover all four quadrants in equal shares
    quad = np.bincount(((np.arctan2(eyes[:, 1], eyes[:, 0]) + math.pi) // (math.pi / 2)).astype(int), minlength=4)
    assert quad.min() > 110
    rng = np.random.default_rng(0)
    pts = np.concatenate([rng.normal(0, 0.005, (50, 3)), rng.normal(0.2, 0.005, (50, 3)), [[1.0, 1, 1]]])
    a, b = dbscan_labels(pts, 0.02, 4, "open3d"), dbscan_labels(pts, 0.02, 4, "sklearn")
    assert a[-1] == b[-1] == -1 and len(set(a[:100])) == len(set(b[:100])) == 2
    assert (a[:50] == a[0]).all() and (b[50:100] == b[50]).all()
    for kw, key in ((dict(percentile=150), "planner.percentile"), (dict(eps=0), "planner.eps"),
                    (dict(min_elevation_deg=60, max_elevation_deg=30), "planner.max_elevation_deg"),
                    (dict(bogus=1), "planner.bogus"), (dict(cluster_backend="x"), "planner.cluster_backend")):
        with pytest.raises(ConfigError) as exc:
            AffordanceVP(**kw)
        assert exc.value.key == key
    assert look_at(eye_at(0, 30), [0, 0, 0]).shape == (4, 4)
