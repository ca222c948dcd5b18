"""An independent oracle: the LEAP hopper's hybrid model in plain ``scipy.integrate.solve_ivp``.

Written from the equations (DESIGN-NOTES section 1, the paper's eqs (1)-(6) with the erratum in
eq (4)), not from ``leap_opt.hoppers.leap.dynamics`` or ``leap_opt.analysis.simulation``: only
``leap_opt.hoppers.leap.model.Model`` is used, to read the parameters. The tests compare leap-opt
against it.

State ``x = [q1, q2, q1', q2', I]``: torso height, stroke, their rates, coil current (SI units).
Foot height ``y = q1 - q2``.

    torso  m1 q1''          =  F_leg - m1 g
    foot   m2 (q1'' - q2'') = -F_leg - m2 g + F_ground      (+F_ground: the ground pushes the
                                                             foot UP; the paper prints -F_y)
    coil   L I'             =  V - R I - Kb(q2) q2'
    F_leg = k (l0 - q2) - b q2' + Kf(q2) I + F_min_stop - F_max_stop + F_stroke_friction

Friction (the model's ``friction`` section): the stroke's bearings resist q2' with a dry force
whose size falls from the breakaway force Fs at rest to the sliding force Fc (Stribeck speed vs,
a Gaussian fall-off), signed by a smooth sign ``tanh(v / eps)`` of slip speed eps; the rail
resists the torso's q1' with a sliding force Fr (same smooth sign) plus a viscous c_r q1', and
acts on the torso alone (added to its equation, not to F_leg).

Contact law (eq (5)) for a penetration d and its rate d':
``F = kg d (1 + d'/vmax)`` if ``d > 0`` and ``d' > -vmax``, else 0.
    ground:   d = -y            (pushes the foot up)
    max stop: d = q2 - q2_max   (reduces q2)
    min stop: d = q2_min - q2   (increases q2)

Bang-bang law (eq (6)): V = 0 if q2 > q2_thresh; else -Vmax if q2' < 0; else +Vmax.

How it is integrated
--------------------
Explicit modes: which contacts are active, the controller branch (-1 compress, 0 off,
+1 extend) and whether a foot apex is awaited. Inside a mode every force is a fixed smooth
expression (an active contact uses ``kg d (1 + d'/vmax)`` without its if), so the solver sees a
smooth right-hand side. The mode ends at the first terminal event (scipy locates it with brentq
on the dense output); the mode is switched and ``solve_ivp`` restarts from the event state.

Guards (``direction`` is the sign of the crossing that ends the mode):
    contact active:    min(d, vmax + d')          crossing down   -> released
    contact inactive:  min(d, vmax + d') - 1e-12  crossing up     -> engaged
        (the 1e-12 hysteresis keeps a margin resting at exactly 0 -- the extended stop during the
        initial free fall -- from firing: scipy treats 0 -> 0 as a crossing)
    branch off:        q2 - q2_thresh             crossing down   -> compress/extend by sign(q2')
    branch compress:   q2 - q2_thresh up -> off;  q2' up   -> extend
    branch extend:     q2 - q2_thresh up -> off;  q2' down -> compress
    apex awaited (after lift-off, foot in the air): y' crossing down -> apex recorded
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

from leap_opt.hoppers.leap.model import Model

OFF, COMPRESS, EXTEND = 0, -1, 1
CONTACTS = ("ground", "max_stop", "min_stop")
ENGAGE_HYSTERESIS = 1e-12  # [m or m/s]; see the module docstring
_KIND = {("ground", True): "touchdown", ("ground", False): "lift-off",
         ("max_stop", True): "max_stop_contact", ("max_stop", False): "max_stop_release",
         ("min_stop", True): "min_stop_contact", ("min_stop", False): "min_stop_release"}


@dataclass
class ReferenceResult:
    """What the reference run produced (times [s], heights [m])."""

    duration_s: float
    events: list[tuple[float, str, float]]  # (time, kind, value): value = foot height for apex
    apex_times_s: np.ndarray
    apex_heights_m: np.ndarray
    touchdown_times_s: np.ndarray
    lift_off_times_s: np.ndarray
    final_state: np.ndarray
    segments: int = 0
    rhs_evaluations: int = 0
    sample_times_s: np.ndarray = field(default_factory=lambda: np.empty(0))
    samples: np.ndarray = field(default_factory=lambda: np.empty((0, 5)))  # rows: x at those

    @property
    def steady_state_height_m(self) -> float:
        """Mean foot apex height (ground clearance) over the apexes in the second half [m]."""
        late = self.apex_heights_m[self.apex_times_s > self.duration_s / 2]
        return float(late.mean()) if late.size else 0.0

    def kinds(self) -> list[str]:
        """Event kinds in time order."""
        return [kind for _, kind, _ in self.events]


def _parameters(model: Model) -> dict:
    c = model.coil
    k = model.spring.stiffness_N_m
    if model.spring.damping_N_s_m is not None:
        b = model.spring.damping_N_s_m
    else:  # the paper's definition of critical damping uses the torso mass
        b = model.spring.damping_ratio * 2.0 * math.sqrt(k * model.torso_mass_kg)
    return dict(
        m1=model.torso_mass_kg, m2=model.foot_mass_kg, g=model.gravity_m_s2,
        k=k, b=b, l0=model.spring.rest_length_m,
        R=c.resistance_ohm, L=c.inductance_H, Vmax=c.max_voltage_V,
        Kb_const=c.back_emf_V_s_m,
        kf_nodes=np.linspace(model.stroke.min_m, model.stroke.max_m,
                             len(c.force_constant_profile)),
        kf_values=c.force_constant_N_A * np.asarray(c.force_constant_profile, dtype=float),
        q2_min=model.stroke.min_m, q2_max=model.stroke.max_m,
        kg=model.ground.stiffness_N_m, vmax=model.ground.max_relaxation_speed_m_s,
        thresh=model.controller.flight_threshold_m,
        friction=model.friction,
    )


def force_constant(model: Model, q2: np.ndarray) -> np.ndarray:
    """Kf(q2) [N/A]: the model's profile, linear between its nodes over the stroke, clamped."""
    P = _parameters(model)
    return np.interp(q2, P["kf_nodes"], P["kf_values"])


