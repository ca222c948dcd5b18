"""The comparison's result: a row per controller, with the tables, summary, report and files of
``leap-opt compare-controllers``."""

from __future__ import annotations

import math
from collections.abc import Hashable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from ...embedded.rows import COMPARABLE
from ...engines.integration import Integration
from ...io import RunFolder, chosen_frame
from ...hoppers.leap.model import Model
from ...status import Status, status_text
from .metrics import METRICS, DropRun, RunMetrics
from .problem import ComparisonProblem, mismatch_changes
if TYPE_CHECKING:  # pandas is imported where it is used
    import pandas as pd


@dataclass(frozen=True)
class ControllerComparison:
    """One controller's row of the comparison.

    Attributes
    ----------
    name : str
        A controller of the registry (:data:`~leap_opt.control.registry.CONTROLLERS`).
    status : Status
        ``ok``; ``no flight`` for a nominal run without a steady hop (the controller stops
        the hopper: its numbers are what the run gave); ``failed`` for a design or a nominal
        run that failed, ``infeasible`` for a requested height out of reach (then there are
        no numbers).
    message : str
        Why, for a status other than ``ok``.
    nominal : RunMetrics or None
        The nominal run.
    robustness : dict of str to float
        Steady height [m] per mismatch (``m1-20%``, ``m1+20%``, ``b-20%``, ...), NaN for a run
        that failed.
    recovery_hops : int or None
        Hops after the drop until the apex is, and stays, within the tolerance of the nominal
        steady height; None if it does not within the run.
    recovery : DropRun or None
        The apexes after the drop.
    design : dict
        What the design produced that a person would check (gains, poles, voltages).
    notes : dict of str to str
        Runs that failed, by case name, with the reason.
    wall_time_s : float
        Design and simulations, summed over processes [s].
    tolerances : tuple of float or None
        The (rtol, atol) its runs integrated to (the registry's ``tolerances`` where the
        problem leaves them unset).
    """

    name: str
    status: Status
    message: str = ""
    nominal: RunMetrics | None = None
    robustness: dict[str, float] = field(default_factory=dict)
    recovery_hops: int | None = None
    recovery: DropRun | None = None
    design: dict[str, Any] = field(default_factory=dict)
    notes: dict[str, str] = field(default_factory=dict)
    wall_time_s: float = 0.0
    tolerances: tuple[float, float] | None = None

    @property
    def label(self) -> str:
        """Its name in tables (an export's row: ``servo-bang-bang (C, fixed-point)``)."""
        return COMPARABLE[self.name].label


