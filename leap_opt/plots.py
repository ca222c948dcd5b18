"""Figures a person would rather look at than read: the paper's Fig. 7 and Fig. 4 analogues.

Figures are built with matplotlib's object API (``Figure``, no pyplot), so writing a PNG never
touches the backend of an interactive session or a notebook.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from .simulation import SimulationResult
from .sweep import SweepResult


def plot_simulation(result: SimulationResult, path: Path) -> None:
    """Fig. 7-like: torso and foot height (top), commanded and actual coil force (bottom)."""
    t = result.time_s
    fig = Figure(figsize=(9, 6), layout="tight")
    top, bottom = fig.subplots(2, 1, sharex=True)
    top.plot(t, 100 * result.states[:, 0], label="torso height $q_1$")
    top.plot(t, 100 * result.signals["foot_height_m"], label="foot height $q_1 - q_2$")
    if result.hops:
        top.plot(result.apex_times_s, 100 * result.apex_heights_m, "v", ms=4, color="C3",
                 label="foot apexes")
    top.axhline(100 * result.steady_state_height_m, color="C3", lw=0.8, ls="--",
                label=f"steady state {100 * result.steady_state_height_m:.2f} cm")
    top.set_ylabel("height [cm]")
    top.legend(loc="upper right", fontsize=8)
    m = result.model
    top.set_title(f"{m.name}: k = {m.spring.stiffness_N_m:g} N/m, "
                  f"b = {m.damping_N_s_m:.3g} N s/m, {result.solver.name}")
    bottom.plot(t, result.signals["commanded_force_N"], label="commanded $K_f V / R$", lw=0.9)
    bottom.plot(t, result.signals["coil_force_N"], label="actual $K_f I$", lw=0.9)
    bottom.set_ylabel("coil force [N]")
    bottom.set_xlabel("time [s]")
    bottom.legend(loc="upper right", fontsize=8)
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
    fig.savefig(path, dpi=120)


def plot_sweep(result: SweepResult, path: Path) -> None:
    """Fig. 4-like: steady hop height vs stiffness, one curve per damping ratio, optima marked."""
    fig = Figure(figsize=(8, 5), layout="tight")
    ax = fig.subplots()
    best = {row["damping_ratio"]: row for row in result.best()}
    failed_label = "failed points"
    for i, ratio in enumerate(result.problem.damping_ratios):
        pts = [p for p in result.points if p.damping_ratio == ratio]
        k = np.array([p.stiffness_N_m for p in pts])
        h = np.array([p.height_m for p in pts])
        ax.plot(k, 100 * h, color=f"C{i}", label=f"{100 * ratio:g} % critical damping")
        failed = [p.stiffness_N_m for p in pts if p.status != "ok"]
        if failed:
            ax.plot(failed, np.zeros(len(failed)), "x", color=f"C{i}", label=failed_label)
            failed_label = None
        if ratio in best:
            row = best[ratio]
            ax.plot(row["stiffness_N_m"], 100 * row["height_m"], "o", color=f"C{i}", ms=7)
            ax.annotate(f"{row['stiffness_N_m']:.0f} N/m\n{100 * row['height_m']:.2f} cm",
                        (row["stiffness_N_m"], 100 * row["height_m"]),
                        textcoords="offset points", xytext=(8, 4), fontsize=8, color=f"C{i}")
    ax.set_ylim(bottom=0, top=1.15 * ax.get_ylim()[1])  # room for the optimum labels
    ax.set_xlabel("spring stiffness k [N/m]")
    ax.set_ylabel("steady-state hop height (foot clearance) [cm]")
    ax.set_title(f"{result.problem.name}: {result.model.name}")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.savefig(path, dpi=120)
