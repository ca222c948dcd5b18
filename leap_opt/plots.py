"""Figures a person would rather look at than read: the paper's Fig. 7 and Fig. 4 analogues.

Figures are built with matplotlib's object API (``Figure``, no pyplot), so writing a PNG never
touches the backend of an interactive session or a notebook.
"""

from __future__ import annotations

import math
import textwrap
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.patheffects import withStroke
from matplotlib.ticker import MaxNLocator

from .dynamics import MODE_NAMES, PHYSICAL_NAMES
from .model import split_unit
from .status import ORBIT_OUTCOMES, Status, status_text

if TYPE_CHECKING:  # the results' modules are the commands' to import, not the figures'
    from .calibration import Calibration
    from .codesign import Codesign
    from .comparison import Comparison
    from .model import Model
    from .ocp import OptimalHop
    from .simulation import SimulationResult
    from .sweep import SweepResult


#: The steady hop's height, by one name in every figure: the foot's clearance at its apexes.
HEIGHT_LABEL = "steady hop height (foot clearance) [mm]"


def plot_simulation(result: SimulationResult, path: Path, zoom_s: float = 1.0) -> None:
    """Fig. 7-like: torso and foot height (top), commanded and actual coil force (bottom).

    The left column shows the whole run, the right one its last ``zoom_s`` seconds [s]; the
    legends stand to the right of the rows, off the curves. Heights in mm.
    """
    t = result.time_s
    fig = Figure(figsize=(13.5, 6), layout="constrained")
    axes = fig.subplots(2, 2, sharex="col", width_ratios=[2, 1])
    start = max(0.0, t[-1] - zoom_s)
    steady_mm = 1000 * result.steady_state_height_m
    for col, (lo, hi) in enumerate([(t[0], t[-1]), (start, t[-1])]):
        top, bottom = axes[0, col], axes[1, col]
        shown = (t >= lo) & (t <= hi)
        top.plot(t[shown], 1000 * result.states[shown, 0], label="torso height $q_1$")
        top.plot(t[shown], 1000 * result.signals["foot_height_m"][shown],
                 label="foot height $q_1 - q_2$")
        apex = (result.apex_times_s >= lo) & (result.apex_times_s <= hi)
        if apex.any():
            top.plot(result.apex_times_s[apex], 1000 * result.apex_heights_m[apex], "v", ms=4,
                     color="C3", label="foot apexes")
        top.axhline(steady_mm, color="C3", lw=0.8, ls="--",
                    label=f"steady state {steady_mm:.2f} mm")
        bottom.plot(t[shown], result.signals["commanded_force_N"][shown],
                    label="commanded $K_f V / R$", lw=0.9)
        bottom.plot(t[shown], result.signals["coil_force_N"][shown], label="actual $K_f I$",
                    lw=0.9)
        bottom.set_xlabel("time [s]")
        for ax in (top, bottom):
            ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("height [mm]")
    axes[1, 0].set_ylabel("coil force [N]")
    for row in axes:  # the whole run's entries (the zoom may have no apex)
        row[1].legend(*row[0].get_legend_handles_labels(), loc="upper left",
                      bbox_to_anchor=(1.02, 1), fontsize=8)
    axes[0, 1].set_title(f"last {zoom_s:g} s", fontsize=10)
    m = result.model
    solver = result.solver
    axes[0, 0].set_title(f"{m.label}: k = {m.spring.stiffness_N_m:g} N/m, "
                         f"b = {m.damping_N_s_m:.3g} N s/m, {solver.method} ({solver.engine} "
                         "engine)", fontsize=10)
    fig.savefig(path, dpi=110)


def _name_and_unit(path: str) -> tuple[str, str]:
    """A field's name for people (``spring stiffness``) and its unit's symbol (``N/m``)."""
    name, _, unit = split_unit(path)
    return name.replace(".", " ").replace("_", " "), unit


def field_label(path: str) -> str:
    """A model field's axis label with its unit: ``spring.stiffness_N_m`` -> ``spring
    stiffness [N/m]``."""
    name, unit = _name_and_unit(path)
    return f"{name} [{unit}]"


