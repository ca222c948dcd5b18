"""Optimal voltage profiles for a steady hop: multiple shooting, solved by IPOPT.

The hop runs apex to apex through a fixed sequence of phases with free durations:

1. **flight down**, from the apex (foot clearance ``H``) to touchdown. Without flight actuation
   the leg hangs on its extended stop, so the fall is ballistic and exact in closed form:
   touchdown at ``q1 = q2 = max`` with ``q1' = -sqrt(2 g H)``. With flight actuation it is
   integrated like the other phases (the coil may retract the leg).
2. **stance**, from touchdown to lift-off: the compliant ground of eq (5) exactly as the
   simulator has it (``F = kg d (1 + d'/vmax)``, positive throughout: penetration ``d >= 0`` and
   ``vmax + d' >= 0`` at every node), ending when the ground stops pushing
   (``vmax + d' = 0``, how the simulator's lift-offs happen).
3. **flight up, free leg**, from lift-off until the stroke reaches its extended stop.
4. the **stop impact**, taken as plastic (the foot takes the torso's velocity, momentum is
   kept), then the **locked ascent**, ballistic and closed form, to the next apex.

Periodicity closes the hop: the apex height at the end equals ``H``.

Why this formulation: the stroke stops and the ground are stiff, nearly plastic contacts
(``kg d / vmax`` ~ 1400 N s/m at 1 mm). Integrating them inside a shooting interval made
IPOPT crawl or stall (their force law is only continuous, and the leg *rests* on the extended
stop in flight, right at the kink). So the stops are state constraints (the stroke stays within
``[min, max]`` at every node) with a plastic impact where the leg must hit the extended stop,
and the ground is the exact compliant law in stance, where it is smooth. The answer is judged
by the full hybrid simulator (:func:`replay`).

Each phase is split into intervals with one voltage each (``|V| <= Vmax``); the stance grid is
graded towards touchdown, where the landing transient lasts about a millisecond, and towards
lift-off, where the optimal voltage changes fastest. Each interval
is integrated either by a fixed-step Rosenbrock method (``rosenbrock``: ROS2, a linearly
implicit, L-stable Runge-Kutta method, ``substeps`` steps per interval, so the whole transcription
is one CasADi expression with exact derivatives) or by SUNDIALS CVODES (``cvodes``: adaptive,
slower). Without flight actuation the voltage is zero off the ground, like the bang-bang law.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from .controllers import HOP_PHASES, BangBang, VoltageProfile
from .dynamics import (ENERGY_ROW, MODE_NAMES, PARAMETER_FIELDS, PHYSICAL_NAMES, STATE_NAMES,
                       HopperDynamics, ModelShape, State, model_shape, physical_parameters)
from .errors import InputError, interruptible
from .io import RunFolder, data_frame, shipped_file
from .model import Model, field_value, with_fields
from .hybrid import HybridRun, apex_segments
from .integration import PRECISE_TOLERANCES, SHOOTING_TOLERANCES, Integration, prepared
from .orbit import NoFlight, Orbit, last_apex_state, periodic_orbit
from .schema import Config, ProblemFile, check, read_config, to_dict
from .simulation import solver_for_model, start_state
from .status import Status

if TYPE_CHECKING:  # pandas is imported where it is used
    import pandas as pd

OBJECTIVES = ("height", "energy", "copper_loss")
INTEGRATORS = ("rosenbrock", "cvodes")
HESSIANS = ("exact", "limited-memory")
#: The shipped default problem.
DEFAULT_PROBLEM = shipped_file("problems", "optimal_hop.yaml")
#: Fields a joint co-design may make decision variables of the optimal-control problem.
DESIGNABLE_FIELDS = (*PARAMETER_FIELDS, "coil.max_voltage_V")

# scales of the decision variables: states [m, m, m/s, m/s, A, J, J], heights [m], times [s]
_STATE_SCALE = np.array([0.01, 0.01, 1.0, 1.0, 1.0, 1.0, 1.0])
_HEIGHT_SCALE, _TIME_SCALE = 0.01, 0.1
#: The shooting state: ``STATE_NAMES``, then the electrical energy in and the copper loss [J]
#: (rows ``_ELECTRICAL`` and ``_COPPER``, as in the simulator's integrated state).
_N_STATE = len(STATE_NAMES) + 2
_ELECTRICAL, _COPPER = ENERGY_ROW["electrical_in_J"], ENERGY_ROW["copper_loss_J"]
assert (_ELECTRICAL, _COPPER) == (len(STATE_NAMES), len(STATE_NAMES) + 1)


@dataclass(frozen=True)
class Intervals(Config):
    """Shooting intervals per phase (one voltage each). ``flight_down`` is used only with
    flight actuation (otherwise that phase is in closed form)."""

    flight_down: int = field(default=20, metadata=check(ge=1))
    stance: int = field(default=140, metadata=check(ge=20))
    flight_up: int = field(default=7, metadata=check(ge=1))

    def with_total(self, total: int, flight_actuation: bool) -> Intervals:
        """``total`` intervals over the integrated phases, shared as these are (at least one
        per phase; ``ValueError`` if that leaves stance fewer than 20)."""
        names = ("flight_down", "stance", "flight_up") if flight_actuation else \
            ("stance", "flight_up")
        counts = np.array([getattr(self, n) for n in names], dtype=float)
        shares = np.maximum(np.round(total * counts / counts.sum()), 1).astype(int)
        shares[names.index("stance")] = total - (shares.sum() - shares[names.index("stance")])
        return dataclasses.replace(self, **dict(zip(names, map(int, shares))))

    def scaled(self, factor: int) -> Intervals:
        """Every phase's intervals times ``factor`` (for refinement studies)."""
        return Intervals(self.flight_down * factor, self.stance * factor,
                         self.flight_up * factor)


