"""A co-design's problem file: the design variables, damping ratios, objective and law, and the
check of its design against the model (see :mod:`leap_opt.studies.codesign`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ...errors import InputError
from ...engines.integration import Integration
from ...io import shipped_file
from ...hoppers.leap.model import DAMPING_FIELDS, Model, check_number_field, with_fields
from ...core.hopper import hopper_of
from ...optimal import require_transcription
from ...control.registry import CODESIGN_LAWS
from ...schema import Config, ProblemFile, check, read_config

OBJECTIVES = ("height", "energy")
#: Voltage laws a co-design can use (:data:`~leap_opt.control.registry.CODESIGN_LAWS`): the paper's
#: bang-bang law, or the optimal voltage profile (the design variables then join the
#: optimal-control problem, :mod:`leap_opt.optimal`).
CONTROLLERS = tuple(CODESIGN_LAWS)

#: The shipped default problem: the spring stiffness for 0, 5 and 10 % damping.
DEFAULT_PROBLEM = shipped_file("problems", "codesign.yaml")


@dataclass(frozen=True)
class DesignVariable(Config):
    """A model field to design, by its dotted path, within ``[min, max]``; the optimum is
    located to ``tolerance`` (same unit as the field)."""

    path: str
    min: float
    max: float
    tolerance: float = field(metadata=check(gt=0))

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.max > self.min:
            raise ValueError(f"max: must be > min ({self.min:g}), got {self.max:g}")


@dataclass(frozen=True)
class CodesignProblem(ProblemFile):
    """Design variables, damping ratios and objective of a co-design (see
    :mod:`leap_opt.studies.codesign`).

    ``integrator`` says how the orbits integrate (unset tolerances:
    :data:`~leap_opt.engines.integration.PRECISE_TOLERANCES`). ``model`` is a model file path
    relative to the problem file; ``--model`` overrides it.
    """

    name: str
    design: tuple[DesignVariable, ...] = field(metadata=check(min_len=1))
    damping_ratios: tuple[float, ...] = field(metadata=check(ge=0, min_len=1))
    objective: str = field(default="height", metadata=check(choices=OBJECTIVES))
    required_height_m: float | None = field(default=None, metadata=check(gt=0))
    controller: str = field(default="bang-bang", metadata=check(choices=CONTROLLERS))
    bracket_points: int = field(default=15, metadata=check(ge=3))
    integrator: Integration = field(default_factory=Integration)
    model: str | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.objective == "energy" and self.required_height_m is None:
            raise ValueError("required_height_m: the energy objective needs a required height")
        if self.integrator.method != "cvodes":
            raise ValueError("integrator.method: periodic orbits integrate with cvodes (forward "
                             f"sensitivities), not {self.integrator.method}")
        paths = [v.path for v in self.design]
        twice = sorted({p for p in paths if paths.count(p) > 1})
        if twice:
            raise ValueError(f"design: {', '.join(twice)} appears twice")


def load_codesign_problem(path: str | Path | None = None) -> tuple[CodesignProblem, Path]:
    """Read and validate a co-design problem file (the shipped one by default)."""
    return read_config(CodesignProblem, path, DEFAULT_PROBLEM)


def check_design(problem: CodesignProblem, model: Model, source: str) -> None:
    """Every design path names a number field of the model, and both bounds give a valid
    model; ``InputError`` naming ``source`` and the design entry otherwise."""
    designable = ()
    if problem.controller == "optimal":
        require_transcription(model)
        designable = hopper_of(model).optimal_hop.designable
    for i, variable in enumerate(problem.design):
        where = f"design[{i}]"
        if variable.path in DAMPING_FIELDS:
            raise InputError(source, f"{where}.path", "the damping is set by damping_ratios")
        check_number_field(variable.path, source, f"{where}.path", type(model))
        if problem.controller == "optimal" and variable.path not in designable:
            raise InputError(source, f"{where}.path", f"{variable.path} does not enter the "
                             f"optimal-control problem (it designs {', '.join(designable)})")
        for bound in ("min", "max"):
            try:
                with_fields(model, {variable.path: getattr(variable, bound)})
            except InputError as exc:
                raise InputError(source, f"{where}.{bound}",
                                 f"outside the valid range ({exc.field}: {exc.message})") from None

