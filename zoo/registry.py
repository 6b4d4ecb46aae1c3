"""The zoo: model name -> LightningModule class, and loading of any zoo checkpoint.

A model is in the zoo by one registration: a line of :data:`MODELS` (GraspZoo's own models, named
``"module:Class"`` and imported on first use) or :func:`register` (users' code: ``@register("name")``
on the class). Everything else that lists models (``zoo models``, :func:`load` and the name a
checkpoint records, the command line's flat keys, the tests over :func:`models`) follows the registry.
"""
from __future__ import annotations

import importlib
import re
import warnings
from pathlib import Path

import torch

from zoo.errors import CheckpointError, CheckpointNotFound

__all__ = ["MODELS", "models", "get", "register", "hparams_classes", "load", "describe", "read_checkpoint",
           "checkpoint_thread", "THREAD_VERBS"]

# name -> "module:Class"; imported on first use so that `import zoo` stays light. The class's
# ``zoo_name`` (what its checkpoints record) is the same name (get() refuses a class that says otherwise).
MODELS: dict[str, str] = {
    "ggcnn": "zoo.planar.ggcnn:GGCNN",
    "ggcnn2": "zoo.planar.ggcnn2:GGCNN2",
    "grconvnet": "zoo.planar.grconvnet:GRConvNet",
    "gaussian_gcnn": "zoo.planar.gaussian_gcnn:GaussianGCNN",
    "tog_v1": "zoo.tog.v1:TOGv1",
    "tog_v2": "zoo.tog.v2:TOGv2",
}


def models() -> list[str]:
    """Names of the models in the zoo."""
    return sorted(MODELS)


def get(name: str):
    """The LightningModule class registered under ``name``."""
    if name not in MODELS:
        raise KeyError(f"unknown model {name!r}; the zoo has: {', '.join(models())}")
    module, qualname = MODELS[name].split(":")
    cls = importlib.import_module(module)
    for part in qualname.split("."):
        cls = getattr(cls, part)
    own = getattr(cls, "zoo_name", name)
    if own != name:
        raise ValueError(f"model {name!r} is registered as {MODELS[name]}, whose zoo_name is {own!r}: its checkpoints "
                         f"would record another model; set zoo_name = {name!r}")
    return cls


_NAME = re.compile(r"[a-z][a-z0-9_]*")


def register(name: str, target: str | type | None = None):
    """Add the model ``target`` to the zoo as ``name``; returns ``target``.

    ``@register("my_net")`` on a LightningModule class (defined at the top of an importable module)
    registers it when its module is imported and sets its ``zoo_name``, so that its checkpoints
    record ``my_net`` and :func:`load` finds it; ``register("my_net", "my_pkg.nets:MyNet")`` registers
    a class by name without importing it, as a line of :data:`MODELS`. ``name``: lower-case letters,
    digits and ``_``, the name of its ``configs/model/`` file. A name already registered for another
    class is a ``ValueError``; registering the same class again (its module imported again) is not.
    """
    if target is None:
        return lambda cls: register(name, cls)
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise ValueError(f"zoo model name must be lower-case letters, digits and _ (starting with a letter), "
                         f"got {name!r}")
    if isinstance(target, str):
        path = target
        if not re.fullmatch(r"[A-Za-z_][\w.]*:[A-Za-z_][\w.]*", path):
            raise ValueError(f"zoo model {name!r}: the target must be 'module:Class', got {path!r}")
    else:
        if "<locals>" in target.__qualname__:
            raise ValueError(f"zoo model {name!r}: {target.__qualname__} is defined inside a function; "
                             "register a class defined at the top of a module")
        path = f"{target.__module__}:{target.__qualname__}"
        own = target.__dict__.get("zoo_name")
        if own and own != name:
            raise ValueError(f"zoo model {name!r}: {path} has zoo_name {own!r}; register it as {own!r} "
                             "or drop its zoo_name")
    if MODELS.get(name, path) != path:
        raise ValueError(f"zoo model {name!r} is already registered as {MODELS[name]}; choose another name for {path}")
    if not isinstance(target, str):
        target.zoo_name = name
    MODELS[name] = path
    return target


def hparams_classes() -> list[type]:
    """The hyper-parameter class (``hparams_class``) of every zoo model that has one, in :func:`models` order;
    imports every model's module (what :func:`zoo.hparams.translate_overrides` needs from the command line)."""
    return [c for c in (getattr(get(n), "hparams_class", None) for n in models()) if c is not None]


#: which verbs take a checkpoint of each thread
THREAD_VERBS: dict[str, tuple[str, ...]] = {
    "planar": ("test", "predict", "export", "simulate", "classify", "fit ckpt_path="),
    "tog": ("test", "plan", "fit ckpt_path="),
}

#: thread -> the module of its ``zoo sweep report`` plug-in (its seed-study sections), imported by name by
#: :mod:`zoo.sweep.plugins` so that zoo.sweep imports no thread; ``sim`` extends the planar sections
REPORTS: dict[str, str] = {
    "planar": "zoo.planar.report",
    "tog": "zoo.tog.report",
    "sim": "zoo.sim.report",
}


