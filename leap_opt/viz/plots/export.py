"""The figure of an export's check in the loop: the stroke the encoder read, the C and the
Python command on the same readings, and their difference."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.figure import Figure

if TYPE_CHECKING:  # the results' modules are the commands' to import, not the figures'
    from ...embedded.export import Export


def plot_export(export: Export, path: Path) -> None:
    """Three rows over the check run's samples: the stroke [mm] as the encoder read it (and the
    bang-bang law's flight threshold, for the laws that switch on it), the command [V] of the C
    law (in the loop) and of the Python law beside it, and the absolute difference of the two
    [V] on a log scale (zeros drawn at the axis' floor)."""
    design = export.design
    columns = {name: np.asarray(values, dtype=float)
               for name, values in export.check_columns().items()}
    time_s = columns["time_s"]
    fig = Figure(figsize=(10, 7), layout="constrained")
    top, middle, bottom = fig.subplots(3, 1, sharex=True)
    top.step(time_s, columns["stroke_read_mm"], where="post", lw=0.8, label="stroke read")
    if design.profile is None:  # (a profile reads the foot's height, not this threshold)
        top.axhline(1e3 * design.law.model.controller.flight_threshold_m, color="C3", lw=0.8,
                    ls="--", label="flight threshold")
    top.set_ylabel("stroke [mm]")
    middle.step(time_s, columns["command_c_V"], where="post", lw=0.9,
                label="C law (in the loop)")
    middle.step(time_s, columns["command_python_V"], where="post", lw=0.9, ls="--",
                label="Python law (same readings)")
    middle.set_ylabel("command [V]")
    difference = np.abs(columns["command_c_V"] - columns["command_python_V"])
    floor = 1e-9
    bottom.semilogy(time_s, np.maximum(difference, floor), ".", ms=2, color="C2")
    bound = columns.get("command_error_bound_V", np.zeros(1))
    bottom.set_ylim(floor / 2, max(1e-3, 2 * difference.max(), 2 * bound.max()))
    bottom.set_ylabel("|C - Python| [V]")
    bottom.set_xlabel("time [s]")
    for ax in (top, middle):
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1), fontsize=8)
    for ax in (top, middle, bottom):
        ax.grid(alpha=0.3)
    p = design.provenance
    top.set_title(f"{p.controller} exported as C ({export.variant}, {design.prefix}_controller),"
                  f" checked in the simulator's {design.law.sample_rate_hz:g}-Hz loop",
                  fontsize=10)
    if export.fixed is not None:
        bottom.step(time_s, columns["command_error_bound_V"], where="post", color="C3",
                    lw=0.8, label="the stated bound")
        bottom.legend(loc="upper left", bbox_to_anchor=(1.01, 1), fontsize=8)
    fig.savefig(path, dpi=110)
