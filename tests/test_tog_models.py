"""TOG-v1 / TOG-v2 (zoo/tog): contract batches, scoring, affordance supervision, training, checkpoints."""
import dataclasses
import subprocess
import sys
import warnings

import lightning as L
import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

import zoo
from zoo.errors import ConfigError
from zoo.geometry.poses import control_points
from zoo.tog import TOGv1, TOGv2, representative_point
from zoo.tog.module import grasp_centres

TINY = dict(width=4, npoints=(16, 4), nsamples=((4, 8), (4, 8)), head_width=16, embed_dim=8, num_points=64,
            class_dropout=0.0, num_tasks=8, num_classes=8)
TINY_V2 = dict(TINY, knn=4, contact_width=8)
TINY_V1 = dict(TINY, object_points=32, npoints=(8, 4))
TASKS = ["pour", "cut", "handover", "stab"]
CLASSES = ["mug", "knife", "spatula"]


pytestmark = pytest.mark.usefixtures("one_thread")


def random_rotations(n, gen):
    q = torch.randn(n, 4, generator=gen)
    q = q / q.norm(dim=1, keepdim=True)
    w, x, y, z = q.unbind(1)
    return torch.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
                        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
                        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], 1).view(n, 3, 3)


def random_poses(n, gen):
    poses = torch.eye(4).repeat(n, 1, 1)
    poses[:, :3, :3] = random_rotations(n, gen)
    poses[:, :3, 3] = torch.randn(n, 3, generator=gen) * 0.04
    return poses


def make_batch(b=2, n=64, g=8, seed=0):
    """A batch in the TOG contract's format (random geometry)."""
    gen = torch.Generator().manual_seed(seed)
    pts = torch.randn(b, n, 3, generator=gen)
    pts = pts / pts.norm(dim=-1, keepdim=True) * 0.05 * (1 + 0.3 * torch.rand(b, n, 1, generator=gen))
    poses = random_poses(b * g, gen).view(b, g, 4, 4)
    labels = torch.randint(0, 2, (b, g), generator=gen).float()
    labels[:, 0], labels[:, 1], labels[-1, -1] = 1.0, 0.0, -1.0
    poses[-1, -1] = torch.eye(4)
    return {"points": pts, "part_labels": torch.full((b, n), -1), "task": torch.arange(b) % len(TASKS),
            "object_class": torch.arange(b) % len(CLASSES), "grasps": poses,
            "control_points": control_points(poses), "labels": labels,
            "meta": [{"instance_id": f"obj{i}", "class_name": CLASSES[i % 3], "task_name": TASKS[i % 4], "view": -1,
                      "camera_pose": None} for i in range(b)]}


class RandomTOG(L.LightningDataModule):
    """Contract batches of random geometry with a vocabulary (for the Trainer tests)."""

    def __init__(self, n_batches=2, num_points=64):
        super().__init__()
        self.tasks, self.classes, self.num_points = list(TASKS), list(CLASSES), num_points
        self.batches = [make_batch(n=num_points, seed=i) for i in range(n_batches)]

    def setup(self, stage=None):
        pass

    def _loader(self):
        return DataLoader(self.batches, batch_size=None)

    train_dataloader = val_dataloader = test_dataloader = _loader


# -- representative point ---------------------------------------------------------------------------
def test_representative_point_matches_its_definition():
    # c+ = (0, 0, 0) inside a ring of visible points (as on a real surface), c- = (-2, 0, 0)
    pts = torch.tensor([[1.0, 0, 0], [-1.0, 0, 0], [0.0, 1, 0], [0.0, -1, 0], [-0.9, 0, 0], [3.0, 0, 0]])
    centres = torch.tensor([[0.0, 0.1, 0], [0.0, -0.1, 0], [-2.0, 0.5, 0], [-2.0, -0.5, 0], [9.0, 9, 9]])
    labels = torch.tensor([1.0, 1.0, 0.0, 0.0, -1.0])  # last ignored
    idx, valid = representative_point(pts, centres, labels, alpha=0.5)
    cpos, cneg = torch.tensor([0.0, 0, 0]), torch.tensor([-2.0, 0, 0])
    objective = -(pts - cpos).norm(dim=1) + 0.5 * (pts - cneg).norm(dim=1)
    assert bool(valid) and int(idx) == int(objective.argmax())
    # of the points around c+, the one on the far side from the negatives wins, even over a nearer one
    assert int(idx) == 0
    # without negatives, or with alpha = 0: the point nearest c+
    assert int(representative_point(pts, centres, torch.tensor([1.0, 1, -1, -1, -1]))[0]) == 4
    assert int(representative_point(pts, centres, labels, alpha=0.0)[0]) == 4
    # no positive: invalid; the batched form agrees with the unbatched one
    assert not bool(representative_point(pts, centres, torch.zeros(5))[1])
    bi, bv = representative_point(pts[None].repeat(2, 1, 1), centres[None].repeat(2, 1, 1),
                                  torch.stack([labels, torch.zeros(5)]))
    assert bi.tolist() == [0, 0] and bv.tolist() == [True, False]


