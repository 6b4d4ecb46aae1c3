"""TOG-v1: coupled task-oriented grasp scoring, GraspZoo's version of GCNGrasp (Murali et al.,
"Same Object, Different Grasps: Data and Semantic Knowledge for Task-Oriented Grasping", CoRL 2020).

Per grasp, the gripper's six control points are appended to the object cloud with an indicator
feature (1 = gripper, 0 = object), and the combined cloud is encoded by PointNet++ (multi-scale
SA1 → SA2 → global SA3). The grasp feature is concatenated with the task and class embeddings
(refined by a graph convolution, ``graph``: by default over the dataset's semantic graph of tasks,
classes and the concepts relating them, GCNGrasp's knowledge-graph step) and an MLP gives the logit. The object
cloud is first reduced to ``object_points`` by farthest point sampling — once per view, not
learnt — and the control points are always SA1 centres (FPS starts from them). Every grasp is
a separate encoder pass, so the cost grows linearly with the number of grasps (benchmarks/
tog_scaling.py); grasps labelled −1 are not encoded at all.

Parameters (default constructor: ``width=16``, ``embed_dim=32``, 64-entry tables, ``graph=data``): 55,521.
"""
from __future__ import annotations

from typing import Any

import torch
from torch import nn

from zoo.tog.hparams import TOGv1HParams
from zoo.tog.module import TOGModule
from zoo.tog.pointops import SetAbstraction, SetAbstractionMSG, farthest_point_sample, index_points, mlp

__all__ = ["TOGv1"]


class TOGv1(TOGModule):
    """Coupled TOG model: one PointNet++ pass per (cloud + gripper) pair.

    Hyper-parameters (:class:`~zoo.tog.hparams.TOGv1HParams`, every default there):

        width: base width ``w``; SA1 MLPs ``[w, w, 2w]`` per scale, SA2 ``[2w, 2w, 4w]`` per scale,
            SA3 ``[4w, 8w]`` (default 16: trainable on two CPU cores).
        object_points: object points kept per view before the gripper is appended (default 256).
        npoints, radii, nsamples: as :class:`~zoo.tog.TOGv2` (defaults 64/16 centres for the
            smaller cloud, radii ``[[0.03, 0.06], [0.06, 0.12]]``, ``[[16, 32], [16, 32]]``).
        head_width: hidden width of the score MLP (default 64).
        grasp_chunk: grasps encoded per pass (memory only; default 512).
        graph: ``data`` (default: the dataset's semantic graph, as GCNGrasp's knowledge graph),
            ``learnt`` (the task–class graph of the training pairs: earlier checkpoints'
            ``graph: true``) or ``none`` (:class:`~zoo.tog.module.TaskClassEmbedding`).
        and the options of :class:`~zoo.tog.module.TOGModule` (``loss``, ``optim``, embeddings).
    """

    zoo_name = "tog_v1"
    coupling_kind = "v1"

    hparams_class = TOGv1HParams

    def __init__(self, **config: Any):
        super().__init__(**config)
        hp = self.hp
        w, e, cs, npoints, nsamples, head_width = hp.width, hp.embed_dim, hp.coord_scale, hp.npoints, hp.nsamples, hp.head_width
        radii = [[r / cs for r in level] for level in hp.radii]  # in network units
        self.sa1 = SetAbstractionMSG(npoints[0], radii[0], nsamples[0], 1, [[w, w, 2 * w]] * len(radii[0]), first=6)
        self.sa2 = SetAbstractionMSG(npoints[1], radii[1], nsamples[1], self.sa1.out_channels, [[2 * w, 2 * w, 4 * w]] * len(radii[1]))
        self.sa3 = SetAbstraction(None, None, None, self.sa2.out_channels, [4 * w, 8 * w], group_all=True)
        self.head = mlp([8 * w + 2 * e, head_width, head_width, 1], last_act=False)

    # -- network ------------------------------------------------------------------------------
    def object_cloud(self, points: torch.Tensor) -> torch.Tensor:
        """``(B, N, 3)`` -> ``(B, object_points, 3)`` by farthest point sampling (once per view)."""
        m = self.hp.object_points
        if points.shape[1] == m:
            return points
        return index_points(points, farthest_point_sample(points, m))

    def encode_grasps(self, obj: torch.Tensor, control_points: torch.Tensor) -> torch.Tensor:
        """Object clouds ``(R, P, 3)`` and control points ``(R, 6, 3)`` (one row per grasp, network
        units) -> grasp features ``(R, 8w)``; the gripper points come first, with indicator 1."""
        r, p = obj.shape[:2]
        xyz = torch.cat([control_points, obj], 1)
        ind = torch.cat([xyz.new_ones(r, 6, 1), xyz.new_zeros(r, p, 1)], 1)
        l1_xyz, l1_f = self.sa1(xyz, ind)
        l2_xyz, l2_f = self.sa2(l1_xyz, l1_f)
        return self.sa3(l2_xyz, l2_f)[1][:, 0]

    def logits_of(self, obj: torch.Tensor, te: torch.Tensor, ce: torch.Tensor, sample: torch.Tensor,
                  control_points: torch.Tensor) -> torch.Tensor:
        """Logits ``(R,)`` of grasps ``(R, 6, 3)`` on the views ``sample (R,)`` (indices into ``obj (B, P, 3)``, ``te``, ``ce``); metres."""
        out = []
        cs = self.hp.coord_scale
        obj, control_points = obj / cs, control_points / cs
        chunk = self.hp.grasp_chunk
        for i in range(0, len(sample), chunk):
            s, cp = sample[i:i + chunk], control_points[i:i + chunk]
            f = self.encode_grasps(obj[s], cp)
            out.append(self.head(torch.cat([f, te[s], ce[s]], -1))[:, 0])
        return torch.cat(out) if out else obj.new_zeros(0)

    def forward(self, batch: dict) -> dict[str, torch.Tensor]:
        """Batch -> ``logits (B, G)``; grasps labelled −1 (when labels are given) get logit 0 unencoded."""
        cps = batch["control_points"]
        b, g = cps.shape[:2]
        labels = batch.get("labels")
        valid = (labels >= 0) if labels is not None else torch.ones(b, g, dtype=torch.bool, device=cps.device)
        obj = self.object_cloud(batch["points"])
        te, ce = self.task_class_embedding(batch["task"], batch["object_class"])
        sample, slot = valid.nonzero(as_tuple=True)
        logits = cps.new_zeros(b, g)
        logits = logits.index_put((sample, slot), self.logits_of(obj, te, ce, sample, cps[sample, slot]))
        return {"logits": logits}

    # -- inference ------------------------------------------------------------------------------
    def score_tensor(self, points, task, object_class, control_points):
        obj = self.object_cloud(points)
        te, ce = self.embed(task, object_class)
        g = control_points.shape[1]
        return self.logits_of(obj, te, ce, torch.zeros(g, dtype=torch.long, device=points.device), control_points[0])

    def affordance(self, points, task, object_class=None):
        raise NotImplementedError(
            "TOG-v1 scores grasps only: it has no affordance head (the coupled model never encodes the "
            "cloud without a gripper); use TOG-v2 (model=tog_v2) for affordance(points, task)")
