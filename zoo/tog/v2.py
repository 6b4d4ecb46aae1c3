"""TOG-v2: decoupled task-oriented grasp scoring with an affordance head (GraspZoo's version of
GCNGrasp-VP, Tong et al., 2026).

The object cloud is encoded once per view, whatever the number of grasps:

1. PointNet++ encoder (multi-scale grouping): SA1 (``npoints[0]`` centres, radii
   ``radii[0]``) → SA2 (``npoints[1]``, ``radii[1]``) → SA3 (group all) → global feature.
2. Task and class embeddings (:class:`~zoo.tog.module.TaskClassEmbedding`) are concatenated to
   the global feature and fused by an MLP: the object–task embedding ``g``.
3. Feature propagation (PointNet++ Eq. 2) lifts ``g`` back through SA2 and SA1 to every input
   point (skip links: each level's SA features and coordinates): dense per-point features
   ``F (N, C)`` that carry the task.
4. Grasp head, per grasp and linear in the grasps only through gathers: for each of the six
   control points ``c`` the ``knn`` nearest points ``p_j`` are grouped as ``[p_j − c, F_j]`` and
   passed through a shared MLP with max-pooling (a set-abstraction grouping centred on the
   control point); the six pooled vectors, the control points themselves and ``g`` are
   concatenated, and an MLP gives the logit. The first layer of the shared MLP is applied to the
   points before the gather (``W [p − c; F] = (W_x p + W_F F) − W_x c``, exactly the same
   function), so the per-grasp cost is a gather and a subtraction. Scoring on the CPU (no
   autograd) runs this head as compiled kernels (:mod:`zoo.tog.contact`: exact grid kNN, the
   contact MLP a block of queries at a time, no ``(6G, k, C)`` tensor);
   ``grasp_logits(..., reference=True)`` is the torch formulation, which training and CUDA use.
5. Affordance head: an MLP on the SA1-level (``npoints[0]`` points) propagated features gives a
   per-point logit; :meth:`TOGv2.affordance` upsamples it to all input points (3-NN inverse-
   distance interpolation of the probabilities).

Loss: grasp BCE (labels −1 ignored) + ``affordance.weight`` (λ) · affordance BCE against a soft
Gaussian target (σ = ``affordance.sigma``) around the :func:`representative_point` of each sample
that has a positive grasp (config keys ``model.affordance.weight``, ``model.affordance.sigma``).
λ = 0 leaves the affordance head out of the loss (and its gradients).

Parameters (default constructor: ``width=16``, ``embed_dim=32``, 64-entry tables, ``graph=data``): 133,474.
"""
from __future__ import annotations

import contextlib
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from zoo.tog import contact
from zoo.tog.hparams import TOGv2HParams
from zoo.tog.module import TOGModule, grasp_centres
from zoo.tog.pointops import (FeaturePropagation, SetAbstraction, SetAbstractionMSG, index_points, knn, mlp, reference_ops,
                              three_interpolate)

__all__ = ["TOGv2", "representative_point", "affordance_target"]


def representative_point(points: torch.Tensor, grasp_centres: torch.Tensor, labels: torch.Tensor,
                         alpha: float = 0.5) -> tuple[torch.Tensor, torch.Tensor]:
    """The point of a cloud that stands for a task's affordance: near the positive grasps, away
    from the negative ones.

    Rule (exactly): with ``c⁺`` the centroid of the centres of the positive grasps (label 1) and
    ``c⁻`` that of the negative ones (label 0), the representative point is

        ``argmax_p  −‖p − c⁺‖ + α ‖p − c⁻‖``  over the visible points ``p``,

    (lowest index on ties). Without negatives the second term is left out (the point nearest
    ``c⁺``). ``α`` (default 0.5) must stay below 1: ``−‖p − c⁺‖`` falls with slope 1 in every
    direction and ``α‖p − c⁻‖`` rises with slope α, so the objective is largest at ``c⁺`` and the
    pick stays near the positives; among the visible points around ``c⁺`` (which, for grasp
    centres inside the object, are all some distance from it) it prefers those on the side away
    from the negatives. With α ≥ 1 the far end of the cloud from ``c⁻`` could win.
    Labels −1 are ignored.

    Args:
        points: ``(B, N, 3)`` (or ``(N, 3)``) visible points.
        grasp_centres: ``(B, G, 3)`` (or ``(G, 3)``) where each grasp holds the object
            (:func:`~zoo.tog.module.grasp_centres`).
        labels: ``(B, G)`` (or ``(G,)``) in {1, 0, −1}.
        alpha: weight of the distance from the negative centroid, in [0, 1).

    Returns:
        ``(index (B,), valid (B,))``: the point's index and whether the sample has a positive
        grasp (the index is 0 and meaningless where not). Unbatched input gives 0-d tensors.
    """
    single = points.ndim == 2
    if single:
        points, grasp_centres, labels = points[None], grasp_centres[None], labels[None]
    pos, neg = (labels == 1).to(points.dtype), (labels == 0).to(points.dtype)
    npos, nneg = pos.sum(1), neg.sum(1)
    cpos = (grasp_centres * pos[..., None]).sum(1) / npos.clamp_min(1)[:, None]
    cneg = (grasp_centres * neg[..., None]).sum(1) / nneg.clamp_min(1)[:, None]
    dpos = (points - cpos[:, None]).norm(dim=-1)
    dneg = (points - cneg[:, None]).norm(dim=-1)
    objective = -dpos + alpha * (nneg > 0).to(points.dtype)[:, None] * dneg
    idx = objective.argmax(1)
    valid = npos > 0
    idx = torch.where(valid, idx, torch.zeros_like(idx))
    return (idx[0], valid[0]) if single else (idx, valid)


