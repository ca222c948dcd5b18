"""The straightforward baseline: the hopper's equations as a plain Python right-hand side with
if-switches, integrated by ``scipy.integrate.solve_ivp`` (LSODA) with a 1 kHz output grid.

This is how one would write the paper's model without leap-opt; the benchmark measures leap-opt
against it in the same run. Written independently of ``leap_opt.hoppers.leap.dynamics`` on purpose.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from leap_opt.hoppers.leap.model import Model


def rhs_factory(model: Model):
    """A Python RHS ``f(t, x)`` for ``x = [q1, q2, q1', q2', I]`` with eqs (1)-(6)."""
    m1, m2, g = model.torso_mass_kg, model.foot_mass_kg, model.gravity_m_s2
    k, b, l0 = model.spring.stiffness_N_m, model.damping_N_s_m, model.spring.rest_length_m
    c = model.coil
    R, L, vmax_coil = c.resistance_ohm, c.inductance_H, c.max_voltage_V
    lo, hi = model.stroke.min_m, model.stroke.max_m
    kg, vmax = model.ground.stiffness_N_m, model.ground.max_relaxation_speed_m_s
    thresh = model.controller.flight_threshold_m
    nodes = np.linspace(lo, hi, len(c.force_constant_profile))
    profile = c.force_constant_N_A * np.asarray(c.force_constant_profile)

    def law(d, d_rate):
        return kg * d * (1 + d_rate / vmax) if d > 0 and d_rate > -vmax else 0.0

    def rhs(t, x):
        q1, q2, v1, v2, current = x
        kf = np.interp(q2, nodes, profile)
        kb = kf if c.back_emf_V_s_m is None else c.back_emf_V_s_m
        if q2 > thresh:
            volts = 0.0
        elif v2 < 0:
            volts = -vmax_coil
        else:
            volts = vmax_coil
        ground = law(q2 - q1, v2 - v1)
        stops = law(lo - q2, -v2) - law(q2 - hi, v2)
        leg = k * (l0 - q2) - b * v2 + kf * current + stops
        a1 = (leg - m1 * g) / m1
        a_foot = (-leg - m2 * g + ground) / m2
        return [v1, v2, a1, a1 - a_foot, (volts - R * current - kb * v2) / L]

    return rhs


def steady_state_height(model: Model, duration: float = 10.0, rtol: float = 1e-4,
                        atol: float = 1e-5) -> float:
    """Mean foot apex height over the second half, from the 1 kHz output of LSODA [m]."""
    x0 = [model.initial.torso_height_m, model.initial.stroke_m, 0.0, 0.0, 0.0]
    t_eval = np.linspace(0.0, duration, int(round(duration * 1000)) + 1)
    sol = solve_ivp(rhs_factory(model), (0.0, duration), x0, method="LSODA", t_eval=t_eval,
                    rtol=rtol, atol=atol)
    foot = sol.y[0] - sol.y[1]
    rate = np.gradient(foot, sol.t)
    peaks = np.nonzero((rate[:-1] > 0) & (rate[1:] <= 0) & (foot[:-1] > 0))[0]
    late = peaks[sol.t[peaks] > duration / 2]
    return float(foot[late].max(initial=0.0) if late.size == 0 else foot[late].mean())
