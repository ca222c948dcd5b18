"""The figure of a study: the paper's Fig. 4 analogue (curves along one axis), a heat map over
two, or a histogram of samples."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patheffects import withStroke

from .common import (HEIGHT_LABEL, _best_marker, _name_and_unit, _outside_legend, _title,
                     _value_label, field_label, field_value_text)

if TYPE_CHECKING:  # the results' modules are the commands' to import, not the figures'
    from ..sweep import SweepResult


def plot_sweep(result: SweepResult, path: Path) -> None:
    """A study's steady hops: along one axis, curves (one per combination of the other axes'
    values, Fig. 4's one per damping ratio) with each curve's best point; over two axes with
    many values each, a heat map with the best of every row (the optimum ridge); for samples,
    a histogram with its quantiles and the required height. Heights in mm; failed points
    crossed."""
    fig = Figure(figsize=(10, 5), layout="constrained")
    ax = fig.subplots()
    problem = result.problem
    if problem.samples is not None:
        _plot_samples(result, fig, ax)
    else:
        others = {p.values[1:] for p in result.points}
        if len(problem.fields) == 2 and len(others) > 8:
            _plot_map(result, fig, ax)
        else:
            _plot_curves(result, fig, ax)
    how = (f"{problem.duration_s:g}-s trials" if problem.method == "simulate"
           else "periodic orbits")
    _title(ax, f"{problem.name}: {how} ({result.integration.engine} engine)", result.model)
    fig.savefig(path, dpi=120)


def _plot_curves(result: SweepResult, fig: Figure, ax: Axes) -> None:
    fields = result.problem.fields
    entries: list[tuple[Any, str]] = []
    curves: dict[tuple[float, ...], list] = {}
    for p in result.points:
        curves.setdefault(p.values[1:], []).append(p)
    for i, (key, points) in enumerate(curves.items()):
        colour = f"C{i % 10}"
        x = np.array([p.values[0] for p in points])
        h = np.array([p.height_m for p in points])
        line = ax.plot(x, 1000 * h, ".-", ms=3, color=colour)[0]
        twos = [p for p in points if p.period_2]
        if twos:
            ax.plot([p.values[0] for p in twos], [1000 * p.height_m for p in twos], "D", ms=3.5,
                    mfc="white", color=colour)
        label = ", ".join(_value_label(f, v) for f, v in zip(fields[1:], key))
        failed = [p.values[0] for p in points if p.status != "ok"]
        if failed:  # on the axis, unclipped
            ax.plot(failed, np.zeros(len(failed)), "x", color=colour, clip_on=False)
        ok = [p for p in points if p.status == "ok"]
        if ok:
            top = max(ok, key=lambda p: p.height_m)
            best = (f"best {field_value_text(fields[0], top.values[0])}, "
                    f"{1000 * top.height_m:.1f} mm")
            entries.append(((line, _best_marker(ax, top.values[0], top.height_m, colour)),
                            f"{label}\n{best}" if label else best))
        else:
            entries.append((line, f"{label}\nno point succeeded" if label
                            else "no point succeeded"))
    if any(p.period_2 for p in result.points):
        entries.append((Line2D([], [], ls="none", marker="D", ms=3.5, mfc="white", color="0.3"),
                        "period-2 orbits: the mean\nof a high and a low hop"))
    if any(p.status != "ok" for p in result.points):
        entries.append((Line2D([], [], ls="none", marker="x", color="0.3"), "failed points"))
    ax.set_ylim(bottom=0)
    ax.set_xlabel(field_label(fields[0]))
    ax.set_ylabel(HEIGHT_LABEL)
    ax.grid(alpha=0.3)
    _outside_legend(fig, entries)


def _plot_map(result: SweepResult, fig: Figure, ax) -> None:
    fields = result.problem.fields
    xs = np.unique([p.values[0] for p in result.points])
    ys = np.unique([p.values[1] for p in result.points])
    heights = np.full((ys.size, xs.size), np.nan)
    for p in result.points:
        heights[np.searchsorted(ys, p.values[1]), np.searchsorted(xs, p.values[0])] = \
            1000 * p.height_m if p.status == "ok" else np.nan
    mesh = ax.pcolormesh(xs, ys, heights, shading="nearest", cmap="viridis")
    fig.colorbar(mesh, ax=ax, label=HEIGHT_LABEL)
    best = result.best()
    # white, outlined in black: seen on the map's bright end and in the legend's white box
    ax.plot([row[fields[0]] for row in best], [row[fields[1]] for row in best], "w.-", ms=5,
            lw=1, mec="k", mew=0.6, path_effects=[withStroke(linewidth=2.2, foreground="k")],
            label="best along each row (the optimum ridge)")

    failed = [p for p in result.points if p.status != "ok"]
    if failed:
        ax.plot([p.values[0] for p in failed], [p.values[1] for p in failed], "rx", ms=5,
                label="failed points")
    ax.set_xlabel(field_label(fields[0]))
    ax.set_ylabel(field_label(fields[1]))
    fig.legend(loc="outside lower center", ncols=2, fontsize=8)  # off the map


def _plot_samples(result: SweepResult, fig: Figure, ax) -> None:
    d = result.distribution()
    heights = 1000 * np.array([p.height_m for p in result.points if p.status == "ok"])
    ax.hist(heights, bins=max(10, min(60, int(np.sqrt(max(heights.size, 1))))), color="C0",
            alpha=0.7, label=f"{heights.size} samples ({result.failures} failed)")
    if heights.size:
        q = {k: 1000 * v for k, v in d["quantiles_m"].items()}
        ax.axvline(q["0.5"], color="k", lw=1, label=f"median {q['0.5']:.1f} mm")
        for key in ("0.05", "0.95"):  # one legend entry, in the lines' own (dashed) style
            ax.axvline(q[key], color="k", lw=1, ls="--",
                       label=(f"5 and 95 % quantiles: {q['0.05']:.1f} and {q['0.95']:.1f} mm"
                              if key == "0.05" else None))
    if "probability" in d:
        low, high = d["probability_95"]
        ax.axvline(1000 * d["required_height_m"], color="C3", lw=2,
                   label=f"required {1000 * d['required_height_m']:.1f} mm: reached by "
                         f"{100 * d['probability']:.1f} % ({100 * low:.1f} .. {100 * high:.1f} "
                         "%, 95 %)")
    ax.set_xlabel(HEIGHT_LABEL)
    ax.set_ylabel("samples")
    ax.set_ylim(top=1.25 * ax.get_ylim()[1])  # room for the legend
    ax.legend(fontsize=8, loc="upper left")
    ax.text(0.99, 0.98, "uncertain:\n" + "\n".join(_uncertain_text(f)
                                                    for f in result.problem.samples.fields),
            transform=ax.transAxes, ha="right", va="top", fontsize=8,
            bbox={"boxstyle": "round", "fc": "white", "alpha": 0.8})


def _uncertain_text(field: Any) -> str:
    name = _name_and_unit(field.path)[0]
    if field.distribution == "uniform":
        return f"{name}: uniform {field.low:g} .. {field.high:g}"
    if field.distribution == "normal":
        spread = (f"{100 * field.relative_std:g} %" if field.relative_std is not None
                  else f"sd {field.std:g}")
        return f"{name}: normal, {spread}"
    return f"{name}: lognormal, sigma {field.sigma:g}"
