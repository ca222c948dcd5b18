"""The multiple-shooting NLP of an optimal hop (``casadi.Opti``): its phases, objective and
limits, the initial guess from a bang-bang hop, and the IPOPT solve."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

import casadi as ca
import numpy as np

from ..controllers import BangBang
from ..dynamics import STATE_NAMES, State, model_shape, physical_parameters
from ..errors import interruptible
from ..hybrid import HybridRun
from ..model import Model, field_value
from .intervals import _COPPER, _ELECTRICAL, _N_STATE, interval_function
from .problem import OptimalHopProblem
from .result import Phase

# scales of the decision variables: states [m, m, m/s, m/s, A, J, J], heights [m], times [s]
_STATE_SCALE = np.array([0.01, 0.01, 1.0, 1.0, 1.0, 1.0, 1.0])
_HEIGHT_SCALE, _TIME_SCALE = 0.01, 0.1


def _stance_fractions(n: int) -> np.ndarray:
    """Interval lengths as fractions of the stance, graded towards both ends by factors of 1.5:
    from 1/50 of the uniform length at touchdown (the landing transient lasts about a
    millisecond) and from 1/5 at lift-off (where the optimal voltage changes fastest; with a
    uniform end the optimal height moved by 0.6 % when 95 stance intervals were doubled, graded
    by 0.05 %)."""
    k = np.arange(n)
    weights = np.minimum.reduce([np.ones(n), 0.02 * 1.5 ** k, 0.2 * 1.5 ** (n - 1 - k)])
    return weights / weights.sum()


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
        # the voltage's row in the bang-bang hop's parameter vector, by name
        v_row = self.shape.system(BangBang.parameters_size).parameter_index("voltage_V")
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
