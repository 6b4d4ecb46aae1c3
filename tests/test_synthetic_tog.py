"""Synthetic TOG benchmark: objects, antipodal grasps, task labels, renderer, splits, DataModule batches."""
import math

import numpy as np
import pytest
import torch

from datamodules.geometry.parts import Primitive, sample_surface
from datamodules.geometry.views import render_partial
from datamodules.tog.synthetic import CLASSES, PARTS, TASK_PARTS, TASKS, SyntheticTOGGenerator, tog_split
from datamodules.tog import TOGDataModule, TOGSamples, collate_tog
from zoo.geometry import GRIPPER_DEPTH, GRIPPER_WIDTH, control_points, look_at

CONTRACT_KEYS = {"points", "part_labels", "task_part", "task", "object_class", "grasps", "control_points", "labels", "meta"}


@pytest.fixture(scope="module")
def gen():
    g = SyntheticTOGGenerator(seed=3, n_instances_per_class=1, n_points=1536, grasps_per_instance=16, n_views=2)
    for c in CLASSES:
        g.instance(c, 0)
    return g


def _local(pose, pts):
    inv = np.linalg.inv(pose.astype(np.float64))
    return pts @ inv[:3, :3].T + inv[:3, 3]


def test_generator_is_deterministic_per_seed():
    a = SyntheticTOGGenerator(seed=5, n_instances_per_class=1, n_points=512, grasps_per_instance=8).instance("mug", 0)
    b = SyntheticTOGGenerator(seed=5, n_instances_per_class=1, n_points=512, grasps_per_instance=8).instance("mug", 0)
    c = SyntheticTOGGenerator(seed=6, n_instances_per_class=1, n_points=512, grasps_per_instance=8).instance("mug", 0)
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.grasps, b.grasps)
    np.testing.assert_array_equal(a.part_labels, b.part_labels)
    np.testing.assert_array_equal(a.labels("pour"), b.labels("pour"))
    for (ca, ia, pa), (cb, ib, pb) in zip(a.views, b.views):
        np.testing.assert_array_equal(ia, ib)
        np.testing.assert_array_equal(pa, pb)
    assert not np.array_equal(a.points, c.points)
    assert a.dims != c.dims


def test_every_class_has_labelled_parts_and_grasps(gen):
    for c in CLASSES:
        inst = gen.instance(c, 0)
        assert abs(inst.points.mean(0)).max() < 1e-6       # object-centred
        names = {PARTS[k] for k in np.unique(inst.part_labels)}
        assert set(TASK_PARTS[c].values()) <= names
        assert len(inst.grasps) >= 8, (c, inst.stats)
        assert inst.stats["kept"] == len(inst.grasps)
        assert inst.stats["collision"] + inst.stats["no_opposite"] + inst.stats["not_antipodal"] > 0   # rejections counted


def test_positive_grasps_hold_the_task_part(gen):
    """Brute force: transform the labelled points into each positive grasp and count the parts between the fingers."""
    checked = 0
    for c in CLASSES:
        inst = gen.instance(c, 0)
        for task in TASKS:
            y = inst.labels(task)
            if task not in TASK_PARTS[c]:
                assert not y.any()
                continue
            want = PARTS.index(TASK_PARTS[c][task])
            for g in np.flatnonzero(y == 1):
                q = _local(inst.grasps[g], inst.points.astype(np.float64))
                inside = ((np.abs(q[:, 0]) <= inst.widths[g] / 2) & (np.abs(q[:, 1]) <= 0.01)
                          & (q[:, 2] >= GRIPPER_DEPTH / 2) & (q[:, 2] <= GRIPPER_DEPTH))
                counts = np.bincount(inst.part_labels[inside], minlength=len(PARTS))
                assert inside.sum() > 0 and counts.argmax() == want, (c, task, g, counts)
                checked += 1
            # and the negatives of a compatible task do not hold it
            for g in np.flatnonzero(y == 0):
                assert inst.held[g] != want
    assert checked > 30


