"""The steady hop read from foot apexes: which lift-offs are hops, and which apexes a steady
value averages. One definition for every simulated height (``simulate``, ``sweep``, the
orbits' fallback, ``compare-controllers``) and every orbit's.

**Hops and ground bounces.** A lift-off whose foot apex clears the ground by less than the
model's ``min_hop_clearance_m`` (:data:`~leap_opt.core.hopper.MIN_HOP_CLEARANCE_M`, 0.25 mm,
by default: under one count of the paper's rail encoder read in quadrature, 1 / (4 x 788
counts/m) = 0.32 mm) is a *ground bounce*: the foot barely leaves the compliant ground, and the
rail encoder would not see it. (The default lies between the low apexes of Fig. 4's period-2
points, 0.28-0.45 mm where they are hops, 0.12-0.19 mm where they are bounces, so that
integration error does not move a point from one side to the other.) A bounce is counted and
reported as such, and no steady value averages it: a soft spring whose apexes alternate 14.8 mm
and 0.005 mm hops 14.8 mm, with a bounce between hops.

**Whole periods.** The steady values are taken over the hops of a run's second half, in whole
periods of the hops' pattern: where their apexes alternate high and low (a period-2 hop: the
apexes two apart agree at least twice as well, on average, as neighbouring ones), heights are
averaged over an even number of hops, and periods and energies over an even number of hop
intervals, each ending at the last hop, so that an odd count does not weigh one of the two
hops more (up to 3.3 % of the mean in a 10-s trial). Otherwise over all of them.
"""

from __future__ import annotations

import numpy as np


def is_hop(heights_m: np.ndarray, min_clearance_m: float) -> np.ndarray:
    """Per apex: True for a hop (foot apex height >= ``min_clearance_m`` [m]), False for a
    ground bounce."""
    return np.asarray(heights_m, dtype=float) >= min_clearance_m


def hop_period(heights_m: np.ndarray) -> int:
    """Hops per period of a sequence of hop apex heights [m]: 2 where they alternate (the
    mean ``|h[i+2] - h[i]|`` below half the mean ``|h[i+1] - h[i]|``; at least three
    heights), else 1."""
    h = np.asarray(heights_m, dtype=float)
    if h.size < 3:
        return 1
    return 2 if np.abs(h[2:] - h[:-2]).mean() < 0.5 * np.abs(np.diff(h)).mean() else 1


def steady_hops(times_s: np.ndarray, heights_m: np.ndarray, duration_s: float,
                min_clearance_m: float) -> tuple[np.ndarray, int]:
    """The hops of a run's second half and their period.

    Parameters
    ----------
    times_s, heights_m : ndarray
        Every foot apex of the run: its time [s] and foot height [m].
    duration_s : float
        The run's length [s].
    min_clearance_m : float
        The least apex height of a hop [m] (lower ones are ground bounces).

    Returns
    -------
    indices : ndarray of int
        The hops after ``duration_s / 2``, indices into the apexes, in time order.
    period : int
        Their hops per period (:func:`hop_period`).
    """
    times, heights = np.asarray(times_s, dtype=float), np.asarray(heights_m, dtype=float)
    late = np.nonzero((times > duration_s / 2) & is_hop(heights, min_clearance_m))[0]
    return late, hop_period(heights[late])


def whole_periods(indices: np.ndarray, period: int, *, intervals: bool = False) -> np.ndarray:
    """The last of ``indices`` that make whole periods: a multiple of ``period`` of them, or
    (``intervals``) of the intervals between them."""
    count = indices.size - 1 if intervals else indices.size
    return indices[count % period:] if count > 0 else indices


def contact_phase(ground_contact: np.ndarray, foot_height_m: np.ndarray) -> np.ndarray:
    """The phase of each point of a run, from its ground-contact flag and foot height [m].

    ``stance`` where the ground holds the foot; ``release`` where the contact has ended but the
    foot is still below the ground's rest level (it rises faster than the compliant ground
    relaxes behind it: for a few ms after each lift-off, down to about -2 mm on the shipped
    model); ``flight`` above the ground.
    """
    return np.where(np.asarray(ground_contact) > 0.5, "stance",
                    np.where(np.asarray(foot_height_m) < 0, "release", "flight")).astype(object)


__all__ = ["contact_phase", "hop_period", "is_hop", "steady_hops", "whole_periods"]
