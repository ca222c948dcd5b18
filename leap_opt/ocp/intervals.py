"""One shooting interval's map: a fixed-step Rosenbrock method (one CasADi expression with
exact derivatives) or SUNDIALS CVODES, with the energy drawn and the copper loss."""

from __future__ import annotations

import math
from functools import lru_cache

import casadi as ca

from ..dynamics import ENERGY_ROW, MODE_NAMES, STATE_NAMES, HopperDynamics, ModelShape, State
from ..integration import SHOOTING_TOLERANCES
from .problem import INTEGRATORS

#: The shooting state: ``STATE_NAMES``, then the electrical energy in and the copper loss [J]
#: (rows ``_ELECTRICAL`` and ``_COPPER``, as in the simulator's integrated state).
_N_STATE = len(STATE_NAMES) + 2
_ELECTRICAL, _COPPER = ENERGY_ROW["electrical_in_J"], ENERGY_ROW["copper_loss_J"]
assert (_ELECTRICAL, _COPPER) == (len(STATE_NAMES), len(STATE_NAMES) + 1)


def _rosenbrock_interval(rhs: ca.Function, substeps: int) -> ca.Function:
    """``x(h)`` from ``x(0)`` under constant ``u`` by ``substeps`` steps of ROS2 (Verwer et al.
    1999: L-stable, second order, gamma = 1 + 1/sqrt(2)), one linear solve per stage.

    The two integrals after the hopper's five states do not feed back, so the Jacobian of the
    whole state is block lower triangular and ROS2's stages of the integrals follow from the
    five states' by a product, without a larger solve. Integrated so, and not by a quadrature
    rule on the steps' ends, a linear integrand keeps ROS2's exact balance (that rule misses the
    current's transients after every voltage step: 10 to 100 times the error of one interval,
    0.3 % of the energy per hop at 95 stance intervals)."""
    x = ca.SX.sym("x", _N_STATE)
    u, h = ca.SX.sym("u"), ca.SX.sym("h")
    p = ca.SX.sym("p", rhs.size1_in(2))
    n = len(STATE_NAMES)

    def f(state: ca.SX) -> ca.SX:
        return rhs(ca.vertcat(state, 0, 0), u, p)

    mech = ca.SX.sym("mech", n)
    jac = ca.Function("rhs_jacobian", [mech, u, p], [ca.jacobian(f(mech), mech)])
    gamma, dt = 1 + 1 / math.sqrt(2), h / substeps
    xk, energy = x[:n], x[n:]
    rate = f(xk)
    for _ in range(substeps):
        j = jac(xk, u, p)
        w = ca.SX.eye(n) - gamma * dt * j[:n, :]
        k1 = ca.solve(w, rate[:n])
        e1 = rate[n:] + gamma * dt * ca.mtimes(j[n:, :], k1)
        stage = f(xk + dt * k1)
        k2 = ca.solve(w, stage[:n] - 2 * k1)
        e2 = stage[n:] - 2 * e1 + gamma * dt * ca.mtimes(j[n:, :], k2)
        xk = xk + dt * (1.5 * k1 + 0.5 * k2)
        energy = energy + dt * (1.5 * e1 + 0.5 * e2)
        rate = f(xk)
    return ca.Function("interval", [x, u, h, p], [ca.vertcat(xk, energy)],
                       ["x0", "u", "h", "p"], ["xf"], {"cse": True})


def _cvodes_interval(rhs: ca.Function) -> ca.Function:
    """``x(h)`` from ``x(0)`` under constant ``u`` by CVODES (time scaled by ``h``)."""
    x = ca.SX.sym("x", _N_STATE)
    u, h = ca.SX.sym("u"), ca.SX.sym("h")
    p = ca.SX.sym("p", rhs.size1_in(2))
    dae = {"x": x, "p": ca.vertcat(u, h, p), "ode": h * rhs(x, u, p)}
    rtol, atol = SHOOTING_TOLERANCES
    integrator = ca.integrator("cvodes_interval", "cvodes", dae, 0.0, 1.0,
                               {"abstol": atol, "reltol": rtol})
    xs, us, hs = ca.MX.sym("x", _N_STATE), ca.MX.sym("u"), ca.MX.sym("h")
    ps = ca.MX.sym("p", p.shape[0])
    xf = integrator(x0=xs, p=ca.vertcat(us, hs, ps))["xf"]
    return ca.Function("interval", [xs, us, hs, ps], [xf], ["x0", "u", "h", "p"], ["xf"])


@lru_cache(maxsize=16)
def interval_function(shape: ModelShape, ground: bool, integrator: str,
                      substeps: int) -> ca.Function:
    """The map ``(x0, u [V], h [s], p) -> x(h)`` of one shooting interval, in stance
    (``ground``) or in flight, for physical parameters ``p``
    (:func:`~leap_opt.dynamics.physical_parameters`).

    The state is ``q1, q2, q1', q2', I`` and the energy drawn and the copper loss [J] (the
    latter from the circuit's energy balance, so that it is as accurate as the rest). The
    stroke stops are left out (the problem keeps the stroke between them); in stance the ground
    is the compliant law of eq (5).
    """
    dyn = HopperDynamics(shape, 0)
    x = ca.vertcat(dyn.x, dyn.energy[:2])
    u = ca.SX.sym("u")
    p = ca.SX.sym("p", dyn.p.shape[0] - len(MODE_NAMES) - 1)
    mode = ca.vertcat(1.0 if ground else 0.0, 0.0, 0.0, u, 0.0, 0.0)  # no guards: no release
    # integrated: the state, the electrical energy in and the back-EMF's work, both linear in
    # the current (the copper loss, quadratic in it, follows from the circuit's balance)
    current, v2 = dyn.x[State.CURRENT], dyn.x[State.Q2_DOT]
    expr = ca.vertcat(dyn.ode, dyn.quad[0], dyn.back_emf_constant * current * v2)
    expr, inductance = ca.substitute([expr, dyn["L"]], [dyn.p], [ca.vertcat(p, mode)])
    rhs = ca.Function("rhs", [x, u, p], [expr])
    if integrator == "rosenbrock":
        inner, sym = _rosenbrock_interval(rhs, substeps), ca.SX
    elif integrator == "cvodes":
        inner, sym = _cvodes_interval(rhs), ca.MX
    else:
        raise ValueError(f"integrator must be one of {', '.join(INTEGRATORS)}, got "
                         f"{integrator!r}")
    x0, us, hs = sym.sym("x0", _N_STATE), sym.sym("u"), sym.sym("h")
    ps = sym.sym("p", p.shape[0])
    end = inner(ca.vertcat(x0[:_COPPER], 0), us, hs, ps)
    i0, i1 = x0[State.CURRENT], end[State.CURRENT]
    # V I = R I^2 + d(L I^2 / 2)/dt + Kb q2' I, eq (2) times I
    copper = (x0[_COPPER] + end[_ELECTRICAL] - x0[_ELECTRICAL]
              - 0.5 * ca.Function("L", [p], [inductance])(ps) * (i1 ** 2 - i0 ** 2)
              - end[_COPPER])
    return ca.Function("interval", [x0, us, hs, ps], [ca.vertcat(end[:_COPPER], copper)],
                       ["x0", "u", "h", "p"], ["xf"], {"cse": True} if sym is ca.SX else {})