@dataclass(frozen=True)
class Limits(Config):
    """Optional limits on the profile: peak current [A] (at every node), RMS current over a
    hop [A] (a thermal limit: copper loss / (R period)), voltage slew between neighbouring
    intervals [V/s]."""

    peak_current_A: float | None = field(default=None, metadata=check(gt=0))
    rms_current_A: float | None = field(default=None, metadata=check(gt=0))
    slew_rate_V_s: float | None = field(default=None, metadata=check(gt=0))


@dataclass(frozen=True)
class OptimalHopProblem(ProblemFile):
    """An optimal-control problem for one steady hop (``problems/optimal_hop.yaml``).

    ``objective``: ``height`` maximises the apex foot clearance; ``energy`` (electrical energy
    drawn per hop) and ``copper_loss`` minimise it at ``required_height_m`` or more (by default
    the bang-bang orbit's height: what could the same hop cost?). ``hessian`` is IPOPT's
    (``exact`` or ``limited-memory``), ``tolerance`` its ``tol`` and ``max_iterations`` its
    ``max_iter``; ``replay_hops`` the length of the open-loop replay; ``simulator`` the engine
    and tolerances of the hybrid simulator for the bang-bang orbit the solve starts from and for
    the replay (unset tolerances: :data:`~leap_opt.integration.PRECISE_TOLERANCES`; the
    ``integrator`` above is the shooting intervals' own). ``model`` is a model file relative to
    the problem file; ``--model`` overrides it.
    """

    name: str
    objective: str = field(default="height", metadata=check(choices=OBJECTIVES))
    required_height_m: float | None = field(default=None, metadata=check(gt=0))
    intervals: Intervals = field(default_factory=Intervals)
    flight_actuation: bool = False
    integrator: str = field(default="rosenbrock", metadata=check(choices=INTEGRATORS))
    substeps: int = field(default=4, metadata=check(ge=1))
    limits: Limits = field(default_factory=Limits)
    hessian: str = field(default="exact", metadata=check(choices=HESSIANS))
    tolerance: float = field(default=1e-6, metadata=check(gt=0))
    max_iterations: int = field(default=500, metadata=check(ge=1))
    replay_hops: int = field(default=10, metadata=check(ge=1))
    simulator: Integration = field(default_factory=Integration)
    model: str | None = None


def load_optimal_hop_problem(path: str | Path | None = None) -> tuple[OptimalHopProblem, Path]:
    """Read and validate a problem file (the shipped one by default)."""
    return read_config(OptimalHopProblem, path, DEFAULT_PROBLEM)


@dataclass(frozen=True)
class Phase:
    """One phase of an optimal hop: its intervals' start times [s, from the apex], lengths [s]
    and voltages [V], and the states at its nodes (``nodes``: rows ``q1, q2, q1', q2', I``,
    one column per interval boundary, first and last included)."""

    name: str
    start_s: float
    durations_s: np.ndarray
    voltages_V: np.ndarray
    nodes: np.ndarray

    @property
    def node_times_s(self) -> np.ndarray:
        """Times of the nodes [s from the apex]."""
        return self.start_s + np.concatenate([[0.0], np.cumsum(self.durations_s)])


@dataclass(frozen=True)
class Replay:
    """The optimal profile played open loop in the full hybrid simulator.

    ``mode`` is ``open loop`` (the apex heights of ``hops`` hops from the periodic state all
    stay within 2 % of the prediction; ``height_m`` is their mean over the second half) or
    ``one hop`` (the open-loop orbit drifts off, as an unstable one would; ``height_m`` is the
    apex after one hop from the periodic state, which is what the prediction is about).
    """

    mode: str
    height_m: float
    energy_per_hop_J: float
    apex_heights_m: np.ndarray
    run: HybridRun


