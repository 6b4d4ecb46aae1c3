"""Import checkpoints of the original GR-ConvNet, GG-CNN and GG-CNN2 code into GraspZoo.

The original repositories save whole ``nn.Module`` objects (``torch.save(net, path)``, legacy or
zip serialisation) or state dicts. Unpickling a whole module the ordinary way imports, and can
run, the other project's code; an untrusted pickle can run anything. :func:`read_foreign` instead
unpickles with :data:`RESTRICTED_PICKLE` (torch's ``load`` takes it as ``pickle_module``): it
admits torch's tensor rebuilders, storage types, ``OrderedDict`` / ``set`` and nothing callable
beyond those, and maps the classes of the known networks (and of ``torch.nn`` layers inside
them) to :class:`ForeignRecord` objects that only hold their pickled state. Any other global is
refused with :class:`ForeignPickleError` naming it, before it is looked up, so nothing from the
file runs.

:func:`import_checkpoint` then finds the network family, maps the tensor names to GraspZoo's
(GR-ConvNet: ``resN.`` -> ``residual.N-1.``, ``pos/cos/sin/width_output`` -> ``heads.*``; GG-CNN:
``conv1-3`` / ``convt1-3`` -> ``encoder`` / ``decoder``; GG-CNN2: ``features.i`` -> ``encoder`` /
``decoder``), infers the hyper-parameters from the tensors (input channels -> input mode, channel
width, dropout), checks the layer settings of a whole-module pickle against GraspZoo's network,
and writes a GraspZoo checkpoint that :func:`zoo.load` reads, recording the source file, its
SHA-256 and what was inferred.
"""
from __future__ import annotations

import collections
import hashlib
import io
import pickle
import re
import tarfile
import types
import warnings
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any, Callable

import torch

from zoo.errors import DataError
from zoo.registry import get

__all__ = ["ForeignPickleError", "ForeignRecord", "RESTRICTED_PICKLE", "ForeignNetwork", "read_foreign",
           "import_checkpoint", "FAMILIES"]


class ForeignPickleError(DataError):
    """The file holds something the restricted unpickler does not admit (named in the message)."""


# -- the restricted unpickler -----------------------------------------------------------------------
class ForeignRecord:
    """Inert stand-in for one pickled object of a foreign (or ``torch.nn``) class.

    ``state`` is what the pickle's BUILD gave (for a module: its ``__dict__``, with
    ``_parameters``, ``_buffers``, ``_modules`` and its settings such as ``stride``); ``args`` are
    the constructor arguments a pickle passed, kept and never used. No method of the original
    class exists here.
    """

    foreign_module: str = ""
    foreign_name: str = ""

    def __new__(cls, *args: Any, **kwargs: Any):
        obj = object.__new__(cls)
        obj.__dict__["args"] = args
        obj.__dict__["state"] = {}
        return obj

    def __init__(self, *args: Any, **kwargs: Any):
        pass

    def __setstate__(self, state: Any) -> None:
        if isinstance(state, tuple) and len(state) == 2:       # (dict state, slots state)
            merged = dict(state[0] or {})
            merged.update(state[1] or {})
            state = merged
        self.__dict__["state"] = dict(state) if isinstance(state, dict) else {"_state": state}

    @classmethod
    def class_path(cls) -> str:
        return f"{cls.foreign_module}.{cls.foreign_name}"

    def __repr__(self) -> str:
        return f"<record of {self.class_path()}>"


_RECORD_CLASSES: dict[tuple[str, str], type] = {}


def _record_class(module: str, name: str) -> type:
    key = (module, name)
    if key not in _RECORD_CLASSES:
        _RECORD_CLASSES[key] = type(f"Record_{name}", (ForeignRecord,), {"foreign_module": module, "foreign_name": name})
    return _RECORD_CLASSES[key]


def _drop_hooks(fn: Callable) -> Callable:
    """A tensor rebuilder that ignores the pickled backward hooks (always empty in checkpoints)."""
    def rebuild(*args):
        args = list(args)
        if len(args) > 5:
            args[5] = collections.OrderedDict()
        return fn(*args)

    rebuild.__name__ = fn.__name__
    return rebuild


def _rebuild_parameter(data, requires_grad, backward_hooks, state=None):
    # Python attributes a Parameter carried (``state``) are dropped: they are not weights.
    return torch.nn.Parameter(data, requires_grad)


