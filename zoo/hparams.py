"""Hyper-parameter groups: small validated dataclasses, the one home of every model default.

A model's hyper-parameters are one frozen dataclass (e.g. :class:`zoo.planar.hparams.GaussianGCNNHParams`)
whose fields are its top-level options (architecture, input) and its groups — nested
:class:`HParams` dataclasses of the options that govern one thing (target encoding, loss,
decoding, affordance, optimiser). ``configs/model/*.yaml`` mirror the groups as nested keys
(``model.targets.sigma_q``) and document the same defaults (a test checks they are equal). The
optimiser group is one class for every thread, :class:`zoo.optim.Optim`, which each thread
subclasses with its defaults alone.

:meth:`HParams.from_config` builds one from plain values (a Hydra node, a checkpoint's
``hyper_parameters``, keyword arguments): it checks types and ranges, raising
:class:`~zoo.errors.ConfigError` keyed by the full config path a user types
(``model.targets.sigma_q: must be > 0``), converts numbers to the field's type (an integer given
for a float field is stored as a float), and accepts the flat keys of earlier versions
(``sigma_q`` for ``targets.sigma_q``; :meth:`HParams.flat_names`), so older checkpoints and
keyword arguments keep working. A flat name that is another name of the option, not its flat path
(``affordance_weight`` for ``affordance.weight``: a group's ``flat_aliases``), is read with a
:class:`DeprecationWarning` naming the option's one name, until the next release; values stored
by a checkpoint are read in :func:`reading_stored`, without it (such checkpoints keep loading).
:meth:`HParams.as_dict` gives the plain nested values that a checkpoint stores (no dataclass
pickles: checkpoints load with ``weights_only``).
"""
from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import math
import sys
import typing
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping
from typing import Any, ClassVar, TypeVar

from zoo.errors import ConfigError

__all__ = ["HParams", "translate_overrides", "reading_stored"]

T = TypeVar("T", bound="HParams")

_STORED: contextvars.ContextVar[bool] = contextvars.ContextVar("zoo_hparams_stored", default=False)


@contextlib.contextmanager
def reading_stored() -> Iterator[None]:
    """Within it, the hyper-parameters read are a checkpoint's stored values: the earlier names
    they may hold (``affordance_weight``) are read without a :class:`DeprecationWarning`, since
    the user cannot respell them."""
    token = _STORED.set(True)
    try:
        yield
    finally:
        _STORED.reset(token)


def _warn_renamed(old: str, new: str) -> None:
    if _STORED.get():
        return
    # attributed to the first caller outside GraspZoo and Lightning (the line that wrote the old name)
    level, frame = 1, sys._getframe(1)
    while frame is not None and str(frame.f_globals.get("__name__", "")).partition(".")[0] in ("zoo", "lightning", "hydra"):
        level, frame = level + 1, frame.f_back
    warnings.warn(f"{old} is an earlier name of {new}: write {new} ({old} is read until the next release)",
                  DeprecationWarning, stacklevel=level + 1)


def _is_group(tp: Any) -> bool:
    return isinstance(tp, type) and issubclass(tp, HParams)


