"""Names that moved, still found at their old place for one release, with a ``DeprecationWarning``.

A module whose names moved keeps a table ``MOVED`` (old name -> the module it lives in now, or
``(module, name there)``, or ``(module, adapter)`` where the old call signature needs one) and ends
in ``def __getattr__(name): return moved(__name__, MOVED, name)``. A leaf: it imports nothing of
GraspZoo, so any layer may use it.
"""
from __future__ import annotations

import importlib
import warnings
from collections.abc import Mapping

__all__ = ["moved"]


def moved(old: str, table: Mapping, name: str, home: str | None = None):
    """The object that ``old.name`` names now, with a DeprecationWarning pointing at the caller;
    ``AttributeError`` for a name not in ``table``. ``home``: the package to import it from when
    that is not the module it is defined in (e.g. ``zoo.runs`` for ``zoo.runs.folders``)."""
    if name not in table:
        raise AttributeError(f"module {old!r} has no attribute {name!r}")
    entry = table[name]
    module, new = (entry, name) if isinstance(entry, str) else entry
    shown = new if isinstance(new, str) else name
    where = home or module
    warnings.warn(f"{old}.{name} moved to {module}.{shown} (import it from {where}: from {where} import {shown}); "
                  f"the old name goes in the next release", DeprecationWarning, stacklevel=3)
    return getattr(importlib.import_module(module), new) if isinstance(new, str) else new
