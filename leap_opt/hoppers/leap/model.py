"""The LEAP hopper's parameters: the model file schema (``models/*.yaml``) as typed objects.

SI units throughout; every name carries its unit. The schema is a contract: fields may be added,
none renamed. :func:`load_model` reads and validates a file, with ``--set`` style overrides.
The symbolic equations built from these parameters live in :mod:`leap_opt.hoppers.leap.dynamics`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import Any, Protocol, Sequence

from ...errors import InputError
from ...core.hopper import MIN_HOP_CLEARANCE_M, file_key, kind_from_file
from ...io import read_yaml, shipped_file
from ...schema import INTERNAL, Config, apply_overrides, build, check, field_type, to_dict

#: The model used when none is named: Table I of the paper with an assumed bell-shaped Kf(q2).
DEFAULT_MODEL = shipped_file("models", "leap_table1.yaml")
#: The two ways to give the spring's damping (setting one removes the other).
DAMPING_FIELDS = ("spring.damping_ratio", "spring.damping_N_s_m")
#: Units of the model fields by the suffix of their names (longest first), with their symbols
#: in matplotlib's mathtext.
UNIT_SUFFIXES = (("_N_s_m", "N s/m"), ("_V_s_m", "V s/m"), ("_m_s2", "m/s$^2$"),
                 ("_N_m", "N/m"), ("_N_A", "N/A"), ("_m_s", "m/s"), ("_ohm", "$\\Omega$"),
                 ("_kg", "kg"), ("_V", "V"), ("_A", "A"), ("_H", "H"), ("_m", "m"),
                 ("_N", "N"))


def split_unit(path: str) -> tuple[str, str, str]:
    """A field's dotted path without its unit suffix, the suffix (no leading underscore) and
    the unit's symbol: ``spring.stiffness_N_m`` -> ``("spring.stiffness", "N_m", "N/m")``;
    ``(path, "", "-")`` for a field without a unit (a ratio)."""
    for suffix, symbol in UNIT_SUFFIXES:
        if path.endswith(suffix):
            return path[:-len(suffix)], suffix[1:], symbol
    return path, "", "-"


@dataclass(frozen=True)
class Spring(Config):
    """Compression spring in parallel with the coil.

    Exactly one of ``damping_ratio`` (b = ratio * 2 sqrt(k m1), the paper's definition) and
    ``damping_N_s_m`` is given.
    """

    stiffness_N_m: float = field(metadata=check(gt=0))
    rest_length_m: float = field(metadata=check(gt=0))
    damping_ratio: float | None = field(default=None, metadata=check(ge=0, one_of="damping"))
    damping_N_s_m: float | None = field(default=None, metadata=check(ge=0, one_of="damping"))

    def __post_init__(self) -> None:
        super().__post_init__()
        if (self.damping_ratio is None) == (self.damping_N_s_m is None):
            raise ValueError("damping_ratio: give exactly one of damping_ratio and damping_N_s_m")


@dataclass(frozen=True)
class Coil(Config):
    """Voice coil: series R-L circuit with back-EMF, force F = Kf(q2) I (eqs 1-2)."""

    resistance_ohm: float = field(metadata=check(gt=0))
    inductance_H: float = field(metadata=check(gt=0))
    force_constant_N_A: float = field(metadata=check(gt=0))
    force_constant_profile: tuple[float, ...] = field(metadata=check(gt=0, min_len=2))
    max_voltage_V: float = field(metadata=check(ge=0))
    back_emf_V_s_m: float | None = field(default=None, metadata=check(gt=0))


@dataclass(frozen=True)
class Stroke(Config):
    """Travel of the prismatic joint; hard stops at both ends use the ground contact law."""

    min_m: float
    max_m: float

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.max_m > self.min_m:
            raise ValueError(f"max_m: must be > min_m ({self.min_m:g}), got {self.max_m:g}")


@dataclass(frozen=True)
class Ground(Config):
    """Compliant ground, eq (5): F = -kg y (1 - y'/vmax) while y < 0 and y' < vmax."""

    stiffness_N_m: float = field(metadata=check(gt=0))
    max_relaxation_speed_m_s: float = field(metadata=check(gt=0))


@dataclass(frozen=True)
class Friction(Config):
    """Dry and viscous friction in the stroke's linear bearings and on the torso's rail.

    The stroke's friction force opposes the stroke rate q2': the breakaway (static) force where
    the stroke starts to slip, falling to the sliding (Coulomb) force as it slips faster than
    ``stribeck_speed_m_s``. The rail's force on the torso opposes q1': sliding plus viscous.
    Dry friction is regularised over ``slip_speed_m_s`` (a relative speed well below any
    hop's; see :mod:`leap_opt.hoppers.leap.dynamics` and docs/design.md). All forces default to 0
    (no friction); a breakaway of 0 means "equal to the sliding force".
    """

    stroke_breakaway_N: float = field(default=0.0, metadata=check(ge=0))
    stroke_sliding_N: float = field(default=0.0, metadata=check(ge=0))
    rail_sliding_N: float = field(default=0.0, metadata=check(ge=0))
    rail_viscous_N_s_m: float = field(default=0.0, metadata=check(ge=0))
    stribeck_speed_m_s: float = field(default=1e-3, metadata=check(gt=0))
    slip_speed_m_s: float = field(default=1e-5, metadata=check(gt=0))

    def __post_init__(self) -> None:
        super().__post_init__()
        if 0 < self.stroke_breakaway_N < self.stroke_sliding_N:
            raise ValueError(f"stroke_breakaway_N: must be 0 (equal to the sliding force) or "
                             f">= stroke_sliding_N ({self.stroke_sliding_N:g}), got "
                             f"{self.stroke_breakaway_N:g}")
        if self.slip_speed_m_s >= self.stribeck_speed_m_s:
            raise ValueError(f"slip_speed_m_s: must be < stribeck_speed_m_s "
                             f"({self.stribeck_speed_m_s:g}), got {self.slip_speed_m_s:g}")


@dataclass(frozen=True)
class ControllerSettings(Config):
    """Settings of the bang-bang law, eq (6)."""

    flight_threshold_m: float


@dataclass(frozen=True)
class InitialState(Config):
    """Initial torso height q1 and stroke q2; all velocities and the current start at zero."""

    torso_height_m: float
    stroke_m: float


@dataclass(frozen=True)
class Model(Config):
    """All parameters of one LEAP hopper (Table I of the paper and the model file)."""

    name: str
    torso_mass_kg: float = field(metadata=check(gt=0))
    foot_mass_kg: float = field(metadata=check(gt=0))
    gravity_m_s2: float = field(metadata=check(ge=0))
    spring: Spring
    coil: Coil
    stroke: Stroke
    ground: Ground
    controller: ControllerSettings
    initial: InitialState
    friction: Friction = field(default_factory=Friction)
    #: The least foot apex height of a hop [m]; a lift-off below it is a ground bounce, which
    #: no steady value averages (:mod:`leap_opt.analysis.steady`).
    min_hop_clearance_m: float = field(default=MIN_HOP_CLEARANCE_M, metadata=check(ge=0))
    #: The file it was read from, for people (:attr:`label`); not a model value.
    source: str = field(default="", compare=False, repr=False, metadata=INTERNAL)

    def __post_init__(self) -> None:
        super().__post_init__()
        lo, hi = self.stroke.min_m, self.stroke.max_m
        if not lo < self.controller.flight_threshold_m < hi:
            raise ValueError(f"controller.flight_threshold_m: must lie inside the stroke "
                             f"({lo:g}, {hi:g}), got {self.controller.flight_threshold_m:g}")
        if not lo <= self.initial.stroke_m <= hi:
            raise ValueError(f"initial.stroke_m: must lie within the stroke [{lo:g}, {hi:g}], "
                             f"got {self.initial.stroke_m:g}")
        foot = self.initial.torso_height_m - self.initial.stroke_m
        if foot < 0:
            raise ValueError(f"initial.torso_height_m: puts the foot {-foot:g} m below the "
                             f"ground (torso height must be >= stroke_m)")

    @property
    def damping_N_s_m(self) -> float:
        """Spring damping b [N s/m], from the ratio (b = ratio * 2 sqrt(k m1)) or as given."""
        if self.spring.damping_N_s_m is not None:
            return self.spring.damping_N_s_m
        return self.spring.damping_ratio * 2.0 * math.sqrt(self.spring.stiffness_N_m
                                                          * self.torso_mass_kg)

    def to_dict(self) -> dict[str, Any]:
        """The model in the file schema (what ``load_model`` reads), with the ``hopper:``
        key of a kind read from a model file (:mod:`leap_opt.core.hopper`)."""
        key = file_key(self)
        return to_dict(self) if key is None else {"hopper": key, **to_dict(self)}

    @property
    def label(self) -> str:
        """Its name, the file it came from and what differs from the shipped model of that
        name, for summaries and plot titles: an edited copy of Table I does not pass for it
        (:func:`model_differences`)."""
        differences = model_differences(self)
        shown = [f"{path} {_value_text(value)} (shipped {_value_text(shipped)})"
                 for path, value, shipped in differences[:3]]
        if len(differences) > 3:
            shown.append(f"{len(differences) - 3} more")
        details = [self.source] if self.source else []
        if shown:
            details.append("differs in " + ", ".join(shown))
        return f"{self.name} ({'; '.join(details)})" if details else self.name

    def with_spring(self, stiffness_N_m: float, damping_ratio: float) -> Model:
        """A copy with another spring stiffness [N/m] and damping ratio [-]."""
        spring = replace(self.spring, stiffness_N_m=stiffness_N_m, damping_ratio=damping_ratio,
                         damping_N_s_m=None)
        return replace(self, spring=spring)


def field_value(model: Model, path: str) -> Any:
    """The value of the model field at a dotted ``path`` (``spring.stiffness_N_m``)."""
    value: Any = model
    for name in path.split("."):
        value = getattr(value, name)
    return value


def check_number_field(path: str, source: str, where: str,
                       model_class: type = Model) -> None:
    """``InputError`` naming ``source`` and the problem entry ``where`` unless ``path`` is a
    number field of the model schema (``model_class``'s: what a study, a design or a fit can
    vary)."""
    try:
        kind = field_type(model_class, path, source)
    except InputError as exc:
        raise InputError(source, where, f"{path}: {exc.message}") from None
    if kind is not float:
        raise InputError(source, where, f"{path} is not a number field")


def with_fields(model: Model, values: dict[str, float]) -> Model:
    """``model`` with the fields at the given dotted paths set (validated like a model file
    of its kind)."""
    overrides = [f"{path}={float(value)!r}" for path, value in values.items()]
    cls = type(model)
    changed = model_from_dict(apply_overrides(cls, to_dict(model), overrides), model_class=cls)
    return _with_source(changed, getattr(model, "source", ""))


def _with_source(model: Model, source: str) -> Model:
    """``model`` knowing the file it came from, if its kind keeps that (a ``source`` field)."""
    return replace(model, source=source) if hasattr(model, "source") else model


@lru_cache(maxsize=1)
def shipped_models() -> dict[str, Model]:
    """The shipped model files (``models/*.yaml``) by their ``name``."""
    models = (load_model(path) for path in sorted(DEFAULT_MODEL.parent.glob("*.yaml")))
    return {model.name: model for model in models}


def model_differences(model: Model) -> list[tuple[str, Any, Any]]:
    """``(path, value, shipped value)`` of every field where ``model`` differs from the
    shipped model of the same name (none if no shipped model has its name)."""
    shipped = shipped_models().get(model.name)
    if shipped is None:
        return []
    mine, theirs = _flat(model.to_dict()), _flat(shipped.to_dict())
    return [(path, mine.get(path), theirs.get(path)) for path in dict.fromkeys([*mine, *theirs])
            if mine.get(path) != theirs.get(path)]


def _flat(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """A nested mapping as ``{dotted path: value}`` (lists kept whole)."""
    flat: dict[str, Any] = {}
    for key, value in data.items():
        path = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(_flat(value, path + "."))
        else:
            flat[path] = value
    return flat


def _value_text(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, list):
        return "[" + ", ".join(f"{v:.3g}" for v in value) + "]"
    return "none" if value is None else str(value)


def model_from_dict(data: dict[str, Any], source: str = "<model>",
                    overrides: Sequence[str] = (), model_class: type | None = None,
                    folder: Path | None = None) -> Model:
    """Validate a model given as a dictionary, after applying ``PATH=VALUE`` overrides.

    The model is of the kind its ``hopper:`` key names (:func:`leap_opt.core.hopper.kind_from_file`,
    found beside ``folder``, by default the working directory), else of ``model_class``, else
    the LEAP hopper's :class:`Model`. An error in an overridden field names ``--set`` as its
    source; any other error, once overrides are applied, names the file *with* the overrides
    (they may have caused it).
    """
    data = dict(data)
    key = data.pop("hopper", None)
    if key is not None:
        try:
            model_class = kind_from_file(str(key), folder or Path.cwd()).model_class
        except ValueError as exc:
            raise InputError(source, "hopper", str(exc)) from None
    model_class = model_class or Model
    data = apply_overrides(model_class, data, overrides)
    overridden = {item.partition("=")[0].strip() for item in overrides}
    try:
        return build(model_class, data, source, taken=("hopper",))
    except InputError as exc:
        if any(exc.field == p or exc.field.startswith((p + ".", p + "[")) for p in overridden):
            raise InputError("--set", exc.field, exc.message) from None
        if overrides:
            raise InputError(f"{source} with --set {' '.join(overrides)}", exc.field,
                             exc.message) from None
        raise


def load_model(path: str | Path | None = None, overrides: Sequence[str] = ()) -> Model:
    """Read, override and validate a model file.

    Parameters
    ----------
    path : str or Path, optional
        A model YAML file; the shipped default (``models/leap_table1.yaml``) when omitted. A
        file with a top-level ``hopper: module:NAME`` holds a model of that kind of hopper
        (:mod:`leap_opt.core.hopper`; the module is looked for beside the file first).
    overrides : sequence of str
        ``PATH=VALUE`` items such as ``spring.stiffness_N_m=600``; values are YAML.

    Raises
    ------
    InputError
        Naming the file (or ``--set``) and the field at fault.
    """
    given = path is not None
    path = Path(path) if given else DEFAULT_MODEL
    # name a file as a user in the repository would
    source = os.path.relpath(path) if path.resolve().is_relative_to(Path.cwd()) else str(path)
    model = model_from_dict(read_yaml(path), str(path) if given else source, overrides,
                            folder=path.resolve().parent)
    return _with_source(model, source)


class NamesModelFile(Protocol):
    """A problem (sweep, co-design, optimal hop, comparison, calibration) that may name a model
    file relative to itself (a :class:`~leap_opt.schema.ProblemFile`)."""

    model: str | None
    source: str

    def resolve(self, name: str | Path) -> Path: ...


def load_problem_model(problem: NamesModelFile, problem_path: str | Path | None = None,
                       path: str | Path | None = None, overrides: Sequence[str] = ()) -> Model:
    """The model a problem runs on: ``path`` if given, else the file the problem's ``model:``
    names (relative to the problem file: ``problem_path``, by default the file the problem was
    read from), else the shipped default; with ``overrides`` (:func:`load_model`)."""
    if path is None and problem.model is not None:
        if problem_path is not None:
            problem = replace(problem, source=str(problem_path))
        path = problem.resolve(problem.model)
    return load_model(path, overrides)