def field_value_text(path: str, value: float, *, tolerance: float | None = None,
                     plain: bool = False) -> str:
    """A model field's value with its unit: ``681 N/m``.

    Parameters
    ----------
    path : str
        The field's dotted model path (its name's suffix gives the unit).
    value : float
        Its value, in that unit.
    tolerance : float, optional
        How well the value is known (a design variable's ``tolerance``): as many decimals as
        it has (1 N/m: ``681 N/m``; 1e-4 m: ``0.0562 m``). None: four significant digits.
    plain : bool
        Units as plain text (``ohm``) rather than matplotlib's mathtext, for a console.
    """
    unit = _name_and_unit(path)[1]
    if plain:
        unit = unit.replace("$\\Omega$", "ohm").replace("$^2$", "^2")
    if tolerance is None:
        digits = f"{value:.4g}"
    else:
        digits = f"{value:.{max(0, -math.floor(math.log10(tolerance)))}f}"
    return digits + ("" if unit == "-" else f" {unit}")


def _short(status: str) -> str:
    """A status, cut at a word to fit one line of a note."""
    return textwrap.shorten(status, width=80, placeholder=" ...")


def _title(ax: Axes, what: str, model: Model) -> None:
    """A title over ``ax`` alone (the legend beside it keeps clear): what it shows, then the
    model's :attr:`~leap_opt.model.Model.label`, wrapped to the axes' width."""
    ax.set_title(what + "\n" + textwrap.fill(model.label, 110), fontsize=9)


def _best_marker(
ax: Axes, x: float, height_m: float, colour: str) -> Line2D:
    """The open circle that marks a curve's best point."""
    return ax.plot(x, 1000 * height_m, "o", mfc="none", mew=1.5, ms=8, color=colour)[0]


def _outside_legend(fig: Figure, entries: list[tuple[Any, str]]) -> None:
    """One legend right of the axes, so that no entry covers a curve; an entry's handle may be
    a tuple (a curve with its best point), drawn on top of each other."""
    handles, labels = zip(*entries)
    fig.legend(handles, labels, loc="outside right upper", fontsize=8, labelspacing=0.8)


def _value_label(path: str, value: float, tolerance: float | None = None) -> str:
    if path == "spring.damping_ratio":
        return f"{100 * value:g} % critical damping"
    return f"{_name_and_unit(path)[0]} {field_value_text(path, value, tolerance=tolerance)}"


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


#: How the co-design plot marks a design whose height is a simulation average, by its orbit's
#: status.
_FALLBACK_MARKERS = {Status.UNSTABLE: "x", Status.NOT_CONVERGED: "s", Status.NO_FLIGHT: "v"}