def test_antipodal_grasps_close_along_normals_and_fit_the_gripper(gen):
    cos_tol = math.cos(math.radians(15.0)) - 1e-4
    for c in CLASSES:
        inst = gen.instance(c, 0)
        pts, nrm = inst.points.astype(np.float64), inst.normals.astype(np.float64)
        for g, (i, j) in enumerate(inst.contacts):
            pose = inst.grasps[g].astype(np.float64)
            x = pose[:3, 0]
            assert abs(np.linalg.det(pose[:3, :3]) - 1) < 1e-4
            np.testing.assert_allclose(x, -nrm[i], atol=1e-4)              # closing axis along the seed's inward normal
            assert np.dot(nrm[j], x) >= cos_tol                            # opposite contact inside the friction cone
            opening = np.dot(pts[j] - pts[i], x)
            assert 0 < opening <= GRIPPER_WIDTH - 2 * 0.005 + 1e-6
            assert inst.widths[g] <= GRIPPER_WIDTH + 1e-9
            assert np.linalg.norm(np.cross(pts[j] - pts[i], x)) < 0.003 + 1e-6   # on the ray
            centre = _local(pose, (pts[i] + x * opening / 2)[None])[0]       # on the closing axis, between the contacts
            assert abs(centre[0]) < 1e-4 and abs(centre[1]) < 1e-4
            mid = _local(pose, ((pts[i] + pts[j]) / 2)[None])[0]
            assert np.hypot(mid[0], mid[1]) < 0.003
            assert 0.6 * GRIPPER_DEPTH - 1e-4 <= centre[2] <= 0.9 * GRIPPER_DEPTH + 1e-4
            q = _local(pose, pts)                                          # nothing inside the palm box
            palm = (np.abs(q[:, 0]) <= inst.widths[g] / 2 + 0.01) & (np.abs(q[:, 1]) <= 0.01) & (q[:, 2] >= 0) \
                & (q[:, 2] < GRIPPER_DEPTH / 2)
            assert not palm.any()


def test_surface_sampling_is_area_weighted_and_on_the_surface():
    r, h = 0.03, 0.1
    cyl = Primitive("cylinder", "body", np.eye(4), r0=r, h=h)
    pts, nrm, lab = sample_surface([cyl], 20000, np.random.default_rng(0))
    caps = np.abs(np.abs(pts[:, 2]) - h / 2) < 1e-12
    side = ~caps
    np.testing.assert_allclose(np.hypot(pts[side, 0], pts[side, 1]), r, atol=1e-9)
    assert (np.hypot(pts[caps, 0], pts[caps, 1]) <= r + 1e-12).all()
    expected = 2 * math.pi * r * r / (2 * math.pi * r * r + 2 * math.pi * r * h)
    assert abs(caps.mean() - expected) < 0.015
    np.testing.assert_allclose(nrm[side, :2], pts[side, :2] / r, atol=1e-9)
    assert (lab == PARTS.index("body")).all()
    # a frustum's side: area density grows with the radius, normals are orthogonal to the slant
    fr = Primitive("frustum", "body", np.eye(4), r0=0.01, r1=0.04, h=0.1)
    p, n = fr.sample("side", 20000, np.random.default_rng(1))
    rad = np.hypot(p[:, 0], p[:, 1])
    np.testing.assert_allclose(rad, 0.01 + 0.03 * (p[:, 2] / 0.1 + 0.5), atol=1e-9)
    assert abs(np.mean(p[:, 2] > 0) - (0.025 + 0.04) / 2 * 0.05 / (0.025 * 0.1)) < 0.015   # share of the upper half
    slant = np.stack([0.03 * p[:, 0] / rad, 0.03 * p[:, 1] / rad, np.full(len(p), 0.1)], -1)
    np.testing.assert_allclose(np.sum(n * slant, -1), 0, atol=1e-9)
    # two overlapping boxes: no sampled point lies inside the other box
    a = Primitive("box", "body", np.eye(4), size=(0.1, 0.1, 0.1))
    t = np.eye(4)
    t[0, 3] = 0.07
    b = Primitive("box", "handle", t, size=(0.1, 0.02, 0.02))
    pts, _, lab = sample_surface([a, b], 5000, np.random.default_rng(2))
    assert not a.contains(pts[lab == PARTS.index("handle")]).any()
    assert not b.contains(pts[lab == PARTS.index("body")]).any()