def affordance_target(xyz: torch.Tensor, centre: torch.Tensor, sigma: float) -> torch.Tensor:
    """Soft target ``exp(−‖p − r‖² / 2σ²)`` at points ``xyz (B, M, 3)`` around ``centre (B, 3)`` -> ``(B, M)``."""
    return torch.exp(-((xyz - centre[:, None]) ** 2).sum(-1) / (2.0 * sigma * sigma))


class TOGv2(TOGModule):
    """Decoupled TOG model: encode the view once, score any number of grasps by kNN contact queries.

    Hyper-parameters (:class:`~zoo.tog.hparams.TOGv2HParams`, every default there):

        width: base width ``w`` of the encoder; SA1 MLPs ``[w, w, 2w]`` per scale, SA2
            ``[2w, 2w, 4w]`` per scale, SA3 ``[4w, 8w]``, feature propagation ``[4w]``, ``[2w]``,
            ``[2w]`` (default 16: trains on two CPU cores; GCNGrasp's encoder is about 8× wider).
        npoints: SA1 and SA2 centres (default 256, 64 for 1,024-point clouds).
        radii, nsamples: per SA level, one radius (metres) and neighbour count per scale
            (defaults ``[[0.02, 0.05], [0.05, 0.10]]``, ``[[16, 32], [16, 32]]``: hand-held
            objects of 5-30 cm).
        knn: neighbours gathered around each control point (default 16).
        contact_width: width of the control-point MLP (default 32; one hidden layer + the
            factorised first layer).
        head_width: hidden width of the grasp and affordance heads (default 64).
        affordance.weight: λ of the affordance loss (default 0.5; 0 disables it).
        affordance.sigma: σ (metres) of the Gaussian affordance target (default 0.03: about the
            fingers' contact area).
        affordance.rep_alpha: α of :func:`representative_point` (default 0.5).
        graph: ``data`` (default), ``learnt`` or ``none``, as TOG-v1
            (:class:`~zoo.tog.module.TaskClassEmbedding`; earlier TOG-v2 checkpoints, ``graph:
            false``, load as ``none``).
        and the options of :class:`~zoo.tog.module.TOGModule` (``loss``, ``optim``, embeddings).
    """

    zoo_name = "tog_v2"
    coupling_kind = "v2"

    hparams_class = TOGv2HParams

    def __init__(self, **config: Any):
        super().__init__(**config)
        hp = self.hp
        w, e, npoints, nsamples = hp.width, hp.embed_dim, hp.npoints, hp.nsamples
        contact_width, head_width = hp.contact_width, hp.head_width
        radii = [[r / hp.coord_scale for r in level] for level in hp.radii]  # in network units
        self.sa1 = SetAbstractionMSG(npoints[0], radii[0], nsamples[0], 0, [[w, w, 2 * w]] * len(radii[0]))
        self.sa2 = SetAbstractionMSG(npoints[1], radii[1], nsamples[1], self.sa1.out_channels, [[2 * w, 2 * w, 4 * w]] * len(radii[1]))
        self.sa3 = SetAbstraction(None, None, None, self.sa2.out_channels, [4 * w, 8 * w], group_all=True)
        self.fuse = mlp([8 * w + 2 * e, 8 * w, 8 * w])
        self.fp3 = FeaturePropagation(3 + self.sa2.out_channels + 8 * w, [4 * w])
        self.fp2 = FeaturePropagation(3 + self.sa1.out_channels + 4 * w, [2 * w])
        self.fp1 = FeaturePropagation(3 + 2 * w, [2 * w])
        self.contact_in = nn.Linear(3 + 2 * w, contact_width)
        self.contact_mlp = nn.Sequential(nn.LayerNorm(contact_width), nn.ReLU(inplace=True), *mlp([contact_width, contact_width]))
        self.grasp_head = mlp([6 * contact_width + 18 + 8 * w, head_width, head_width, 1], last_act=False)
        self.affordance_head = mlp([2 * w, head_width, 1], last_act=False)

    # -- network ------------------------------------------------------------------------------
    def encode(self, points: torch.Tensor, task: torch.Tensor, object_class: torch.Tensor) -> dict[str, torch.Tensor]:
        """Once per view: ``points (B, N, 3)``, ids ``(B,)`` -> dense features and the fused embedding.

        Returns ``xyz (B, N, 3)`` (network units: metres / ``coord_scale``), ``feat (B, N, 2w)``
        (dense, task-aware), ``l1_xyz (B, M, 3)`` (metres) and ``l1_feat (B, M, 2w)`` (the
        affordance head's points), ``g (B, 8w)``.
        """
        cs = self.hp.coord_scale
        points = points / cs
        l1_xyz, l1_f = self.sa1(points, None)
        l2_xyz, l2_f = self.sa2(l1_xyz, l1_f)
        l3_xyz, l3_f = self.sa3(l2_xyz, l2_f)
        te, ce = self.task_class_embedding(task, object_class)
        g = self.fuse(torch.cat([l3_f[:, 0], te, ce], -1))
        # skip links carry each level's coordinates too: the SA features are translation-invariant
        # local shapes, and the affordance head must be able to say *where* on the object
        l2_f = self.fp3(l2_xyz, l3_xyz, torch.cat([l2_xyz, l2_f], -1), g[:, None])
        l1_f = self.fp2(l1_xyz, l2_xyz, torch.cat([l1_xyz, l1_f], -1), l2_f)
        l0_f = self.fp1(points, l1_xyz, points, l1_f)
        return {"xyz": points, "feat": l0_f, "l1_xyz": l1_xyz * cs, "l1_feat": l1_f, "g": g}

    def grasp_logits(self, enc: dict[str, torch.Tensor], control_points: torch.Tensor, reference: bool = False) -> torch.Tensor:
        """Logits ``(B, G)`` of control points ``(B, G, 6, 3)`` (metres) against an :meth:`encode` result.

        Without autograd on the CPU the contact features come from the compiled kernels of
        :mod:`zoo.tog.contact` (grid kNN, the contact MLP by blocks of queries: the same function,
        no ``(6G, k, C)`` tensor); ``reference=True`` (and every other case: training, CUDA) runs
        the torch path.
        """
        b, g = control_points.shape[:2]
        control_points = control_points / self.hp.coord_scale
        xyz = enc["xyz"]
        k = min(self.hp.knn, xyz.shape[1])
        q = control_points.reshape(b, g * 6, 3)
        pre = self.contact_in(torch.cat([xyz, enc["feat"]], -1))           # W_x p + W_F F + b, per point
        wx = self.contact_in.weight[:, :3]
        if not reference and self._compiled_contacts(pre, q):
            ln1, _, lin, ln2, _ = self.contact_mlp
            h = torch.stack([contact.contact_features(pre[i], xyz[i], q[i], wx, k, ln1, lin, ln2, knn) for i in range(b)])
            return self._head_split(h.reshape(b, g, -1), control_points.reshape(b, g, 18), enc["g"])
        else:
            shift = q @ wx.T                                                # W_x c, per control point
            with reference_ops() if reference else contextlib.nullcontext():
                _, idx = knn(q, xyz, k)                                     # (B, 6G, k)
                h = index_points(pre, idx) - shift.unsqueeze(2)             # = W [p − c; F] + b
            h = self.contact_mlp(h).amax(2).reshape(b, g, -1)               # (B, G, 6·contact_width)
        z = torch.cat([h, control_points.reshape(b, g, 18), enc["g"][:, None].expand(-1, g, -1)], -1)
        return self.grasp_head(z)[..., 0]

    def _head_split(self, h: torch.Tensor, cp: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """``grasp_head([h, cp, g])`` with its first layer applied part by part: the ``g`` part
        (and the bias) once per view, not once per grasp, and no concatenated input."""
        first = self.grasp_head[0]
        nh, nc = h.shape[-1], cp.shape[-1]
        w = first.weight
        y = torch.addmm((g @ w[:, nh + nc:].T + first.bias).repeat_interleave(h.shape[1], 0),
                        h.reshape(-1, nh), w[:, :nh].T)
        y = torch.addmm(y, cp.reshape(-1, nc), w[:, nh:nh + nc].T).view(*h.shape[:2], -1)
        return self.grasp_head[1:](y)[..., 0]

    def _compiled_contacts(self, pre: torch.Tensor, q: torch.Tensor) -> bool:
        """Whether :mod:`zoo.tog.contact`'s kernels compute this call's contact features exactly:
        CPU float32 tensors, no gradient wanted, finite control points, the contact MLP as built here."""
        if not contact.available() or pre.device.type != "cpu" or pre.dtype != torch.float32 or q.dtype != torch.float32:
            return False
        if not torch.isfinite(q).all():
            return False
        if torch.is_grad_enabled() and (pre.requires_grad or q.requires_grad):
            return False
        kinds = [type(m) for m in self.contact_mlp]
        norms = [m for m in self.contact_mlp if isinstance(m, nn.LayerNorm)]
        return kinds == [nn.LayerNorm, nn.ReLU, nn.Linear, nn.LayerNorm, nn.ReLU] and all(
            m.elementwise_affine and m.bias is not None and tuple(m.normalized_shape) == (m.weight.shape[0],) for m in norms)

    def forward(self, batch: dict) -> dict[str, torch.Tensor]:
        """Batch -> ``logits (B, G)``, ``affordance_logits (B, M)`` at ``affordance_xyz (B, M, 3)``."""
        enc = self.encode(batch["points"], batch["task"], batch["object_class"])
        return {"logits": self.grasp_logits(enc, batch["control_points"]),
                "affordance_logits": self.affordance_head(enc["l1_feat"])[..., 0],
                "affordance_xyz": enc["l1_xyz"]}

    # -- loss -----------------------------------------------------------------------------------
    def affordance_loss(self, outputs: dict, batch: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """BCE of the affordance logits against the Gaussian target around each sample's
        representative point, averaged over the samples with a positive grasp; ``(loss, n)``."""
        hp = self.hp.affordance
        idx, valid = representative_point(batch["points"], grasp_centres(batch["control_points"]), batch["labels"], hp.rep_alpha)
        logits = outputs["affordance_logits"]
        if not valid.any():
            return logits.sum() * 0.0, valid.sum()
        rep = index_points(batch["points"], idx[:, None])[:, 0]
        target = affordance_target(outputs["affordance_xyz"], rep, hp.sigma)
        per = F.binary_cross_entropy_with_logits(logits, target, reduction="none").mean(1)
        return per[valid].mean(), valid.sum()

    def compute_loss(self, outputs: dict, batch: dict) -> dict[str, torch.Tensor]:
        grasp = self.grasp_loss(outputs["logits"], batch["labels"])
        parts = {"grasp": grasp}
        weight = self.hp.affordance.weight                   # model.affordance.weight (λ)
        if weight > 0:
            aff, n = self.affordance_loss(outputs, batch)
            parts.update(affordance=aff, affordance_samples=n)
            parts["loss"] = grasp + weight * aff
        else:
            parts["loss"] = grasp
        return parts

    # -- inference ------------------------------------------------------------------------------
    def score_tensor(self, points, task, object_class, control_points):
        enc = self.encode(points, task, object_class)
        chunk = self.hp.score_chunk
        if self._compiled_contacts(enc["feat"], control_points):
            chunk = max(chunk, control_points.shape[1])  # the kernels hold a block of queries at a time, whatever G
        return torch.cat([self.grasp_logits(enc, control_points[:, i:i + chunk])[0]
                          for i in range(0, control_points.shape[1], chunk)])

    @torch.no_grad()
    def affordance(self, points, task, object_class=None):
        """Per-point affordance ``(N,)`` in [0, 1] for every input point (see :meth:`score` for the
        arguments): the head's probabilities at the SA1 points, interpolated (3-NN inverse
        distance) to the given points. numpy in, numpy out."""
        was_training = self.training
        self.eval()
        pts, t, c = self._inputs(points, task, object_class)
        enc = self.encode(self.resample(pts)[None], t, c)
        prob = torch.sigmoid(self.affordance_head(enc["l1_feat"]))
        out = three_interpolate(pts[None], enc["l1_xyz"], prob)[0, :, 0].clamp(0.0, 1.0)
        if was_training:
            self.train()
        return out.cpu().numpy() if not isinstance(points, torch.Tensor) else out.to(points.device)
