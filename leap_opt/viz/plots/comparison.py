"""The figure of a controller comparison: apex heights, energy against height, robustness."""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ...status import status_text
from .common import HEIGHT_LABEL, _outside_legend

if TYPE_CHECKING:  # the results' modules are the commands' to import, not the figures'
    from ...studies.comparison import Comparison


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
                        row.label))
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
                            f"{row.label}: no result\n{note}"))
    _outside_legend(fig, entries)
    fig.suptitle(f"{problem.name}: {comparison.model.label}, k = "
                 f"{comparison.model.spring.stiffness_N_m:g} N/m", fontsize=11)
    fig.savefig(path, dpi=110)
