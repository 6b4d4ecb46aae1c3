"""The task-oriented grasping (TOG) LightningModule that TOG-v1 and TOG-v2 share.

A subclass supplies the network: ``forward(batch) -> {"logits": (B, G), ...}``, ``compute_loss``
(the base gives the grasp BCE, labels −1 ignored) and ``score_tensor`` (one cloud, many grasps).
The base owns everything around it: the task and object-class vocabularies (read from
``trainer.datamodule.tasks / .classes`` in ``setup`` and stored in the checkpoint), the
task/class embeddings with the optional graph convolution (over the dataset's semantic graph or the
learnt task–class graph), the grouped-mAP metrics
(instance, class and task mAP as in Murali et al., 2020), AdamW with a cosine schedule, and the
public ``score(points, task, grasps)`` / ``affordance(points, task)``.

Batches follow the TOG contract of ``datamodules/tog/`` (``points`` ``B×N×3``, ``task``,
``object_class``, ``grasps`` ``B×G×4×4``, ``control_points`` ``B×G×6×3``, ``labels`` ``B×G`` in
{1, 0, −1}, ``meta``).
"""
from __future__ import annotations

import dataclasses
import warnings
import zlib
from typing import Any, ClassVar

import lightning as L
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from datamodules.tog.graph import SemanticGraph
from zoo.errors import ConfigError, check
from zoo.geometry.poses import GRIPPER_DEPTH, GRIPPER_WIDTH, control_points
from zoo.metrics.affordance import AffordanceQuality
from zoo.metrics.grouped_map import GroupedMAP
from zoo.hparams import reading_stored
from zoo.tog.hparams import TOGHParams, check_grouping  # noqa: F401  (check_grouping: its old home)
from zoo.tog.pointops import farthest_point_sample, three_interpolate
from zoo.optim import configure_optimizers as configure_optim

__all__ = ["TOGModule", "TaskClassEmbedding", "control_points_from_poses", "grasp_centres", "instance_group_id",
           "GRIPPER_WIDTH", "GRIPPER_DEPTH"]

MAP_GROUPS = ("instance", "class", "task")


def control_points_from_poses(poses: torch.Tensor, width: float = GRIPPER_WIDTH, depth: float = GRIPPER_DEPTH) -> torch.Tensor:
    """The six gripper control points ``(..., 6, 3)`` of poses ``(..., 4, 4)``
    (:func:`zoo.geometry.poses.control_points`, as a tensor like ``poses``)."""
    return torch.as_tensor(control_points(poses, width, depth), dtype=poses.dtype, device=poses.device)


def grasp_centres(control_points: torch.Tensor) -> torch.Tensor:
    """Where a grasp holds the object: the mean of the four finger control points ``(..., 6, 3) -> (..., 3)``.

    That is the gripper-frame point ``(0, 0, 0.75·depth)`` between the fingers
    (:data:`zoo.geometry.poses.GRASP_DEPTH_RATIO`).
    """
    return control_points[..., 2:, :].mean(-2)


def instance_group_id(instance_id: str) -> int:
    """A stable integer for an instance name (CRC-32), the same on every process, so that the
    instance-grouped mAP agrees under DDP without a shared table."""
    return zlib.crc32(str(instance_id).encode("utf-8"))


