"""Optional heavy dependencies, each imported on first use through one function here.

The default install (``pip install -e ".[dev,sim,export,3d]"``, what ``make`` runs) promises three
optional libraries: open3d (``3d``: DBSCAN for Affordance-VP, point-cloud files), PyBullet (``sim``:
``zoo simulate``) and onnxruntime (``export``: ``zoo export format=onnx`` checks). Code that needs
one calls :func:`import_open3d` / :func:`import_optional` instead of importing it directly, so that
a missing or unloadable library ends in one :class:`MissingDependency` line naming the extra to
install, never a loader traceback from deep inside.

open3d's Linux wheels (``open3d`` and ``open3d-cpu`` alike) link ``libusb-1.0.so.0``, which a
fresh Debian or Ubuntu machine does not have. The ``libusb-package`` wheel (part of the ``3d``
extra) ships that library; :func:`import_open3d` loads it into the process with ``RTLD_GLOBAL``
before importing open3d whenever the system's own copy cannot be loaded, so no system package is
needed. This module is the only place that knows about it.
"""
from __future__ import annotations

import ctypes
import importlib
import sys
from types import ModuleType

__all__ = ["MissingDependency", "import_open3d", "import_optional", "open3d_available", "EXTRAS"]

#: import name -> (pip extra of GraspZoo that installs it, what needs it)
EXTRAS: dict[str, tuple[str, str]] = {
    "open3d": ("3d", "DBSCAN clustering and point-cloud files"),
    "pybullet": ("sim", "grasp execution (zoo simulate)"),
    "onnxruntime": ("export", "ONNX export checks (zoo export format=onnx)"),
    "onnx": ("export", "ONNX export (zoo export format=onnx)"),
    "sklearn": ("3d", "scikit-learn's DBSCAN"),
}

_LIBUSB = "libusb-1.0.so.0"
_failures: dict[str, str] = {}


class MissingDependency(ImportError):
    """An optional library is not installed or cannot be loaded; the message says which extra brings it."""

    def __init__(self, name: str, reason: str):
        extra, purpose = EXTRAS.get(name, (None, "this feature"))
        fix = (f"install GraspZoo's '{extra}' extra: pip install -e '.[{extra}]'" if extra
               else f"pip install {name}")
        self.package, self.reason = name, reason
        super().__init__(f"{name} is needed for {purpose} but cannot be loaded ({reason}); {fix}")


def _load_bundled_libusb() -> str | None:
    """Make ``libusb-1.0.so.0`` resolvable for the dynamic loader; returns why not, or None when it is.

    The system's copy is used when there is one; otherwise the copy in the ``libusb-package`` wheel
    is loaded globally, which satisfies open3d's ``NEEDED`` entry by its soname.
    """
    if not sys.platform.startswith("linux"):
        return None
    try:
        ctypes.CDLL(_LIBUSB, mode=ctypes.RTLD_GLOBAL)
        return None
    except OSError:
        pass
    try:
        import libusb_package
    except ImportError:
        return f"{_LIBUSB} is not on this system and the libusb-package wheel is not installed"
    path = libusb_package.get_library_path()
    if path is None:
        return f"{_LIBUSB} is not on this system and libusb-package ships no library for this platform"
    try:
        ctypes.CDLL(str(path), mode=ctypes.RTLD_GLOBAL)
    except OSError as err:
        return f"libusb-package's {path} cannot be loaded: {err}"
    return None


def _forget(name: str) -> None:
    """Drop a half-imported package from ``sys.modules`` so that a later import starts clean."""
    for mod in [m for m in sys.modules if m == name or m.startswith(name + ".")]:
        del sys.modules[mod]


def import_open3d() -> ModuleType:
    """The ``open3d`` module, with libusb provided from pip when the system lacks it.

    Raises :class:`MissingDependency` (one line: the reason and the extra to install) when open3d
    is not installed or its shared libraries cannot be loaded. A failure is remembered, so the
    (slow) attempt is made once per process.
    """
    if sys.modules.get("open3d") is not None and "open3d" not in _failures:
        return sys.modules["open3d"]
    if "open3d" in _failures:
        raise MissingDependency("open3d", _failures["open3d"])
    libusb_problem = _load_bundled_libusb()
    try:
        return importlib.import_module("open3d")
    except (ImportError, OSError) as err:
        _forget("open3d")
        reason = str(err).splitlines()[0] if str(err) else type(err).__name__
        if libusb_problem and "libusb" in reason:
            reason = libusb_problem
        _failures["open3d"] = reason
        raise MissingDependency("open3d", reason) from None


def open3d_available() -> bool:
    """Whether :func:`import_open3d` succeeds (the attempt is made once per process)."""
    try:
        import_open3d()
        return True
    except MissingDependency:
        return False


def import_optional(name: str) -> ModuleType:
    """Import the optional library ``name`` (``pybullet``, ``onnxruntime``, ``onnx``, ``sklearn``,
    or ``open3d``), raising :class:`MissingDependency` with the extra to install when it cannot load."""
    if name == "open3d":
        return import_open3d()
    try:
        return importlib.import_module(name)
    except (ImportError, OSError) as err:
        _forget(name)
        raise MissingDependency(name, str(err).splitlines()[0] if str(err) else type(err).__name__) from None