def _reconstructor(cls, base, state):
    """``copyreg._reconstructor`` of protocol-0/1 pickles, for record classes only."""
    if isinstance(cls, type) and issubclass(cls, ForeignRecord) and base is object and state is None:
        return cls.__new__(cls)
    raise ForeignPickleError(f"copyreg._reconstructor of {getattr(cls, '__name__', cls)!r} is not admitted")


_TORCH_DTYPES = {"float32", "float64", "float16", "bfloat16", "int64", "int32", "int16", "int8", "uint8", "bool",
                 "float", "double", "half", "long", "int", "short"}
_STORAGES = {"FloatStorage", "DoubleStorage", "HalfStorage", "BFloat16Storage", "LongStorage", "IntStorage",
             "ShortStorage", "CharStorage", "ByteStorage", "BoolStorage", "UntypedStorage"}

SAFE_GLOBALS: dict[tuple[str, str], Any] = {
    ("collections", "OrderedDict"): collections.OrderedDict,
    ("builtins", "set"): set,
    ("builtins", "frozenset"): frozenset,
    ("copyreg", "_reconstructor"): _reconstructor,
    ("builtins", "object"): object,
    ("torch._utils", "_rebuild_tensor"): torch._utils._rebuild_tensor,
    ("torch._utils", "_rebuild_tensor_v2"): _drop_hooks(torch._utils._rebuild_tensor_v2),
    ("torch._utils", "_rebuild_tensor_v3"): _drop_hooks(torch._utils._rebuild_tensor_v3),
    ("torch._utils", "_rebuild_parameter"): _rebuild_parameter,
    ("torch._utils", "_rebuild_parameter_with_state"): _rebuild_parameter,
    ("torch", "Size"): torch.Size,
    **{("torch", d): getattr(torch, d) for d in _TORCH_DTYPES},
    **{("torch", s): getattr(torch, s) for s in _STORAGES},
}

# Foreign network classes: (last component of the module path, class name) -> family. The
# package part varies with how the other project was laid out or installed.
FOREIGN_CLASSES: dict[tuple[str, str], str] = {
    **{(m, c): "grconvnet" for m in ("grconvnet", "grconvnet2", "grconvnet3", "grconvnet4")
       for c in ("GenerativeResnet", "ResidualBlock")},
    ("ggcnn", "GGCNN"): "ggcnn",
    ("ggcnn2", "GGCNN2"): "ggcnn2",
}


# Python 2 names that protocol-2 pickles use (pickle's own find_class renames them the same way)
_PY2_MODULES = {"__builtin__": "builtins", "copy_reg": "copyreg"}


def _admitted(module: str, name: str) -> Any:
    module = _PY2_MODULES.get(module, module)
    if (module, name) in SAFE_GLOBALS:
        return SAFE_GLOBALS[(module, name)]
    if (module.rsplit(".", 1)[-1], name) in FOREIGN_CLASSES:
        return _record_class(module, name)
    if (module == "torch.nn.modules" or module.startswith("torch.nn.modules.")) and name[:1].isupper() \
            and re.fullmatch(r"[A-Za-z0-9_]+", name):
        return _record_class(module, name)
    return None


def _describe(obj: Any) -> str:
    if isinstance(obj, type) or callable(obj):
        return f"{getattr(obj, '__module__', '?')}.{getattr(obj, '__qualname__', getattr(obj, '__name__', repr(obj)))}"
    return f"a {type(obj).__module__}.{type(obj).__qualname__}"


def _build(self: pickle._Unpickler) -> None:
    """The BUILD opcode: state is given only to :class:`ForeignRecord` instances (which keep it
    inertly) and, as ``_metadata``, to the ``OrderedDict`` of a state dict. BUILD on anything
    else (an admitted function or class, whose attributes torch's legacy loader trusts) is refused."""
    state = self.stack.pop()
    inst = self.stack[-1]
    if isinstance(inst, ForeignRecord):                # an instance: a record class itself is not one
        inst.__setstate__(state)
        return
    if type(inst) is collections.OrderedDict and isinstance(state, dict) and set(state) <= {"_metadata"}:
        inst.__dict__.update(state)                    # torch's per-module versions of a state dict
        return
    keys = sorted(state[1] if isinstance(state, tuple) and len(state) == 2 and isinstance(state[1], dict)
                  else state if isinstance(state, dict) else [])
    raise ForeignPickleError(f"refusing BUILD of {keys or type(state).__name__} on {_describe(inst)}: only pickled "
                             "network layers take state (nothing from the file was run)")


