"""Type-check a composed config against the constructors it will call, before anything runs.

Hydra passes command-line values through as YAML scalars: ``data.batch_size=1.5`` reaches the
DataModule as a float (and trains with batch 1), ``trainer.max_epochs=abc`` as a string (an
``AssertionError`` deep inside Lightning). :func:`check_config_types` walks a plain-dict config,
and for every node with a ``_target_`` compares each given value with the annotation of that
parameter in the target's signature (a class's ``__init__``, following ``**kwargs`` up its bases):
``int`` refuses ``1.5``, ``True`` and ``"abc"``; ``float`` takes ints; ``bool`` takes only
booleans; ``str`` refuses numbers for choices. Unions and ``None`` are understood; annotations it
cannot judge (tensors, callables, ``Any``) pass. A zoo model (a class with an ``hparams_class``,
:mod:`zoo.hparams`) is judged by its hyper-parameter dataclass instead, groups and flat keys of
earlier versions included. The error is a :class:`ConfigError` with the full
config path a user types (``data.batch_size: must be an integer, got 1.5``).
"""
from __future__ import annotations

import importlib
import inspect
import math
import types
import typing
from typing import Any, Union

from zoo.errors import ConfigError

__all__ = ["check_config_types", "check_value"]

def _target(path: str):
    module, _, name = path.rpartition(".")
    try:
        obj = importlib.import_module(module)
        for part in name.split("."):
            obj = getattr(obj, part)
        return obj
    except (ImportError, AttributeError, ValueError):
        return None     # instantiation reports an unknown target with its own message


def _annotations(target) -> dict[str, Any]:
    """Parameter name -> annotation of ``target``'s signature (classes: their ``__init__`` and, while
    an ``__init__`` takes ``**kwargs``, those of the bases)."""
    funcs = [c.__dict__["__init__"] for c in target.__mro__ if "__init__" in c.__dict__] if inspect.isclass(target) else [target]
    out: dict[str, Any] = {}
    for fn in funcs:
        try:
            sig = inspect.signature(fn, eval_str=True)
        except Exception:
            try:
                sig = inspect.signature(fn)
            except (TypeError, ValueError):
                break
        for name, p in sig.parameters.items():
            if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD) or name == "self" or name in out:
                continue
            out[name] = p.annotation
        if not any(p.kind == p.VAR_KEYWORD for p in sig.parameters.values()):
            break
    return out


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _describe(expected) -> str:
    return {int: "an integer", float: "a number", bool: "true or false", str: "a string"}.get(expected, str(expected))


def _flatten(annotation) -> list:
    """The members of a (nested) union, ``None`` left out."""
    out = []
    for a in typing.get_args(annotation):
        if typing.get_origin(a) in (Union, types.UnionType):
            out += _flatten(a)
        elif a is not type(None):
            out.append(a)
    return out


def check_value(key: str, value, annotation) -> None:
    """Raise :class:`ConfigError` for ``key`` when ``value`` cannot be ``annotation``."""
    if value is None or annotation is inspect.Parameter.empty or annotation is Any:
        return
    if isinstance(value, str) and value.startswith("${"):
        return                      # an unresolved interpolation: judged once resolved
    origin = typing.get_origin(annotation)
    if origin is typing.Literal:
        if value not in typing.get_args(annotation):
            raise ConfigError(key, f"must be one of {', '.join(map(repr, typing.get_args(annotation)))}, got {value!r}")
        return
    if origin in (Union, types.UnionType):
        args = _flatten(annotation)
        simple = [a for a in args if a in (int, float, bool, str) or typing.get_origin(a) is typing.Literal]
        if len(simple) != len(args):
            return                  # a union with a container or class: not judged here
        for a in simple:
            try:
                check_value(key, value, a)
                return
            except ConfigError:
                pass
        words = [_describe(a) if a in (int, float, bool, str) else " or ".join(map(repr, typing.get_args(a))) for a in simple]
        raise ConfigError(key, f"must be {' or '.join(words)}, got {value!r}")
    if annotation is bool:
        if not isinstance(value, bool):
            raise ConfigError(key, f"must be true or false, got {value!r}")
    elif annotation is int:
        if isinstance(value, float) and value.is_integer() and math.isfinite(value):
            return                  # 2.0 is the integer 2
        if not _is_int(value):
            raise ConfigError(key, f"must be an integer, got {value!r}")
    elif annotation is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(key, f"must be a number, got {value!r}")
    elif annotation is str:
        if not isinstance(value, str):
            raise ConfigError(key, f"must be a string, got {value!r}")
    elif origin in (tuple, list) or annotation in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(key, f"must be a list, got {value!r}")


def check_config_types(node, key: str = "") -> None:
    """Check every ``_target_`` node under ``node`` (a plain dict/list config); ``key`` is its path."""
    if isinstance(node, list):
        for i, v in enumerate(node):
            check_config_types(v, f"{key}[{i}]" if key else str(i))
        return
    if not isinstance(node, dict):
        return
    target = _target(node["_target_"]) if isinstance(node.get("_target_"), str) else None
    hparams_class = getattr(target, "hparams_class", None)
    if hparams_class is not None and hasattr(hparams_class, "check_types"):
        hparams_class.check_types(node, key or "model")     # a zoo model: its hyper-parameter dataclass judges
        return
    annotations = _annotations(target) if target is not None else {}
    for name, value in node.items():
        if name.startswith("_"):
            continue
        sub = f"{key}.{name}" if key else str(name)
        if name in annotations and not isinstance(value, (dict, list)):
            check_value(sub, value, annotations[name])
        check_config_types(value, sub)