def test_grasp_centre_is_between_the_fingers():
    pose = random_poses(1, torch.Generator().manual_seed(3))
    expect = pose[0, :3, :3] @ torch.tensor([0.0, 0.0, 0.75 * 0.06]) + pose[0, :3, 3]
    torch.testing.assert_close(grasp_centres(control_points(pose))[0], expect)


# -- scoring ------------------------------------------------------------------------------------------
def test_v2_score_of_a_grasp_does_not_depend_on_the_others():
    torch.manual_seed(0)
    model = TOGv2(**TINY_V2).eval()
    b = make_batch(b=1, g=8)
    pts, grasps = b["points"][0], b["grasps"][0]
    alone = model.score(pts, 1, grasps[:3])
    more = model.score(pts, 1, torch.cat([grasps[:3], random_poses(40, torch.Generator().manual_seed(9))]))
    torch.testing.assert_close(more[:3], alone, rtol=0, atol=1e-5)
    model.hp = dataclasses.replace(model.hp, score_chunk=5)  # chunking is memory only
    torch.testing.assert_close(model.score(pts, 1, grasps[:3]), alone, rtol=0, atol=1e-5)
    assert ((alone >= 0) & (alone <= 1)).all() and alone.shape == (3,)
    # the batch path and score() agree (score without a class uses the unknown-class vector)
    logits = model({**b, "task": torch.tensor([1]), "labels": torch.ones(1, 8)})["logits"][0]
    c = int(b["object_class"][0])
    torch.testing.assert_close(model.score(pts, 1, grasps, object_class=c), torch.sigmoid(logits), rtol=0, atol=1e-5)
    assert not torch.allclose(model.score(pts, 1, grasps), torch.sigmoid(logits))


def test_v1_score_matches_batch_path_and_is_per_grasp():
    torch.manual_seed(0)
    model = TOGv1(**TINY_V1).eval()
    b = make_batch(b=1, g=6)
    pts, grasps = b["points"][0], b["grasps"][0]
    scores = model.score(pts.numpy(), 0, grasps.numpy(), object_class=0)
    assert isinstance(scores, np.ndarray) and scores.shape == (6,)
    logits = model({**b, "task": torch.tensor([0]), "labels": torch.ones(1, 6)})["logits"][0]
    np.testing.assert_allclose(scores, torch.sigmoid(logits).detach().numpy(), atol=1e-5)
    np.testing.assert_allclose(model.score(pts.numpy(), 0, grasps[2:4].numpy(), object_class=0), scores[2:4], atol=1e-5)
    with pytest.raises(NotImplementedError, match="no affordance head"):
        model.affordance(pts, 0)


def test_affordance_covers_every_input_point():
    torch.manual_seed(0)
    model = TOGv2(**TINY_V2)
    pts = make_batch(b=1, n=150)["points"][0]  # more points than num_points: resampled, then upsampled back
    aff = model.affordance(pts.numpy(), 2)
    assert isinstance(aff, np.ndarray) and aff.shape == (150,) and (aff >= 0).all() and (aff <= 1).all()
    assert model.training  # mode restored
    few = model.affordance(pts[:20], 2)
    assert few.shape == (20,)


