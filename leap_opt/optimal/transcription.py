"""The multiple-shooting NLP of an optimal hop (``casadi.Opti``), for any kind of hopper with a
plan (:mod:`leap_opt.core.hop_plan`): the plan's phases shot, its closed forms around them, the
objective and limits, the initial guess from a bang-bang hop, and the IPOPT solve."""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import casadi as ca
import numpy as np

from ..control.controllers import HOP_PHASES, BangBang
from ..core.hop_plan import HopPlan, ShootingPhase
from ..core.hopper import hopper_of, shape_of
from ..core.hybrid import HybridRun
from ..errors import interruptible
from ..hoppers.leap.model import Model, field_value
from .intervals import COPPER, ELECTRICAL, interval_function
from .problem import OptimalHopProblem
from .result import Phase

# scales of the apex height [m] and of the phases' durations [s] as decision variables
_HEIGHT_SCALE, _TIME_SCALE = 0.01, 0.1


def graded(n: int) -> np.ndarray:
    """Interval lengths as fractions of a phase, graded towards both ends by factors of 1.5:
    from 1/50 of the uniform length at the start (the LEAP leg's landing transient lasts about
    a millisecond) and from 1/5 at the end (where the optimal voltage changes fastest; with a
    uniform end the optimal height moved by 0.6 % when 95 stance intervals were doubled, graded
    by 0.05 %)."""
    k = np.arange(n)
    weights = np.minimum.reduce([np.ones(n), 0.02 * 1.5 ** k, 0.2 * 1.5 ** (n - 1 - k)])
    return weights / weights.sum()


