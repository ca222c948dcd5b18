"""Typed, validated configuration objects built from plain dictionaries (parsed YAML).

A configuration class is a frozen dataclass deriving from :class:`Config`, whose fields carry
their constraint in the field metadata (``field(metadata=check(gt=0))``); the constraints are
checked whenever an object is made, in Python or from a file. :func:`build` turns a nested
dictionary into such an object, checking types, constraints and unknown keys, and raises
:class:`~leap_opt.errors.InputError` naming the source file and the dotted field path.
:func:`to_dict` is the inverse, so a resolved configuration can be written back in the same
schema.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import functools
import math
import os
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

from .errors import InputError
from .io import parse_yaml, read_yaml

T = TypeVar("T")


def check(
    *,
    gt: float | None = None,
    ge: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    min_len: int | None = None,
    choices: tuple[str, ...] | None = None,
    one_of: str | None = None,
) -> dict[str, Any]:
    """Field metadata describing a constraint on a number, a list of numbers or a string.

    Bounds apply to a number or to every element of a list; ``min_len`` to a list's length;
    ``choices`` to a string. Fields of one class sharing a ``one_of`` group are alternatives:
    an override of one of them (:func:`apply_overrides`) removes the others.
    """
    return {"gt": gt, "ge": ge, "le": le, "lt": lt, "min_len": min_len, "choices": choices,
            "one_of": one_of}


#: Field metadata of a field that is not part of the file schema (where an object came from,
#: say): files cannot set it and :func:`to_dict` leaves it out.
INTERNAL: dict[str, Any] = {"internal": True}


def schema_fields(cls: Any) -> list[dataclasses.Field]:
    """The fields of a configuration class (or object) that files have, in order."""
    return [f for f in dataclasses.fields(cls) if not f.metadata.get("internal")]


def _did_you_mean(name: str, options: typing.Iterable[str]) -> str:
    close = difflib.get_close_matches(name, list(options), n=1, cutoff=0.6)
    return f"; did you mean '{close[0]}'?" if close else ""


def _join(path: str, name: str) -> str:
    return f"{path}.{name}" if path else name


def _check_type_number(value: Any, source: str, path: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(source, path, f"must be a number, got {value!r}")
    return float(value)


_BOUNDS = (("gt", lambda a, b: a > b, ">"), ("ge", lambda a, b: a >= b, ">="),
           ("lt", lambda a, b: a < b, "<"), ("le", lambda a, b: a <= b, "<="))


def _check_constraints(value: Any, meta: Mapping[str, Any], name: str) -> None:
    """Raise ``ValueError("name: message")`` if ``value`` breaks its field's constraints."""
    if value is None:
        return
    if isinstance(value, tuple):
        min_len = meta.get("min_len")
        if min_len is not None and len(value) < min_len:
            raise ValueError(f"{name}: must have at least {min_len} entries, got {len(value)}")
        for i, item in enumerate(value):
            _check_constraints(item, meta, f"{name}[{i}]")
    elif isinstance(value, str):
        choices = meta.get("choices")
        if choices and value not in choices:
            raise ValueError(f"{name}: must be one of {', '.join(choices)}, got {value!r}"
                             + _did_you_mean(value, choices))
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        if not math.isfinite(value):
            raise ValueError(f"{name}: must be finite, got {value}")
        for key, ok, word in _BOUNDS:
            bound = meta.get(key)
            if bound is not None and not ok(value, bound):
                raise ValueError(f"{name}: must be {word} {bound:g}, got {value:g}")


class Config:
    """Base of the configuration dataclasses: field constraints hold for every object made.

    A subclass with cross-field checks calls ``super().__post_init__()`` first and raises
    ``ValueError("field: message")`` itself. A subclass may name one of its fields as its
    ``shorthand`` (a class attribute): a file may then give that field's value alone where the
    whole object is expected.
    """

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            _check_constraints(getattr(self, f.name), f.metadata, f.name)

    def to_dict(self) -> dict[str, Any]:
        """The object in the file schema (:func:`to_dict`): what its file would hold."""
        return to_dict(self)


@dataclasses.dataclass(frozen=True)
class ProblemFile(Config):
    """Base of the problem classes (sweep, co-design, optimal hop, comparison, calibration):
    a problem knows the file it was read from, and resolves the paths it names (its
    ``model``, a dataset's ``file``) against that file's folder, wherever it runs from.

    Attributes
    ----------
    source : str
        The file the problem was read from (:func:`read_config` sets it); empty for a problem
        made in Python, whose paths are relative to the current folder.
    """

    source: str = dataclasses.field(default="", kw_only=True, compare=False, repr=False,
                                    metadata=INTERNAL)

    def resolve(self, name: str | Path) -> Path:
        """The path ``name`` that the problem names, relative to its file's folder (as is, if
        absolute)."""
        return Path(os.path.normpath(Path(self.source).parent / name))


@functools.lru_cache(maxsize=None)
def _type_hints(cls: type) -> dict[str, Any]:
    """The resolved field types of a configuration class (resolving them is slow: models are
    built for every design an optimiser tries)."""
    return typing.get_type_hints(cls)


