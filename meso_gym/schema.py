"""Typed configs: dataclass schemas whose fields carry their documentation, type and range.

A schema is a frozen dataclass whose fields are made by :func:`setting`: what the key
sets (its doc, units named), its default (none: the key is required) and what a value
must be (the field's annotation, bounds, or a ``check`` function). :func:`from_mapping`
builds one from a YAML mapping and refuses the first bad key by its dotted path with a
:class:`ConfigError`: an unknown key (naming the valid ones), a missing one, a value of
the wrong type or out of range. A field whose type is a schema is a nested block; a YAML
``null`` for a block (a schema, mapping or list field with a default) means its default.

The training, sweep and uncertainty-set configs are schemas (:mod:`agents.config`,
:mod:`agents.tuning.config`, :mod:`meso_gym.uncertainty`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
import os
import types
import typing
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Literal

import yaml

__all__ = [
    "ConfigError", "setting", "field_docs", "yaml_number_hint", "read_yaml", "from_mapping"
]

_BOUNDS = (("gt", ">"), ("ge", ">="), ("le", "<="), ("lt", "<"))
"""Bound keywords of :func:`setting` and the comparison each names."""
_NONE = type(None)


class ConfigError(ValueError):
    """A config value that its schema refuses.

    :param key: the value's dotted path in the config (``evaluation.freq``).
    :param problem: what is wrong with it, a phrase that follows the key.
    :param label: how the message introduces the key (``sweep config key``, ...).
    """

    def __init__(self, key: str, problem: str, label: str = "config key"):
        super().__init__(f"{label} {key!r}: {problem}")
        self.key, self.problem, self.label = key, problem, label


def setting(doc: str, default: Any = dataclasses.MISSING, *, factory: Callable | Any = dataclasses.MISSING,
            what: str | None = None, check: Callable[[Any], Any] | None = None, gt: float | None = None,
            ge: float | None = None, le: float | None = None, lt: float | None = None):
    """A schema field.

    :param doc: what the key sets, and why; units named.
    :param default: its value when the key is absent (none and no ``factory``: required).
    :param factory: makes the default (for mutable and nested blocks).
    :param what: how messages describe a valid value, in place of the annotation's words.
    :param check: ``check(value) -> value``, used instead of the annotation: converts and
        checks a value, raising ``ValueError(problem)`` (or a :class:`ConfigError`).
    :param gt, ge, le, lt: bounds on a number (``>``, ``>=``, ``<=``, ``<``).
    """
    bounds = {name: bound for name, bound in (("gt", gt), ("ge", ge), ("le", le), ("lt", lt))
              if bound is not None}
    metadata = {"doc": doc, "what": what, "check": check, "bounds": bounds}
    return dataclasses.field(default=default, default_factory=factory, metadata=metadata)


def field_docs(schema: type) -> dict[str, str]:
    """``{field: doc}`` of a schema, every field (an empty doc where one has none)."""
    return {f.name: f.metadata.get("doc", "") for f in dataclasses.fields(schema)}


def yaml_number_hint(value: Any) -> str:
    """What a string that reads as a number was meant to be: YAML 1.1 (PyYAML) reads
    ``2e3`` and ``3e-4`` as strings, and only ``2.0e3`` and ``3.0e-4`` as numbers."""
    if not isinstance(value, str):
        return ""
    try:
        number = float(value)
    except ValueError:
        return ""
    if not math.isfinite(number):
        return ""
    meant = int(number) if number.is_integer() else number
    return (f" (YAML reads {value} as a string: did you mean {meant}? A YAML number needs a dot"
            " and a signed exponent: 2.0e+3, 3.0e-4)")


def read_yaml(path: str | os.PathLike, what: str) -> Any:
    """The YAML document at ``path``; ``ValueError`` saying ``what`` is missing or malformed."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{what} {str(path)!r} does not exist")
    try:
        return yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise ValueError(f"{what} {str(path)!r} is not valid YAML: {exc}") from None


