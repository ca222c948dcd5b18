"""The figure of a simulation: the paper's Fig. 7 analogue."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from matplotlib.figure import Figure

if TYPE_CHECKING:  # the results' modules are the commands' to import, not the figures'
    from ...analysis.simulation import SimulationResult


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
        top.plot(t[shown], 1000 * result.state("q1_m")[shown], label="torso height $q_1$")
        top.plot(t[shown], 1000 * result.signals[result.height][shown], label="foot height")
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