def plot_codesign(codesign: Codesign, out: Path) -> None:
    """Steady height vs the first design variable through each optimum (the designs the
    optimiser solved with the other variables at their optimal values), one curve per damping
    ratio; the optimum and its 5 % range marked, designs without a stable orbit marked by
    why (:data:`~leap_opt.orbit.ORBIT_OUTCOMES`: an unstable orbit, one not converged, no
    flight). Joint designs with the optimal voltage profile are stars in their damping ratio's
    colour. The legend, right of the axes, gives every optimum's design (to its variable's
    tolerance) and height [mm]."""
    results, path = codesign.results, codesign.paths[0]
    tolerances = {v.path: v.tolerance for v in codesign.problem.design}
    fig = Figure(figsize=(10, 5), layout="constrained")
    ax = fig.subplots()
    ratios = sorted({r.damping_ratio for r in results})
    curves: list[tuple[Any, str]] = []
    stars: list[tuple[Any, str]] = []
    spans, fallbacks = False, set()
    for r in results:
        colour = f"C{ratios.index(r.damping_ratio)}"
        damping = f"{100 * r.damping_ratio:g} % critical damping"
        optimum = (f"{field_value_text(path, r.design[path], tolerance=tolerances.get(path))}, "
                   f"{1000 * r.height_m:.1f} mm")
        if r.status != Status.OPTIMAL:
            optimum += f" ({_short(status_text(r.status, r.message))})"
        optimum += "".join(f"\nat {_value_label(p, v, tolerances.get(p))}"
                           for p, v in r.design.items() if p != path)
        if r.controller == "optimal":
            star = ax.plot(r.design[path], 1000 * r.height_m, "*", ms=12, color=colour)[0]
            stars.append((star, f"optimal profile, {damping}\n{optimum}"))
            continue
        handles = [_best_marker(ax, r.design[path], r.height_m, colour)]
        others = [v for p, v in r.design.items() if p != path]
        profile = sorted((values[0], h, str(status)) for values, h, status in r.points
                         if np.allclose(values[1:], others))
        if profile:
            xs, hs, statuses = (np.array(column) for column in zip(*profile))
            handles.insert(0, ax.plot(xs, 1000 * hs, ".-", ms=3, lw=1, color=colour)[0])
            for status, marker in _FALLBACK_MARKERS.items():
                at = statuses == status
                ax.plot(xs[at], 1000 * hs[at], marker, color=colour, mfc="none")
                fallbacks.update([status] if at.any() else [])
        curves.append((tuple(handles), f"{damping}\noptimum {optimum}"))
        if np.all(np.isfinite(r.flat_range)):
            ax.axvspan(*r.flat_range, color=colour, alpha=0.12)
            spans = True
    for status, marker in _FALLBACK_MARKERS.items():
        if status in fallbacks:
            curves.append((Line2D([], [], ls="none", marker=marker, color="0.3", mfc="none"),
                           f"{ORBIT_OUTCOMES[status]} (simulation average)"))
    if spans:
        curves.append((Patch(color="0.5", alpha=0.25), "within 5 % of the optimum"))
    ax.set_xlabel(field_label(path))
    ax.set_ylabel(HEIGHT_LABEL)
    ax.set_ylim(bottom=0)
    laws = " and ".join(dict.fromkeys(
        "bang-bang law (periodic orbits)" if r.controller == "bang-bang"
        else "optimal profile (IPOPT)" for r in results))
    _title(ax, f"{codesign.problem.name}: {laws}", codesign.model)
    ax.grid(alpha=0.3)
    _outside_legend(fig, curves + stars)
    fig.savefig(out, dpi=120)


def plot_optimal_hop(hop: OptimalHop, model: Model, path: Path) -> None:
    """Voltage, current, stroke and foot height over one hop (time from the apex): the
    optimal profile (its nodes and closed-form flights; IPOPT's last iterate, so named, when it
    did not succeed), its open-loop replay in the simulator, and the bang-bang orbit's hop. One
    legend, under the panels."""
    fig = Figure(figsize=(11, 7.4), layout="constrained")
    axes = fig.subplots(2, 2, sharex=True).ravel()
    optimal = hop.trajectory(model)
    prediction = ("optimal (prediction)" if hop.success
                  else f"IPOPT's last iterate ({hop.status}: not a solution)")
    curves = [("prediction", optimal["time_s"], optimal["voltage_V"],
               np.vstack([optimal[k] for k in ("q1_m", "q2_m", "current_A")]), "steps-post")]
    n_profile = len(model.coil.force_constant_profile)
    v_row = len(PHYSICAL_NAMES) + n_profile + MODE_NAMES.index("voltage_V")
    for kind, run in (("replay", hop.replay.run if hop.replay else None),
                      ("bang-bang", hop.bang_bang_hop)):
        if run is None:
            continue
        t, x, p = run.time_s, run.states, run.params
        first = t <= (hop.period_s if kind == "replay" else t[-1])
        curves.append((kind, t[first], p[v_row, first], x[[0, 1, 4]][:, first], "default"))
    looks = {"prediction": (prediction, "C0", 2.4, "-"),  # broad, the replay over it
             "replay": ("optimal, replayed" if hop.success else "last iterate, replayed", "C1",
                        1.0, "--"),
             "bang-bang": ("bang-bang orbit", "C2", 1.0, "-")}
    for kind, t, volts, states, style in curves:
        label, color, lw, ls = looks[kind]
        axes[0].plot(t, volts, drawstyle=style, color=color, lw=lw, ls=ls, label=label)
        axes[1].plot(t, states[2], color=color, lw=lw, ls=ls, label=label)
        axes[2].plot(t, 1000 * states[1], color=color, lw=lw, ls=ls, label=label)
        axes[3].plot(t, 1000 * (states[0] - states[1]), color=color, lw=lw, ls=ls, label=label)
    axes[3].axhline(0.0, color="0.4", lw=0.8, ls=":",
                    label="the ground's surface (below it: the foot in the compliant ground)")
    labels = ("voltage [V]", "current [A]", "stroke $q_2$ [mm]", "foot height $q_1 - q_2$ [mm]")
    for ax, label in zip(axes, labels):
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    for ax in axes[2:]:
        ax.set_xlabel("time from the apex [s]")
    fig.legend(*axes[3].get_legend_handles_labels(), loc="outside lower center", ncols=4,
               fontsize=8)  # under the panels, off the curves
    replayed = (f", replay {1000 * hop.replay.height_m:.2f} mm ({hop.replay.mode})"
                if hop.replay else "")
    bang_bang = (f", bang-bang orbit {1000 * hop.bang_bang.apex_height_m:.2f} mm"
                 if hop.bang_bang else "")
    name = hop.problem.name if hop.problem is not None else "optimal hop"
    fig.suptitle(f"{name}: {textwrap.fill(model.label, 110)}\nobjective {hop.objective} "
                 f"({hop.status}): apex {1000 * hop.height_m:.2f} mm{replayed}{bang_bang}; "
                 f"{hop.energy_per_hop_J:.2f} J per hop", fontsize=10)
    fig.savefig(path, dpi=110)


