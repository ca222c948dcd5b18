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
    """Three rows over the check run's samples: the stroke [mm] as the encoder read it, the
    command [V] of the C law (in the loop) and of the Python law beside it, and the absolute
    difference of the two [V] on a log scale (zeros drawn at the axis' floor)."""
    design = export.design
    samples = np.array(sorted(export.trace))
    rows = np.array([export.trace[k] for k in samples], dtype=float)
    sensors = design.law.sensors
    time_s = samples / design.law.sample_rate_hz
    stroke = np.array([((int(c) - sensors.encoder_zero_counts + 2 ** (sensors.encoder_bits - 1))
                        % 2**sensors.encoder_bits) - 2 ** (sensors.encoder_bits - 1)
                       for c in rows[:, 0]]) * sensors.stroke_resolution_m
    fig = Figure(figsize=(10, 7), layout="constrained")
    top, middle, bottom = fig.subplots(3, 1, sharex=True)
    top.step(time_s, 1e3 * stroke, where="post", lw=0.8, label="stroke read")
    top.axhline(1e3 * design.law.model.controller.flight_threshold_m, color="C3", lw=0.8,
                ls="--", label="flight threshold")
    top.set_ylabel("stroke [mm]")
    middle.step(time_s, rows[:, 2], where="post", lw=0.9, label="C law (in the loop)")
    middle.step(time_s, rows[:, 4], where="post", lw=0.9, ls="--",
                label="Python law (same readings)")
    middle.set_ylabel("command [V]")
    difference = np.abs(rows[:, 2] - rows[:, 4])
    floor = 1e-9
    bottom.semilogy(time_s, np.maximum(difference, floor), ".", ms=2, color="C2")
    bottom.set_ylim(floor / 2, max(1e-3, 2 * difference.max()))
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
    fig.savefig(path, dpi=110)
