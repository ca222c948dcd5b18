"""A co-design's results: the best design of each damping ratio and how flat it is, with the
tables, summaries and files of ``leap-opt codesign``."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, overload

from ...engines.integration import Integration
from ...io import RunFolder, chosen_frame
from ...hoppers.leap.model import Model, split_unit
from ...status import ORBIT_OUTCOMES, Status, status_text
from .problem import CodesignProblem
if TYPE_CHECKING:  # pandas is imported where it is used
    import pandas as pd


@dataclass(frozen=True)
class CodesignResult:
    """The best design for one damping ratio, with how it was found and how flat it is.

    Attributes
    ----------
    design : dict of str to float
        The optimum, by model path.
    height_m, energy_per_hop_J : float
        Steady apex height [m] and electrical energy per hop [J] there.
    status : Status
        ``optimal``; ``infeasible`` (energy objective: the height cannot be reached; the
        message says the highest one); ``not converged`` (the message is the optimiser's);
        ``not a stable orbit`` (the optimum's hop is no stable orbit of one hop or two: its
        height is the simulation average; the message says whether the orbit was unstable or
        did not converge, :data:`~leap_opt.analysis.orbit.ORBIT_OUTCOMES`); or ``failed`` (the
        message says why).
    message : str
        For people: what the status means here (for the joint design also its replay).
    gradient : dict of str to float
        d(height)/d(variable) at the optimum [m per unit].
    curvature : float
        Second difference of the height in the first variable at the optimum [m per unit^2],
        over five tolerances; with ``slopes`` (left and right difference quotients) it tells a
        smooth peak from a kink. NaN at a bound.
    flat_range : tuple of float
        The range of the first variable, others held, where the height is within 5 % of the
        optimum's.
    evaluations : int
        Orbits solved.
    points : list of (values, height, status)
        Every evaluated design: its values, height, and its orbit's status (``stable``, else
        the height is a simulation average: ``unstable``, ``not converged`` or ``no
        flight``).
    """

    damping_ratio: float
    controller: str
    design: dict[str, float]
    height_m: float
    energy_per_hop_J: float
    status: Status
    message: str
    gradient: dict[str, float]
    curvature: float
    slopes: tuple[float, float]
    flat_range: tuple[float, float]
    evaluations: int
    wall_time_s: float
    points: list[tuple[tuple[float, ...], float, bool]]

    def __repr__(self) -> str:
        design = ", ".join(f"{path}={value:.6g}" for path, value in self.design.items())
        return (f"CodesignResult(damping_ratio={self.damping_ratio:g}, {self.controller}, "
                f"{design}, height {1000 * self.height_m:.2f} mm, {self.status}, "
                f"{self.evaluations} evaluations)")



@dataclass(frozen=True, repr=False)
class Codesign(Sequence[CodesignResult]):
    """A co-design's results, one :class:`CodesignResult` per damping ratio (two with the
    ``optimal`` controller: the bang-bang design, then the joint one); a sequence of them,
    with the tables, summaries and files of ``leap-opt codesign``.

    Attributes
    ----------
    problem : CodesignProblem
        What was designed.
    model : Model
        The model designed on (its damping set by each result's ratio).
    results : list of CodesignResult
        In the order of the problem's damping ratios.
    integration : Integration
        How the orbits integrated (engine and tolerances resolved).
    wall_time_s : float
        Wall time of the whole co-design [s].
    """

    problem: CodesignProblem
    model: Model
    results: list[CodesignResult]
    integration: Integration
    wall_time_s: float

    @overload
    def __getitem__(self, index: int) -> CodesignResult: ...
    @overload
    def __getitem__(self, index: slice) -> list[CodesignResult]: ...
    def __getitem__(self, index: int | slice) -> CodesignResult | list[CodesignResult]:
        return self.results[index]

    def __len__(self) -> int:
        return len(self.results)

    @property
    def paths(self) -> list[str]:
        """The design variables' model paths."""
        return [v.path for v in self.problem.design]

    @property
    def failures(self) -> list[CodesignResult]:
        """The results without a design (``infeasible`` or ``failed``)."""
        return [r for r in self.results if not r.status.has_result]

    def rows(self) -> dict[str, list[Any]]:
        """Columns of ``codesign.csv``, one row per result: damping ratio, law, the design by
        path, height [m], energy per hop [J], status and message, work, the height's gradient
        by path, curvature, one-sided slopes and the range within 5 % of the optimum.

        Every name carries its unit: for ``spring.stiffness_N_m`` the gradient is
        ``dheight_d_spring.stiffness_m_per_N_m``, the curvature (in the first variable)
        ``curvature_m_per_N_m_squared``, the slopes ``left_slope_m_per_N_m`` and
        ``right_slope_m_per_N_m``, the range ``flat_min_spring.stiffness_N_m`` and
        ``flat_max_spring.stiffness_N_m``; a variable without a unit leaves ``_per_...`` out.
        """
        results, paths = self.results, self.paths

        def per(path: str, power: str = "") -> str:  # height [m] per unit of the variable
            unit = split_unit(path)[1]
            return f"_m_per_{unit}{power}" if unit else "_m"

        first = paths[0]
        columns: dict[str, list[Any]] = {"damping_ratio": [r.damping_ratio for r in results],
                                         "controller": [r.controller for r in results]}
        columns.update({p: [r.design[p] for r in results] for p in paths})
        for name in ("height_m", "energy_per_hop_J", "status", "message", "evaluations",
                     "wall_time_s"):
            columns[name] = [getattr(r, name) for r in results]
        columns.update({f"dheight_d_{split_unit(p)[0]}{per(p)}":
                        [r.gradient.get(p, math.nan) for r in results] for p in paths})
        columns.update({
            f"curvature{per(first, '_squared')}": [r.curvature for r in results],
            f"left_slope{per(first)}": [r.slopes[0] for r in results],
            f"right_slope{per(first)}": [r.slopes[1] for r in results],
            f"flat_min_{first}": [r.flat_range[0] for r in results],
            f"flat_max_{first}": [r.flat_range[1] for r in results]})
        return columns

    def point_rows(self) -> dict[str, list[Any]]:
        """Columns of ``codesign_points.csv``, one row per evaluated design: damping ratio,
        the design by path, height [m] and its orbit's outcome (``stable orbit``, ``unstable
        orbit``, ``orbit not converged``, ``no flight``:
        :data:`~leap_opt.analysis.orbit.ORBIT_OUTCOMES`; all but the first a simulation average)."""
        points = [(r.damping_ratio, *point) for r in self.results for point in r.points]
        return {"damping_ratio": [z for z, _, _, _ in points],
                **{p: [v[i] for _, v, _, _ in points] for i, p in enumerate(self.paths)},
                "height_m": [h for _, _, h, _ in points],
                "orbit": [ORBIT_OUTCOMES[status] for _, _, _, status in points]}

    def to_pandas(self, table: str = "results") -> pd.DataFrame:
        """A table as a DataFrame: ``results`` (:meth:`rows`) or ``points``
        (:meth:`point_rows`, every design evaluated)."""
        tables = {"results": self.rows, "points": self.point_rows}
        return chosen_frame(tables, table)

    def summary(self) -> dict[str, Any]:
        """What ``codesign --json`` prints: every result and the wall time."""
        return {"results": [{
            "damping_ratio": r.damping_ratio, "controller": r.controller, "design": r.design,
            "height_m": r.height_m, "energy_per_hop_J": r.energy_per_hop_J, "status": r.status,
            "message": r.message, "evaluations": r.evaluations, "wall_time_s": r.wall_time_s,
            "gradient": r.gradient, "curvature": r.curvature, "slopes": r.slopes,
            "flat_range": r.flat_range} for r in self.results],
            "wall_time_s": self.wall_time_s}

    def report(self) -> str:
        """The human summary ``codesign`` prints: one line per result, each design variable
        to its tolerance, heights in mm."""
        from ...viz.plots import field_value_text
        problem, paths = self.problem, self.paths
        laws = ("bang-bang and optimal (joint) laws" if problem.controller == "optimal"
                else f"{problem.controller} law")
        tolerance = {v.path: v.tolerance for v in problem.design}

        def text(path: str, value: float) -> str:
            return field_value_text(path, value, tolerance=tolerance[path], plain=True)

        width = max(16, *(len(p) for p in paths))
        lines = [f"{problem.name}: {self.model.label}, objective {problem.objective}, {laws}, "
                 f"{len(problem.damping_ratios)} damping "
                 f"ratio{'s' if len(problem.damping_ratios) != 1 else ''} in "
                 f"{self.wall_time_s:.1f} s",
                 "  damping  law        " + "  ".join(f"{p:>{width}}" for p in paths)
                 + "  height [mm]      within 5 % of best   evals  status"]
        for r in self.results:
            values = "  ".join(f"{text(p, r.design[p]):>{width}}" for p in paths)
            flat = (f"{text(paths[0], r.flat_range[0])} .. {text(paths[0], r.flat_range[1])}"
                    if all(map(math.isfinite, r.flat_range)) else "")
            lines.append(f"  {r.damping_ratio:7.2f}  {r.controller:9}  {values}  "
                         f"{1000 * r.height_m:11.2f}  {flat:>22}  {r.evaluations:6d}  "
                         f"{status_text(r.status, r.message)}")
        return "\n".join(lines)

    def write(self, folder: RunFolder) -> None:
        """``codesign.csv``, ``codesign_points.csv`` and ``codesign.png`` into a run
        folder."""
        from ...viz.plots import plot_codesign
        folder.write_csv("codesign.csv", self.rows())
        folder.write_csv("codesign_points.csv", self.point_rows())
        plot_codesign(self, folder.file("codesign.png"))

    def __repr__(self) -> str:
        return (f"Codesign({self.problem.name!r}, {len(self)} results, "
                f"{len(self.failures)} without a design, {self.wall_time_s:.1f} s)")