def plot_comparison(comparison: Comparison, path: Path) -> None:
    """Apex heights over time for every controller, nominal and after the drop (top), energy
    per hop against steady height, and the steady heights with the model mismatched
    (bottom). One legend names the controllers; a controller without a result is listed
    under the figure with its status."""
    fig = Figure(figsize=(14, 9.5), layout="constrained")
    (nominal_ax, drop_ax), (energy_ax, robust_ax) = fig.subplots(2, 2)
    problem, rows = comparison.problem, comparison.rows
    cases = comparison.cases
    width = 0.8 / max(len(rows), 1)
    markers = "osD^vph8"  # open outlines all: stacked ones show through each other
    entries: list[tuple[Any, str]] = []
    for i, row in enumerate(rows):
        colour, marker = f"C{i}", markers[i % len(markers)]
        if row.nominal is None:
            continue
        nominal_ax.plot(row.nominal.apex_times_s, 1000 * row.nominal.apex_heights_m, ".-",
                        ms=4, lw=1, color=colour)
        if row.recovery is not None:
            drop = row.recovery
            drop_ax.plot(np.concatenate([[0.0], drop.times_s]),
                         1000 * np.concatenate([[drop.lift_height_m], drop.heights_m]), ".-",
                         ms=4, lw=1, color=colour)
            band = row.nominal.height_m * np.array([1 - problem.recovery_tolerance,
                                                    1 + problem.recovery_tolerance])
            drop_ax.axhspan(*(1000 * band), color=colour, alpha=0.08)
        # one size, hollow: controllers at one point show as outlines of different shapes
        energy_ax.plot(row.nominal.energy_per_hop_J, 1000 * row.nominal.height_m, marker,
                       ms=14, mfc="none", mew=1.8, color=colour, zorder=3, clip_on=False)
        entries.append((Line2D([], [], color=colour, marker=marker, mfc="none", mew=1.8, lw=1),
                        row.name))
        if row.robustness:
            heights = [1000 * row.robustness[case] for case in cases]
            robust_ax.bar(np.arange(len(cases)) + (i - (len(rows) - 1) / 2) * width, heights,
                          width, color=colour)
            robust_ax.hlines(1000 * row.nominal.height_m, -0.5, len(cases) - 0.5,
                             color=colour, lw=0.8, ls=":")
    energy_ax.margins(0.15)  # no marker on the axes' edges
    nominal_ax.set_title("nominal model, from the model's initial state", fontsize=10)
    drop_ax.set_title(f"after a drop from {problem.drop_factor:g}x the steady height (bands: "
                      f"+-{100 * problem.recovery_tolerance:g} % of it)", fontsize=10)
    energy_ax.set_title("steady hop, nominal model", fontsize=10)
    robust_ax.set_title("steady height with the model mismatched: bars, one per controller "
                        "(dotted: its nominal height)", fontsize=10)
    nominal_ax.set_xlabel("time [s]")
    drop_ax.set_xlabel("time since the lift [s]")
    for ax in (nominal_ax, drop_ax):
        ax.set_ylabel("foot apex height [mm]")
    energy_ax.set_xlabel("electrical energy per hop [J]")
    energy_ax.set_ylabel(HEIGHT_LABEL)
    robust_ax.set_xticks(np.arange(len(cases)), cases)
    robust_ax.set_ylabel(HEIGHT_LABEL)
    for ax in (nominal_ax, drop_ax, energy_ax, robust_ax):
        ax.grid(alpha=0.3)
    entries.append((Line2D([], [], color="0.3", lw=0.8, ls=":"), "nominal height (bars)"))
    for row in rows:
        if row.nominal is None:  # listed, so that it does not vanish without a word
            note = textwrap.fill(status_text(row.status, row.message), 40)
            entries.append((Line2D([], [], ls="none", marker="x", color="C3"),
                            f"{row.name}: no result\n{note}"))
    _outside_legend(fig, entries)
    fig.suptitle(f"{problem.name}: {comparison.model.label}, k = "
                 f"{comparison.model.spring.stiffness_N_m:g} N/m", fontsize=11)
    fig.savefig(path, dpi=110)


