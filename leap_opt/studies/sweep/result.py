"""A study's points and its result: the best of each slice, a sample's distribution, the
report, and the rows of ``sweep.csv`` (written, and read back to resume)."""

from __future__ import annotations

import collections
import itertools
import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ...engines.integration import Integration
from ...io import data_frame
from ...hoppers.leap.model import Model
from ...status import Status
from .problem import PERIOD_2_METHOD, SweepProblem

if TYPE_CHECKING:  # pandas is imported where it is used
    import pandas as pd

#: Quantiles reported of a sampled study's heights.
QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)


@dataclass(frozen=True)
class SweepPoint:
    """One point of a study: its field values (in the problem's ``fields`` order), steady hop
    and how it was found.

    Attributes
    ----------
    index : int
        Its place in the study.
    values : tuple of float
        The fields it sets.
    height_m : float
        Steady apex height (ground clearance) [m], the mean over a period-2 orbit's two hops;
        NaN if it failed.
    energy_per_hop_J, period_s : float
        Electrical energy per hop [J] and the hop period [s], means over the steady hops (NaN
        where unknown).
    floquet_multiplier : float
        The largest modulus of the orbit's Floquet multipliers, of its whole period (NaN for a
        simulation).
    status : Status
        ``ok`` or ``failed``.
    message : str
        Why it failed; for ``ok``, empty, or why an orbit point was simulated (the orbit
        solver's message: ``Newton stalled at ...``, say).
    method : str
        ``simulate``, ``orbit``, ``orbit (period 2)``, or for an orbit's fallback
        ``simulate (<outcome>)``: ``simulate (orbit not converged)``, ``simulate (unstable
        orbit)`` or ``simulate (no flight)`` (:data:`~leap_opt.analysis.orbit.ORBIT_OUTCOMES`).
    wall_time_s : float
        Time to compute it [s].
    """

    index: int
    values: tuple[float, ...]
    height_m: float
    energy_per_hop_J: float
    period_s: float
    floquet_multiplier: float
    status: Status
    message: str
    method: str
    wall_time_s: float

    @property
    def period_2(self) -> bool:
        """Whether its steady hop is a period-2 orbit
        (:data:`~leap_opt.studies.sweep.problem.PERIOD_2_METHOD`): a high and a low hop."""
        return self.method == PERIOD_2_METHOD


