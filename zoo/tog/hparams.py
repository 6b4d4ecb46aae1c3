"""The TOG models' hyper-parameters, grouped by what they govern; every default lives here.

==============  ===========================================================================  ======
group           options                                                                      models
==============  ===========================================================================  ======
(top level)     ``coupling``; encoder ``width``, ``npoints``, ``radii``, ``nsamples``,        both
                ``head_width``; TOG-v1's ``object_points``, ``grasp_chunk``; TOG-v2's
                ``knn``, ``contact_width``; task/class embedding ``num_tasks``,
                ``num_classes``, ``embed_dim``, ``graph``, ``graph_layers``, ``graph_nodes``,
                ``task_blind``;
                input ``num_points``, ``coord_scale``, ``gripper_width``, ``gripper_depth``;
                ``score_chunk``
``loss``        ``pos_weight``, ``class_dropout``, ``graph_dropout``                         both
``affordance``  ``weight`` (λ), ``sigma``, ``rep_alpha``                                     TOG-v2
``optim``       ``optimizer`` (AdamW), ``lr``, ``weight_decay``, ``scheduler``,               both
                ``min_lr_ratio`` (:class:`zoo.optim.Optim`)
==============  ===========================================================================  ======

``configs/model/tog_v1.yaml`` and ``tog_v2.yaml`` hold the same keys nested the same way
(``model.affordance.weight``). The flat names of earlier versions (``model.lr``) are still accepted
and put into their group (:meth:`zoo.hparams.HParams.from_config`); the two that were other names
(``model.affordance_weight``, ``model.affordance_sigma``, :attr:`Affordance.flat_aliases`) are read
with a DeprecationWarning until the next release, and without one from a checkpoint that stores them.

``graph`` was a boolean before the semantic graph came (true: the task-class graph learnt from the
training pairs, false: none); a stored or given boolean is read as ``learnt`` / ``none``, so every
earlier checkpoint loads as the model it was.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import ClassVar

from zoo.errors import check
from zoo.geometry.poses import GRIPPER_DEPTH, GRIPPER_WIDTH
from zoo.hparams import HParams, check_positive
from zoo.optim import Optim as BaseOptim

__all__ = ["Loss", "Affordance", "Optim", "TOGHParams", "TOGv1HParams", "TOGv2HParams", "check_grouping", "GRAPH_MODES"]

#: ``model.graph``: the dataset's semantic graph, the task-class graph learnt from the training pairs, or none
GRAPH_MODES = ("data", "learnt", "none")


def check_grouping(radii, nsamples, prefix: str = "model") -> None:
    """The two set-abstraction levels' radii (metres) and neighbour counts (config keys
    ``model.radii`` / ``model.nsamples``)."""
    check(len(radii) == 2 and all(len(r) >= 1 and all(v > 0 for v in r) for r in radii), f"{prefix}.radii",
          f"needs 2 levels of positive radii, got {[list(r) for r in radii]}")
    check(len(nsamples) == 2 and all(len(k) == len(r) and all(v >= 1 for v in k) for k, r in zip(nsamples, radii)),
          f"{prefix}.nsamples", f"needs one positive count per radius, got {[list(k) for k in nsamples]} "
                                f"for radii {[list(r) for r in radii]}")


@dataclass(frozen=True)
class Loss(HParams):
    """``pos_weight``: weight of the positive grasps in the BCE (1.0: none); ``class_dropout``:
    probability, in training, of replacing a sample's class by "unknown" so that ``score`` works
    without a class; ``graph_dropout`` (``graph=data`` only): probability, in training, of reading a
    sample's task embedding (and, drawn apart, its class embedding) from the semantic graph without
    the node's own learnt vector, from its edges alone, as a held-out task's must be read (default
    0.25: GCNGrasp's node features are fixed word vectors, so the paper has no counterpart)."""

    pos_weight: float = 1.0
    class_dropout: float = 0.1
    graph_dropout: float = 0.25

    def check(self, prefix: str) -> None:
        check(self.pos_weight > 0, f"{prefix}.pos_weight", f"must be > 0, got {self.pos_weight}")
        check(0 <= self.class_dropout < 1, f"{prefix}.class_dropout", f"must be in [0, 1), got {self.class_dropout}")
        check(0 <= self.graph_dropout < 1, f"{prefix}.graph_dropout", f"must be in [0, 1), got {self.graph_dropout}")


@dataclass(frozen=True)
class Affordance(HParams):
    """TOG-v2's affordance head: ``weight`` λ of its loss (0 leaves it out), ``sigma`` of the
    Gaussian target around the representative point (metres), ``rep_alpha`` of the
    representative point's rule (:func:`~zoo.tog.v2.representative_point`, in [0, 1))."""

    flat_aliases: ClassVar[dict[str, str]] = {"affordance_weight": "weight", "affordance_sigma": "sigma"}

    weight: float = 0.5
    sigma: float = 0.03
    rep_alpha: float = 0.5

    def check(self, prefix: str) -> None:
        check(self.weight >= 0, f"{prefix}.weight", f"must be >= 0, got {self.weight}")
        check_positive(self.sigma, f"{prefix}.sigma", " metres")
        check(0 <= self.rep_alpha < 1, f"{prefix}.rep_alpha", f"must be in [0, 1), got {self.rep_alpha}")


@dataclass(frozen=True)
class Optim(BaseOptim):
    """The TOG defaults of :class:`zoo.optim.Optim`: AdamW with weight decay 1e-4 and ``scheduler``
    ``cosine`` (decay over the run's optimiser steps to ``lr·min_lr_ratio``)."""

    optimizer: str = "adamw"
    weight_decay: float = 1e-4
    scheduler: str = "cosine"


@dataclass(frozen=True)
class TOGHParams(HParams):
    """Options both TOG models have; see :class:`~zoo.tog.module.TOGModule`."""

    coupling: str = ""
    num_tasks: int = 64
    num_classes: int = 64
    embed_dim: int = 32
    graph: str = "data"
    graph_layers: int = 2
    graph_nodes: int = 64
    task_blind: bool = False
    num_points: int = 1024
    coord_scale: float = 0.05
    gripper_width: float = GRIPPER_WIDTH
    gripper_depth: float = GRIPPER_DEPTH
    score_chunk: int = 2048
    loss: Loss = field(default_factory=Loss)
    optim: Optim = field(default_factory=Optim)

    @classmethod
    def _kwargs(cls, values, prefix, build):
        # graph was a boolean (true = the learnt task-class graph, false = none): earlier checkpoints
        # and commands give it so
        if isinstance(values, Mapping) and isinstance(values.get("graph"), bool):
            values = {**values, "graph": "learnt" if values["graph"] else "none"}
        return super()._kwargs(values, prefix, build)

    def check(self, prefix: str) -> None:
        check(self.graph in GRAPH_MODES, f"{prefix}.graph", f"must be one of {', '.join(GRAPH_MODES)}, got {self.graph!r}")
        for key in ("num_tasks", "num_classes", "embed_dim", "num_points", "score_chunk", "graph_nodes"):
            val = getattr(self, key)
            check(val >= 1, f"{prefix}.{key}", f"must be an int >= 1, got {val!r}")
        check(self.graph_layers >= 0, f"{prefix}.graph_layers", f"must be an int >= 0, got {self.graph_layers!r}")
        check(self.coord_scale > 0, f"{prefix}.coord_scale", f"must be > 0 metres, got {self.coord_scale}")
        check(self.gripper_width > 0 and self.gripper_depth > 0, f"{prefix}.gripper_width",
              f"gripper width and depth must be > 0, got {self.gripper_width}, {self.gripper_depth}")


@dataclass(frozen=True)
class TOGv1HParams(TOGHParams):
    """TOG-v1 (coupled; :class:`~zoo.tog.TOGv1`)."""

    coupling: str = "v1"
    width: int = 16
    object_points: int = 128
    npoints: tuple[int, ...] = (32, 8)
    radii: tuple[tuple[float, ...], ...] = ((0.03, 0.06), (0.06, 0.12))
    nsamples: tuple[tuple[int, ...], ...] = ((8, 16), (8, 16))
    head_width: int = 64
    grasp_chunk: int = 512

    def check(self, prefix: str) -> None:
        super().check(prefix)
        for key in ("width", "object_points", "head_width", "grasp_chunk"):
            val = getattr(self, key)
            check(val >= 1, f"{prefix}.{key}", f"must be an int >= 1, got {val!r}")
        n = list(self.npoints)
        check(len(n) == 2 and 6 <= n[0] and n[1] >= 1, f"{prefix}.npoints",
              f"needs 2 ints (SA1 >= 6 for the control points, SA2 >= 1), got {n}")
        check_grouping(self.radii, self.nsamples, prefix)


@dataclass(frozen=True)
class TOGv2HParams(TOGHParams):
    """TOG-v2 (decoupled, with the affordance head; :class:`~zoo.tog.TOGv2`)."""

    coupling: str = "v2"
    width: int = 16
    npoints: tuple[int, ...] = (128, 32)
    radii: tuple[tuple[float, ...], ...] = ((0.02, 0.05), (0.05, 0.10))
    nsamples: tuple[tuple[int, ...], ...] = ((16, 32), (16, 32))
    knn: int = 16
    contact_width: int = 32
    head_width: int = 64
    affordance: Affordance = field(default_factory=Affordance)

    def check(self, prefix: str) -> None:
        super().check(prefix)
        check(self.width >= 1, f"{prefix}.width", f"must be an int >= 1, got {self.width!r}")
        n = list(self.npoints)
        check(len(n) == 2 and all(v >= 1 for v in n), f"{prefix}.npoints", f"needs 2 positive ints (SA1, SA2), got {n}")
        check_grouping(self.radii, self.nsamples, prefix)
        for key in ("knn", "contact_width", "head_width"):
            val = getattr(self, key)
            check(val >= 1, f"{prefix}.{key}", f"must be an int >= 1, got {val!r}")