class HParams:
    """Base of a hyper-parameter dataclass (subclasses are ``@dataclass(frozen=True)``).

    Subclasses override :meth:`check` for their ranges (``prefix`` is the config path of the
    group, e.g. ``model.targets``) and may set ``flat_aliases`` (earlier flat name -> field name,
    where the two differ, e.g. ``affordance_weight`` -> ``weight`` in the affordance group).
    """

    flat_aliases: ClassVar[dict[str, str]] = {}

    def check(self, prefix: str) -> None:
        """Raise :class:`~zoo.errors.ConfigError` ``f"{prefix}.<field>"`` for a value out of range."""

    # -- construction ------------------------------------------------------------------------
    @classmethod
    def _hints(cls) -> dict[str, Any]:
        return typing.get_type_hints(cls)

    @classmethod
    def groups(cls) -> dict[str, type[HParams]]:
        """Field name -> group class, for the fields that are groups."""
        hints = cls._hints()
        return {f.name: hints[f.name] for f in dataclasses.fields(cls) if _is_group(hints[f.name])}

    @classmethod
    def flat_names(cls) -> dict[str, tuple[str, str]]:
        """Flat (earlier) option name -> ``(group, field)``, for every field of every group."""
        out: dict[str, tuple[str, str]] = {}
        for group, gcls in cls.groups().items():
            renamed = {v: k for k, v in gcls.flat_aliases.items()}
            for f in dataclasses.fields(gcls):
                out[renamed.get(f.name, f.name)] = (group, f.name)
        return out

    @classmethod
    def renamed(cls) -> dict[str, tuple[str, str]]:
        """The flat names of :meth:`flat_names` that are another name of their option (a group's
        ``flat_aliases``, e.g. ``affordance_weight`` -> ``("affordance", "weight")``), not its flat path."""
        return {k: v for k, v in cls.flat_names().items() if k != v[1]}

    @classmethod
    def from_config(cls: type[T], values: Mapping | None = None, prefix: str = "model") -> T:
        """Validated instance from plain values (nested mappings for the groups; flat keys accepted)."""
        obj = cls(**cls._kwargs(values, prefix, build=True))
        obj.check(prefix)
        return obj

    @classmethod
    def check_types(cls, values: Mapping | None, prefix: str = "model") -> None:
        """The type and key checks of :meth:`from_config` alone, for a config that may still hold
        interpolations (``${data.input}``, left for later): what :mod:`zoo.typecheck` runs on a
        composed config before anything is built."""
        cls._kwargs(values, prefix, build=False)

    @classmethod
    def _kwargs(cls, values: Mapping | None, prefix: str, build: bool) -> dict[str, Any]:
        if values is None:
            values = {}
        if not isinstance(values, Mapping):
            raise ConfigError(prefix, f"must be a mapping of options, got {values!r}")
        values = {str(k): v for k, v in values.items() if not str(k).startswith("_")}   # Hydra's _target_ etc.
        names = {f.name for f in dataclasses.fields(cls)}
        groups = cls.groups()
        flat = cls.flat_names()
        nested: dict[str, dict[str, Any]] = {}
        for g in groups:
            sub = values.pop(g, None)
            if sub is not None and not isinstance(sub, Mapping):
                raise ConfigError(f"{prefix}.{g}", f"must be a group of options ({', '.join(_field_names(groups[g]))}), got {sub!r}")
            nested[g] = {str(k): v for k, v in (sub or {}).items()}
        for key in list(values):
            if key in names:
                continue
            if key not in flat:
                raise ConfigError(f"{prefix}.{key}", f"unknown option; options: {', '.join(cls.option_paths())}")
            g, name = flat[key]
            if name in nested[g]:
                raise ConfigError(f"{prefix}.{key}", f"given twice, also as {prefix}.{g}.{name}")
            if key != name:
                _warn_renamed(f"{prefix}.{key}", f"{prefix}.{g}.{name}")
            nested[g][name] = values.pop(key)
        kwargs: dict[str, Any] = {}
        hints = cls._hints()
        for f in dataclasses.fields(cls):
            key = f"{prefix}.{f.name}"
            if f.name in groups:
                if build:
                    kwargs[f.name] = groups[f.name].from_config(nested[f.name], key)
                else:
                    groups[f.name].check_types(nested[f.name], key)
            elif f.name in values:
                value = values[f.name]
                if not build and isinstance(value, str) and value.startswith("${"):
                    continue            # an unresolved interpolation: judged once resolved
                kwargs[f.name] = _coerce(value, hints[f.name], key)
        return kwargs

    @classmethod
    def option_paths(cls) -> list[str]:
        """Every option as its path below the model (``targets.sigma_q``, ``channels``)."""
        out = []
        groups = cls.groups()
        for f in dataclasses.fields(cls):
            if f.name in groups:
                out += [f"{f.name}.{n}" for n in groups[f.name].option_paths()]
            else:
                out.append(f.name)
        return out

    def as_dict(self) -> dict[str, Any]:
        """Plain nested values (groups as dicts, tuples as lists): what a checkpoint stores."""
        return {f.name: _plain(getattr(self, f.name)) for f in dataclasses.fields(self)}