# ---- a mapping as a schema -------------------------------------------------------------------
def from_mapping(schema: type, data: Any, path: str = "", root: str = ""):
    """``schema`` built from ``data``, every key and value checked.

    :param path: the dotted path of ``data`` in the config (keys are named from it).
    :param root: the name of the top-level mapping where ``path`` is empty (the
        unknown-key messages name its keys ``root.key``).
    :raises ConfigError: naming the first bad key.
    """
    block = path or root or "the top level"
    fields = dataclasses.fields(schema)
    names = [f.name for f in fields]
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(block, f"must be a mapping with keys {names}, got {data!r}")
    unknown = [key for key in data if key not in names]
    if unknown:
        raise ConfigError(_join(path or root, unknown[0]),
                          f"is unknown (unknown key(s) {unknown} in {block}; valid keys are {names})")
    hints, values = _hints(schema), {}
    for f in fields:
        key = _join(path, f.name)
        if data.get(f.name) is None and f.default_factory is not dataclasses.MISSING:
            continue  # an absent or null block: its default
        if f.name in data:
            values[f.name] = _value(f, hints[f.name], data[f.name], key)
        elif f.default is dataclasses.MISSING:
            raise ConfigError(key, f"is required ({block} has no {f.name!r})")
    return schema(**values)


def _join(path: str, key: Any) -> str:
    return f"{path}.{key}" if path else str(key)


@functools.cache
def _hints(schema: type) -> dict[str, Any]:
    return typing.get_type_hints(schema)


def _value(f: dataclasses.Field, tp: Any, value: Any, key: str) -> Any:
    """One field's value, converted by its check or its annotation and bounds."""
    options = typing.get_args(tp) if typing.get_origin(tp) in (typing.Union, types.UnionType) else (tp,)
    if value is None and _NONE in options:
        return None
    meta = f.metadata
    if meta.get("check") is not None:
        try:
            return meta["check"](value)
        except ConfigError:
            raise
        except ValueError as exc:
            raise ConfigError(key, str(exc)) from None
    bounds = meta.get("bounds", {})
    for option in options:
        if dataclasses.is_dataclass(option) and isinstance(value, Mapping):
            return from_mapping(option, value, key)
        converted = _as(option, value)
        if converted is not _REFUSED and all(_holds(converted, b, bound) for b, bound in bounds.items()):
            return converted
    what = meta.get("what") or " or ".join(_words(option, bounds) for option in options)
    hint = yaml_number_hint(value) if int in options or float in options else ""
    raise ConfigError(key, f"must be {what}, got {value!r}{hint}")


_REFUSED = object()


def _as(tp: Any, value: Any) -> Any:
    """``value`` as type ``tp`` (an integral float counts as an int), or ``_REFUSED``."""
    number = isinstance(value, numbers.Real) and not isinstance(value, bool)
    if tp is Any:
        return value
    if tp is bool:
        return value if isinstance(value, bool) else _REFUSED
    if tp is int:
        integral = isinstance(value, numbers.Integral) or number and float(value).is_integer()
        return int(value) if number and integral else _REFUSED
    if tp is float:
        return float(value) if number and math.isfinite(value) else _REFUSED
    if tp is str:
        return value if isinstance(value, str) else _REFUSED
    if tp is dict:
        return dict(value) if isinstance(value, Mapping) else _REFUSED
    if tp is list:
        return list(value) if isinstance(value, list) else _REFUSED
    if typing.get_origin(tp) is Literal:
        return value if value in typing.get_args(tp) else _REFUSED
    return _REFUSED


def _holds(value: Any, name: str, bound: float) -> bool:
    return {"gt": value > bound, "ge": value >= bound, "le": value <= bound, "lt": value < bound}[name]


def _words(tp: Any, bounds: Mapping[str, float]) -> str:
    """How a message describes a value of type ``tp`` within ``bounds``."""
    limits = " and ".join(f"{op} {bounds[name]}" for name, op in _BOUNDS if name in bounds)
    if tp is int and bounds in ({"ge": 1}, {"gt": 0}):
        return "a positive integer"
    if tp is int and bounds == {"ge": 0}:
        return "a non-negative integer"
    if tp in (int, float):
        return " ".join(filter(None, ["an integer" if tp is int else "a finite number", limits]))
    if typing.get_origin(tp) is Literal:
        choices = list(typing.get_args(tp))
        return repr(choices[0]) if len(choices) == 1 else f"one of {choices}"
    if dataclasses.is_dataclass(tp):
        return f"a mapping with keys {[f.name for f in dataclasses.fields(tp)]}"
    named = {bool: "true or false", str: "a string", dict: "a mapping", list: "a list", _NONE: "null"}
    return named.get(tp, getattr(tp, "__name__", str(tp)))