def _unreadable_reason(path: Path, exc: BaseException) -> str:
    """Why torch could not read ``path``, in words (never the advice to load it unsafely)."""
    text = str(exc)
    if path.stat().st_size == 0:
        return "the file is empty (0 bytes)"
    if "central directory" in text or "zip archive" in text or isinstance(exc, EOFError) or "Ran out of input" in text:
        return "the file is truncated or not a PyTorch file (an incomplete save or a copy cut short?)"
    glob = re.search(r"Unsupported global: GLOBAL ([\w.]+)", text)
    if glob:
        return (f"the file holds a pickled Python object ({glob.group(1)}) that safe loading refuses: not written by "
                "GraspZoo (for a GR-ConvNet / GG-CNN checkpoint of the original projects use `zoo import`)")
    if "invalid load key" in text or "Weights only load failed" in text or "UnpicklingError" in type(exc).__name__:
        return "not a readable checkpoint (not a PyTorch checkpoint: unreadable contents)"
    first = text.strip().splitlines()[0] if text.strip() else type(exc).__name__
    return f"not a readable checkpoint (not a PyTorch checkpoint: torch.load failed with {type(exc).__name__}: {first[:200]})"


def read_checkpoint(path: str | Path) -> dict:
    """The raw checkpoint dict of a GraspZoo checkpoint, read safely (``weights_only``).

    Raises :class:`CheckpointNotFound` or :class:`CheckpointError` naming the file and the reason
    (empty, truncated, not a torch file, foreign pickle, no GraspZoo model recorded).
    """
    path = Path(path)
    if not path.is_file():
        if path.is_dir():
            raise CheckpointError(f"{path}: is a directory, not a checkpoint file (did you mean {path}/checkpoints/last.ckpt?)")
        raise CheckpointNotFound(f"checkpoint not found: {path}")
    try:
        with warnings.catch_warnings():     # torch warns about the "pickle protocol" of random bytes
            warnings.simplefilter("ignore")
            ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # corrupt or foreign file
        raise CheckpointError(f"{path}: {_unreadable_reason(path, exc)}") from None
    name = ckpt.get("zoo_model") if isinstance(ckpt, dict) else None
    if not name:
        keys = ", ".join(sorted(map(str, ckpt))[:6]) if isinstance(ckpt, dict) else type(ckpt).__name__
        raise CheckpointError(f"{path}: not a GraspZoo checkpoint (no 'zoo_model' entry; it holds: {keys or 'nothing'})")
    if name not in MODELS:
        raise CheckpointError(f"{path}: records model {name!r}, which this GraspZoo does not have ({', '.join(models())})")
    return ckpt


def checkpoint_thread(path: str | Path) -> str:
    """The research thread (``planar`` / ``tog``) of the model a checkpoint holds."""
    return get(read_checkpoint(path)["zoo_model"]).thread


def load(path: str | Path, map_location: str | torch.device = "cpu", thread: str | None = None, verb: str | None = None):
    """Load any zoo checkpoint into its LightningModule class, in eval mode.

    Works in a fresh process with no config: the class is named in the checkpoint and the
    hyper-parameters it stores are plain Python values, so torch's default ``weights_only``
    loading applies. With ``thread`` (``planar`` / ``tog``), a checkpoint of another thread is a
    :class:`CheckpointError` saying what it holds and which verbs take it (``verb`` names the verb
    that refused it). Every problem is a :class:`CheckpointError` naming the file.
    """
    path = Path(path)
    ckpt = read_checkpoint(path)
    name = ckpt["zoo_model"]
    cls = get(name)
    if thread is not None and cls.thread != thread:
        takes = ", ".join(f"zoo {v}" for v in THREAD_VERBS.get(cls.thread, ()))
        raise CheckpointError(f"{path}: a {name} checkpoint (a {cls.thread} model); "
                              f"{'zoo ' + verb if verb else 'this'} needs a {thread} model; {name} checkpoints are for: {takes}")
    pixel_size = ckpt.get("zoo_pixel_size")
    del ckpt
    try:
        model = cls.load_from_checkpoint(path, map_location=map_location)
    except (RuntimeError, KeyError, TypeError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(f"{path}: a {name} checkpoint that does not match this GraspZoo's {name} ({first[:300]})") from None
    # metres per pixel of the training images at their working distance, where recorded
    model.pixel_size = pixel_size
    return model.eval()


def describe() -> list[dict]:
    """One row per model: name, thread, parameter count (default constructor), input size.

    A class with ``variants`` (name -> constructor flags, e.g. the ablation rows of
    :class:`~zoo.planar.GaussianGCNN`) gets one more row per variant, named ``model:variant``.
    """
    rows = []
    for name in models():
        cls = get(name)
        configs = [(name, {})] + [(f"{name}:{v}", flags) for v, flags in getattr(cls, "variants", {}).items()]
        for row_name, flags in configs:
            model = cls(**flags)
            rows.append({
                "name": row_name,
                "thread": cls.thread,
                "parameters": sum(p.numel() for p in model.parameters()),
                "input": "x".join(str(s) for s in cls.input_size) + f" {getattr(model.hparams, 'input_mode', '')}".rstrip(),
            })
    return rows