def test_renderer_hides_the_rear_plane_behind_the_front_plane():
    rng = np.random.default_rng(0)
    g = np.linspace(-0.05, 0.05, 41)
    front = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    front = np.concatenate([front, np.full((len(front), 1), 0.5)], 1)              # 10 cm square, 0.5 m away
    g2 = np.linspace(-0.1, 0.1, 61)
    rear = np.stack(np.meshgrid(g2, g2), -1).reshape(-1, 2)
    rear = np.concatenate([rear, np.full((len(rear), 1), 0.7)], 1)                  # 20 cm square, 0.7 m away
    pts = np.concatenate([front, rear])
    cam = look_at([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], up=[0.0, -1.0, 0.0])
    view = render_partial(pts, cam, image_size=(96, 96), fov_deg=40.0, noise_std=0.0)
    vis = np.zeros(len(pts), bool)
    vis[view.index] = True
    vis_front, vis_rear = vis[: len(front)], vis[len(front):]
    assert vis_front.mean() > 0.99
    # rear points whose line of sight crosses the front square are hidden; those well outside it are seen
    shadow = (np.abs(rear[:, 0]) * 0.5 / 0.7 < 0.05 - 0.004) & (np.abs(rear[:, 1]) * 0.5 / 0.7 < 0.05 - 0.004)
    clear = (np.abs(rear[:, 0]) * 0.5 / 0.7 > 0.05 + 0.006) | (np.abs(rear[:, 1]) * 0.5 / 0.7 > 0.05 + 0.006)
    assert shadow.sum() > 500 and not vis_rear[shadow].any()
    assert vis_rear[clear].mean() > 0.99
    np.testing.assert_allclose(view.points, pts[view.index])                        # no noise: exact points
    assert view.depth.shape == (96, 96) and view.depth.max() <= 0.7 + 1e-9
    # Gaussian depth noise moves points along their rays by about noise_std
    noisy = render_partial(pts, cam, image_size=(96, 96), fov_deg=40.0, noise_std=0.002, rng=rng)
    np.testing.assert_array_equal(noisy.index, view.index)
    dz = noisy.points[:, 2] - pts[noisy.index, 2]
    assert 0.0015 < dz.std() < 0.0025
    ray = pts[noisy.index] / np.linalg.norm(pts[noisy.index], axis=1, keepdims=True)
    np.testing.assert_allclose(np.linalg.norm(np.cross(noisy.points, ray), axis=1), 0, atol=1e-9)
    # points behind the camera are never visible
    behind = render_partial(-pts, cam, noise_std=0.0)
    assert len(behind.index) == 0


def test_partial_views_keep_part_labels_and_see_less(gen):
    inst = gen.instance("mug", 0)
    for cam, idx, pts in inst.views:
        assert 0.1 * len(inst.points) < len(idx) < 0.8 * len(inst.points)
        assert np.abs(pts - inst.points[idx]).max() < 0.02                    # noisy copies of the visible points
        eye = cam[:3, 3]
        assert eye[2] > 0 and 0.4 < np.linalg.norm(eye) < 0.8                  # on the upper hemisphere
        # visible points face the camera far more often than hidden ones
        facing = np.sum(inst.normals * (eye - inst.points), 1) > 0
        assert facing[idx].mean() > 0.9


