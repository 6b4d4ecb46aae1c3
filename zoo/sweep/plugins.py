"""The thread plug-ins of ``zoo sweep report``: zoo.sweep knows no research thread.

A seed study's test sections (tables over seeds, claims, paired comparisons, the thread's own
figures) depend on what its trials tested: rectangle accuracy per image for planar grasp
detection, grouped mAPs per grasp for task-oriented grasping. Each thread writes them in its own
module, its *report plug-in* (``zoo/planar/report.py``, ``zoo/tog/report.py``, and
``zoo/sim/report.py``, which adds the simulated-success table to the planar sections).

**Registration.** :data:`zoo.registry.REPORTS` maps each thread to the name of its plug-in module,
as :data:`zoo.registry.MODELS` names each model's module; this module imports them by name
(:func:`importlib.import_module`) the first time a report or a spec's claims need them. So zoo.sweep
imports no thread package (the import-linter contract ``sweep`` in ``pyproject.toml``), a thread
imports nothing of zoo.sweep (a section gets zoo.sweep's generic helpers as a :class:`ReportKit`),
and the plug-ins are the same in every process whatever was imported before (a report rebuilt from
a storage alone, a test calling :func:`zoo.sweep.write_report`). The verb's
:class:`~zoo.sweep.worker.TrialRunner` does not name the plug-in: one verb (``fit``) trains every
thread, so the trials' own records say which plug-in reports them (:func:`plugin_for`).

**A plug-in** is a module with:

- ``THREAD``: its key in :data:`zoo.registry.REPORTS`;
- ``recognises(trial) -> bool``: whether a trial's recorded test results (its ``test`` metrics, its
  ``test_items.csv``) are this thread's;
- ``section(spec, rows, out_dir, kit) -> list[str]``: the Markdown lines of a study's seed-study
  sections, ``rows`` the ``[(label, trials)]`` of :func:`zoo.sweep.seeds.study_rows`, ``out_dir``
  the report's folder (figures go there), ``kit`` a :class:`ReportKit`;
- optionally ``claim_metric(metric) -> bool`` and ``CLAIM_EXAMPLES``: the test metrics a spec's
  ``claims`` may name for this thread, and examples of them for the error of an unknown one;
- optionally ``FALLBACK = True`` (one plug-in): it reports a study whose trials no plug-in
  recognises (none tested yet);
- or, instead of ``recognises`` and ``section``, ``EXTENDS = "<thread>"`` and
  ``supplement(rows, out_dir) -> list[str]``: lines that the extended thread's section places
  where it calls ``kit.supplements(rows)``.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from functools import lru_cache
from typing import Callable

from zoo import registry

__all__ = ["ReportPlugin", "ReportKit", "plugins", "plugin_for", "supplements", "claim_thread", "claim_examples"]


@dataclass(frozen=True)
class ReportPlugin:
    """One loaded plug-in module (see the module docstring)."""

    thread: str
    module: str
    recognises: Callable | None = None
    section: Callable | None = None
    claim_metric: Callable | None = None
    claim_examples: tuple[str, ...] = ()
    fallback: bool = False
    extends: str | None = None
    supplement: Callable | None = None


@dataclass(frozen=True)
class ReportKit:
    """What zoo.sweep hands a plug-in's ``section``: its generic helpers, so that a thread imports
    nothing of zoo.sweep.

    ``seed_of(trial)``: a trial's seed; ``converged(trials)``: ``"k/n"`` of them that met the
    plateau rule (``"n/a"`` when none recorded it); ``claim_verdict(result, margin=None,
    alpha=0.05)``: a claim's verdict from a bootstrap result
    (:func:`zoo.sweep.seeds.claim_verdict`); ``curves(rows, figures)``: the ``## Curves`` section,
    the learning curves drawn by zoo.sweep first, then the thread's own ``figures``
    (``[(png name, note)]``, already drawn in the report's folder); ``supplements(rows)``: the lines
    of the plug-ins that extend this one.
    """

    seed_of: Callable
    converged: Callable
    claim_verdict: Callable
    curves: Callable
    supplements: Callable


def _load(thread: str, name: str) -> ReportPlugin:
    where = f"zoo.registry.REPORTS[{thread!r}] = {name!r}"
    try:
        mod = importlib.import_module(name)
    except ImportError as exc:
        raise ImportError(f"{where}: the report plug-in cannot be imported ({exc})") from exc
    if getattr(mod, "THREAD", None) != thread:
        raise TypeError(f"{where}: the module's THREAD is {getattr(mod, 'THREAD', None)!r}, not {thread!r}")
    extends = getattr(mod, "EXTENDS", None)
    needs = ("supplement",) if extends else ("recognises", "section")
    missing = [f for f in needs if not callable(getattr(mod, f, None))]
    if missing:
        raise TypeError(f"{where}: the module defines no {missing[0]}() (see zoo.sweep.plugins)")
    return ReportPlugin(thread=thread, module=name, recognises=getattr(mod, "recognises", None),
                        section=getattr(mod, "section", None), claim_metric=getattr(mod, "claim_metric", None),
                        claim_examples=tuple(getattr(mod, "CLAIM_EXAMPLES", ())), fallback=bool(getattr(mod, "FALLBACK", False)),
                        extends=extends, supplement=getattr(mod, "supplement", None))


@lru_cache(maxsize=None)
def _loaded(entries: tuple[tuple[str, str], ...]) -> tuple[ReportPlugin, ...]:
    return tuple(_load(thread, name) for thread, name in entries)


def plugins() -> tuple[ReportPlugin, ...]:
    """The plug-ins that :data:`zoo.registry.REPORTS` names, in its order (imported once)."""
    return _loaded(tuple(registry.REPORTS.items()))


def plugin_for(trials) -> ReportPlugin | None:
    """The plug-in whose thread's test results some of ``trials`` recorded (the first in
    :data:`zoo.registry.REPORTS` order), else the fallback plug-in; ``None`` without either."""
    sections = [p for p in plugins() if p.section is not None]
    trials = list(trials)
    for p in sections:
        if any(p.recognises(t) for t in trials):
            return p
    return next((p for p in sections if p.fallback), None)


def supplements(thread: str, rows, out_dir) -> list[str]:
    """The lines of every plug-in that extends ``thread``, in registry order."""
    return [line for p in plugins() if p.extends == thread for line in p.supplement(rows, out_dir)]


def claim_thread(metric: str) -> str | None:
    """The thread whose plug-in tests a claim on ``metric`` (``None``: no plug-in does)."""
    return next((p.thread for p in plugins() if p.claim_metric is not None and p.claim_metric(metric)), None)


def claim_examples() -> tuple[str, ...]:
    """Examples of the claim metrics of every plug-in, in registry order."""
    return tuple(m for p in plugins() for m in p.claim_examples)