class RestrictedUnpickler(pickle._Unpickler):
    """An unpickler that admits only :data:`SAFE_GLOBALS`, the known network classes and
    ``torch.nn`` layer classes (the latter two as :class:`ForeignRecord` classes).

    It is pickle's pure-Python unpickler with its BUILD opcode replaced (:func:`_build`), and with
    the persistent ids torch's loaders resolve filtered (:meth:`_persistent_load`): a ``module``
    id (a class the legacy formats pickle beside its source) is answered here, and only for a
    record class, so torch's source comparison, which writes ``<class __name__>.patch`` files
    when a class says ``dump_patches``, never runs on the file's objects.
    """

    dispatch = dict(pickle._Unpickler.dispatch)
    dispatch[pickle.BUILD[0]] = _build

    def find_class(self, module: str, name: str) -> Any:
        found = _admitted(module, name)
        if found is None:
            raise ForeignPickleError(f"refusing to unpickle {module}.{name}: not a tensor, a container or a "
                                     "known network class (nothing from the file was run)")
        return found

    # torch assigns its loader's ``persistent_load`` to the unpickler; the property keeps it behind the filter
    @property
    def persistent_load(self) -> Callable:
        return self._persistent_load

    @persistent_load.setter
    def persistent_load(self, fn: Callable) -> None:
        self.__dict__["_torch_persistent_load"] = fn

    def _persistent_load(self, pid: Any) -> Any:
        if isinstance(pid, tuple) and pid:
            kind = pid[0].decode("ascii", "replace") if isinstance(pid[0], bytes) else pid[0]
            container = pid[1] if kind == "module" and len(pid) > 1 else pid[0] if isinstance(pid[0], type) else None
            if kind == "module" or container is not None:
                # ('module', class, source file, source) (legacy format) or (class, file, source) (tar format)
                if isinstance(container, type) and issubclass(container, ForeignRecord) and container is not ForeignRecord:
                    return container
                raise ForeignPickleError(f"refusing the persistent id ('module', {_describe(container)}, ...): only "
                                         "known network and torch.nn layer classes are admitted (nothing from the file "
                                         "was run)")
        fn = self.__dict__.get("_torch_persistent_load")
        if fn is None:
            raise pickle.UnpicklingError("unsupported persistent id encountered")
        return fn(pid)


def _restricted_load(file, **kwargs):
    return RestrictedUnpickler(file, **kwargs).load()


def _restricted_loads(data: bytes, **kwargs):
    return RestrictedUnpickler(io.BytesIO(data), **kwargs).load()


#: A stand-in for the ``pickle`` module to pass to ``torch.load(pickle_module=...)``.
RESTRICTED_PICKLE = types.ModuleType("zoo_restricted_pickle")
RESTRICTED_PICKLE.Unpickler = RestrictedUnpickler
RESTRICTED_PICKLE.load = _restricted_load
RESTRICTED_PICKLE.loads = _restricted_loads
RESTRICTED_PICKLE.UnpicklingError = pickle.UnpicklingError


# -- reading a foreign file ---------------------------------------------------------------------------
@dataclass
class ForeignNetwork:
    """What a foreign file holds: flat tensors, and (whole-module pickles) each module's settings.

    ``tensors``: state-dict names -> tensors, in the file's naming. ``modules``: module path
    (``""`` for the top) -> ``(class path, settings)`` with the non-tensor attributes
    (``stride``, ``p``, ``dropout`` ...); empty for a state-dict file. ``kind`` is
    ``"module"`` or ``"state_dict"``; ``serialisation`` ``"zip"`` or ``"legacy"``.
    """

    tensors: dict[str, torch.Tensor]
    modules: dict[str, tuple[str, dict]] = field(default_factory=dict)
    kind: str = "state_dict"
    serialisation: str = "zip"

    @property
    def top_class(self) -> str:
        return self.modules[""][0] if "" in self.modules else ""


_SETTINGS = ("in_channels", "out_channels", "kernel_size", "stride", "padding", "dilation", "output_padding",
             "groups", "padding_mode", "eps", "momentum", "affine", "track_running_stats", "p", "inplace",
             "scale_factor", "mode", "align_corners", "dropout", "training")