def _field_names(cls: type[HParams]) -> list[str]:
    return [f.name for f in dataclasses.fields(cls)]


def _plain(value: Any) -> Any:
    if isinstance(value, HParams):
        return value.as_dict()
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    return value


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _coerce(value: Any, tp: Any, key: str) -> Any:
    """``value`` as the field type ``tp`` (float, int, bool, str, tuple[float, ...]), or ConfigError."""
    if tp is float:
        if not _is_number(value):
            raise ConfigError(key, f"must be a number, got {value!r}")
        return float(value)
    if tp is int:
        if _is_number(value) and float(value).is_integer():
            return int(value)
        raise ConfigError(key, f"must be an integer, got {value!r}")
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(key, f"must be true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(key, f"must be a string, got {value!r}")
        return value
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is tuple:
        if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
            raise ConfigError(key, f"must be a list, got {value!r}")
        items = list(value)
        inner = args[0] if args else Any
        if len(args) == 2 and args[1] is Ellipsis or len(args) == 1:
            return tuple(_coerce(v, inner, key) if inner is not Any else v for v in items)
        if len(items) != len(args):
            raise ConfigError(key, f"must be a list of {len(args)}, got {value!r}")
        return tuple(_coerce(v, a, key) for v, a in zip(items, args))
    return value


def check_positive(value: float, key: str, what: str = "") -> None:
    """``value > 0`` (NaN refused, ``inf`` allowed), else ConfigError."""
    if math.isnan(value) or not value > 0:
        raise ConfigError(key, f"must be > 0{what}, got {value!r}")


def translate_overrides(overrides: list[str],
                        hparams_classes: Iterable[type[HParams]] | Callable[[], Iterable[type[HParams]]]) -> list[str]:
    """Command-line overrides with the flat model keys of earlier versions rewritten to their
    group (``model.sigma_q=0.1`` -> ``model.targets.sigma_q=0.1``), so that commands written for
    them keep working (silently: an error about the value then names the new key, and the
    command's one-line error contract holds). ``hparams_classes``: the hyper-parameter classes of
    the models to translate for, or a function returning them, called only when an override may
    need it (the command line passes :func:`zoo.registry.hparams_classes`, which imports every zoo
    model). A flat name is rewritten only where every model that has it puts it in the same group;
    other overrides pass unchanged. A flat name that is another name of its option
    (:meth:`HParams.renamed`: ``model.affordance_weight`` -> ``model.affordance.weight``) is
    rewritten with a :class:`DeprecationWarning` naming the new key."""
    def split(o: str) -> tuple[str, str, str]:
        head, eq, rest = o.partition("=")
        sign = head[:len(head) - len(head.lstrip("+~"))]
        return sign, head[len(sign):], eq + rest

    candidates = [o for o in overrides if split(o)[1].startswith("model.") and split(o)[1].count(".") == 1]
    if not candidates:
        return list(overrides)
    if callable(hparams_classes):
        hparams_classes = hparams_classes()
    table: dict[str, str] = {}
    clash: set[str] = set()
    renamed: set[str] = set()
    for cls in hparams_classes:
        renamed |= set(cls.renamed())
        for name, (group, field) in cls.flat_names().items():
            path = f"{group}.{field}"
            if table.get(name, path) != path:
                clash.add(name)
            table[name] = path
    out = []
    for o in overrides:
        sign, key, tail = split(o)
        name = key[len("model."):]
        if o in candidates and name in table and name not in clash:
            if name in renamed:
                _warn_renamed(f"model.{name}", f"model.{table[name]}")
            o = f"{sign}model.{table[name]}{tail}"
        out.append(o)
    return out