def plot_calibration(calibration: Calibration, path: Path) -> None:
    """Measured against fitted, one panel per dataset (heights and peaks over stiffness with
    the fitted model's curve, each trajectory signal over time, the force-sensor line), and
    the normalised residuals of the fit in the last panel. Heights in mm."""
    cal = calibration
    table = {k: np.asarray(v) for k, v in cal.residuals.items()}
    files = list(dict.fromkeys([*table["file"], *(f.file for f in cal.line_fits)]))
    panels: list[tuple[str, str]] = []
    for name in files:
        here = table["file"] == name
        kind = str(table["kind"][here][0]) if here.any() else "force_sensor"
        quantities = dict.fromkeys(table["quantity"][here]) if kind == "trajectory" else [kind]
        panels += [(name, str(q)) for q in quantities]
    if cal.profile:
        panels.append(("", "profile"))
    fig = Figure(figsize=(11, 3.0 * (len(panels) + 1) + 0.6), layout="constrained")
    axes = np.atleast_1d(fig.subplots(len(panels) + 1, 1))
    for ax, (name, what) in zip(axes, panels):
        here = table["file"] == name
        if what in ("heights", "peak"):
            _calibration_heights(ax, cal, name, what, table, here)
        elif what == "force_sensor":
            _calibration_line(ax, cal, name, table, here)
        elif what == "profile":
            _calibration_profile(ax, cal)
        else:
            rows = here & (table["quantity"] == what)
            label, unit = what.rsplit("_", 1)
            scale = 1000 if unit == "m" else 1
            ax.plot(table["x"][rows], scale * table["measured"][rows], ".", ms=2, color="0.4",
                    label="measured")
            ax.plot(table["x"][rows], scale * table["fitted"][rows], lw=1, color="C1",
                    label="fitted model")
            ax.set_xlabel("time [s]")
            ax.set_ylabel(f"{label.replace('_', ' ')} [{'mm' if unit == 'm' else unit}]")
            ax.set_title(f"{Path(name).name}: recorded trajectory", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1), fontsize=8)
    last = axes[-1]
    for i, name in enumerate(files):
        here = table["file"] == name
        if here.any():
            last.plot(np.flatnonzero(here), table["normalised"][here], "o", ms=3,
                      color=f"C{i}", label=Path(name).name)
    last.axhline(0, color="0.3", lw=0.8)
    last.xaxis.set_major_locator(MaxNLocator(integer=True))
    if len(table["quantity"]) <= 12:  # few enough to say which is which
        for i, (quantity, value) in enumerate(zip(table["quantity"], table["normalised"])):
            last.annotate(quantity, (i, value), textcoords="offset points", xytext=(6, 0),
                          va="center", fontsize=8)
    last.set_xlabel("residual (in the order of residuals.csv)")
    last.set_ylabel("(fitted - measured) / sd" if cal.absolute else "fitted - measured [SI]")
    estimates = "; ".join(f"{e.path} = {e.value:.4g} +- {e.std_error:.2g}"
                          for e in cal.estimates)
    last.set_title("\n".join(textwrap.wrap(f"residuals of the fit at {estimates}", 110)),
                   fontsize=10)
    last.grid(alpha=0.3)
    last.legend(loc="upper left", bbox_to_anchor=(1.01, 1), fontsize=8)
    # the fitted model by its name and the model the fit started from: the fitted one may
    # bear a shipped model's name (models/leap_hardware.yaml), and its label would list the
    # differences from that file, not what the fit changed
    axes[0].set_title(f"{cal.problem.name}: {_short(status_text(cal.status, cal.message))}\n"
                      + textwrap.fill(f"{cal.fitted.name}, fitted from {cal.model.label}", 110),
                      fontsize=9)
    fig.savefig(path, dpi=110)


