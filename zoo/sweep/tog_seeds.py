"""Deprecated: the report of task-oriented grasping studies is the TOG report plug-in, :mod:`zoo.tog.report`
(see :mod:`zoo.sweep.plugins`); a claim's verdict is :func:`zoo.sweep.seeds.claim_verdict`.

The old names are found here for one release, each with a DeprecationWarning. zoo.sweep imports no
thread: the new module is imported by name when an old name is used.
"""
from __future__ import annotations

import importlib

from zoo.moved import moved
from zoo.sweep import seeds as _seeds

_TOG = "zoo.tog.report"


def _tog_section(spec, rows, seed_of, converged, charts):
    """The old signature of the TOG sections (the verdict was this module's own)."""
    return importlib.import_module(_TOG).tog_section(spec, rows, seed_of, converged, charts, _seeds.claim_verdict)


#: old name -> (module, name there); a callable stands for an adapter of the old signature
MOVED = {**{n: (_TOG, n) for n in ("TOG_FIELDS", "MAP_METRICS", "N_BOOT", "ALPHA", "AFFORDANCE", "is_tog_items", "read_tog_items",
                                   "trial_maps", "instance_bootstrap", "bootstrap_draws", "tog_metric")},
         "tog_section": (_TOG, _tog_section),
         "claim_verdict": ("zoo.sweep.seeds", "claim_verdict")}


def __getattr__(name: str):
    return moved(__name__, MOVED, name)
