"""Figures a person would rather look at than read: the paper's Fig. 7 and Fig. 4 analogues.

Figures are built with matplotlib's object API (``Figure``, no pyplot), so writing a PNG never
touches the backend of an interactive session or a notebook.

The package's modules, one figure family each (this package exports their public names):
:mod:`~leap_opt.plots.common` the height's label, field labels and values, shared helpers;
:mod:`~leap_opt.plots.simulation` a run; :mod:`~leap_opt.plots.sweep` a study;
:mod:`~leap_opt.plots.codesign` a co-design; :mod:`~leap_opt.plots.optimal_hop` an optimal hop;
:mod:`~leap_opt.plots.comparison` a controller comparison; :mod:`~leap_opt.plots.calibration` a
calibration. None imports an algorithm at run time: the results' modules are the commands' to
import, not the figures'.
"""

from __future__ import annotations

from .calibration import plot_calibration
from .codesign import plot_codesign
from .common import HEIGHT_LABEL, field_label, field_value_text
from .comparison import plot_comparison
from .optimal_hop import plot_optimal_hop
from .simulation import plot_simulation
from .sweep import plot_sweep

__all__ = ["HEIGHT_LABEL", "field_label", "field_value_text", "plot_simulation", "plot_sweep",
           "plot_codesign", "plot_optimal_hop", "plot_comparison", "plot_calibration"]