@dataclass(frozen=True)
class OptimalHop:
    """The solution of an :class:`OptimalHopProblem`.

    Attributes
    ----------
    status : Status
        ``optimal``, ``acceptable`` (IPOPT's reduced tolerances), ``infeasible`` or
        ``not converged`` (the message gives IPOPT's status).
    objective : str
        The objective solved.
    height_m : float
        Apex foot clearance of the periodic hop [m].
    energy_per_hop_J, copper_loss_per_hop_J : float
        Electrical energy drawn and lost in the coil's resistance per hop [J].
    period_s : float
        Apex to apex [s].
    phases : list of Phase
        The integrated phases (``flight_down`` only with flight actuation).
    durations_s : dict of str to float
        Every phase's length, closed-form ones included (``flight_down``, ``stance``,
        ``flight_up``, ``locked_ascent``).
    design : dict of str to float
        Values of the designed model fields (empty without a design).
    solver : dict
        IPOPT's ``return_status``, ``iterations``, ``wall_time_s`` (solve), ``build_time_s``.
    message : str
        For people.
    simulator : Integration
        How the hybrid simulator ran the bang-bang orbit and the replay: the engine that ran
        and the tolerances used.
    """

    status: Status
    objective: str
    height_m: float
    energy_per_hop_J: float
    copper_loss_per_hop_J: float
    period_s: float
    phases: list[Phase]
    durations_s: dict[str, float]
    design: dict[str, float]
    solver: dict[str, Any]
    message: str
    simulator: Integration
    bang_bang: Orbit | None = None
    bang_bang_hop: HybridRun | None = None
    replay: Replay | None = None
    #: IPOPT's primal and dual values at the end, to warm-start a problem of the same shape
    #: (``optimal_hop(..., start=hop)``)
    warm_start: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)
    #: What was solved: the problem and the model (before the design)
    problem: OptimalHopProblem | None = field(default=None, repr=False)
    model: Model | None = field(default=None, repr=False)

    def trajectory(self, model: Model | None = None, points: int = 40) -> dict[str, np.ndarray]:
        """The hop apex to apex [s from the apex]: the integrated phases at their nodes, the
        closed-form flights at ``points`` times each. Columns ``time_s``, ``phase``,
        ``voltage_V`` (the voltage from that time on), ``STATE_NAMES`` and ``foot_height_m``.
        ``model`` is the one solved (by default :attr:`model`).
        """
        design_model = with_design(model or self.model, self.design)
        g, q_max = design_model.gravity_m_s2, design_model.stroke.max_m
        rows: list[tuple[np.ndarray, str, np.ndarray, np.ndarray]] = []

        def ballistic(t0: float, duration: float, y0: float, v0: float, name: str) -> None:
            tau = np.linspace(0.0, duration, points)
            states = np.zeros((len(STATE_NAMES), points))
            states[State.Q2] = q_max
            states[State.Q1] = q_max + y0 + v0 * tau - 0.5 * g * tau ** 2
            # the locked leg: q2 at its stop, q2' = 0, no current
            states[State.Q1_DOT] = v0 - g * tau
            rows.append((t0 + tau, name, np.zeros(points), states))

        phases = {p.name: p for p in self.phases}
        if "flight_down" not in phases:
            ballistic(0.0, self.durations_s["flight_down"], self.height_m, 0.0, "flight_down")
        for phase in self.phases:
            voltages = np.append(phase.voltages_V, 0.0)
            rows.append((phase.node_times_s, phase.name, voltages, phase.nodes))
        lock = self.phases[-1]
        q1, q2, v1, v2, _ = lock.nodes[:, -1]
        m1, m2 = design_model.torso_mass_kg, design_model.foot_mass_kg
        ascent = (m1 * v1 + m2 * (v1 - v2)) / (m1 + m2)
        ballistic(lock.node_times_s[-1], self.durations_s["locked_ascent"], q1 - q2,
                  ascent, "locked_ascent")
        columns: dict[str, Any] = {
            "time_s": np.concatenate([r[0] for r in rows]),
            "phase": np.concatenate([np.full(r[0].size, r[1], dtype=object) for r in rows]),
            "voltage_V": np.concatenate([r[2] for r in rows])}
        states = np.column_stack([r[3] for r in rows])
        columns.update({name: states[i] for i, name in enumerate(STATE_NAMES)})
        columns["foot_height_m"] = states[State.Q1] - states[State.Q2]
        return columns

    @property
    def success(self) -> bool:
        """True for ``optimal`` and ``acceptable``."""
        return self.status in (Status.OPTIMAL, Status.ACCEPTABLE)

    def controller(self) -> VoltageProfile:
        """The profile as a controller for the simulator: per phase, against the time since
        the phase began (the locked ascent and, without flight actuation, the flights at 0 V).
        """
        by_name = {p.name: p for p in self.phases}
        durations, voltages = [], []
        for name in HOP_PHASES:
            phase = by_name.get(name)
            if phase is None:
                durations.append((math.inf,))
                voltages.append((0.0,))
            elif name == "flight_up":  # then the locked ascent, unpowered
                durations.append((*phase.durations_s, math.inf))
                voltages.append((*phase.voltages_V, 0.0))
            else:
                durations.append(tuple(phase.durations_s))
                voltages.append(tuple(phase.voltages_V))
        return VoltageProfile.from_arrays(durations, voltages)

    def to_pandas(self) -> pd.DataFrame:
        """:meth:`trajectory` as a DataFrame (the table of ``profile.csv``)."""
        return data_frame(self.trajectory())

    def summary(self) -> dict[str, Any]:
        """What ``optimize --json`` prints (and its manifest records)."""
        orbit, played = self.bang_bang, self.replay
        return {
            "status": self.status, "objective": self.objective, "message": self.message,
            "height_m": self.height_m, "energy_per_hop_J": self.energy_per_hop_J,
            "copper_loss_per_hop_J": self.copper_loss_per_hop_J, "period_s": self.period_s,
            "durations_s": self.durations_s, "design": self.design,
            "bang_bang_height_m": orbit.apex_height_m if orbit else math.nan,
            "bang_bang_energy_per_hop_J": orbit.electrical_energy_per_hop_J if orbit
            else math.nan,
            "replay_height_m": played.height_m if played else math.nan,
            "replay_mode": played.mode if played else "not replayed",
            "replay_apex_heights_m": played.apex_heights_m if played else [],
            "replay_energy_per_hop_J": played.energy_per_hop_J if played else math.nan,
            "solver": self.solver}

    def report(self) -> str:
        """The human summary ``optimize`` prints: the hopper, IPOPT's work, the apex and
        energies against the bang-bang orbit's, the replay and the phases (heights in mm).
        A failure's reason is not repeated here: ``message`` has it."""
        problem, model = self.problem, with_design(self.model, self.design)
        where = "in flight too" if problem.flight_actuation else "in stance only"
        s = self.solver
        lines = [f"{problem.name}: {model.label}; k = {model.spring.stiffness_N_m:g} N/m, "
                 f"{100 * model.spring.damping_ratio:g} % critical damping (b = "
                 f"{model.damping_N_s_m:.3g} N s/m); objective {self.objective}, voltage "
                 f"{where}",
                 f"  {self.status if self.success else 'IPOPT'}: {s['iterations']} iterations "
                 f"(limit {problem.max_iterations}), {s['wall_time_s']:.2f} s (set-up "
                 f"{s['build_time_s']:.2f} s), {s['integrator']} intervals"]
        if not self.success:
            lines.append("  (the numbers below are IPOPT's last iterate, not a solution)")
        orbit = self.bang_bang
        if self.objective != "height":
            required = problem.required_height_m or (orbit.apex_height_m if orbit
                                                     else math.nan)
            lines.append(f"  required apex height {1000 * required:.2f} mm"
                         + ("" if problem.required_height_m else " (the bang-bang orbit's)"))
        if orbit is not None:
            gain = 100 * (self.height_m / orbit.apex_height_m - 1)
            lines.append(f"  apex {1000 * self.height_m:.2f} mm (bang-bang orbit "
                         f"{1000 * orbit.apex_height_m:.2f} mm, {gain:+.1f} %); energy per hop "
                         f"{self.energy_per_hop_J:.2f} J (bang-bang "
                         f"{orbit.electrical_energy_per_hop_J:.2f} J), copper loss "
                         f"{self.copper_loss_per_hop_J:.2f} J")
        if self.objective == "height":
            lines.append("  (the energies are this profile's: the height objective does not "
                         "price them, and equally high profiles differ)")
        if self.replay is not None:
            r = self.replay
            error = 100 * (r.height_m / self.height_m - 1)
            lines.append(f"  replayed in the simulator: {1000 * r.height_m:.2f} mm "
                         f"({error:+.2f} %, {r.mode}, {r.apex_heights_m.size} hops)")
            if abs(error) > 2:
                lines.append("  the replay disagrees with the prediction by more than 2 %: too "
                             "few intervals, or an open-loop orbit that drifts off")
        d = self.durations_s
        free_leg = (f"free leg {d['flight_up']:.4f}" if d["flight_up"] > 1e-6
                    else "no free leg (lift-off on the extended stop)")
        lines.append(f"  period {self.period_s:.4f} s: fall {d['flight_down']:.4f}, stance "
                     f"{d['stance']:.4f}, {free_leg}, locked ascent {d['locked_ascent']:.4f} s")
        return "\n".join(lines)

    def write(self, folder: RunFolder) -> None:
        """``profile.csv`` (:meth:`trajectory`) and ``optimize.png`` into a run folder."""
        from .plots import plot_optimal_hop
        folder.write_csv("profile.csv", self.trajectory())
        plot_optimal_hop(self, self.model, folder.file("optimize.png"))

    def __repr__(self) -> str:
        return (f"OptimalHop({self.status}, objective {self.objective}, height "
                f"{1000 * self.height_m:.2f} mm, {self.energy_per_hop_J:.2f} J per hop, "
                f"{sum(p.durations_s.size for p in self.phases)} intervals)")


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
    (``ground``) or in flight, for physical parameters ``p`` (:func:`physical_parameters`).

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


