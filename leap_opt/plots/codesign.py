"""The figure of a co-design: the steady height through each optimum."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from ..status import ORBIT_OUTCOMES, Status, status_text
from .common import (HEIGHT_LABEL, _best_marker, _outside_legend, _short, _title, _value_label,
                     field_label, field_value_text)

if TYPE_CHECKING:  # the results' modules are the commands' to import, not the figures'
    from ..codesign import Codesign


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