@dataclass(frozen=True)
class SweepResult:
    """Every point of a study in study order, how they were integrated (engine and
    tolerances resolved), and the best of each slice (:meth:`best`) or the distribution
    (:meth:`distribution`)."""

    problem: SweepProblem
    model: Model
    points: list[SweepPoint]
    wall_time_s: float
    workers: int
    integration: Integration

    def best(self) -> list[dict[str, float]]:
        """Along the first axis, the highest successful point of every combination of the
        other axes' values (per damping ratio for Fig. 4); none for samples."""
        if self.problem.samples is not None:
            return []
        fields = self.problem.fields
        rows = []
        for key, group in itertools.groupby(self.points, key=lambda p: p.values[1:]):
            ok = [p for p in group if p.status == Status.OK]
            if ok:
                top = max(ok, key=lambda p: p.height_m)
                rows.append({**dict(zip(fields[1:], key)), fields[0]: top.values[0],
                             "height_m": top.height_m})
        return rows

    def distribution(self) -> dict[str, Any]:
        """A sampled study's heights: how many succeeded, their mean, standard deviation and
        :data:`QUANTILES`, and the probability of reaching ``required_height_m`` (with a 95 %
        Wilson interval) if the problem names one."""
        heights = np.array([p.height_m for p in self.points if p.status == Status.OK])
        summary: dict[str, Any] = {"points": len(self.points), "ok": int(heights.size)}
        if heights.size:
            summary.update(mean_m=float(heights.mean()), std_m=float(heights.std(ddof=1))
                           if heights.size > 1 else math.nan,
                           quantiles_m={f"{q:g}": float(np.quantile(heights, q))
                                        for q in QUANTILES})
        required = self.problem.required_height_m
        if required is not None and heights.size:
            n, k = heights.size, int((heights >= required).sum())
            summary["required_height_m"] = required
            summary["probability"] = k / n
            from scipy.stats import binomtest
            interval = binomtest(k, n).proportion_ci(0.95, method="wilson")
            summary["probability_95"] = (interval.low, interval.high)
        return summary

    @property
    def failures(self) -> int:
        """Number of points that did not succeed."""
        return sum(p.status != Status.OK for p in self.points)

    def summary(self) -> dict[str, Any]:
        """What the manifest reports besides the points: failures, workers, wall time, and
        :meth:`best` for a grid or :meth:`distribution` for samples."""
        summary: dict[str, Any] = {"failures": self.failures, "workers": self.workers,
                                   "wall_time_s": self.wall_time_s}
        if self.problem.samples is not None:
            summary["distribution"] = self.distribution()
        else:
            summary["best"] = self.best()
        return summary

    def to_dict(self) -> dict[str, Any]:
        """What ``sweep --json`` prints: :meth:`summary` and every point (``point``, the
        fields by path, :data:`RESULT_COLUMNS`)."""
        table = sweep_rows(self.problem, self.points)
        points = [dict(zip(table, row)) for row in zip(*table.values())]
        return {**self.summary(), "points": points}

    def to_pandas(self) -> pd.DataFrame:
        """The table of ``sweep.csv`` as a DataFrame: one row per point."""
        return data_frame(sweep_rows(self.problem, self.points))

    def report(self) -> str:
        """The human summary ``sweep`` prints: the best of each slice, or the distribution
        (heights in mm)."""
        problem = self.problem
        lines = [f"{problem.name}: {self.model.label}, {len(self.points)} points on "
                 f"{self.workers} worker{'s' if self.workers != 1 else ''} in "
                 f"{self.wall_time_s:.1f} s ({self.failures} failed)"]
        if problem.method == "orbit":
            ok = [p.method for p in self.points if p.status == Status.OK]
            simulated = collections.Counter(m[len("simulate ("):-1] for m in ok
                                            if m.startswith("simulate ("))
            why = ", ".join(f"{n} {outcome}" for outcome, n in sorted(simulated.items()))
            lines.append(f"  {ok.count('orbit')} period-1 orbits, "
                         f"{ok.count(PERIOD_2_METHOD)} period-2 orbits, "
                         f"{sum(simulated.values())} points simulated"
                         + (f" ({why})" if why else ""))
        if problem.samples is not None:
            d = self.distribution()
            if d["ok"]:
                q = d["quantiles_m"]
                lines.append(f"  steady hop over {d['ok']} samples: mean {1000 * d['mean_m']:.2f}"
                             f" mm, std {1000 * d['std_m']:.2f} mm; 5 / 50 / 95 %: "
                             f"{1000 * q['0.05']:.2f} / {1000 * q['0.5']:.2f} / "
                             f"{1000 * q['0.95']:.2f} mm")
            if "probability" in d:
                low, high = d["probability_95"]
                lines.append(f"  P(height >= {1000 * d['required_height_m']:.2f} mm) = "
                             f"{d['probability']:.3f} (95 %: {low:.3f} .. {high:.3f})")
            return "\n".join(lines)
        first, rest = problem.fields[0], problem.fields[1:]
        lines.append(f"  best along {first}" + (f" per {', '.join(rest)}" if rest else "") + ":")
        for row in self.best():
            where = ", ".join(f"{path} = {row[path]:g}" for path in rest)
            lines.append(f"    {where + ': ' if where else ''}{first} = {row[first]:g}, "
                         f"height {1000 * row['height_m']:.2f} mm")
        return "\n".join(lines)

    def __repr__(self) -> str:
        return (f"SweepResult({self.problem.name!r}, {len(self.points)} points, "
                f"{self.failures} failed, {self.wall_time_s:.1f} s)")

    def column(self, name: str) -> np.ndarray:
        """One column of the table, in study order: a field by its path (``spring.damping_ratio``)
        or a result (``height_m``, ``status``, ... :data:`RESULT_COLUMNS`)."""
        if name in self.problem.fields:
            j = self.problem.fields.index(name)
            return np.array([p.values[j] for p in self.points])
        return np.array([getattr(p, name) for p in self.points])



#: Columns of ``sweep.csv`` after the fields (attributes of :class:`SweepPoint`).
RESULT_COLUMNS = ("height_m", "energy_per_hop_J", "period_s", "floquet_multiplier", "status",
                  "message", "method", "wall_time_s")


def sweep_rows(problem: SweepProblem, points: Iterable[SweepPoint]) -> dict[str, list[Any]]:
    """Columns of ``sweep.csv``: ``point`` (the index), the fields by path, then
    :data:`RESULT_COLUMNS`."""
    points = list(points)
    columns: dict[str, list[Any]] = {"point": [p.index for p in points]}
    for j, path in enumerate(problem.fields):
        columns[path] = [p.values[j] for p in points]
    for name in RESULT_COLUMNS:
        columns[name] = [getattr(p, name) for p in points]
    return columns


def points_from_rows(problem: SweepProblem, rows: Iterable[dict[str, str]]) -> list[SweepPoint]:
    """The points a ``sweep.csv`` holds (the inverse of :func:`sweep_rows`, for resuming)."""

    def number(text: str) -> float:
        return float(text) if text != "" else math.nan

    points = []
    for row in rows:
        values = tuple(number(row[path]) for path in problem.fields)
        points.append(SweepPoint(
            index=int(row["point"]), values=values, height_m=number(row["height_m"]),
            energy_per_hop_J=number(row["energy_per_hop_J"]), period_s=number(row["period_s"]),
            floquet_multiplier=number(row["floquet_multiplier"]), status=Status(row["status"]),
            message=row["message"], method=row["method"],
            wall_time_s=number(row["wall_time_s"])))
    return points
