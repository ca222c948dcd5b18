"""One shooting interval's map: a fixed-step Rosenbrock method (one CasADi expression with
exact derivatives) or SUNDIALS CVODES, of a mode of the hopper's declaration, with the energy
the supply delivered and the copper loss.

The shooting state is the declaration's states, then the energy delivered and the copper loss
[J] (:data:`ELECTRICAL`, :data:`COPPER`: their offsets after the states)."""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any

import casadi as ca

from ..core.hop_plan import HopPlan
from ..core.hopper import Shape, hopper_of, shape_of
from ..engines.integration import SHOOTING_TOLERANCES
from .problem import INTEGRATORS

#: The rows of the energy delivered and the copper loss, after the declaration's states.
ELECTRICAL, COPPER = 0, 1


def _rosenbrock_interval(rhs: ca.Function, n: int, substeps: int) -> ca.Function:
    """``x(h)`` from ``x(0)`` under constant ``u`` by ``substeps`` steps of ROS2 (Verwer et al.
    1999: L-stable, second order, gamma = 1 + 1/sqrt(2)), one linear solve per stage.

    The two integrals after the ``n`` states do not feed back, so the Jacobian of the
    whole state is block lower triangular and ROS2's stages of the integrals follow from the
    states' by a product, without a larger solve. Integrated so, and not by a quadrature
    rule on the steps' ends, a linear integrand keeps ROS2's exact balance (that rule misses the
    current's transients after every voltage step: 10 to 100 times the error of one interval,
    0.3 % of the energy per hop at 95 stance intervals)."""
    x = ca.SX.sym("x", n + 2)
    u, h = ca.SX.sym("u"), ca.SX.sym("h")
    p = ca.SX.sym("p", rhs.size1_in(2))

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
    x = ca.SX.sym("x", rhs.size1_in(0))
    u, h = ca.SX.sym("u"), ca.SX.sym("h")
    p = ca.SX.sym("p", rhs.size1_in(2))
    dae = {"x": x, "p": ca.vertcat(u, h, p), "ode": h * rhs(x, u, p)}
    rtol, atol = SHOOTING_TOLERANCES
    integrator = ca.integrator("cvodes_interval", "cvodes", dae, 0.0, 1.0,
                               {"abstol": atol, "reltol": rtol})
    xs, us, hs = ca.MX.sym("x", x.shape[0]), ca.MX.sym("u"), ca.MX.sym("h")
    ps = ca.MX.sym("p", p.shape[0])
    xf = integrator(x0=xs, p=ca.vertcat(us, hs, ps))["xf"]
    return ca.Function("interval", [xs, us, hs, ps], [xf], ["x0", "u", "h", "p"], ["xf"])


@lru_cache(maxsize=16)
def interval_function(plan: HopPlan, shape: Shape, mode: tuple[tuple[str, float], ...],
                      integrator: str, substeps: int) -> ca.Function:
    """The map ``(x0, u [V], h [s], p) -> x(h)`` of one shooting interval in the declared
    ``mode`` (the flags it sets, :class:`~leap_opt.core.hop_plan.ShootingPhase`) of
    ``shape``'s system, for the model's parameter entries ``p`` (the system's
    ``model_slots``).

    The state is the declaration's states, then the energy delivered and the copper loss [J].
    The intervals integrate the power the supply delivers and the power the coil converts
    (:meth:`~leap_opt.core.hop_plan.HopPlan.converted_power`), both linear in the current; the
    copper loss, quadratic in it, follows from the circuit's balance with the field's stored
    energy, so that it is as accurate as the rest. No guard acts within an interval.
    """
    system = shape.system(0)
    n, slots = len(system.state_names), system.model_slots
    x = ca.vertcat(system.x, ca.SX.sym("energy", 2))
    u = ca.SX.sym("u")
    p = ca.SX.sym("p", slots.stop - slots.start)
    flags = dict(mode)
    unknown = set(flags) - set(system.flags)
    if unknown:
        raise ValueError(f"{system.name} declares no flag {', '.join(sorted(unknown))}")
    full = ca.vertcat(*(
        p[i - slots.start] if slots.start <= i < slots.stop
        else u if name == system.input else flags.get(name, 0.0)  # no guards: no release
        for i, name in enumerate(system.parameter_names)))
    supplied = system.integrands[system.integral_index(plan.supplied) - system.n_state]
    expr = ca.vertcat(system.flow, supplied, plan.converted_power(shape))
    expr, magnetic = ca.substitute([expr, system.stored_energies[plan.magnetic]], [system.p],
                                   [full])
    rhs = ca.Function("rhs", [x, u, p], [expr])
    if integrator == "rosenbrock":
        inner, sym = _rosenbrock_interval(rhs, n, substeps), ca.SX
    elif integrator == "cvodes":
        inner, sym = _cvodes_interval(rhs), ca.MX
    else:
        raise ValueError(f"integrator must be one of {', '.join(INTEGRATORS)}, got "
                         f"{integrator!r}")
    field = ca.Function("magnetic", [system.x, p], [magnetic])
    x0, us, hs = sym.sym("x0", n + 2), sym.sym("u"), sym.sym("h")
    ps = sym.sym("p", p.shape[0])
    electrical, copper = n + ELECTRICAL, n + COPPER
    end = inner(ca.vertcat(x0[:copper], 0), us, hs, ps)
    # V I = R I^2 + d(field energy)/dt + (converted power), the circuit's balance
    loss = (x0[copper] + end[electrical] - x0[electrical]
            - (field(end[:n], ps) - field(x0[:n], ps)) - end[copper])
    return ca.Function("interval", [x0, us, hs, ps], [ca.vertcat(end[:copper], loss)],
                       ["x0", "u", "h", "p"], ["xf"], {"cse": True} if sym is ca.SX else {})


def phase_interval(model: Any, phase: str, integrator: str, substeps: int) -> ca.Function:
    """:func:`interval_function` of the phase named ``phase`` of the plan of ``model``'s kind
    of hopper (with its parameter entries: ``shape_of(model).parameters(model)``).

    Raises
    ------
    ValueError
        If the kind has no plan, or its plan no such phase.
    """
    plan = hopper_of(model).optimal_hop
    if plan is None:
        raise ValueError(f"the {hopper_of(model).name} has no plan of an optimal hop")
    modes = {p.name: p.mode for p in plan.phases(flight_actuation=True)}
    if phase not in modes:
        raise ValueError(f"the {hopper_of(model).name}'s plan has no phase {phase!r} (it has "
                         f"{', '.join(modes)})")
    return interval_function(plan, shape_of(model), modes[phase], integrator, substeps)