@pytest.mark.parametrize("mode,key", [("instance", "instance_id"), ("task", "task"), ("class", "class_name")])
def test_splits_are_disjoint_and_cover_everything_across_folds(mode, key):
    items = SyntheticTOGGenerator(seed=0, n_instances_per_class=8).samples("complete")
    keys = [it[key] for it in items]
    tests = []
    for fold in range(4):
        parts = tog_split(keys, folds=4, fold=fold, val_fraction=0.1, seed=0, what=mode)
        groups = {k: {keys[i] for i in v} for k, v in parts.items()}
        assert all(groups.values())
        assert not groups["train"] & groups["test"] and not groups["train"] & groups["val"] \
            and not groups["val"] & groups["test"]
        assert sorted(sum(parts.values(), [])) == list(range(len(items)))
        tests.append(groups["test"])
        again = tog_split(keys, folds=4, fold=fold, val_fraction=0.1, seed=0, what=mode)
        assert again == parts
    assert set().union(*tests) == set(keys)
    assert sum(len(t) for t in tests) == len(set(keys))
    assert tog_split(keys, folds=4, fold=0, seed=1) != tog_split(keys, folds=4, fold=0, seed=0)


def _small_dm(**kw):
    args = dict(n_instances_per_class=2, n_surface_points=768, num_points=256, grasps_per_sample=12, batch_size=4,
                folds=2, seed=0)
    args.update(kw)
    return TOGDataModule(**args)


def test_datamodule_batch_follows_the_contract():
    dm = _small_dm(views="partial", n_views=1)
    dm.setup()
    assert dm.tasks == TASKS and dm.classes == CLASSES
    for loader in (dm.train_dataloader(), dm.val_dataloader()):
        batch = next(iter(loader))
        assert set(batch) == CONTRACT_KEYS
        b = len(batch["meta"])
        shapes = {"points": ((b, 256, 3), torch.float32), "part_labels": ((b, 256), torch.int64),
                  "task_part": ((b, 256), torch.int8),
                  "task": ((b,), torch.int64), "object_class": ((b,), torch.int64),
                  "grasps": ((b, 12, 4, 4), torch.float32), "control_points": ((b, 12, 6, 3), torch.float32),
                  "labels": ((b, 12), torch.float32)}
        for k, (shape, dtype) in shapes.items():
            assert tuple(batch[k].shape) == shape and batch[k].dtype == dtype, k
        assert set(torch.unique(batch["labels"]).tolist()) <= {-1.0, 0.0, 1.0}
        torch.testing.assert_close(batch["control_points"], control_points(batch["grasps"]))
        for m, t, c in zip(batch["meta"], batch["task"], batch["object_class"]):
            assert set(m) == {"instance_id", "class_name", "task_name", "view", "camera_pose"}
            assert dm.tasks[int(t)] == m["task_name"] and dm.classes[int(c)] == m["class_name"]
            assert m["view"] >= 0 and np.asarray(m["camera_pose"]).shape == (4, 4)
        assert (batch["part_labels"] >= 0).all()
    # complete clouds: centred, view -1, no camera
    dm = _small_dm()
    dm.setup()
    batch = next(iter(dm.val_dataloader()))
    assert all(m["view"] == -1 and m["camera_pose"] is None for m in batch["meta"])
    assert batch["points"].mean(1).abs().max() < 0.02
    again = _small_dm()
    again.setup()
    b2 = next(iter(again.val_dataloader()))
    torch.testing.assert_close(batch["points"], b2["points"])      # deterministic per seed
    torch.testing.assert_close(batch["labels"], b2["labels"])


def test_padding_and_train_augmentation_keep_grasps_on_their_parts():
    dm = _small_dm(num_points=768, augment={"jitter": 0.0})
    dm.setup()
    train = dm.datasets["train"]
    torch.manual_seed(0)
    sample = train[0]
    rec = train.source.record(train.indices[0])
    assert not torch.allclose(sample["grasps"][: len(rec["grasps"])], torch.as_tensor(rec["grasps"]))   # rotated
    # the rotation moved points and grasps together: positives still hold the task part
    from datamodules.geometry.antipodal import grasp_regions, held_parts

    n = len(rec["grasps"])
    inst = train.source.generator.instance(rec["class_name"], int(rec["instance_id"].split("_")[0]))
    regions = grasp_regions(sample["points"].numpy(), sample["grasps"][:n].numpy().astype(np.float64), inst.widths)
    np.testing.assert_array_equal(held_parts(regions["between"], sample["part_labels"].numpy()), inst.held)
    # rotation about z only: heights unchanged
    np.testing.assert_allclose(np.sort(sample["points"][:, 2].numpy()), np.sort(rec["points"][:, 2]), atol=1e-6)
    # padding: identity poses labelled -1
    wide = TOGSamples(train.source, train.indices[:2], dm.tasks, dm.classes, num_points=64, grasps_per_sample=n + 5)
    batch = collate_tog([wide[0], wide[1]])
    assert (batch["labels"][:, n:] == -1).all() and (batch["labels"][:, :n] >= 0).all()
    torch.testing.assert_close(batch["grasps"][:, n:], torch.eye(4).expand(2, 5, 4, 4))