def _stance_fractions(n: int) -> np.ndarray:
    """Interval lengths as fractions of the stance, graded towards both ends by factors of 1.5:
    from 1/50 of the uniform length at touchdown (the landing transient lasts about a
    millisecond) and from 1/5 at lift-off (where the optimal voltage changes fastest; with a
    uniform end the optimal height moved by 0.6 % when 95 stance intervals were doubled, graded
    by 0.05 %)."""
    k = np.arange(n)
    weights = np.minimum.reduce([np.ones(n), 0.02 * 1.5 ** k, 0.2 * 1.5 ** (n - 1 - k)])
    return weights / weights.sum()


def _bang_bang_hop(model: Model, integration: Integration) -> tuple[Orbit, HybridRun]:
    """The bang-bang orbit and one hop of it from its apex (the initial guess)."""
    orbit = periodic_orbit(model, gradient_fields=(), integration=integration)
    solver = solver_for_model(model, BangBang(), integration.with_tolerances(PRECISE_TOLERANCES))
    start = orbit.start
    if start is None:  # no stable orbit: a hop from the last apex of a short simulation
        try:
            start = last_apex_state(solver, model, BangBang(), 3.0)
        except NoFlight as exc:
            raise InputError("<model>", "model", f"no hop to start the optimisation from: "
                             f"{exc}") from None
    run = solver.run(model, BangBang(), start, 3.0, output_interval_s=1e-4, stop_at_apex=True)
    return orbit, run


