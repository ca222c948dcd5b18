"""The figure of a calibration: measured against fitted, per dataset, and the residuals."""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from ..status import status_text
from .common import HEIGHT_LABEL, _short, field_label, field_value_text

if TYPE_CHECKING:  # the results' modules are the commands' to import, not the figures'
    from ..calibration import Calibration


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