class TaskClassEmbedding(nn.Module):
    """Task and object-class embeddings, optionally refined by a graph convolution (GCNGrasp's
    knowledge-graph step, Murali et al., 2020). ``graph`` is one of:

    ``data``: the dataset's semantic graph (:class:`~datamodules.tog.graph.SemanticGraph`, given
        by :meth:`set_graph`: tasks, classes and the concepts relating them, e.g. part kinds and
        super-classes). Its task and class nodes are the rows of the task and class tables (matched
        by name to the model's vocabulary); its other nodes get rows of a table of their own
        (``graph_nodes`` of them). A task or class never seen in training (:meth:`observe`; the
        ``seen_tasks`` / ``seen_classes`` buffers) enters the graph convolution with a zero vector
        of its own, so that it is read from its edges alone and not from an untrained vector; in
        training, ``graph_dropout`` of the samples read theirs that way too (:meth:`forward`).
        Without a graph (none given yet) the nodes have no edge.
    ``learnt``: the task-class graph learnt from the data, the only graph before the semantic one:
        a task and a class are joined when a training sample of that pair has a positive grasp
        (the ``edges`` buffer, filled by :meth:`observe`); a held-out task has no edge.
    ``none``: no graph convolution (the tables as they are).

    With a graph, ``graph_layers`` residual GCN layers ``H <- H + ReLU(Â H W)`` (Kipf & Welling,
    2017; ``Â = D^{-1/2} (A + I) D^{-1/2}``, ``A`` the symmetric adjacency) run over all nodes
    before the lookup.

    ``task_blind`` replaces the task embedding by zeros (the task-blind baseline: the model then
    scores grasps from geometry and class alone). Class id −1 stands for an unknown class and
    gets a learnt vector of its own (used by ``score`` without a class, and by class dropout).
    ``graph`` given as a boolean (checkpoints of earlier versions) means ``learnt`` / ``none``.
    """

    def __init__(self, num_tasks: int, num_classes: int, dim: int, graph: str | bool = "none", graph_layers: int = 2,
                 task_blind: bool = False, graph_nodes: int = 64):
        super().__init__()
        if isinstance(graph, bool):
            graph = "learnt" if graph else "none"
        check(graph in ("data", "learnt", "none"), "model.graph", f"must be one of data, learnt, none, got {graph!r}")
        self.num_tasks, self.num_classes, self.mode, self.task_blind = num_tasks, num_classes, graph, task_blind
        self.graph = graph != "none"
        self.tasks = nn.Embedding(num_tasks, dim)
        self.classes = nn.Embedding(num_classes, dim)
        self.unknown_class = nn.Parameter(torch.zeros(dim))
        nn.init.normal_(self.tasks.weight, std=0.5)
        nn.init.normal_(self.classes.weight, std=0.5)
        self.layers = nn.ModuleList(nn.Linear(dim, dim) for _ in range(graph_layers if self.graph else 0))
        self.register_buffer("edges", torch.zeros(num_tasks, num_classes))
        self.graph_nodes = int(graph_nodes) if graph == "data" else 0
        self.node_names: list[tuple[str, str]] = []
        if graph == "data":
            self.concepts = nn.Embedding(self.graph_nodes, dim)
            nn.init.normal_(self.concepts.weight, std=0.5)
            self.register_buffer("seen_tasks", torch.zeros(num_tasks))
            self.register_buffer("seen_classes", torch.zeros(num_classes))
            n = num_tasks + num_classes + self.graph_nodes
            self.register_buffer("adjacency", torch.eye(n), persistent=False)

    @torch.no_grad()
    def observe(self, task: torch.Tensor, object_class: torch.Tensor, positive: torch.Tensor) -> None:
        """Training samples ``(B,)``: with ``learnt``, add the edges (task, class) of those with
        ``positive`` true; with ``data``, mark their tasks and classes as seen."""
        if self.mode == "data":
            t, c = task[(task >= 0) & (task < self.num_tasks)], object_class[(object_class >= 0) & (object_class < self.num_classes)]
            self.seen_tasks[t] = 1.0
            self.seen_classes[c] = 1.0
            return
        t, c = task[positive], object_class[positive]
        keep = (c >= 0) & (c < self.num_classes) & (t >= 0) & (t < self.num_tasks)
        self.edges[t[keep], c[keep]] = 1.0

    @torch.no_grad()
    def set_graph(self, graph, tasks: list[str], classes: list[str]) -> None:
        """Use ``graph`` (a :class:`~datamodules.tog.graph.SemanticGraph`; None: no edges) over the
        vocabulary ``tasks`` / ``classes`` (``graph=data`` only). Its task and class nodes named in the
        vocabulary are those tables' rows; every other node (a concept, or a task or class the
        vocabulary does not know) takes the next row of the concept table."""
        if self.mode != "data":
            raise ValueError(f"set_graph needs graph=data, this embedding has graph={self.mode}")
        nt, nc = self.num_tasks, self.num_classes
        n = nt + nc + self.graph_nodes
        a = torch.zeros(n, n)
        names: list[tuple[str, str]] = []
        if graph is not None:
            rows, extra = [], 0
            task_id, class_id = {t: i for i, t in enumerate(tasks)}, {c: i for i, c in enumerate(classes)}
            for kind, name in zip(graph.kinds, graph.nodes):
                if kind == "task" and name in task_id:
                    rows.append(task_id[name])
                elif kind == "class" and name in class_id:
                    rows.append(nt + class_id[name])
                else:
                    rows.append(nt + nc + extra)
                    names.append((kind, name))
                    extra += 1
            if extra > self.graph_nodes:
                raise ConfigError("model.graph_nodes", f"the semantic graph has {extra} nodes besides the vocabulary's tasks "
                                                       f"and classes but the concept table holds {self.graph_nodes}; raise model.graph_nodes")
            e = torch.as_tensor(np.asarray(graph.edges, np.int64).reshape(-1, 2))
            if len(e):
                r = torch.as_tensor(rows, dtype=torch.long)
                i, j = r[e[:, 0]], r[e[:, 1]]
                a[i, j] = 1.0
                a[j, i] = 1.0
        a.fill_diagonal_(1.0)
        dinv = a.sum(1).rsqrt()
        self.adjacency = (dinv[:, None] * a * dinv[None, :]).to(self.adjacency)
        self.node_names = names

    def node_features(self, own: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
        """The (graph-refined) task and class tables ``(num_tasks, dim)``, ``(num_classes, dim)``.

        ``own=False`` (``graph=data``): every task and class node enters with a zero vector, so each is
        read from its edges alone."""
        if self.mode == "data":
            keep = torch.cat([self.seen_tasks, self.seen_classes]) * float(own)
            h = torch.cat([torch.cat([self.tasks.weight, self.classes.weight], 0) * keep[:, None], self.concepts.weight], 0)
            for layer in self.layers:
                h = h + F.relu(self.adjacency @ layer(h))
            return h[: self.num_tasks], h[self.num_tasks: self.num_tasks + self.num_classes]
        h = torch.cat([self.tasks.weight, self.classes.weight], 0)
        if self.layers:
            nt = self.num_tasks
            a = torch.zeros(h.shape[0], h.shape[0], device=h.device, dtype=h.dtype)
            a[:nt, nt:] = self.edges
            a[nt:, :nt] = self.edges.T
            a = a + torch.eye(h.shape[0], device=h.device, dtype=h.dtype)
            dinv = a.sum(1).rsqrt()
            a = dinv[:, None] * a * dinv[None, :]
            for layer in self.layers:
                h = h + F.relu(a @ layer(h))
        return h[: self.num_tasks], h[self.num_tasks:]

    def forward(self, task: torch.Tensor, object_class: torch.Tensor, graph_dropout: float = 0.0) -> tuple[torch.Tensor, torch.Tensor]:
        """Ids ``(B,)`` -> ``(task embedding, class embedding)``, each ``(B, dim)``. With ``graph=data``
        and ``graph_dropout`` > 0, that share of the samples' tasks (and, drawn apart, of their classes)
        is read from the graph with no vector of its own (:meth:`node_features` ``own=False``)."""
        tt, ct = self.node_features()
        te = tt[task]
        cidx = object_class.clamp_min(0)
        ce = ct[cidx]
        if self.mode == "data" and graph_dropout > 0:
            td, cd = self.node_features(own=False)
            b = len(task)
            mt = torch.rand(b, device=task.device) < graph_dropout
            mc = torch.rand(b, device=task.device) < graph_dropout
            te = torch.where(mt[:, None], td[task], te)
            ce = torch.where(mc[:, None], cd[cidx], ce)
        if self.task_blind:
            te = torch.zeros_like(te)
        known = object_class >= 0
        ce = torch.where(known[:, None], ce, self.unknown_class.expand(len(object_class), -1))
        return te, ce


class TOGModule(L.LightningModule):
    """Base class of the TOG zoo entries.

    Hyper-parameters: the class's ``hparams_class`` (:mod:`zoo.tog.hparams`, every default
    there), given as keyword arguments: groups (``loss``, ``optim``, TOG-v2's ``affordance``) as
    mappings, as Hydra passes ``model.optim.lr``, or as the flat names of earlier versions
    (``lr=...``). The validated dataclass is ``self.hp``; ``self.hparams`` (what a checkpoint
    stores) holds the same as plain nested values. The options both models have:

        coupling: which architecture this is — ``v1`` (coupled: the cloud is encoded once per
            grasp, :class:`~zoo.tog.TOGv1`) or ``v2`` (decoupled: encoded once per view,
            :class:`~zoo.tog.TOGv2`); fixed by the class (switch with ``model=tog_v1|tog_v2``),
            stored so that sweep reports and checkpoints name it.
        num_tasks, num_classes: capacity of the embedding tables (default 64, the TOG contract's;
            TaskGrasp's 56 tasks fit, its 75 classes need ``num_classes`` >= 75; the synthetic
            vocabulary is far smaller). Checked against the DataModule's vocabulary in ``setup``.
        embed_dim: width of the task and class embeddings.
        graph: the graph the task and class embeddings are refined over (:class:`TaskClassEmbedding`):
            ``data`` (default), the dataset's semantic graph (the DataModule's ``graph``, kept in the
            checkpoint; GCNGrasp's knowledge graph), ``learnt`` (the task–class graph of the
            training pairs: what ``graph: true`` meant before, and what such checkpoints load as) or
            ``none`` (``graph: false``). ``data`` is the default because it is the only one that
            links a held-out task or class to the seen ones (the learnt graph gives a held-out
            task no edge), it costs a GCN over a few dozen nodes per step, and with a dataset
            that has no graph it is a graph with no edges (one warning).
        graph_layers: GCN layers (2); graph_nodes: rows of the table of the graph's other nodes
            (part kinds, super-classes, concepts; 64, checked when the graph is set).
        loss.graph_dropout: share of training samples whose task / class is read from its graph
            edges alone (``graph=data``; 0.25).
        task_blind: zero the task embedding (the task-blind baseline).
        loss.class_dropout: probability, in training, of replacing a sample's class by "unknown"
            so that ``score`` works without a class (default 0.1).
        loss.pos_weight: weight of the positive grasps in the BCE (1.0: none).
        optim.optimizer, optim.lr, optim.weight_decay: the optimiser (AdamW by default) and its
            settings (:class:`zoo.optim.Optim`).
        optim.scheduler: ``cosine`` (cosine decay over the run's optimiser steps to
            ``lr·min_lr_ratio``) or ``constant``.
        optim.min_lr_ratio: final learning rate of the cosine schedule, as a fraction of ``lr``.
        num_points: cloud size the model is fed by ``score``/``affordance`` (clouds are resampled
            to it: farthest point sampling down, repetition up); replaced by the DataModule's
            ``num_points`` in ``setup``.
        coord_scale: length (metres) that the networks see as 1: points, control points and radii
            are divided by it first (default 0.05 m, so that hand-held objects span a few units;
            with raw metres the first layers see inputs of ~0.01 and training stalls for tens of
            steps). Radii and σ in the configs stay in metres.
        gripper_width, gripper_depth: gripper used to turn poses into control points in ``score``.
        score_chunk: grasps scored per pass in ``score`` (memory only; results do not depend on it).
    """

    zoo_name: ClassVar[str] = ""
    thread: ClassVar[str] = "tog"
    input_size: ClassVar[tuple[int, int]] = (1024, 3)
    coupling_kind: ClassVar[str] = ""

    hparams_class: ClassVar[type[TOGHParams]] = TOGHParams

    @classmethod
    def load_from_checkpoint(cls, *args: Any, **kwargs: Any):
        """Lightning's ``load_from_checkpoint``; the stored hyper-parameters are read in
        :func:`zoo.hparams.reading_stored` (a checkpoint's earlier names, such as
        ``affordance_weight``, load without a DeprecationWarning)."""
        with reading_stored():
            return super().load_from_checkpoint(*args, **kwargs)

    def __init__(self, **config: Any):
        super().__init__()
        hp = self.hparams_class.from_config(config, "model")
        check(hp.coupling in ("", self.coupling_kind), "model.coupling",
              f"{type(self).__name__} is the {self.coupling_kind!r} model; got {hp.coupling!r} (use model=tog_{hp.coupling} instead)")
        self.hp = hp = dataclasses.replace(hp, coupling=self.coupling_kind)
        # the checkpoint stores the validated values, plain and nested (floats as floats, lists):
        # load_from_checkpoint passes them back as keyword arguments, with no config and no pickles
        self.save_hyperparameters(hp.as_dict())
        self.tasks: list[str] = []
        self.classes: list[str] = []
        self.num_points = hp.num_points
        self.embed = TaskClassEmbedding(hp.num_tasks, hp.num_classes, hp.embed_dim, graph=hp.graph,
                                        graph_layers=hp.graph_layers, task_blind=hp.task_blind, graph_nodes=hp.graph_nodes)
        self.graph: SemanticGraph | None = None
        self.maps = nn.ModuleDict({f"{stage}_{g}{f}": GroupedMAP() for stage in ("val", "test") for g in MAP_GROUPS
                                   for f in ("", "_stage2")})
        self._stage2_seen: set[str] = set()
        self.affordance_quality = nn.ModuleDict({stage: AffordanceQuality() for stage in ("val", "test")})

    # -- to be provided by subclasses --------------------------------------------------------
    def forward(self, batch: dict) -> dict[str, torch.Tensor]:
        raise NotImplementedError

    def score_tensor(self, points: torch.Tensor, task: torch.Tensor, object_class: torch.Tensor,
                     control_points: torch.Tensor) -> torch.Tensor:
        """One cloud ``(1, N, 3)``, ids ``(1,)``, control points ``(1, G, 6, 3)`` -> logits ``(G,)``."""
        raise NotImplementedError

    # -- embeddings -----------------------------------------------------------------------------
    def task_class_embedding(self, task: torch.Tensor, object_class: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Embeddings of ids ``(B,)``; in training a ``class_dropout`` share of classes become unknown."""
        p = self.hp.loss.class_dropout
        if self.training and p > 0:
            object_class = torch.where(torch.rand(object_class.shape, device=object_class.device) < p,
                                       torch.full_like(object_class, -1), object_class)
        return self.embed(task, object_class, graph_dropout=self.hp.loss.graph_dropout if self.training else 0.0)

    # -- loss -----------------------------------------------------------------------------------
    def grasp_loss(self, logits: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        """Mean BCE over the labelled grasps (labels −1 ignored); 0 (with a graph) when none is labelled."""
        valid = labels >= 0
        if not valid.any():
            return logits.sum() * 0.0
        pw = logits.new_tensor(self.hp.loss.pos_weight)
        return F.binary_cross_entropy_with_logits(logits[valid], labels[valid].float(), pos_weight=pw)

    def compute_loss(self, outputs: dict, batch: dict) -> dict[str, torch.Tensor]:
        loss = self.grasp_loss(outputs["logits"], batch["labels"])
        return {"loss": loss, "grasp": loss}

    # -- Lightning hooks --------------------------------------------------------------------------
    def setup(self, stage: str | None = None) -> None:
        dm = getattr(self.trainer, "datamodule", None) if self._trainer is not None else None
        if dm is None:
            return
        tasks, classes = list(getattr(dm, "tasks", None) or []), list(getattr(dm, "classes", None) or [])
        self._set_vocab(tasks, classes, source="the DataModule")
        if isinstance(getattr(dm, "num_points", None), int):
            self.num_points = dm.num_points
        if self.hp.graph == "data":
            graph = getattr(dm, "graph", None)
            if graph is None and self.graph is None:
                warnings.warn("model.graph=data but the DataModule gives no semantic graph (data.graph=none, or a dataset "
                              "without one): the graph convolution runs with no edges, so held-out tasks and classes "
                              "have nothing linking them to the seen ones", stacklevel=2)
            if graph is not None:
                self.set_graph(graph)

    def set_graph(self, graph: SemanticGraph | None, tasks: list[str] | None = None, classes: list[str] | None = None) -> None:
        """Run the graph convolution over ``graph`` (``model.graph=data``; None: no edges), over the
        model's vocabulary (or ``tasks`` / ``classes``, which then become it). Stored in checkpoints."""
        if tasks is not None or classes is not None:
            self._set_vocab(list(tasks or []), list(classes or []), source="set_graph")
        if self.hp.graph != "data":
            raise ConfigError("model.graph", f"is {self.hp.graph!r}: a semantic graph is used with model.graph=data only")
        self.embed.set_graph(graph, self.tasks, self.classes)
        self.graph = graph

    def _set_vocab(self, tasks: list[str], classes: list[str], source: str) -> None:
        hp = self.hp
        if len(tasks) > hp.num_tasks:
            raise ConfigError("model.num_tasks", f"{source} has {len(tasks)} tasks but the task table holds {hp.num_tasks}; raise model.num_tasks")
        if len(classes) > hp.num_classes:
            raise ConfigError("model.num_classes", f"{source} has {len(classes)} classes but the class table holds {hp.num_classes}; raise model.num_classes")
        for name, old, new in (("tasks", self.tasks, tasks), ("classes", self.classes, classes)):
            if old and new and old != new:
                raise ConfigError("data", f"{source}'s {name} vocabulary {new[:5]}... differs from the model's {old[:5]}...; "
                                          "ids would mean different things")
        self.tasks = [str(t) for t in tasks] or self.tasks
        self.classes = [str(c) for c in classes] or self.classes

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        checkpoint["zoo_model"] = self.zoo_name
        checkpoint["tog_vocab"] = {"tasks": list(self.tasks), "classes": list(self.classes), "num_points": int(self.num_points)}
        if self.graph is not None:
            checkpoint["tog_graph"] = self.graph.as_dict()

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        vocab = checkpoint.get("tog_vocab") or {}
        self._set_vocab(list(vocab.get("tasks", [])), list(vocab.get("classes", [])), source="the checkpoint")
        self.num_points = int(vocab.get("num_points", self.num_points))
        if checkpoint.get("tog_graph") and self.hp.graph == "data":
            self.set_graph(SemanticGraph.from_dict(checkpoint["tog_graph"]))

    def _shared_step(self, batch: dict, stage: str) -> tuple[dict, dict]:
        outputs = self(batch)
        losses = self.compute_loss(outputs, batch)
        bs = batch["points"].shape[0]
        sync = stage != "train"
        self.log(f"{stage}/loss", losses["loss"], prog_bar=True, batch_size=bs, sync_dist=sync)
        for k, v in losses.items():
            if k != "loss":
                self.log(f"{stage}/loss_{k}" if v.is_floating_point() else f"{stage}/{k}", v.float(), batch_size=bs, sync_dist=sync)
        return outputs, losses

    def statistics_step(self, batch: dict) -> None:
        """One forward pass of a training batch, for :class:`zoo.callbacks.PreciseBN`."""
        self(batch)

    def training_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        if self.hp.graph != "none":
            self.embed.observe(batch["task"], batch["object_class"], (batch["labels"] == 1).any(1))
        _, losses = self._shared_step(batch, "train")
        return losses["loss"]

    def _group_ids(self, batch: dict) -> dict[str, torch.Tensor]:
        dev = batch["labels"].device
        inst = torch.tensor([instance_group_id(m.get("instance_id", "")) for m in batch.get("meta") or [{}] * len(batch["task"])],
                            dtype=torch.long, device=dev)
        return {"instance": inst, "class": batch["object_class"].long(), "task": batch["task"].long()}

    def _eval_step(self, batch: dict, stage: str) -> dict:
        outputs, _ = self._shared_step(batch, stage)
        scores = torch.sigmoid(outputs["logits"].detach())
        labels = batch["labels"]
        g = labels.shape[1]
        # TaskGrasp's Stage-2 filter: samples whose object-task pair was judged True / Weak True in
        # Stage 1 (meta "stage2"; None = not known, e.g. synthetic data)
        flags = [m.get("stage2") for m in batch.get("meta") or []]
        known = any(f is not None for f in flags)
        if known:
            self._stage2_seen.add(stage)
            keep = torch.tensor([bool(f) for f in flags], dtype=torch.bool, device=labels.device)
        for name, ids in self._group_ids(batch).items():
            self.maps[f"{stage}_{name}"].update(scores.reshape(-1), labels.reshape(-1), ids[:, None].expand(-1, g).reshape(-1))
            if known and keep.any():
                self.maps[f"{stage}_{name}_stage2"].update(scores[keep].reshape(-1), labels[keep].reshape(-1),
                                                           ids[keep][:, None].expand(-1, g).reshape(-1))
        if "affordance_logits" in outputs and "task_part" in batch:
            self.affordance_quality[stage].update(batch["points"], self.point_affordance(outputs, batch["points"]),
                                                  batch["task_part"])
        return {"scores": scores}

    @staticmethod
    def point_affordance(outputs: dict, points: torch.Tensor) -> torch.Tensor:
        """The affordance head's probabilities ``(B, N)`` at every input point: ``affordance_logits``
        at ``affordance_xyz`` (metres) interpolated by 3-NN inverse distance, as :meth:`affordance` does."""
        prob = torch.sigmoid(outputs["affordance_logits"].detach())[..., None]
        return three_interpolate(points, outputs["affordance_xyz"].detach(), prob)[..., 0].clamp(0.0, 1.0)

    def validation_step(self, batch: dict, batch_idx: int) -> dict:
        """Logs ``val/loss``; accumulates the grouped mAPs (logged at the epoch's end). Returns ``{"scores": (B, G)}``."""
        return self._eval_step(batch, "val")

    def test_step(self, batch: dict, batch_idx: int) -> dict:
        return self._eval_step(batch, "test")

    def _log_maps(self, stage: str) -> None:
        """``{stage}/{group}_map`` over every annotated grasp; with TaskGrasp's Stage-1 flags also the
        same figure as ``{stage}/{group}_map_all`` beside ``{stage}/{group}_map_stage2`` (the Stage-2
        object-task pairs only: TaskGrasp's headline numbers)."""
        stage2 = stage in self._stage2_seen
        self._stage2_seen.discard(stage)
        for name in MAP_GROUPS:
            metric = self.maps[f"{stage}_{name}"]
            filtered = self.maps[f"{stage}_{name}_stage2"]
            if not metric.update_called:
                continue
            value = metric.compute()
            self.log(f"{stage}/{name}_map", value, prog_bar=name == "instance")
            self.log(f"{stage}/{name}_groups_skipped", float(metric.skipped))
            metric.reset()
            if stage2:
                self.log(f"{stage}/{name}_map_all", value)
                if filtered.update_called:
                    self.log(f"{stage}/{name}_map_stage2", filtered.compute())
                    self.log(f"{stage}/{name}_groups_skipped_stage2", float(filtered.skipped))
                else:
                    self.log(f"{stage}/{name}_map_stage2", torch.tensor(float("nan")))
            filtered.reset()

    def _log_affordance(self, stage: str) -> None:
        """``{stage}/affordance_ap``, ``_peak_dist`` (metres) and ``_peak_hit``: the affordance head
        against the task-part labels (:mod:`zoo.metrics.affordance`); only where samples knew them."""
        metric = self.affordance_quality[stage]
        if not metric.update_called:
            return
        q = metric.compute()
        if q["samples"] > 0:
            for k in ("ap", "peak_dist", "peak_hit"):
                self.log(f"{stage}/affordance_{k}", q[k])
        metric.reset()

    def on_validation_epoch_end(self) -> None:
        self._log_maps("val")
        self._log_affordance("val")

    def on_test_epoch_end(self) -> None:
        self._log_maps("test")
        self._log_affordance("test")

    def configure_optimizers(self):
        return configure_optim(self, self.hp.optim)

    # -- inference ------------------------------------------------------------------------------
    def _id(self, value, vocab: list[str], capacity: int, what: str) -> int:
        if isinstance(value, str):
            if value not in vocab:
                known = ", ".join(vocab[:20]) + (" ..." if len(vocab) > 20 else "") if vocab else "none: the model has no vocabulary (pass an id)"
                raise ValueError(f"unknown {what} {value!r}; known: {known}")
            return vocab.index(value)
        if isinstance(value, torch.Tensor):
            value = value.item()
        if isinstance(value, (bool, float)) or not isinstance(value, (int, np.integer)):
            raise ValueError(f"{what} must be an id or a name, got {value!r}")
        value = int(value)
        limit = len(vocab) if vocab else capacity
        if not 0 <= value < limit:
            raise ValueError(f"{what} id {value} is out of range [0, {limit})")
        return value

    def _cloud(self, points) -> torch.Tensor:
        """An input cloud ``(N, 3)`` -> float tensor ``(N, 3)`` on the model's device (checked)."""
        pts = torch.as_tensor(np.asarray(points) if not isinstance(points, torch.Tensor) else points)
        pts = pts.detach().to(self.device, torch.float32)
        if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] == 0:
            raise ValueError(f"points must be a non-empty (N, 3) array, got shape {tuple(pts.shape)}")
        if not torch.isfinite(pts).all():
            raise ValueError(f"points hold {int((~torch.isfinite(pts)).any(1).sum())} non-finite rows")
        return pts

    def resample(self, pts: torch.Tensor) -> torch.Tensor:
        """``(N, 3)`` -> ``(num_points, 3)``: farthest point sampling when larger, all points plus
        seeded random repeats when smaller (deterministic: the same cloud gives the same input)."""
        n, m = pts.shape[0], self.num_points
        if n == m:
            return pts
        if n > m:
            return pts[farthest_point_sample(pts[None], m)[0]]
        gen = torch.Generator().manual_seed(0)
        extra = torch.randint(0, n, (m - n,), generator=gen).to(pts.device)
        return pts[torch.cat([torch.arange(n, device=pts.device), extra])]

    def _inputs(self, points, task, object_class):
        pts = self._cloud(points)
        t = torch.tensor([self._id(task, self.tasks, self.hp.num_tasks, "task")], device=self.device)
        c = -1 if object_class is None else self._id(object_class, self.classes, self.hp.num_classes, "object class")
        return pts, t, torch.tensor([c], device=self.device)

    @torch.no_grad()
    def score(self, points, task, grasps, object_class=None):
        """Task-compatibility scores ``(G,)`` in [0, 1] of grasps ``(G, 4, 4)`` on a cloud ``(N, 3)``.

        ``task`` (and the optional ``object_class``; unknown when omitted) is an id or a name of
        the vocabulary stored with the model. ``points`` and ``grasps`` share one frame, object-
        centred as in training. Returns a numpy array for numpy input, else a tensor on the
        points' device. Runs in eval mode (the mode is restored after).
        """
        was_training = self.training
        self.eval()
        pts, t, c = self._inputs(points, task, object_class)
        poses = torch.as_tensor(np.asarray(grasps) if not isinstance(grasps, torch.Tensor) else grasps).to(self.device, torch.float32)
        if poses.ndim != 3 or poses.shape[1:] != (4, 4):
            raise ValueError(f"grasps must be (G, 4, 4) poses, got shape {tuple(poses.shape)}")
        if poses.shape[0] == 0:
            out = pts.new_zeros(0)
        else:
            cps = control_points_from_poses(poses, self.hp.gripper_width, self.hp.gripper_depth)
            out = torch.sigmoid(self.score_tensor(self.resample(pts)[None], t, c, cps[None]))
        if was_training:
            self.train()
        return out.cpu().numpy() if not isinstance(points, torch.Tensor) else out.to(points.device)

    def affordance(self, points, task, object_class=None):
        """Per-point affordance ``(N,)`` in [0, 1] of a cloud for a task (models with an affordance head)."""
        raise NotImplementedError(f"{type(self).__name__} has no affordance head; TOG-v2 (model=tog_v2) has one")