def test_names_ids_and_errors():
    model = TOGv2(**TINY_V2).eval()
    model.tasks, model.classes = list(TASKS), list(CLASSES)
    b = make_batch(b=1)
    pts, grasps = b["points"][0], b["grasps"][0]
    torch.testing.assert_close(model.score(pts, "cut", grasps), model.score(pts, 1, grasps))
    with pytest.raises(ValueError, match="unknown task 'juggle'"):
        model.score(pts, "juggle", grasps)
    with pytest.raises(ValueError, match="out of range"):
        model.score(pts, 4, grasps)
    with pytest.raises(ValueError, match=r"\(G, 4, 4\)"):
        model.score(pts, 0, grasps[:, :3])
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        model.score(pts[:, :2], 0, grasps)
    assert model.score(pts, 0, grasps[:0]).shape == (0,)
    with pytest.raises(ConfigError, match="model.coupling"):
        TOGv2(coupling="v1")
    with pytest.raises(ConfigError, match="model.affordance.weight"):
        TOGv2(affordance={"weight": -1})
    with pytest.raises(ConfigError, match="model.bogus"):
        TOGv1(bogus=1)


def test_task_blind_ignores_the_task_and_the_graph_uses_edges():
    torch.manual_seed(0)
    b = make_batch(b=1)
    blind = TOGv2(**TINY_V2, task_blind=True).eval()
    torch.testing.assert_close(blind.score(b["points"][0], 0, b["grasps"][0]), blind.score(b["points"][0], 3, b["grasps"][0]))
    model = TOGv1(**TINY_V1, graph=True)
    before = model.embed.node_features()[0].detach().clone()
    model.embed.observe(torch.tensor([1]), torch.tensor([2]), torch.tensor([True]))
    after = model.embed.node_features()[0].detach()
    assert model.embed.edges[1, 2] == 1 and model.embed.edges.sum() == 1
    assert not torch.allclose(before[1], after[1]) and torch.allclose(before[0], after[0])  # task 0 has no edge


# -- losses and training ----------------------------------------------------------------------------------
def _fit_batch(model, batch, steps, lr=1e-2):
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    losses = []
    for _ in range(steps):
        loss = model.compute_loss(model(batch), batch)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    return losses


@pytest.mark.parametrize("cls,kwargs", [(TOGv1, TINY_V1), (TOGv2, TINY_V2)])
def test_overfits_a_tiny_batch(cls, kwargs):
    torch.manual_seed(0)
    model = cls(**kwargs)
    batch = make_batch(b=2, g=8, seed=1)
    losses = _fit_batch(model, batch, 40)
    assert losses[-1] < 0.4 * losses[0], losses[::5]
    logits = model(batch)["logits"]
    valid = batch["labels"] >= 0
    assert ((logits[valid] > 0).float() == batch["labels"][valid]).float().mean() > 0.9


def test_lambda_zero_cuts_the_affordance_gradient():
    torch.manual_seed(0)
    batch = make_batch(seed=2)
    model = TOGv2(**TINY_V2, affordance={"weight": 0.0})
    parts = model.compute_loss(model(batch), batch)
    assert "affordance" not in parts
    parts["loss"].backward()
    assert all(p.grad is None or not p.grad.any() for p in model.affordance_head.parameters())
    grads0 = {n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None}
    model.zero_grad()
    out = model(batch)
    model.grasp_loss(out["logits"], batch["labels"]).backward()  # the grasp BCE alone gives the same gradients
    for n, p in model.named_parameters():
        if n in grads0:
            torch.testing.assert_close(p.grad, grads0[n])
    # lambda > 0: the affordance head learns, and the loss adds lambda * affordance loss
    model2 = TOGv2(**TINY_V2, affordance={"weight": 2.0})
    model2.load_state_dict(model.state_dict())
    p2 = model2.compute_loss(model2(batch), batch)
    torch.testing.assert_close(p2["loss"], p2["grasp"] + 2.0 * p2["affordance"])
    p2["loss"].backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in model2.affordance_head.parameters())


