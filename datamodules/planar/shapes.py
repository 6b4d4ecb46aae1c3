"""Moved: the object shapes of the synthetic planar scenes are :mod:`datamodules.geometry.shapes`.

Every name of this module (``SHAPES``, ``EXTRA_SHAPES``, ``HalfJaw``, ``draw_shape``) is still
importable from here for one release, with a ``DeprecationWarning`` naming its new module.
"""
from __future__ import annotations

from zoo.moved import moved


__all__: list[str] = []

#: names that moved -> their module
MOVED: dict[str, str] = dict.fromkeys(("SHAPES", "EXTRA_SHAPES", "HalfJaw", "draw_shape"),
                                      "datamodules.geometry.shapes")


def __getattr__(name: str):
    return moved(__name__, MOVED, name)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(MOVED))