class Transcription:
    """The multiple-shooting NLP of one problem, built with ``casadi.Opti``.

    What a plan (:class:`~leap_opt.core.hop_plan.HopPlan`) may use: ``opti``, ``problem``,
    ``model``, ``height`` (the apex height [m]), :meth:`field` and ``own`` (its variables)."""

    def __init__(self, model: Model, problem: OptimalHopProblem, required_height_m: float,
                 design: Sequence[Any] = ()) -> None:
        self.model, self.problem = model, problem
        self.plan: HopPlan = hopper_of(model).optimal_hop
        self.shape = shape_of(model)
        self.system = self.shape.system(0)
        self.required_height = required_height_m
        self.opti = opti = ca.Opti()
        self.own: dict[str, Any] = {}
        self.design = {v.path: opti.variable() for v in design}
        for v in design:
            opti.subject_to(opti.bounded(v.min, self.design[v.path], v.max))
        self.p = self.plan.parameters(model, self.design)
        self.vmax = self.field(self.plan.max_input)
        n = len(self.system.state_names)
        #: the shooting state's scales: the states' (by name), then 1 J for the energies
        self.scale = np.array([*(self.plan.state_scales[name]
                                 for name in self.system.state_names), 1.0, 1.0])
        self.electrical, self.copper = n + ELECTRICAL, n + COPPER
        self.height = _HEIGHT_SCALE * opti.variable()
        opti.subject_to(self.height >= 0)
        self.phases: dict[str, dict[str, Any]] = {}
        shot = self.plan.phases(problem.flight_actuation)
        unplayable = [p.name for p in shot if p.name not in HOP_PHASES]
        if unplayable:
            raise ValueError(f"{hopper_of(model).name}'s plan shoots {', '.join(unplayable)}: "
                             f"a replay plays only {', '.join(HOP_PHASES)}")
        opening = self.plan.begin(self)
        end = opening.state
        for phase in shot:
            end = self._phase(phase, end)
        closing = self.plan.finish(self, end)
        opti.subject_to((closing.apex_height - self.height) / _HEIGHT_SCALE == 0)  # periodic
        self.energy = end[self.electrical]
        self.copper_loss = end[self.copper] + closing.copper_left_J
        #: every phase's duration in the order of the hop, closed-form ones included
        self.durations = {**dict([opening.before] if opening.before else []),
                          **{name: ph["duration"] for name, ph in self.phases.items()},
                          closing.after[0]: closing.after[1]}
        self.period = sum(self.durations.values())
        self._objective()
        self._limits()

    def field(self, path: str) -> Any:
        """A model field's value: its decision variable if designed, else the model's."""
        return self.design.get(path, field_value(self.model, path))

    def _phase(self, phase: ShootingPhase, start: Any) -> Any:
        """Shooting intervals of one phase from state ``start``; returns the end state."""
        opti, problem = self.opti, self.problem
        n = getattr(problem.intervals, phase.name)
        tau = opti.variable()
        duration = _TIME_SCALE * tau
        opti.subject_to(opti.bounded(0, tau, 20))
        fractions = graded(n) if phase.graded else np.full(n, 1.0 / n)
        z = opti.variable(self.scale.size, n)
        scale = ca.repmat(ca.DM(self.scale), 1, n)
        x = scale * z
        powered = problem.flight_actuation if phase.powered is None else phase.powered
        if powered:
            v = opti.variable(1, n)
            opti.subject_to(opti.bounded(-1, v, 1))
            voltage = self.vmax * v
        else:
            v, voltage = None, ca.DM.zeros(1, n)
        step = interval_function(self.plan, self.shape, phase.mode, problem.integrator,
                                 problem.substeps)
        starts = ca.horzcat(start, x[:, :-1])
        ends = step.map(n)(starts, voltage, duration * ca.DM(fractions).T,
                           ca.repmat(self.p, 1, n))
        opti.subject_to(ca.vec((ends - x) / scale) == 0)
        self.plan.constrain(self, phase, x)
        self.phases[phase.name] = {"z": z, "x": x, "v": v, "voltage": voltage, "tau": tau,
                                   "duration": duration, "fractions": fractions,
                                   "start": start}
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
        row = self.system.state_index(self.plan.current)
        for ph in self.phases.values():
            if limits.peak_current_A is not None:
                current = ph["x"][row, :]
                opti.subject_to(opti.bounded(-limits.peak_current_A, ca.vec(current),
                                             limits.peak_current_A))
            if limits.slew_rate_V_s is not None and ph["v"] is not None:
                dv = ca.vec(ph["voltage"][1:] - ph["voltage"][:-1])
                most = limits.slew_rate_V_s * ca.vec(ph["duration"]
                                                     * ca.DM(ph["fractions"][1:]).T)
                opti.subject_to(opti.bounded(-most, dv, most))
        if limits.rms_current_A is not None:
            resistance = self.field(self.plan.resistance)
            opti.subject_to(self.copper_loss <= resistance * limits.rms_current_A ** 2
                            * self.period)

    def guess(self, run: HybridRun) -> None:
        """Initial values from one bang-bang hop (apex to apex): phase times from its events
        (:meth:`~leap_opt.core.hop_plan.HopPlan.phase_times`), node states interpolated on its
        trajectory, each interval's voltage at its midpoint."""
        opti, system = self.opti, self.system
        n = len(system.state_names)
        rows = [*range(n), system.integral_index(self.plan.supplied),
                system.integral_index(self.plan.copper)]
        times, states, params = run.time_s, run.states[rows], run.params
        self.plan.guess(self, run)
        for path, variable in self.design.items():
            opti.set_initial(variable, float(field_value(self.model, path)))
        # the input's row in the bang-bang hop's parameter vector, by name
        v_row = self.shape.system(BangBang.parameters_size).parameter_index(system.input)
        bounds = self.plan.phase_times(run)
        origin = bounds[next(iter(self.phases))][0]  # the energies count from here
        base = np.array([np.interp(origin, times, row) for row in states[n:]])
        for name, ph in self.phases.items():
            t0, t1 = bounds[name]
            opti.set_initial(ph["tau"], (t1 - t0) / _TIME_SCALE)
            grid = t0 + (t1 - t0) * np.concatenate([[0.0], np.cumsum(ph["fractions"])])
            nodes = np.array([np.interp(grid[1:], times, row) for row in states])
            nodes[n:] -= base[:, None]
            opti.set_initial(ph["z"], nodes / self.scale[:, None])
            if ph["v"] is not None:
                mid = 0.5 * (grid[:-1] + grid[1:])
                opti.set_initial(ph["v"], np.interp(mid, times, params[v_row])
                                 / field_value(self.model, self.plan.max_input))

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
        n = len(self.system.state_names)
        durations = {name: float(value(d)) for name, d in self.durations.items()}
        clock = 0.0
        for name in durations:
            ph = self.phases.get(name)
            if ph is None:  # closed form
                clock += durations[name]
                continue
            duration = durations[name] = max(0.0, durations[name])  # empty: -0 round-off
            nodes = np.column_stack([np.asarray(value(ph["start"])).reshape(-1, 1),
                                     np.asarray(value(ph["x"])).reshape(self.scale.size, -1)])
            volts = np.atleast_1d(np.asarray(value(ph["voltage"]), dtype=float)).ravel()
            phases.append(Phase(name=name, start_s=clock, durations_s=duration * ph["fractions"],
                                voltages_V=volts, nodes=nodes[:n]))
            clock += duration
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