def test_affordance_weight_has_one_name_and_its_earlier_names_warn():
    """model.affordance.weight (λ) is the one name: the group key configs write, the attribute the
    loss reads (hp.affordance.weight), the checkpoint's hparams["affordance"]["weight"]. The flat
    names of earlier versions still work, with a DeprecationWarning naming the new key, attributed
    to the line that wrote them."""
    with warnings.catch_warnings():
        warnings.filterwarnings("error", ".* is an earlier name of ", DeprecationWarning)
        model = TOGv2(**TINY_V2, affordance={"weight": 0.2, "sigma": 0.02})
    assert model.hp.affordance.weight == 0.2 and model.hparams["affordance"]["weight"] == 0.2
    assert "affordance_weight" not in model.hparams
    with pytest.warns(DeprecationWarning) as record:
        old = TOGv2(**TINY_V2, affordance_weight=0.2, affordance_sigma=0.02)
    messages = sorted(str(w.message) for w in record if issubclass(w.category, DeprecationWarning))
    assert any(m.startswith("model.affordance_weight is an earlier name of model.affordance.weight") for m in messages), messages
    assert any(m.startswith("model.affordance_sigma is an earlier name of model.affordance.sigma") for m in messages), messages
    assert {w.filename for w in record if "earlier name" in str(w.message)} == {__file__}
    assert old.hp == model.hp and old.hparams == model.hparams
    batch = make_batch(seed=2)
    torch.manual_seed(0)
    a = TOGv2(**TINY_V2, affordance={"weight": 3.0})
    with pytest.warns(DeprecationWarning, match=r"model\.affordance\.weight"):
        b = TOGv2(**TINY_V2, affordance_weight=3.0)
    b.load_state_dict(a.state_dict())
    with torch.no_grad():
        pa, pb = a.compute_loss(a(batch), batch), b.compute_loss(b(batch), batch)
    torch.testing.assert_close(pa["loss"], pa["grasp"] + 3.0 * pa["affordance"])
    torch.testing.assert_close(pb["loss"], pa["loss"])
    with pytest.raises(ConfigError, match=r"model\.affordance_weight: given twice, also as model\.affordance\.weight"):
        TOGv2(affordance={"weight": 0.1}, affordance_weight=0.2)


def test_affordance_training_peaks_at_the_representative_point():
    torch.manual_seed(0)
    batch = make_batch(b=1, g=8, seed=4)
    model = TOGv2(**TINY_V2, affordance={"weight": 5.0, "sigma": 0.04})
    _fit_batch(model, batch, 40)
    idx, _ = representative_point(batch["points"], grasp_centres(batch["control_points"]), batch["labels"])
    rep = batch["points"][0, idx[0]]
    aff = torch.as_tensor(model.affordance(batch["points"][0], int(batch["task"][0]), int(batch["object_class"][0])))
    d = (batch["points"][0] - rep).norm(dim=1)
    assert aff[d < 0.02].mean() > aff[d > 0.06].mean() + 0.3