def _walk(record: ForeignRecord, prefix: str, net: ForeignNetwork, path: Path) -> None:
    state = record.state
    settings = {k: v for k, v in state.items() if k in _SETTINGS and isinstance(v, (bool, int, float, str, tuple))}
    net.modules[prefix.rstrip(".")] = (record.class_path(), settings)
    non_persistent = state.get("_non_persistent_buffers_set") or set()
    for group in ("_parameters", "_buffers"):
        for name, t in (state.get(group) or {}).items():
            if t is None or (group == "_buffers" and name in non_persistent):
                continue
            if not isinstance(t, torch.Tensor):
                raise DataError(f"{path}: {prefix}{name} is a {type(t).__name__}, expected a tensor")
            net.tensors[prefix + name] = t.detach()
    for name, child in (state.get("_modules") or {}).items():
        if child is None:
            continue
        if not isinstance(child, ForeignRecord):
            raise DataError(f"{path}: submodule {prefix}{name} is a {type(child).__name__}, not a module")
        _walk(child, f"{prefix}{name}.", net, path)


def _state_dict_of(obj: Any, path: Path) -> dict[str, torch.Tensor] | None:
    """A flat ``{name: tensor}`` dict from a state-dict file (or one nested under a usual key)."""
    if not isinstance(obj, dict):
        return None
    for key in ("state_dict", "model_state_dict", "model", "net"):
        if key in obj and isinstance(obj[key], dict) and obj[key] and \
                all(isinstance(v, torch.Tensor) for v in obj[key].values()):
            obj = obj[key]
            break
    if not obj or not all(isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in obj.items()):
        return None
    keys = list(obj)
    if all(k.startswith("module.") for k in keys):          # saved from nn.DataParallel
        obj = {k[len("module."):]: v for k, v in obj.items()}
    return {k: v.detach() for k, v in obj.items()}


_TAR_KINDS = ((tarfile.TarInfo.issym, "a symbolic link"), (tarfile.TarInfo.islnk, "a hard link"),
              (tarfile.TarInfo.isfifo, "a FIFO"), (tarfile.TarInfo.ischr, "a character device"),
              (tarfile.TarInfo.isblk, "a block device"), (tarfile.TarInfo.isdir, "a directory"),
              (tarfile.TarInfo.issparse, "a sparse file"))


def _check_legacy_tar(path: Path) -> None:
    """Refuse a legacy tar checkpoint (torch before 0.4) unless every member is a plain file with a
    relative name inside the archive: torch extracts ``storages`` and ``tensors`` into a temporary
    folder and opens them, so a FIFO member would wait forever, a link would read another file."""
    try:
        tar = tarfile.open(path, mode="r:")
    except (tarfile.TarError, OSError):
        return                                          # not a tar: a zip or a legacy pickle
    with tar:
        try:
            members = tar.getmembers()
        except (tarfile.TarError, OSError) as exc:
            raise DataError(f"{path}: corrupt legacy tar checkpoint ({exc})") from None
    for m in members:
        name = PurePosixPath(m.name)
        problem = ("an absolute path" if name.is_absolute() else "leaves the archive" if ".." in name.parts else None)
        if problem is None:
            problem = next((f"is {what}" for test, what in _TAR_KINDS if test(m)), None)
            if problem is None and not m.isreg():
                problem = f"is not a regular file (tar type {m.type!r})"
        else:
            problem = f"is {problem}" if problem.startswith("an") else problem
        if problem:
            raise DataError(f"{path}: legacy tar member {m.name!r} {problem}; a torch tar checkpoint holds only "
                            "regular files (sys_info, pickle, storages, tensors)")