def _event_time(run: HybridRun, kind: str, after: float = -1.0, last: bool = False) -> float:
    times = [e.time_s for e in run.events if e.kind == kind and e.time_s > after]
    if not times:
        return math.nan
    return times[-1] if last else times[0]


class _Transcription:
    """The multiple-shooting NLP of one problem, built with ``casadi.Opti``."""

    def __init__(self, model: Model, problem: OptimalHopProblem, required_height_m: float,
                 design: Sequence[Any] = ()) -> None:
        self.model, self.problem = model, problem
        self.required_height = required_height_m
        self.opti = opti = ca.Opti()
        self.design = {v.path: opti.variable() for v in design}
        for v in design:
            opti.subject_to(opti.bounded(v.min, self.design[v.path], v.max))
        self.p = physical_parameters(model, self.design)
        get = self._field
        self.m1, self.m2, self.g = (get(f) for f in ("torso_mass_kg", "foot_mass_kg",
                                                     "gravity_m_s2"))
        self.q_min, self.q_max = get("stroke.min_m"), get("stroke.max_m")
        self.v_max_ground = get("ground.max_relaxation_speed_m_s")
        self.vmax = get("coil.max_voltage_V")
        self.shape = model_shape(model)
        self.n_profile = self.shape.profile_nodes
        self.height = _HEIGHT_SCALE * opti.variable()
        opti.subject_to(self.height >= 0)
        self.phases: dict[str, dict[str, Any]] = {}
        scale = ca.DM(_STATE_SCALE)

        if problem.flight_actuation:
            apex = ca.vertcat(self.height + self.q_max, self.q_max, 0, 0, 0, 0, 0)
            touchdown = self._phase("flight_down", apex, ground=False,
                                    n=problem.intervals.flight_down, powered=True)
            q1, q2 = touchdown[0], touchdown[1]
            opti.subject_to((q1 - q2) / scale[0] == 0)  # touchdown
            self.fall_time = self.phases["flight_down"]["duration"]
        else:  # the leg hangs on its stop: a ballistic fall
            self.touchdown_speed = opti.variable()
            opti.subject_to(self.touchdown_speed >= 0)
            opti.subject_to(self.touchdown_speed ** 2 == 2 * self.g * self.height)
            touchdown = ca.vertcat(self.q_max, self.q_max, -self.touchdown_speed, 0, 0, 0, 0)
            self.fall_time = self.touchdown_speed / self.g
        liftoff = self._phase("stance", touchdown, ground=True, n=problem.intervals.stance,
                              powered=True)
        lock = self._phase("flight_up", liftoff, ground=False, n=problem.intervals.flight_up,
                           powered=problem.flight_actuation)
        q1, q2, v1, v2, current = (lock[i] for i in State)
        # the plastic stop impact: the foot takes the common velocity, momentum is kept
        self.ascent_speed = (self.m1 * v1 + self.m2 * (v1 - v2)) / (self.m1 + self.m2)
        opti.subject_to(self.ascent_speed >= 0)
        apex_height = q1 - q2 + self.ascent_speed ** 2 / (2 * self.g)
        opti.subject_to((apex_height - self.height) / _HEIGHT_SCALE == 0)  # periodic
        self.energy = lock[_ELECTRICAL]
        # the current left at the lock decays unpowered: its magnetic energy goes to copper
        self.copper_loss = lock[_COPPER] + 0.5 * get("coil.inductance_H") * current ** 2
        self.period = (self.fall_time + sum(ph["duration"] for ph in self.phases.values())
                       + self.ascent_speed / self.g)
        self._objective()
        self._limits()

    def _field(self, path: str) -> Any:
        """A model field's value: its decision variable if designed, else the model's."""
        return self.design.get(path, field_value(self.model, path))

    def _phase(self, name: str, start: Any, ground: bool, n: int, powered: bool) -> Any:
        """Shooting intervals of one phase from state ``start``; returns the end state."""
        opti, problem = self.opti, self.problem
        tau = opti.variable()
        duration = _TIME_SCALE * tau
        opti.subject_to(opti.bounded(0, tau, 20))
        fractions = _stance_fractions(n) if name == "stance" else np.full(n, 1.0 / n)
        z = opti.variable(_N_STATE, n)
        scale = ca.repmat(ca.DM(_STATE_SCALE), 1, n)
        x = scale * z
        if powered:
            v = opti.variable(1, n)
            opti.subject_to(opti.bounded(-1, v, 1))
            voltage = self.vmax * v
        else:
            v, voltage = None, ca.DM.zeros(1, n)
        step = interval_function(self.shape, ground, problem.integrator, problem.substeps)
        starts = ca.horzcat(start, x[:, :-1])
        ends = step.map(n)(starts, voltage, duration * ca.DM(fractions).T,
                           ca.repmat(self.p, 1, n))
        opti.subject_to(ca.vec((ends - x) / scale) == 0)
        q1, q2, v1, v2 = x[0, :], x[1, :], x[2, :], x[3, :]
        s = _STATE_SCALE[1]
        if ground:
            opti.subject_to(opti.bounded(self.q_min / s, q2 / s, self.q_max / s))
            opti.subject_to(ca.vec(q2 - q1) / s >= 0)  # the ground pushes: d >= 0 ...
            rate = (self.v_max_ground + v2 - v1) / self.v_max_ground  # ... and vmax + d' >= 0
            opti.subject_to(ca.vec(rate[:-1]) >= 0)
            opti.subject_to(rate[-1] == 0)  # lift-off
        elif name == "flight_up":
            if n > 1:  # (the last node is on the stop by the phase's end condition)
                opti.subject_to(opti.bounded(self.q_min / s, ca.vec(q2[:-1]) / s,
                                             self.q_max / s))
            opti.subject_to((q2[-1] - self.q_max) / s == 0)  # the stroke reaches its stop
        else:
            opti.subject_to(opti.bounded(self.q_min / s, ca.vec(q2) / s, self.q_max / s))
            if n > 1:
                opti.subject_to(ca.vec(q1[:-1] - q2[:-1]) / s >= 0)  # above the ground
        self.phases[name] = {"z": z, "x": x, "v": v, "voltage": voltage, "tau": tau,
                             "duration": duration, "fractions": fractions, "start": start}
        return x[:, -1]

    def _objective(self) -> None:
        problem, opti = self.problem, self.opti
        if problem.objective == "height":
            opti.minimize(-self.height / _HEIGHT_SCALE)
            return
        opti.subject_to(self.height >= self.required_height)
        cost = self.energy if problem.objective == "energy" else self.copper_loss
        opti.minimize(cost)

    def _limits(self) -> None:
        limits, opti = self.problem.limits, self.opti
        for ph in self.phases.values():
            if limits.peak_current_A is not None:
                current = ph["x"][4, :]
                opti.subject_to(opti.bounded(-limits.peak_current_A, ca.vec(current),
                                             limits.peak_current_A))
            if limits.slew_rate_V_s is not None and ph["v"] is not None:
                dv = ca.vec(ph["voltage"][1:] - ph["voltage"][:-1])
                most = limits.slew_rate_V_s * ca.vec(ph["duration"]
                                                     * ca.DM(ph["fractions"][1:]).T)
                opti.subject_to(opti.bounded(-most, dv, most))
        if limits.rms_current_A is not None:
            resistance = self._field("coil.resistance_ohm")
            opti.subject_to(self.copper_loss <= resistance * limits.rms_current_A ** 2
                            * self.period)

    def guess(self, run: HybridRun) -> None:
        """Initial values from one bang-bang hop (apex to apex): phase times from its events,
        node states interpolated on its trajectory, each interval's voltage at its midpoint."""
        opti = self.opti
        times, states, params = run.time_s, run.states, run.params
        states = states[:_N_STATE].copy()
        touchdown = _event_time(run, "touchdown")
        liftoff = _event_time(run, "lift-off", last=True)
        lock = _event_time(run, "max_stop_contact", after=liftoff)
        lock = liftoff if math.isnan(lock) else lock
        apex_height = float(run.final.x[State.Q1] - run.final.x[State.Q2])
        opti.set_initial(self.height, apex_height)
        if not self.problem.flight_actuation:
            opti.set_initial(self.touchdown_speed, math.sqrt(2 * self.model.gravity_m_s2
                                                             * apex_height))
        bounds = {"flight_down": (0.0, touchdown), "stance": (touchdown, liftoff),
                  "flight_up": (liftoff, lock)}
        for path, variable in self.design.items():
            opti.set_initial(variable, float(field_value(self.model, path)))
        v_row = len(PHYSICAL_NAMES) + self.n_profile + MODE_NAMES.index("voltage_V")
        origin = 0.0 if self.problem.flight_actuation else touchdown  # energies count from here
        base = np.array([np.interp(origin, times, row)
                         for row in states[len(STATE_NAMES):]])
        for name, ph in self.phases.items():
            t0, t1 = bounds[name]
            opti.set_initial(ph["tau"], (t1 - t0) / _TIME_SCALE)
            grid = t0 + (t1 - t0) * np.concatenate([[0.0], np.cumsum(ph["fractions"])])
            nodes = np.array([np.interp(grid[1:], times, row) for row in states])
            nodes[len(STATE_NAMES):] -= base[:, None]
            opti.set_initial(ph["z"], nodes / _STATE_SCALE[:, None])
            if ph["v"] is not None:
                mid = 0.5 * (grid[:-1] + grid[1:])
                opti.set_initial(ph["v"], np.interp(mid, times, params[v_row])
                                 / self.model.coil.max_voltage_V)

    @interruptible("IPOPT")  # IPOPT turns Ctrl-C into a failed solve
    def solve(self, mu_init: float = 1e-3) -> dict[str, Any]:
        """Run IPOPT from barrier parameter ``mu_init`` (small: the start is near the optimum);
        the values of everything reported, and its statistics."""
        problem = self.problem
        options = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                   "ipopt.tol": problem.tolerance, "ipopt.max_iter": problem.max_iterations,
                   # a warm start: keep IPOPT near the initial values
                   "ipopt.mu_init": mu_init, "ipopt.warm_start_init_point": "yes",
                   "ipopt.warm_start_bound_push": 1e-6,
                   "ipopt.warm_start_mult_bound_push": 1e-6}
        if problem.hessian == "limited-memory":
            options["ipopt.hessian_approximation"] = "limited-memory"
        self.opti.solver("ipopt", options)
        started = time.perf_counter()
        try:
            solution = self.opti.solve()
        except RuntimeError:  # not converged or infeasible: read the last iterate
            solution = self.opti.debug
        wall = time.perf_counter() - started
        stats = self.opti.stats()
        value = solution.value
        phases = []
        clock = 0.0 if problem.flight_actuation else float(value(self.fall_time))
        for name, ph in self.phases.items():
            duration = max(0.0, float(value(ph["duration"])))  # an empty phase: -0 round-off
            nodes = np.column_stack([np.asarray(value(ph["start"])).reshape(-1, 1),
                                     np.asarray(value(ph["x"])).reshape(_N_STATE, -1)])
            volts = np.atleast_1d(np.asarray(value(ph["voltage"]), dtype=float)).ravel()
            phases.append(Phase(name=name, start_s=clock, durations_s=duration * ph["fractions"],
                                voltages_V=volts, nodes=nodes[:len(STATE_NAMES)]))
            clock += duration
        durations = {"flight_down": float(value(self.fall_time)),
                     **{p.name: float(p.durations_s.sum()) for p in phases
                        if p.name != "flight_down"},
                     "locked_ascent": float(value(self.ascent_speed / self.g))}
        return {"height_m": float(value(self.height)), "energy": float(value(self.energy)),
                "copper": float(value(self.copper_loss)), "period": sum(durations.values()),
                "phases": phases, "durations": durations,
                "design": {path: float(value(v)) for path, v in self.design.items()},
                "return_status": stats["return_status"], "iterations": int(stats["iter_count"]),
                "wall_time_s": wall,
                "warm_start": (np.asarray(value(self.opti.x), dtype=float).ravel(),
                               np.asarray(value(self.opti.lam_g), dtype=float).ravel())}

    def start_from(self, warm_start: tuple[np.ndarray, np.ndarray]) -> None:
        """Initial primal and dual values from a solved problem of the same shape."""
        x, lam_g = warm_start
        if x.size != self.opti.nx or lam_g.size != self.opti.ng:
            raise ValueError("the warm start comes from a problem of another shape (intervals, "
                             "flight actuation, objective, limits or design differ)")
        self.opti.set_initial(self.opti.x, x)
        self.opti.set_initial(self.opti.lam_g, lam_g)


