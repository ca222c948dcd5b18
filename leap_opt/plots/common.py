"""What every figure shares: the height's label, a model field's label and value with its
unit, and the small helpers of titles, legends and best points."""

from __future__ import annotations

import math
import textwrap
from typing import TYPE_CHECKING, Any

from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ..model import split_unit

if TYPE_CHECKING:  # the results' modules are the commands' to import, not the figures'
    from ..model import Model


#: The steady hop's height, by one name in every figure: the foot's clearance at its apexes.
HEIGHT_LABEL = "steady hop height (foot clearance) [mm]"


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


def _best_marker(ax: Axes, x: float, height_m: float, colour: str) -> Line2D:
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