def _friction(P: dict, v1: float, v2: float) -> tuple[float, float]:
    """(stroke, rail) friction forces [N] at stroke rate v2 and torso rate v1."""
    f = P["friction"]
    eps, vs = f.slip_speed_m_s, f.stribeck_speed_m_s
    sliding = f.stroke_sliding_N
    static = max(f.stroke_breakaway_N, sliding)
    stroke = -(sliding + (static - sliding) * math.exp(-(v2 / vs) ** 2)) * math.tanh(v2 / eps)
    rail = -f.rail_sliding_N * math.tanh(v1 / eps) - f.rail_viscous_N_s_m * v1
    return stroke, rail


def _penetrations(P: dict, x) -> dict:
    """(d, d') of each contact."""
    q1, q2, v1, v2 = x[0], x[1], x[2], x[3]
    return {"ground": (q2 - q1, v2 - v1),            # d = -y
            "max_stop": (q2 - P["q2_max"], v2),
            "min_stop": (P["q2_min"] - q2, -v2)}


def _rhs(P: dict, active: dict, volts: float):
    kg, vmax = P["kg"], P["vmax"]

    def rhs(t, x):
        q1, q2, v1, v2, current = x
        pen = _penetrations(P, x)
        force = {c: (kg * pen[c][0] * (1.0 + pen[c][1] / vmax) if active[c] else 0.0)
                 for c in CONTACTS}
        kf = np.interp(q2, P["kf_nodes"], P["kf_values"])  # clamped outside the nodes
        kb = kf if P["Kb_const"] is None else P["Kb_const"]
        stroke_friction, rail_friction = _friction(P, v1, v2)
        leg = (P["k"] * (P["l0"] - q2) - P["b"] * v2 + kf * current
               + force["min_stop"] - force["max_stop"] + stroke_friction)
        a_torso = (leg - P["m1"] * P["g"] + rail_friction) / P["m1"]
        a_foot = (-leg - P["m2"] * P["g"] + force["ground"]) / P["m2"]  # +F_ground (erratum)
        di = (volts - P["R"] * current - kb * v2) / P["L"]
        return [v1, v2, a_torso, a_torso - a_foot, di]

    return rhs


def _event(fn, direction: float):
    fn.terminal = True
    fn.direction = direction
    return fn


def _guards(P: dict, active: dict, branch: int, apex_armed: bool) -> list[tuple[str, object]]:
    """(name, event function) pairs that end the current mode."""
    guards = []
    vmax = P["vmax"]
    for c in CONTACTS:
        def margin(t, x, c=c):
            d, rate = _penetrations(P, x)[c]
            return min(d, vmax + rate)
        if active[c]:
            guards.append((c, _event(margin, -1.0)))
        else:
            guards.append((c, _event(lambda t, x, m=margin: m(t, x) - ENGAGE_HYSTERESIS, 1.0)))
    threshold = lambda t, x: x[1] - P["thresh"]  # noqa: E731
    if branch == OFF:
        guards.append(("threshold", _event(threshold, -1.0)))
    else:
        guards.append(("threshold", _event(threshold, 1.0)))
        guards.append(("reversal", _event(lambda t, x: x[3], 1.0 if branch == COMPRESS else -1.0)))
    if apex_armed and not active["ground"]:
        guards.append(("apex", _event(lambda t, x: x[2] - x[3], -1.0)))
    return guards