def _calibration_heights(ax: Axes, cal: Calibration, name: str, kind: str,
                         table: dict[str, np.ndarray], here: np.ndarray) -> None:
    for i, curve in enumerate(c for c in cal.curves if c["file"] == name):
        ax.plot(curve["stiffness_N_m"], 1000 * curve["height_m"], "-", lw=1.2, color=f"C{i}",
                label=f"fitted model, {100 * curve['damping_ratio']:g} % damping")
    h = here & (table["quantity"] == "height_m")
    if kind == "heights":
        ax.plot(table["x"][h], 1000 * table["measured"][h], "o", ms=4, color="0.2",
                label="measured")
        ax.plot(table["x"][h], 1000 * table["fitted"][h], "x", color="C3",
                label="fitted at the data")
    else:
        k = here & (table["quantity"] == "stiffness_N_m")
        ax.errorbar(table["measured"][k], 1000 * table["measured"][h],
                    xerr=table["sd"][k] if cal.absolute else None,
                    yerr=1000 * table["sd"][h] if cal.absolute else None, fmt="o",
                    color="0.2", capsize=3,
                    label="reported peak" + (" (+- sd)" if cal.absolute else ""))
        ax.plot(table["fitted"][k], 1000 * table["fitted"][h], "*", ms=11, color="C3",
                label="fitted model's peak")
    ax.set_xlabel("spring stiffness [N/m]")
    ax.set_ylabel(HEIGHT_LABEL)
    ax.set_title(f"{Path(name).name}: {'steady heights' if kind == 'heights' else 'peak'}",
                 fontsize=10)


def _calibration_line(ax: Axes, cal: Calibration, name: str, table: dict[str, np.ndarray],
                      here: np.ndarray) -> None:
    fit = next(f for f in cal.line_fits if f.file == name)
    volts = np.sort(fit.sensor_voltage_V)
    ax.plot(fit.sensor_voltage_V, fit.force_N, "o", ms=4, color="0.2", label="measured")
    ax.plot(volts, fit.slope_N_V * volts + fit.bias_N, "-", color="C0",
            label=f"line fit: slope {fit.slope_N_V:.4g} N/V, bias {fit.bias_N:.3g} N, "
            f"R$^2$ {fit.r_squared:.4f}")
    rows = here & (table["quantity"] == "force_N")
    if rows.any():
        order = np.argsort(table["x"][rows])
        ax.plot(table["x"][rows][order], table["fitted"][rows][order], "--", color="C1",
                label="fitted model ($K_f$ x gain, bias profiled)")
    ax.set_xlabel("sensor voltage [V]")
    ax.set_ylabel("force [N]")
    ax.set_title(f"{Path(name).name}: force against current-sensor voltage", fontsize=10)


def _calibration_profile(ax: Axes, cal: Calibration) -> None:
    """The cost along the profiled field; the other fields' refitted values, per point, listed
    in the legend (notes beside the points would cross the curve)."""
    held = cal.problem.profile.path
    values = [row[held] for row in cal.profile]
    ax.plot(values, [row["cost"] for row in cal.profile], "o-", color="C2",
            label="cost, the other fields refitted")
    best = next(e.value for e in cal.estimates if e.path == held)
    ax.axvline(best, color="C3", lw=0.8, ls="--",
               label=f"the fit: {field_value_text(held, best)}")
    ax.plot([], [], ls="none", label="refitted at each point:")
    for row in cal.profile:
        others = ", ".join(f"{p.rsplit('.', 1)[-1]} {v:.3g}" for p, v in cal.refitted(row))
        ax.plot([], [], ls="none", label=f"  {field_value_text(held, row[held])}: {others}")
    ax.set_xlabel(field_label(held))
    ax.set_ylabel("cost (half the sum of\nsquared residuals)")
    ax.set_title(f"profile of the fit along {held}", fontsize=10)