def test_synthetic_graph_follows_the_generative_structure():
    from datamodules.geometry.parts import class_parts
    from datamodules.tog.synthetic import SUPERCLASSES, synthetic_graph

    g = synthetic_graph()
    assert {n for n, k in zip(g.nodes, g.kinds) if k == "task"} == set(TASKS)
    assert {n for n, k in zip(g.nodes, g.kinds) if k == "class"} == set(CLASSES)
    # a task is joined to exactly the parts TASK_PARTS says it needs, over every class; a class to its parts
    for t in TASKS:
        assert g.neighbours("task", t) == {("part", TASK_PARTS[c][t]) for c in CLASSES if t in TASK_PARTS[c]}, t
    assert g.neighbours("class", "mug") == {("part", "body"), ("part", "handle"), ("superclass", SUPERCLASSES["mug"])}
    assert class_parts("watering_can") == ["body", "handle", "spout"]
    assert ("task", "brush") in {(k, n) for k, n in zip(g.kinds, g.nodes)} and g.index("class", "brush") != g.index("task", "brush")
    # held-out tasks share part nodes with seen ones: 'cut' (knife handle) is linked like 'stir' (spatula handle)
    assert g.neighbours("task", "cut") == g.neighbours("task", "stir") == {("part", "handle")}
    # the shuffled control: same nodes, same number of edges per relation, each between the same kinds, seeded
    s, s2 = g.shuffled(3), g.shuffled(3)
    assert s.nodes == g.nodes and np.array_equal(s.edges, s2.edges) and sorted(s.edge_types) == sorted(g.edge_types)
    assert [(s.kinds[a], s.kinds[b]) for a, b in s.edges] == [(g.kinds[a], g.kinds[b]) for a, b in g.edges]
    assert {tuple(e) for e in s.edges} != {tuple(e) for e in g.edges}
    assert len({tuple(sorted(e)) for e in s.edges.tolist()}) == len(s.edges)
    assert not np.array_equal(g.shuffled(4).edges, s.edges)


def test_datamodule_gives_the_graph_shuffled_or_none():
    kw = dict(split="task", n_instances_per_class=1, n_surface_points=256, num_points=64, grasps_per_sample=4, folds=4)
    dm = TOGDataModule(**kw)
    dm.setup()
    held_out = {dm.datasets["test"].source.items[i]["task"] for i in dm.datasets["test"].indices}
    seen = {dm.datasets["train"].source.items[i]["task"] for i in dm.datasets["train"].indices}
    assert held_out and not held_out & seen
    # the held-out tasks keep their edges, to part nodes that seen tasks are joined to as well
    seen_parts = set().union(*(dm.graph.neighbours("task", t) for t in seen))
    assert all(dm.graph.neighbours("task", t) & seen_parts for t in held_out)
    shuffled = TOGDataModule(**kw, graph="shuffled", graph_seed=7)
    shuffled.setup()
    assert shuffled.graph.nodes == dm.graph.nodes and len(shuffled.graph.edges) == len(dm.graph.edges)
    assert not np.array_equal(shuffled.graph.edges, dm.graph.edges)
    assert np.array_equal(shuffled.graph.edges, dm.graph.shuffled(7).edges)
    none = TOGDataModule(**kw, graph="none")
    none.setup()
    assert none.graph is None
    from zoo.errors import ConfigError
    with pytest.raises(ConfigError, match="data.graph"):
        TOGDataModule(graph="wordnet")