#: IPOPT's return statuses with a status of their own (any other: not converged).
_STATUS = {"Solve_Succeeded": Status.OPTIMAL, "Solved_To_Acceptable_Level": Status.ACCEPTABLE,
           "Infeasible_Problem_Detected": Status.INFEASIBLE}


def optimal_hop(model: Model, problem: OptimalHopProblem | None = None, *,
                design: Sequence[Any] = (), replay_hops: int | None = None,
                start: OptimalHop | None = None) -> OptimalHop:
    """Solve for the optimal voltage profile of a steady hop and replay it in the simulator.

    Parameters
    ----------
    model : Model
        The hopper.
    problem : OptimalHopProblem, optional
        Objective, intervals, integrator and limits; the shipped defaults when omitted.
    design : sequence of DesignVariable
        Model fields to optimise together with the profile (a joint co-design), each within its
        bounds; they must be among :data:`DESIGNABLE_FIELDS`.
    replay_hops : int, optional
        Hops of the open-loop replay (:func:`replay`); ``problem.replay_hops`` by default, 0 for
        none.
    start : OptimalHop, optional
        A solution of a problem of the same shape (a neighbouring model, say) to start IPOPT
        from, multipliers included; by default IPOPT starts from the bang-bang orbit's hop.
        The bang-bang orbit is solved either way, for the comparison.

    Returns
    -------
    OptimalHop
        With the bang-bang orbit it started from and, if the solve succeeded, the replay.
    """
    problem = problem or OptimalHopProblem(name="optimal hop")
    for i, variable in enumerate(design):
        if variable.path not in DESIGNABLE_FIELDS:
            raise InputError("<design>", f"design[{i}].path",
                             f"{variable.path} cannot be designed with the optimal controller "
                             f"(choose from {', '.join(DESIGNABLE_FIELDS)})")
    started = time.perf_counter()
    simulator = prepared(problem.simulator, PRECISE_TOLERANCES, model_shape(model), BangBang)
    orbit, run = _bang_bang_hop(model, simulator)
    required = problem.required_height_m or orbit.apex_height_m
    nlp = _Transcription(model, problem, required, design)
    nlp.guess(run)
    warm = start is not None and start.warm_start is not None
    if warm:
        nlp.start_from(start.warm_start)
    build_time = time.perf_counter() - started
    # from the bang-bang hop (95 stance intervals), mu = 1e-3 took 18 iterations (1e-4: 40); from
    # a solution, less
    values = nlp.solve(mu_init=1e-6 if warm else 1e-3)
    status = _STATUS.get(values["return_status"], Status.NOT_CONVERGED)
    limited = any(v is not None for v in to_dict(problem.limits).values())
    message = {Status.OPTIMAL: "IPOPT converged",
               Status.ACCEPTABLE: "IPOPT converged to its acceptable tolerances",
               Status.INFEASIBLE: f"no hop reaches {1000 * required:.2f} mm"
               + (" with these limits" if limited else "")
               }.get(status, f"IPOPT stopped: {values['return_status']}")
    if values["return_status"] == "Maximum_Iterations_Exceeded":
        message = (f"IPOPT stopped at its limit of {problem.max_iterations} iterations: raise it "
                   "(--max-iterations, or max_iterations in the problem file)")
    hop = OptimalHop(
        status=status, objective=problem.objective, height_m=values["height_m"],
        energy_per_hop_J=values["energy"], copper_loss_per_hop_J=values["copper"],
        period_s=values["period"], phases=values["phases"], durations_s=values["durations"],
        design=values["design"],
        solver={"return_status": values["return_status"], "iterations": values["iterations"],
                "wall_time_s": values["wall_time_s"], "build_time_s": build_time,
                "integrator": problem.integrator, "substeps": problem.substeps,
                "intervals": to_dict(problem.intervals)},
        message=message, simulator=simulator, bang_bang=orbit, bang_bang_hop=run,
        warm_start=values["warm_start"], problem=problem, model=model)
    hops = problem.replay_hops if replay_hops is None else replay_hops
    if hop.success and hops > 0:
        played = replay(with_design(model, hop.design), hop, hops, simulator)
        hop = dataclasses.replace(hop, replay=played)
    return hop


