"""The Poincaré section of a return map, and how a perturbation crosses an event (the saltation
rule, with the system's resets)."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from ...core.system import HybridSystem

#: The section a hop starts and ends on (the hybrid system's declared sections).
SECTION_NAME = "apex"


@dataclass(frozen=True)
class SectionRows:
    """A hybrid system's Poincaré section (:class:`~leap_opt.core.system.Section`) as rows of its
    integrated state.

    Attributes
    ----------
    names : tuple of str
        The section's coordinates (states).
    rows : tuple of int
        Their rows in the integrated state.
    equal : tuple of (int, int)
        Rows the section fixes, each with the coordinate it equals there.
    """

    names: tuple[str, ...]
    rows: tuple[int, ...]
    equal: tuple[tuple[int, int], ...]
    cyclic: tuple[int, ...] = ()

    @classmethod
    def of(cls, system: HybridSystem, name: str = SECTION_NAME) -> SectionRows:
        """The section ``name`` of ``system``."""
        section = system.sections[name]
        equal = tuple((system.state_index(a), section.coordinates.index(b))
                      for a, b in section.equal.items())
        return cls(section.coordinates, tuple(map(system.state_index, section.coordinates)),
                   equal, tuple(map(system.state_index, section.cyclic)))

    def coordinates(self, x: np.ndarray) -> np.ndarray:
        """The section coordinates of an integrated state (rows of ``x``)."""
        return x[list(self.rows)]

    def directions(self, n_rows: int, n_columns: int) -> np.ndarray:
        """The first ``n_rows`` of the integrated state's perturbation on the section with
        respect to ``n_columns`` directions: the section coordinates, then (zeros) the design
        fields."""
        dx = np.zeros((n_rows, n_columns))
        for col, row in enumerate(self.rows):
            dx[row, col] = 1.0
        for row, col in self.equal:
            dx[row, col] = 1.0
        return dx

    def on_section(self, row: np.ndarray) -> np.ndarray:
        """A gradient over the integrated state's rows as one over the section coordinates
        (the rows the section fixes added to the coordinates they equal)."""
        out = np.asarray(row)[list(self.rows)].astype(float)
        for r, col in self.equal:
            out[col] += row[r]
        return out

    def state(self, s: np.ndarray, like: np.ndarray) -> np.ndarray:
        """The integrated state on the section with coordinates ``s``: the cyclic states as
        in ``like`` (an integrated state), the others zero."""
        x = np.zeros(like.size)
        x[list(self.cyclic)] = like[list(self.cyclic)]
        x[list(self.rows)] = s
        for row, col in self.equal:
            x[row] = s[col]
        return x


@functools.cache
def section_rows(system: HybridSystem) -> SectionRows:
    """``system``'s apex section (:data:`SECTION_NAME`) as rows."""
    return SectionRows.of(system)


def saltation(dx: np.ndarray, dt: np.ndarray, rhs_minus: np.ndarray, rhs_plus: np.ndarray,
              reset_x: np.ndarray | None = None,
              reset_p_dp: np.ndarray | None = None) -> np.ndarray:
    """A perturbation carried through an event: ``R_x (dx + f- dt) - f+ dt (+ R_p dp)``,
    computed as ``R_x dx + (R_x f- - f+) dt (+ R_p dp)``.

    Parameters
    ----------
    dx : ndarray, shape (n, k)
        The perturbation just before the event, ``k`` directions.
    dt : ndarray, shape (k,)
        How each direction moves the event time [s]: ``-(g_x dx + g_p dp) / (g_x f-)``.
    rhs_minus, rhs_plus : ndarray, shape (n,)
        The flow before the event and after it (at the reset state, in the new mode).
    reset_x : ndarray, shape (n, n), optional
        The reset's Jacobian ``R_x`` (identity if None).
    reset_p_dp : ndarray, shape (n, k), optional
        ``R_p dp``, the reset's dependence on the perturbed parameters.

    Notes
    -----
    In matrix form, for directions of the state alone, this is the saltation matrix
    ``S = R_x + (f+ - R_x f-) g_x / (g_x f-)``; with an identity reset,
    ``I + (f+ - f-) g_x / (g_x f-)``.
    """
    # R_x dx + (R_x f- - f+) dt: the flows' difference first, as it is nearly zero where the
    # flow is continuous (measured: adding and subtracting f dt moved Floquet multipliers by
    # 2e-5 relative)
    moved, flow_minus = (dx, rhs_minus) if reset_x is None else (reset_x @ dx,
                                                                 reset_x @ rhs_minus)
    moved = moved + np.outer(flow_minus - rhs_plus, dt)
    return moved if reset_p_dp is None else moved + reset_p_dp
