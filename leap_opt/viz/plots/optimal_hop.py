"""The figure of an optimal hop: its profile, its replay and the bang-bang orbit's hop."""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.figure import Figure

from ...core.hopper import hopper_of, shape_of

#: The coil's stroke, by its state name (the paper's law reads it so too).
_STROKE = "q2_m"

if TYPE_CHECKING:  # the results' modules are the commands' to import, not the figures'
    from ...hoppers.leap.model import Model
    from ...optimal import OptimalHop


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
    # by name from the hopper's declaration (with the profile's controller slots, none): the
    # states drawn, the foot's height as the kind's plan gives it, and the voltage's row in the
    # replay's parameter vector (the bang-bang hop's is the same, the mode's entries coming
    # before any controller's)
    plan = hopper_of(model).optimal_hop
    system = shape_of(model).system(hop.controller().parameters_size)
    v_row = system.parameter_index("voltage_V")
    drawn = [system.state_index(name) for name in (plan.current, _STROKE)]

    def panels(states: np.ndarray) -> np.ndarray:
        """The current [A], the stroke and the foot's height [m] of states (rows: the
        declaration's)."""
        return np.vstack([states[drawn], plan.height(states)])

    names = system.state_names
    curves = [("prediction", optimal["time_s"], optimal["voltage_V"],
               panels(np.vstack([optimal[name] for name in names])), "steps-post")]
    for kind, run in (("replay", hop.replay.run if hop.replay else None),
                      ("bang-bang", hop.bang_bang_hop)):
        if run is None:
            continue
        t, x, p = run.time_s, run.states, run.params
        first = t <= (hop.period_s if kind == "replay" else t[-1])
        curves.append((kind, t[first], p[v_row, first], panels(x[:len(names), first]),
                       "default"))
    looks = {"prediction": (prediction, "C0", 2.4, "-"),  # broad, the replay over it
             "replay": ("optimal, replayed" if hop.success else "last iterate, replayed", "C1",
                        1.0, "--"),
             "bang-bang": ("bang-bang orbit", "C2", 1.0, "-")}
    for kind, t, volts, states, style in curves:
        label, color, lw, ls = looks[kind]
        axes[0].plot(t, volts, drawstyle=style, color=color, lw=lw, ls=ls, label=label)
        axes[1].plot(t, states[0], color=color, lw=lw, ls=ls, label=label)
        axes[2].plot(t, 1000 * states[1], color=color, lw=lw, ls=ls, label=label)
        axes[3].plot(t, 1000 * states[2], color=color, lw=lw, ls=ls, label=label)
    axes[3].axhline(0.0, color="0.4", lw=0.8, ls=":",
                    label="the ground's surface (below it: the foot in the compliant ground)")
    labels = ("voltage [V]", "current [A]", "stroke $q_2$ [mm]", "foot height [mm]")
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