def read_foreign(path: str | Path) -> ForeignNetwork:
    """Read a foreign checkpoint with the restricted unpickler; nothing from the file is run.

    Raises :class:`ForeignPickleError` naming the first global the file asks for that is not
    admitted, :class:`~zoo.errors.DataError` when it holds neither a known module nor a state dict.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: checkpoint not found")
    import zipfile

    serialisation = "zip" if zipfile.is_zipfile(path) else "legacy"
    _check_legacy_tar(path)
    try:
        with warnings.catch_warnings():
            # the legacy loader tries to compare the pickled source of module classes with ours
            warnings.simplefilter("ignore")
            obj = torch.load(path, map_location="cpu", pickle_module=RESTRICTED_PICKLE, weights_only=False)
    except ForeignPickleError as exc:
        raise ForeignPickleError(f"{path}: {exc}") from None
    except Exception as exc:
        cause = exc
        while cause.__cause__ is not None or cause.__context__ is not None:
            nxt = cause.__cause__ or cause.__context__
            if isinstance(nxt, ForeignPickleError):
                raise ForeignPickleError(f"{path}: {nxt}") from None
            cause = nxt
        raise DataError(f"{path}: not a readable torch checkpoint ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})") from None
    if isinstance(obj, ForeignRecord):
        net = ForeignNetwork(tensors={}, kind="module", serialisation=serialisation)
        _walk(obj, "", net, path)
        return net
    tensors = _state_dict_of(obj, path)
    if tensors is None:
        raise DataError(f"{path}: holds a {type(obj).__name__}, neither a whole network nor a state dict of tensors")
    return ForeignNetwork(tensors=tensors, kind="state_dict", serialisation=serialisation)


# -- network families -----------------------------------------------------------------------------------
HEAD_NAMES = {"pos_output": "heads.quality", "cos_output": "heads.cos", "sin_output": "heads.sin",
              "width_output": "heads.width"}


def _map_grconvnet(module: str) -> str | None:
    first, _, rest = module.partition(".")
    m = re.fullmatch(r"res(\d+)", first)
    if m:
        return f"residual.{int(m.group(1)) - 1}" + (f".{rest}" if rest else "")
    if first in HEAD_NAMES:
        return HEAD_NAMES[first] + (f".{rest}" if rest else "")
    if re.fullmatch(r"dropout_(pos|cos|sin|wid|width)", first):
        return "dropout"
    if re.fullmatch(r"(conv[1-6]|bn[1-5])", first):
        return module
    return None


def _map_ggcnn(module: str) -> str | None:
    first, _, rest = module.partition(".")
    table = {"conv1": "encoder.0", "conv2": "encoder.2", "conv3": "encoder.4",
             "convt1": "decoder.0", "convt2": "decoder.2", "convt3": "decoder.4", **HEAD_NAMES}
    if first in table:
        return table[first] + (f".{rest}" if rest else "")
    return None


def _map_ggcnn2(module: str) -> str | None:
    first, _, rest = module.partition(".")
    if first in HEAD_NAMES:
        return HEAD_NAMES[first] + (f".{rest}" if rest else "")
    m = re.fullmatch(r"features\.(\d+)", module)
    if m:
        i = int(m.group(1))
        return f"encoder.{i}" if i < 14 else f"decoder.{i - 14}"
    return None


@dataclass(frozen=True)
class Family:
    name: str                                    # GraspZoo model name
    label: str                                   # the original network's name
    map_module: Callable[[str], str | None]      # foreign module path -> GraspZoo module path (None: unknown)
    first_layer: str                             # foreign name of the first convolution's weight
    marker: str                                  # a tensor name only this family's state dicts have


FAMILIES = {
    "grconvnet": Family("grconvnet", "GR-ConvNet", _map_grconvnet, "conv1.weight", "res1.conv1.weight"),
    "ggcnn": Family("ggcnn", "GG-CNN", _map_ggcnn, "conv1.weight", "convt1.weight"),
    "ggcnn2": Family("ggcnn2", "GG-CNN2", _map_ggcnn2, "features.0.weight", "features.0.weight"),
}
MODES = {1: "depth", 3: "rgb", 4: "rgbd"}


def detect_family(net: ForeignNetwork, path: Path) -> Family:
    if net.kind == "module":
        cls = net.top_class.rsplit(".", 1)
        family = FOREIGN_CLASSES.get((cls[0].rsplit(".", 1)[-1], cls[-1]))
        if family is None or cls[-1] == "ResidualBlock":
            raise DataError(f"{path}: the pickled network is a {net.top_class}; zoo import knows "
                            "GR-ConvNet's GenerativeResnet, GG-CNN's GGCNN and GG-CNN2's GGCNN2")
        return FAMILIES[family]
    for fam in FAMILIES.values():
        if fam.marker in net.tensors:
            return fam
    raise DataError(f"{path}: the state dict's tensor names ({', '.join(list(net.tensors)[:4])}, ...) are none of "
                    "GR-ConvNet's (res1.conv1.weight), GG-CNN's (convt1.weight) or GG-CNN2's (features.0.weight); "
                    "name the model with model=")


def _map_key(fam: Family, key: str) -> str | None:
    module, _, leaf = key.rpartition(".")
    target = fam.map_module(module) if module else None
    return f"{target}.{leaf}" if target else None


def _as_tuple(v):
    return tuple(v) if isinstance(v, (tuple, list)) else v


def _check_settings(fam: Family, net: ForeignNetwork, zoo_net: torch.nn.Module, path: Path) -> None:
    """Each foreign layer's settings (stride, padding, eps, ...) must equal its GraspZoo layer's."""
    ours = dict(zoo_net.named_modules())
    for module, (cls, settings) in net.modules.items():
        if not module:
            continue
        target = fam.map_module(module)
        if target is None or target not in ours:
            # containers (Sequential, the network itself) hold no tensors of their own
            if any(k.rpartition(".")[0] == module for k in net.tensors) or cls.rsplit(".", 1)[-1].startswith(("Conv", "BatchNorm", "Linear")):
                raise DataError(f"{path}: layer {module!r} ({cls}) has no counterpart in GraspZoo's {fam.label}")
            continue
        mine = ours[target]
        if cls.rsplit(".", 1)[-1] != type(mine).__name__ and not (
                cls.endswith("UpsamplingBilinear2d") and type(mine).__name__ == "Upsample"):
            raise DataError(f"{path}: layer {module!r} is a {cls.rsplit('.', 1)[-1]}, GraspZoo's {fam.label} has a "
                            f"{type(mine).__name__} there ({target})")
        for key in ("kernel_size", "stride", "padding", "dilation", "output_padding", "groups", "eps", "scale_factor"):
            if key in settings and hasattr(mine, key):
                a, b = _as_tuple(settings[key]), _as_tuple(getattr(mine, key))
                if isinstance(a, tuple) and not isinstance(b, tuple):
                    b = (b,) * len(a)
                if isinstance(b, tuple) and not isinstance(a, tuple):
                    a = (a,) * len(b)
                if (a != b) if not isinstance(a, float) else abs(float(a) - float(b)) > 1e-12 * max(1.0, abs(float(b))):
                    raise DataError(f"{path}: layer {module!r} has {key}={settings[key]!r}, GraspZoo's {fam.label} "
                                    f"has {getattr(mine, key)!r} ({target})")


def _infer(fam: Family, net: ForeignNetwork, path: Path, overrides: dict) -> tuple[dict, dict]:
    """``(constructor hyper-parameters, notes)`` for the GraspZoo model, from the tensors."""
    w = net.tensors.get(fam.first_layer)
    if w is None or w.ndim != 4:
        raise DataError(f"{path}: no 4-D first convolution weight {fam.first_layer!r} in the {fam.label} file")
    cin = int(w.shape[1])
    if cin not in MODES:
        raise DataError(f"{path}: the first layer takes {cin} input channels; GraspZoo reads 1 (depth), 3 (RGB) "
                        "or 4 (depth + RGB)")
    hp: dict[str, Any] = {"input_mode": MODES[cin]}
    notes = {"input_mode": f"{MODES[cin]} ({cin} input channel{'s' if cin > 1 else ''} in {fam.first_layer})"}
    if fam.name == "grconvnet":
        hp["channels"] = int(w.shape[0])
        notes["channels"] = f"{hp['channels']} (output channels of conv1)"
        blocks = sorted({int(m.group(1)) for k in net.tensors for m in [re.match(r"res(\d+)\.", k)] if m})
        if blocks != [1, 2, 3, 4, 5]:
            raise DataError(f"{path}: GR-ConvNet with residual blocks {blocks}; GraspZoo's has res1-res5")
        if net.kind == "module":
            top = net.modules[""][1]
            drops = [s.get("p") for m, (c, s) in net.modules.items() if m.startswith("dropout_") and "p" in s]
            on = bool(top.get("dropout", bool(drops)))
            hp["dropout"] = float(drops[0]) if (on and drops) else 0.0
            notes["dropout"] = (f"{hp['dropout']} (dropout on, p of dropout_pos)" if on and drops
                                else "0.0 (the network was built with dropout off)")
        else:
            hp["dropout"] = 0.1
            notes["dropout"] = "0.1 (not stored in a state dict; GR-ConvNet's default, inactive in eval mode)"
    for key, value in overrides.items():
        hp[key] = value
        notes[key] = f"{value} (given)"
    return hp, notes


def sha256_of(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def import_checkpoint(source: str | Path, out: str | Path | None = None, model: str | None = None,
                      pixel_size: float | None = None, **hparams: Any) -> dict:
    """Convert a foreign checkpoint into a GraspZoo checkpoint; returns a summary dict.

    Args:
        source: the other project's file (whole-module pickle or state dict, legacy or zip).
        out: where to write the GraspZoo checkpoint (``None``: nothing is written; the summary
            still holds the inferred settings and the model is returned under ``"model"``).
        model: ``grconvnet``, ``ggcnn`` or ``ggcnn2`` (default: recognised from the file).
        pixel_size: metres per pixel at the working distance of the images the network was
            trained on, recorded in the checkpoint for ``zoo predict camera=...``.
        **hparams: further GraspZoo hyper-parameters (e.g. ``max_width``), recorded as given.

    The summary has ``model`` (the GraspZoo module, eval mode), ``zoo_model``, ``hparams``,
    ``inferred`` (name -> how it was found), ``source``, ``sha256``, ``kind``, ``serialisation``,
    ``tensors`` and ``out``.
    """
    import lightning as L

    source = Path(source)
    net = read_foreign(source)
    if model is not None:
        if model not in FAMILIES:
            raise DataError(f"model={model!r}: zoo import knows {', '.join(FAMILIES)}")
        fam = FAMILIES[model]
    else:
        fam = detect_family(net, source)
    if pixel_size is not None and not (isinstance(pixel_size, (int, float)) and pixel_size > 0):
        raise DataError(f"pixel_size={pixel_size!r}: must be metres per pixel > 0")
    hp, notes = _infer(fam, net, source, hparams)
    zoo_model = get(fam.name)(**hp).eval()
    zoo_net = zoo_model.net
    if net.kind == "module":
        _check_settings(fam, net, zoo_net, source)
    expected = zoo_net.state_dict()
    mapped: dict[str, torch.Tensor] = {}
    for key, t in net.tensors.items():
        target = _map_key(fam, key)
        if target is None or target not in expected:
            raise DataError(f"{source}: tensor {key!r} has no counterpart in GraspZoo's {fam.label}"
                            + (f" (mapped to {target!r})" if target else ""))
        if tuple(t.shape) != tuple(expected[target].shape):
            raise DataError(f"{source}: tensor {key!r} has shape {tuple(t.shape)}, GraspZoo's {fam.label} "
                            f"({', '.join(f'{k}={v}' for k, v in hp.items())}) expects {tuple(expected[target].shape)} "
                            f"for {target}")
        mapped[target] = t
    missing = [k for k in expected if k not in mapped and not k.endswith("num_batches_tracked")]
    if missing:
        raise DataError(f"{source}: no tensor for GraspZoo's {', '.join(missing[:4])}" + (" ..." if len(missing) > 4 else ""))
    for k in expected:                 # old BatchNorm pickles lack the step counter (not used in eval)
        if k.endswith("num_batches_tracked") and k not in mapped:
            mapped[k] = torch.zeros((), dtype=torch.long)
    zoo_net.load_state_dict({k: v.to(expected[k].dtype) for k, v in mapped.items()}, strict=True)
    digest = sha256_of(source)
    record = {"source": str(source.resolve()), "sha256": digest, "family": fam.label, "kind": net.kind,
              "serialisation": net.serialisation, "foreign_class": net.top_class or None,
              "inferred": dict(notes), "tensors": len(net.tensors)}
    if pixel_size is not None:
        record["pixel_size"] = float(pixel_size)
    summary = {"model": zoo_model, "zoo_model": fam.name, "hparams": dict(zoo_model.hparams), **record, "out": None}
    if out is not None:
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        ckpt = {"state_dict": zoo_model.state_dict(), "hyper_parameters": dict(zoo_model.hparams),
                "zoo_model": fam.name, "pytorch-lightning_version": L.__version__, "epoch": 0, "global_step": 0,
                "zoo_import": record}
        if pixel_size is not None:
            ckpt["zoo_pixel_size"] = float(pixel_size)
        torch.save(ckpt, out)
        summary["out"] = str(out)
    return summary