def with_design(model: Model, design: dict[str, float]) -> Model:
    """``model`` with designed field values (unchanged if there are none)."""
    return with_fields(model, design) if design else model


def replay(model: Model, hop: OptimalHop, hops: int = 10,
           integration: Integration | None = None) -> Replay:
    """Play ``hop``'s profile open loop in the full hybrid simulator from its periodic apex
    (``integration``'s unset tolerances: :data:`~leap_opt.integration.PRECISE_TOLERANCES`).

    See :class:`Replay` for how drift (an unstable open-loop orbit) is told and reported.
    """
    controller = hop.controller()
    settings = (integration or Integration()).with_tolerances(PRECISE_TOLERANCES)
    solver = solver_for_model(model, controller, settings)
    x = start_state(model)
    x[:2] = hop.height_m + model.stroke.max_m, model.stroke.max_m
    start = solver.initial_state(model, controller, x)
    run = solver.run(model, controller, start, hops * hop.period_s * 1.5 + 0.5,
                     output_interval_s=2e-4)
    apexes = np.array([e.value for e in run.events if e.kind == "apex"][:hops])
    first_apex = next(iter(apex_segments(solver, run)), None)
    energy = float(first_apex.x1[len(STATE_NAMES)]) if first_apex else math.nan
    steady = apexes.size == hops and np.all(np.abs(apexes - hop.height_m) <= 0.02 * hop.height_m)
    if steady:
        return Replay(mode="open loop", height_m=float(apexes[hops // 2:].mean()),
                      energy_per_hop_J=energy, apex_heights_m=apexes, run=run)
    return Replay(mode="one hop", height_m=float(apexes[0]) if apexes.size else 0.0,
                  energy_per_hop_J=energy, apex_heights_m=apexes, run=run)