@dataclass(frozen=True)
class Comparison:
    """The comparison of :func:`~leap_opt.studies.comparison.runs.compare_controllers`: the rows in
    the problem's order, the names of the mismatch cases
    (:func:`~leap_opt.studies.comparison.problem.mismatch_cases`) in the order of every row's
    ``robustness``, and how the runs integrated (engine and tolerances resolved)."""

    problem: ComparisonProblem
    model: Model
    rows: list[ControllerComparison]
    cases: list[str]
    wall_time_s: float
    workers: int
    integration: Integration

    @property
    def failures(self) -> list[ControllerComparison]:
        """The controllers without a result (``infeasible`` or ``failed``)."""
        return [row for row in self.rows if not row.status.has_result]

    def controller_columns(self) -> dict[str, list[Any]]:
        """Columns of ``comparison.csv``: one row per controller, its status and message, the
        nominal run's :data:`~leap_opt.studies.comparison.metrics.METRICS`, the hops to recover
        after the drop, and the steady height with each mismatch as ``height_m_<case>`` columns."""
        columns: dict[str, list[Any]] = {"controller": [], "status": [], "message": []}
        columns.update({m: [] for m in METRICS})
        columns["recovery_hops"] = []
        columns.update({f"height_m_{case}": [] for case in self.cases})
        for row in self.rows:
            columns["controller"].append(row.name)
            columns["status"].append(row.status)
            columns["message"].append(row.message)
            for m in METRICS:
                columns[m].append(getattr(row.nominal, m) if row.nominal else math.nan)
            columns["recovery_hops"].append(math.nan if row.recovery_hops is None
                                            else row.recovery_hops)
            for case in self.cases:
                columns[f"height_m_{case}"].append(row.robustness.get(case, math.nan))
        return columns

    def robustness_columns(self) -> dict[str, list[Any]]:
        """The mismatch runs in long form: ``controller``, ``case`` (``nominal`` and
        :attr:`cases`), the changed field and its factor, and the steady ``height_m``."""
        columns: dict[str, list[Any]] = {"controller": [], "case": [], "field": [],
                                         "factor": [], "height_m": []}
        changes = {"nominal": ("", 1.0), **mismatch_changes(self.problem.mismatch)}
        for row in self.rows:
            heights = {"nominal": row.nominal.height_m if row.nominal else math.nan,
                       **row.robustness}
            for case in ("nominal", *self.cases):
                path, factor = changes[case]
                columns["controller"].append(row.name)
                columns["case"].append(case)
                columns["field"].append(path)
                columns["factor"].append(factor)
                columns["height_m"].append(heights.get(case, math.nan))
        return columns

    def apex_columns(self) -> dict[str, list[Hashable]]:
        """Columns of ``apex_heights.csv``: every apex of the nominal runs (time from the
        start) and after the drops (time from the lift), one row each."""
        columns: dict[str, list[Hashable]] = {"controller": [], "run": [], "time_s": [],
                                              "height_m": []}
        for row in self.rows:
            runs = []
            if row.nominal is not None:
                runs.append(("nominal", row.nominal.apex_times_s, row.nominal.apex_heights_m))
            if row.recovery is not None:
                runs.append(("after drop", row.recovery.times_s, row.recovery.heights_m))
            for run, times, heights in runs:
                columns["controller"] += [row.name] * times.size
                columns["run"] += [run] * times.size
                columns["time_s"] += times.tolist()
                columns["height_m"] += heights.tolist()
        return columns

    def to_pandas(self, table: str = "controllers") -> pd.DataFrame:
        """A table as a DataFrame: ``controllers`` (:meth:`controller_columns`),
        ``robustness`` (:meth:`robustness_columns`, long) or ``apexes``
        (:meth:`apex_columns`)."""
        tables = {"controllers": self.controller_columns,
                  "robustness": self.robustness_columns, "apexes": self.apex_columns}
        return chosen_frame(tables, table)

    def summary(self) -> dict[str, Any]:
        """What ``compare-controllers --json`` prints (and the manifest records)."""
        controllers = []
        for row in self.rows:
            n = row.nominal
            entry: dict[str, Any] = {"name": row.name, "status": row.status,
                                     "message": row.message}
            for key in METRICS:
                entry[key] = getattr(n, key) if n is not None else math.nan
            entry["robustness"] = {
                "heights_m": {case: row.robustness.get(case, math.nan) for case in self.cases},
                "recovery_hops": row.recovery_hops}
            entry["design"], entry["notes"] = row.design, row.notes
            entry["tolerances"] = list(row.tolerances) if row.tolerances else None
            controllers.append(entry)
        return {"controllers": controllers, "wall_time_s": self.wall_time_s,
                "workers": self.workers}

    def report(self) -> str:
        """The human summary ``compare-controllers`` prints: the nominal table, the heights
        with the model mismatched, and the apex regulator's and servo's design figures."""
        problem, model = self.problem, self.model
        w = max([17, *(len(row.label) for row in self.rows)])  # the names' column
        lines = [f"{problem.name}: {model.label}; k = {model.spring.stiffness_N_m:g} N/m, b = "
                 f"{model.damping_N_s_m:.3g} N s/m; {problem.duration_s:g}-s runs, sampled "
                 f"loops at {problem.sample_rate_hz:g} Hz; {self.wall_time_s:.1f} s on "
                 f"{self.workers} workers",
                 f"  {'controller':{w + 2}}height  period  energy  copper  work   eff.   peak"
                 "    rms  force err  recovery",
                 f"  {'':{w + 4}}[mm]     [s]  [J/hop] [J/hop] [J/hop] [%]    [A]    "
                 "[A]  [N]        [hops]"]
        for row in self.rows:
            n = row.nominal
            if n is None:
                lines.append(f"  {row.label:{w}}  {status_text(row.status, row.message)}")
                continue
            hops = "never" if row.recovery_hops is None else str(row.recovery_hops)
            error = (f"{n.force_tracking_error_N:9.2f}" if math.isfinite(
                n.force_tracking_error_N) else f"{'-':>9}")
            lines.append(f"  {row.label:{w}} {1000 * n.height_m:7.2f} {n.period_s:7.3f} "
                         f"{n.energy_per_hop_J:7.2f} {n.copper_loss_per_hop_J:7.2f} "
                         f"{n.mechanical_work_per_hop_J:6.2f} {100 * n.efficiency:5.1f} "
                         f"{n.peak_current_A:6.2f} {n.rms_current_A:6.2f}  {error}  {hops:>8}")
            if row.status != Status.OK:
                lines.append(f"  {'':{w}}  {status_text(row.status, row.message)}")
        own = self.integration.rtol, self.integration.atol
        lines += [f"  {row.label} runs at rtol {row.tolerances[0]:g}, atol {row.tolerances[1]:g}"
                  for row in self.rows if row.tolerances and row.tolerances != own]
        phased = [row for row in self.rows if row.nominal is not None and row.nominal.phases > 1]
        if phased:
            lines.append(f"  sampled loops: the means over {problem.sample_phases} sample phases; "
                         "one run (as with the model mismatched) may be anywhere in their range:")
            lines.append("    " + ", ".join(f"{row.label} {1000 * row.nominal.height_min_m:.2f} "
                                            f"to {1000 * row.nominal.height_max_m:.2f} mm"
                                            for row in phased))
        if any(row.robustness for row in self.rows):
            lines.append("  steady height [mm] with the model mismatched (each controller keeps "
                         "its nominal design):")
            lines.append(f"  {'controller':{w + 1}}" + "".join(f"{case:>9}"
                                                               for case in self.cases))
            lines += [f"  {row.label:{w}} " + "".join(f"{1000 * row.robustness[case]:9.2f}"
                                                    for case in self.cases)
                      for row in self.rows if row.robustness]
        for row in self.rows:
            d = row.design
            if row.name == "apex-regulator" and d:
                lines.append(f"  apex regulator: asked for {1000 * d['requested_height_m']:.2f} "
                             f"mm, nominal voltage {d['nominal_voltage_V']:.2f} V")
            elif row.name == "servo-bang-bang" and d:
                period_ms = 1000 / d["sample_rate_hz"]
                steps = {k: f"{v * period_ms:g} ms"
                         for k, v in d["step_samples_within_2pct"].items()}
                lines.append(
                    f"  current servo at {d['sample_rate_hz']:g} Hz: closed-loop poles "
                    f"{', '.join(f'{p:.3f}' for p in d['poles'])} (coil {d['coil_pole']:.3f}); "
                    f"a 2.5-N force step within 2 % after {steps['nominal']} ({steps['R+20%']} "
                    f"with R +20 %, {steps['emf_disturbance_1V']} with an unmeasured 1-V "
                    "back-EMF)")
            elif "variant" in d:
                ops = ", ".join(f"{n} {kind.replace('_', ' ')}"
                                for kind, n in d["operations_per_step"].items() if n)
                bound = d.get("command_error_bound_V")
                lines.append(
                    f"  {row.label}: {ops} a step; state {d['state_bytes']} bytes, constants "
                    f"{d['constant_bytes']} bytes" + ("" if bound is None else
                    f"; the command within {bound['per_run']:.2g} V"
                    + "".join(f" + {v:.2g} V a{'n' if k == 'per_apex' else ''} {k[4:]}"
                              for k, v in bound.items() if k != "per_run" and v)
                    + " of the Python law's"))
        return "\n".join(lines)

    def write(self, folder: RunFolder) -> None:
        """``comparison.csv``, ``robustness.csv``, ``apex_heights.csv`` and ``comparison.png``
        into a run folder."""
        from ...viz.plots import plot_comparison
        folder.write_csv("comparison.csv", self.controller_columns())
        folder.write_csv("robustness.csv", self.robustness_columns())
        folder.write_csv("apex_heights.csv", self.apex_columns())
        plot_comparison(self, folder.file("comparison.png"))

    def __repr__(self) -> str:
        return (f"Comparison({self.problem.name!r}, {len(self.rows)} controllers, "
                f"{len(self.failures)} without a result, {self.wall_time_s:.1f} s)")