def simulate_reference(model: Model, duration: float = 10.0, *, method: str = "BDF",
                       rtol: float = 1e-8, atol: float = 1e-10, max_step: float = 1e-3,
                       max_events: int = 20_000,
                       sample_times_s: np.ndarray | None = None) -> ReferenceResult:
    """Simulate the hopper from the model's initial state (velocities and current zero).

    ``method`` is "BDF" (faster here) or "Radau" (event times agree to < 1e-6 s over 10 s at these
    tolerances). ``max_step`` [s] bounds the solver step so that a guard cannot cross and
    re-cross inside one step unseen (scipy only looks for sign changes between step ends).
    ``sample_times_s`` (increasing, inside the run) are where the state is also recorded
    (``samples``), from each mode's ``t_eval``.
    """
    wanted = np.empty(0) if sample_times_s is None else np.asarray(sample_times_s, dtype=float)
    sampled_t: list[np.ndarray] = []
    sampled_x: list[np.ndarray] = []
    P = _parameters(model)
    x = np.array([model.initial.torso_height_m, model.initial.stroke_m, 0.0, 0.0, 0.0])
    t = 0.0
    pen = _penetrations(P, x)
    active = {c: min(pen[c][0], P["vmax"] + pen[c][1]) > ENGAGE_HYSTERESIS for c in CONTACTS}
    branch = OFF if x[1] > P["thresh"] else (COMPRESS if x[3] < 0 else EXTEND)
    apex_armed = False
    events: list[tuple[float, str, float]] = []
    segments = nfev = 0

    while t < duration:
        guards = _guards(P, active, branch, apex_armed)
        wanted = wanted[wanted >= t]
        sol = solve_ivp(_rhs(P, active, branch * P["Vmax"]), (t, duration), x, method=method,
                        rtol=rtol, atol=atol, max_step=max_step,
                        events=[fn for _, fn in guards],
                        t_eval=wanted if wanted.size else None)
        if sol.status < 0:
            raise RuntimeError(f"reference solver failed at t = {t:.9g} s: {sol.message}")
        if wanted.size:  # the samples this mode reached (scipy gives lists where it reached none)
            sampled_t.append(np.asarray(sol.t, dtype=float))
            sampled_x.append(np.reshape(np.asarray(sol.y, dtype=float), (5, -1)).T)
            if sampled_t[-1].size:
                wanted = wanted[wanted > sampled_t[-1][-1]]
        segments += 1
        nfev += sol.nfev
        if sol.status == 0:  # reached the end
            t, x = duration, sol.y[:, -1]
            break
        fired = [(te[0], i) for i, te in enumerate(sol.t_events) if te.size]
        t_event, i = min(fired)
        name = guards[i][0]
        x = np.array(sol.y_events[i][0], dtype=float)
        t = float(t_event)
        if name in CONTACTS:
            active[name] = not active[name]
            events.append((t, _KIND[(name, active[name])], math.nan))
            if name == "ground":
                apex_armed = not active["ground"]
        elif name == "threshold":
            branch = OFF if branch != OFF else (COMPRESS if x[3] < 0 else EXTEND)
            events.append((t, "voltage_switch", branch * P["Vmax"]))
        elif name == "reversal":
            branch = -branch
            events.append((t, "voltage_switch", branch * P["Vmax"]))
        else:  # apex
            apex_armed = False
            events.append((t, "apex", float(x[0] - x[1])))
        if len(events) > max_events:
            raise RuntimeError(f"more than {max_events} events by t = {t:.9g} s")

    def times(kind):
        return np.array([te for te, k, _ in events if k == kind])

    return ReferenceResult(
        duration_s=duration, events=events,
        apex_times_s=times("apex"),
        apex_heights_m=np.array([v for _, k, v in events if k == "apex"]),
        touchdown_times_s=times("touchdown"), lift_off_times_s=times("lift-off"),
        final_state=np.asarray(x, dtype=float), segments=segments, rhs_evaluations=nfev,
        sample_times_s=np.concatenate([np.empty(0), *sampled_t]),
        samples=np.concatenate([np.empty((0, 5)), *sampled_x]))