# -- Lightning: vocabulary, metrics, checkpoints ------------------------------------------------------------
def test_fit_logs_maps_and_checkpoint_round_trip(tmp_path):
    torch.manual_seed(0)
    dm = RandomTOG()
    model = TOGv2(**TINY_V2, lr=1e-3)
    trainer = L.Trainer(max_steps=2, limit_val_batches=2, logger=False, enable_checkpointing=False,
                        enable_progress_bar=False, enable_model_summary=False, num_sanity_val_steps=0,
                        default_root_dir=tmp_path)
    trainer.fit(model, datamodule=dm)
    for k in ("val/loss", "val/instance_map", "val/class_map", "val/task_map", "train/loss"):
        assert k in trainer.callback_metrics, k
    assert model.tasks == TASKS and model.num_points == 64
    path = tmp_path / "v2.ckpt"
    trainer.save_checkpoint(path)
    b = make_batch(b=1, seed=7)
    pts, grasps = b["points"][0], b["grasps"][0]
    expect = model.eval().score(pts, "stab", grasps, object_class="mug")
    np.save(tmp_path / "pts.npy", pts.numpy())
    np.save(tmp_path / "grasps.npy", grasps.numpy())
    code = (f"import numpy as np, zoo; m = zoo.load({str(path)!r}); "
            f"s = m.score(np.load({str(tmp_path / 'pts.npy')!r}), 'stab', np.load({str(tmp_path / 'grasps.npy')!r}), object_class='mug'); "
            "print(type(m).__name__, m.tasks[3], ' '.join(f'{v:.7f}' for v in s))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    name, task, *vals = out.stdout.split()
    assert name == "TOGv2" and task == "stab"
    np.testing.assert_allclose(np.array(vals, dtype=float), expect.numpy(), atol=1e-6)
    test = trainer.test(model, datamodule=dm, verbose=False)[0]
    assert {"test/instance_map", "test/class_map", "test/task_map", "test/loss"} <= set(test)


def test_v1_checkpoint_in_process_and_vocab_checks(tmp_path):
    torch.manual_seed(0)
    model = TOGv1(**TINY_V1, graph="learnt")
    trainer = L.Trainer(max_steps=1, limit_val_batches=1, logger=False, enable_checkpointing=False,
                        enable_progress_bar=False, enable_model_summary=False, num_sanity_val_steps=0,
                        default_root_dir=tmp_path)
    trainer.fit(model, datamodule=RandomTOG(n_batches=1))
    path = tmp_path / "v1.ckpt"
    trainer.save_checkpoint(path)
    loaded = zoo.load(path)
    b = make_batch(b=1, seed=8)
    np.testing.assert_allclose(loaded.score(b["points"][0].numpy(), "cut", b["grasps"][0].numpy()),
                               model.eval().score(b["points"][0].numpy(), "cut", b["grasps"][0].numpy()), atol=1e-6)
    assert loaded.classes == CLASSES and not loaded.training and loaded.embed.edges.sum() > 0
    small = TOGv2(**{**TINY_V2, "num_tasks": 3})
    with pytest.raises(ConfigError, match="model.num_tasks"):
        L.Trainer(max_steps=1, logger=False, enable_checkpointing=False, enable_progress_bar=False,
                  enable_model_summary=False, default_root_dir=tmp_path).fit(small, datamodule=RandomTOG(n_batches=1))
    other = RandomTOG(n_batches=1)
    other.tasks = ["a", "b", "c", "d"]
    with pytest.raises(ConfigError, match="vocabulary"):
        loaded._set_vocab(other.tasks, other.classes, source="the DataModule")


def test_registry_and_describe():
    from zoo.registry import describe, get

    assert get("tog_v1") is TOGv1 and get("tog_v2") is TOGv2
    rows = {r["name"]: r for r in describe()}
    assert rows["tog_v2"]["thread"] == "tog" and rows["tog_v2"]["parameters"] == sum(p.numel() for p in TOGv2().parameters())


# -- the semantic graph (model.graph=data) -------------------------------------------------------------------
def _toy_batch(tasks, gen, n=64, g=8):
    """Objects of two parts, A (x < 0) and B (x > 0); half the grasps on each. Tasks 0 and 2 need A, task 1 needs B."""
    b = len(tasks)
    side = torch.tensor([-1.0] * (n // 2) + [1.0] * (n // 2))
    pts = torch.randn(b, n, 3, generator=gen) * 0.012
    pts[..., 0] += 0.04 * side
    rot = random_rotations(b * g, gen).view(b, g, 3, 3)
    on_a = torch.tensor([True] * (g // 2) + [False] * (g // 2))
    centre = torch.randn(b, g, 3, generator=gen) * 0.008
    centre[..., 0] += torch.where(on_a, -0.04, 0.04)
    poses = torch.eye(4).repeat(b, g, 1, 1)
    poses[..., :3, :3] = rot
    poses[..., :3, 3] = centre - rot @ torch.tensor([0.0, 0.0, 0.045])   # grasp centres on the part
    labels = torch.stack([on_a.float() if t in (0, 2) else (~on_a).float() for t in tasks])
    return {"points": pts, "task": torch.tensor(tasks), "object_class": torch.zeros(b, dtype=torch.long),
            "grasps": poses, "control_points": control_points(poses), "labels": labels, "on_a": on_a}


def _toy_graph(t2_part="A"):
    from datamodules.tog.graph import SemanticGraph

    return SemanticGraph.from_triples([("task", "t0", "needs", "part", "A"), ("task", "t1", "needs", "part", "B"),
                                       ("task", "t2", "needs", "part", t2_part), ("class", "toy", "has_part", "part", "A"),
                                       ("class", "toy", "has_part", "part", "B")])


def _train_seen_tasks(mode, graph, seed, steps=60):
    """TOG-v2 trained on tasks t0 and t1 only (t2's grasp labels withheld)."""
    torch.manual_seed(seed)
    model = TOGv2(**TINY_V2, graph=mode, affordance={"weight": 0.0})
    model._set_vocab(["t0", "t1", "t2"], ["toy"], "the test")
    if mode == "data":
        model.set_graph(graph)
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    gen = torch.Generator().manual_seed(seed)
    model.train()
    for _ in range(steps):
        b = _toy_batch([0, 1] * 4, gen)
        model.embed.observe(b["task"], b["object_class"], (b["labels"] == 1).any(1))
        loss = model.compute_loss(model(b), b)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
    return model.eval()


def _a_over_b(model, task):
    """Share of (A-grasp, B-grasp) pairs of fresh objects where the A grasp scores higher, for ``task``."""
    b = _toy_batch([task] * 8, torch.Generator().manual_seed(99))
    with torch.no_grad():
        s = model(b)["logits"]
    a, rest = s[:, b["on_a"]], s[:, ~b["on_a"]]
    return float((a[:, :, None] > rest[:, None, :]).float().mean())


def test_held_out_task_is_scored_through_its_graph_edges():
    # t2 is never trained on; only its edge to part A says how to grasp for it
    model = _train_seen_tasks("data", _toy_graph("A"), seed=0)
    assert _a_over_b(model, 0) > 0.9 and _a_over_b(model, 1) < 0.1          # the seen tasks are learnt
    assert _a_over_b(model, 2) > 0.9                                         # the held-out one through its edge
    assert model.embed.seen_tasks.tolist()[:3] == [1.0, 1.0, 0.0]
    model.set_graph(_toy_graph("B"))                                         # the same weights, t2 joined to B instead
    assert _a_over_b(model, 2) < 0.1
    # the shuffled control (trained on it): t2's edge no longer goes to A, and its grasps on A no longer win
    seed = next(s for s in range(20) if ("part", "A") not in _toy_graph().shuffled(s).neighbours("task", "t2"))
    assert _a_over_b(_train_seen_tasks("data", _toy_graph().shuffled(seed), seed=0), 2) < 0.9
    # without a graph t2's vector is untrained: its ranking is a coin flip, right for some seeds, wrong for others
    outcomes = [_a_over_b(_train_seen_tasks("none", None, seed=s), 2) for s in (0, 1, 2)]
    assert min(outcomes) < 0.5 < max(outcomes), outcomes


def test_graph_modes_of_earlier_checkpoints_and_the_graph_in_checkpoints(tmp_path):
    from datamodules.tog.graph import SemanticGraph

    assert TOGv1(**{**TINY_V1, "graph": True}).hp.graph == "learnt" and TOGv2(**{**TINY_V2, "graph": False}).hp.graph == "none"
    assert TOGv2(**TINY_V2).hp.graph == "data" and TOGv1(**TINY_V1).hp.graph == "data"
    with pytest.raises(ConfigError, match="model.graph"):
        TOGv2(**TINY_V2, graph="wordnet")
    with pytest.raises(ConfigError, match="model.graph_nodes"):
        TOGv2(**{**TINY_V2, "graph_nodes": 1}).set_graph(_toy_graph(), ["t0", "t1", "t2"], ["toy"])
    with pytest.raises(ConfigError, match="model.graph"):
        TOGv2(**TINY_V2, graph="none").set_graph(_toy_graph(), ["t0", "t1", "t2"], ["toy"])
    # the graph travels with a checkpoint; a fresh process scores the same
    model = _train_seen_tasks("data", _toy_graph("A"), seed=0, steps=5)
    path = tmp_path / "g.ckpt"
    trainer = L.Trainer(logger=False, enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False,
                        default_root_dir=tmp_path)
    trainer.strategy.connect(model)
    trainer.save_checkpoint(path)
    loaded = zoo.load(path)
    assert isinstance(loaded.graph, SemanticGraph) and loaded.graph.as_dict() == _toy_graph("A").as_dict()
    b = _toy_batch([2] * 2, torch.Generator().manual_seed(5))
    with torch.no_grad():
        torch.testing.assert_close(loaded(b)["logits"], model(b)["logits"])
    # graph dropout reads a task from its edges alone: with p -> 1 a seen task's embedding is the held-out kind
    te_own, _ = model.embed(torch.tensor([0]), torch.tensor([0]))
    te_edges = model.embed.node_features(own=False)[0][0]
    te_drop, _ = model.embed(torch.tensor([0]), torch.tensor([0]), graph_dropout=0.999999)
    torch.testing.assert_close(te_drop[0], te_edges)
    assert not torch.allclose(te_own[0], te_edges)