def _build_value(tp: Any, value: Any, meta: Mapping[str, Any], source: str, path: str) -> Any:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        return _build_value(args[0], value, meta, source, path)
    if dataclasses.is_dataclass(tp):
        shorthand = getattr(tp, "shorthand", None)
        if shorthand is not None and not isinstance(value, Mapping):
            value = {shorthand: value}  # ``integrator: idas`` for ``integrator: {method: idas}``
        return build(tp, value, source, path)
    if tp is float:
        return _check_type_number(value, source, path)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(source, path, f"must be a whole number, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise InputError(source, path, f"must be true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise InputError(source, path, f"must be a string, got {value!r}")
        return value
    if origin is tuple:
        (item_tp, _) = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise InputError(source, path, f"must be a list, got {value!r}")
        return tuple(_build_value(item_tp, v, meta, source, f"{path}[{i}]")
                     for i, v in enumerate(value))
    raise TypeError(f"unsupported field type {tp!r} at {path}")  # a programming error


def read_config(cls: type[T], path: str | Path | None, default: Path) -> tuple[T, Path]:
    """Read and validate a configuration file of class ``cls`` (``default`` when ``path`` is
    None); returns it with the path it was read from (also its ``source``, for a
    :class:`ProblemFile`)."""
    path = Path(path) if path is not None else default
    config = build(cls, read_yaml(path), str(path))
    if isinstance(config, ProblemFile):
        config = dataclasses.replace(config, source=str(path))
    return config, path


def build(cls: type[T], data: Any, source: str, path: str = "",
          taken: tuple[str, ...] = ()) -> T:
    """Build the configuration dataclass ``cls`` from a nested dictionary.

    Parameters
    ----------
    cls : type
        A dataclass whose fields may carry :func:`check` metadata.
    data : Mapping
        Parsed YAML.
    source : str
        The file (or ``--set``) named in error messages.
    path : str
        Dotted prefix of ``data`` inside the whole document.
    taken : tuple of str
        Keys the caller has already taken out of ``data`` (a model file's ``hopper``): offered,
        like the fields, to an unknown key close to one.

    Raises
    ------
    InputError
        On a missing or unknown key, a wrong type or a violated constraint.
    """
    if not isinstance(data, Mapping):
        raise InputError(source, path, f"must be a mapping of fields, got {data!r}")
    fields = {f.name: f for f in schema_fields(cls)}
    for key in data:
        if key not in fields:
            raise InputError(source, _join(path, str(key)),
                             "unknown field" + _did_you_mean(str(key), [*fields, *taken]))
    hints = _type_hints(cls)
    values = {}
    for name, f in fields.items():
        if name in data:
            values[name] = _build_value(hints[name], data[name], f.metadata, source,
                                        _join(path, name))
        elif f.default is not dataclasses.MISSING:
            values[name] = f.default
        elif f.default_factory is not dataclasses.MISSING:
            values[name] = f.default_factory()
        else:
            raise InputError(source, _join(path, name), "missing required field")
    try:
        return cls(**values)
    except ValueError as exc:  # Config.__post_init__ and cross-field checks: "field: message"
        field_path, _, message = str(exc).partition(": ")
        raise InputError(source, _join(path, field_path), message) from None


def to_dict(obj: Any) -> Any:
    """The plain-data form of a configuration object (the inverse of :func:`build`)."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in schema_fields(obj)}
    if isinstance(obj, tuple):
        return [to_dict(v) for v in obj]
    return obj


def field_type(cls: type, dotted: str, source: str) -> Any:
    """The declared type of the field at ``dotted`` inside ``cls``; ``InputError`` if none."""
    tp: Any = cls
    walked = ""
    for name in dotted.split("."):
        walked = _join(walked, name)
        if not (isinstance(tp, type) and dataclasses.is_dataclass(tp)):
            raise InputError(source, walked, "is not a field (its parent is a value)")
        names = [f.name for f in schema_fields(tp)]
        if name not in names:
            raise InputError(source, walked, "unknown field" + _did_you_mean(name, names))
        tp = _unwrap_optional(_type_hints(tp)[name])
    return tp


def check_field_value(cls: type, dotted: str, value: Any) -> None:
    """``ValueError("dotted: message")`` unless ``value`` meets the constraint that the field
    at ``dotted`` inside ``cls`` declares itself (its bounds; not checks across fields)."""
    *parents, leaf = dotted.split(".")
    owner = cls
    for name in parents:
        owner = _unwrap_optional(_type_hints(owner)[name])
    meta = next(f.metadata for f in dataclasses.fields(owner) if f.name == leaf)
    _check_constraints(value, meta, dotted)


def _unwrap_optional(tp: Any) -> Any:
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return next(a for a in typing.get_args(tp) if a is not type(None))
    return tp


def _parse_override(item: str, source: str) -> tuple[str, Any]:
    path, sep, text = item.partition("=")
    path = path.strip()
    if not sep or not path:
        raise InputError(source, item, "expected PATH=VALUE, e.g. spring.stiffness_N_m=600")
    try:
        value = parse_yaml(text)
    except yaml.YAMLError:
        raise InputError(source, path, f"cannot parse value {text!r}") from None
    return path, value


def apply_overrides(cls: type, raw: Mapping[str, Any], overrides: typing.Sequence[str],
                    source: str = "--set") -> dict[str, Any]:
    """Return a copy of ``raw`` with ``PATH=VALUE`` overrides applied.

    Every path must name a field of ``cls`` (checked against the schema, not against ``raw``);
    values are parsed as YAML (``600``, ``null``, ``[1, 0.9]``). The result still has to go
    through :func:`build`, which validates the values.
    """
    result = copy.deepcopy(dict(raw))
    for item in overrides:
        path, value = _parse_override(item, source)
        field_type(cls, path, source)
        *parents, leaf = path.split(".")
        node, owner = result, cls
        for name in parents:
            child = node.get(name)
            if not isinstance(child, dict):
                child = node[name] = {}
            node = child
            owner = _unwrap_optional(_type_hints(owner)[name])
        group = {f.name: f.metadata.get("one_of") for f in dataclasses.fields(owner)}
        if group.get(leaf):
            for other, g in group.items():
                if g == group[leaf] and other != leaf:
                    node.pop(other, None)
        node[leaf] = value
    return result
