"""Moved: the object shapes of the synthetic planar scenes are :mod:`datamodules.geometry.shapes`.

Every name of this module (``SHAPES``, ``EXTRA_SHAPES``, ``HalfJaw``, ``draw_shape``) is still
importable from here for one release, with a ``DeprecationWarning`` naming its new module.
"""
from __future__ import annotations

import warnings
from importlib import import_module

__all__: list[str] = []

#: names that moved -> their module
MOVED: dict[str, str] = dict.fromkeys(("SHAPES", "EXTRA_SHAPES", "HalfJaw", "draw_shape"),
                                      "datamodules.geometry.shapes")


def __getattr__(name: str):
    """``datamodules.planar.shapes.NAME``: the object of :mod:`datamodules.geometry.shapes`, with a
    ``DeprecationWarning`` (for one release)."""
    if name in MOVED:
        warnings.warn(f"datamodules.planar.shapes.{name} is deprecated and will be removed in the next release: "
                      f"import it from {MOVED[name]} (from {MOVED[name]} import {name})",
                      DeprecationWarning, stacklevel=2)
        return getattr(import_module(MOVED[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(MOVED))
