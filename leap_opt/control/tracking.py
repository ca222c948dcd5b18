"""Tracking an optimal hop: time-varying LQR along the optimal stance trajectory.

An optimal voltage profile (:mod:`leap_opt.optimal`) played open loop assumes the hop starts where
the optimiser said and the model is right. :class:`ProfileTracker` plays the same profile
against each phase's clock and, in stance, corrects it at every shooting node ``k`` from the
state measured there:

``V_k = V*_k - K_k (x(t_k) - x*_k)``, clipped to ``[-Vmax, Vmax]``,

with ``x`` the declaration's states (the LEAP leg's ``(q1, q2, q1', q2', I)``), ``x*_k`` and
``V*_k`` the optimal nodes and voltages, and
``t_k`` counted from touchdown as in the optimiser. The gains come from the backward Riccati
recursion of the finite-horizon discrete LQR on the optimiser's own interval maps, linearised
along the optimal stance (``A_k = dx_{k+1}/dx_k``, ``B_k = dx_{k+1}/dV_k``, exact CasADi
derivatives): the loop acts at the optimiser's nodes, 95 per stance by default, 0.04 to 2 ms
apart (graded towards touchdown and lift-off), about as often as a 1 kHz loop.

The costs weigh, lightly, the scaled state error at every node (``state_scale``) and the
voltage correction (``voltage_scale``), and, most, the error of the apex height that the
lift-off state predicts (``c . dx`` with ``c`` the gradient of the apex that the kind's plan
closes the hop at, from the optimal lift-off; for the LEAP leg the locked ballistic ascent's
apex, ``q1 - q2 + v^2 / 2g`` with ``v`` the momentum-weighted velocity after the stop impact;
scale ``height_scale_m``). Why the height and not the whole state: with
a wrong model the optimal time-indexed trajectory cannot be followed, and a tracker that pulls
every state towards it (tight ``state_scale``) hopped *lower* than the open-loop profile with
m1 or Kf off by 20 %; weighing the predicted apex about halves the open-loop profile's height
error over the six mismatches the comparison runs (on the default model a mean of 4.9 mm
against 9.1 mm; where the supply saturates, Kf -20 %, it gains little). Past the last node (a
stance that lasts longer than the optimal one) the last voltage is held without correction;
the flights are open loop, like the profile.

The tracker feeds back the full state, which the hardware's encoders and current sensor give up
to quantisation and differentiation noise; no observer is modelled.

When the optimal profile sits at ``+-Vmax`` (most of a height-optimal stance does), the
saturation leaves the correction no room in one direction: the tracker is then little better
than the open-loop replay, which the comparison (:mod:`leap_opt.studies.comparison`) shows.
"""

from __future__ import annotations

from collections.abc import Hashable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, ClassVar

import casadi as ca
import numpy as np

from .controllers import HOP_PHASES, VoltageProfile
from ..core.hopper import hopper_of, shape_of
from ..hoppers.leap.model import Model, field_value
from ..optimal import OptimalHop, phase_interval, with_design

if TYPE_CHECKING:
    from ..core.system import HybridSystem

_STANCE = HOP_PHASES.index("stance")


@dataclass(frozen=True, eq=False)
class ProfileTracker:
    """An optimal profile with time-varying LQR feedback in stance (see the module docstring).

    The branch is ``(phase, interval, phase start time [s], voltage [V])``, the first three as
    in :class:`~leap_opt.control.controllers.VoltageProfile`.

    Attributes
    ----------
    profile : VoltageProfile
        The optimal hop's open-loop profile.
    stance_nodes : ndarray, shape (n_x, n + 1)
        The optimal stance states at its nodes (SI units; the declaration's states).
    gains : ndarray, shape (n, n_x)
        ``K_k`` per stance interval [V per SI unit of each state].
    max_voltage_V : float
        The supply [V].
    """

    name: ClassVar[str] = "tracking"
    parameters_size: ClassVar[int] = 0
    guard_names: ClassVar[tuple[str, ...]] = ()
    #: the whole integrated state, whose first rows are the hopper's states (on which the
    #: gains act), whatever the kind
    reads: ClassVar[None] = None
    profile: VoltageProfile
    stance_nodes: np.ndarray = field(repr=False)
    gains: np.ndarray = field(repr=False)
    max_voltage_V: float

    def guards(self, system: HybridSystem, p: ca.SX) -> ca.SX:
        """None: the tracker acts on the clock and on the hopper's events."""
        return ca.SX(0, 1)

    def initial_branch(self, model: Model, x: np.ndarray) -> Hashable:
        """The profile's first branch (a run starts at an apex)."""
        return self._with_voltage(self.profile.initial_branch(model, x), x)

    def after_event(self, index: int, x: np.ndarray, branch: Hashable) -> Hashable:
        """Unreachable (no guards)."""
        return branch

    def next_time_event(self, branch: Hashable) -> float:
        """The profile's next interval boundary."""
        return self.profile.next_time_event(branch[:3])

    def after_time_event(self, time_s: float, x: np.ndarray, branch: Hashable) -> Hashable:
        """The next interval, with its corrected voltage."""
        return self._with_voltage(self.profile.after_time_event(time_s, x, branch[:3]), x)

    def after_hopper_event(self, kind: str, time_s: float, x: np.ndarray,
                           branch: Hashable) -> Hashable:
        """A new phase at the hopper's events, as the profile; a correction at touchdown."""
        profile_branch = self.profile.after_hopper_event(kind, time_s, x, branch[:3])
        if profile_branch == branch[:3]:
            return branch
        return self._with_voltage(profile_branch, x)

    def voltage(self, model: Model, branch: Hashable) -> float:
        """The held voltage [V]."""
        return branch[3]

    def parameters(self, model: Model, branch: Hashable) -> tuple[float, ...]:
        """None."""
        return ()

    def _with_voltage(self, branch: tuple, x: np.ndarray) -> tuple:
        """``branch`` with its voltage: the profile's, corrected at a stance node."""
        phase, interval, _ = branch
        volts = self.profile.interval_voltage(branch)
        if phase == _STANCE and interval < self.gains.shape[0]:
            nodes = self.stance_nodes[:, interval]
            error = np.asarray(x[:nodes.size], dtype=float) - nodes
            volts = float(np.clip(volts - self.gains[interval] @ error, -self.max_voltage_V,
                                  self.max_voltage_V))
        return (*branch, volts)


#: The tracker's default costs: the voltage correction [V] and the predicted apex's error [m]
#: counted as one unit (see :func:`design_profile_tracker`).
DEFAULT_VOLTAGE_SCALE_V, DEFAULT_HEIGHT_SCALE_M = 5.0, 1e-4


@dataclass(frozen=True, eq=False)
class StanceMaps:
    """The optimiser's stance interval map on an optimal hop's design model, for any
    intervals: chained (:meth:`states`) and linearised (:meth:`jacobians`). Build it with
    :meth:`of`.

    Attributes
    ----------
    step : casadi.Function
        ``(x0, u [V], h [s], p) -> x(h)`` (:func:`~leap_opt.optimal.phase_interval`), ``x``
        the declaration's states, then the interval's energy integrals.
    parameters : ndarray
        The design model's parameter entries ``p``.
    n_x : int
        The number of the declaration's states.
    """

    step: ca.Function
    parameters: np.ndarray
    n_x: int

    @classmethod
    def of(cls, model: Model, hop: OptimalHop, substeps: int | None = None) -> StanceMaps:
        """The maps of ``hop``'s stance on ``model`` with ``hop``'s design, integrated as its
        optimiser integrated them (with ``substeps``, if given, steps an interval)."""
        design_model = with_design(model, hop.design)
        step = phase_interval(design_model, "stance", hop.solver["integrator"],
                              substeps or hop.solver["substeps"])
        shape = shape_of(design_model)
        return cls(step, np.asarray(shape.parameters(design_model), dtype=float).ravel(),
                   shape.system(0).n_state)

    def _full(self, states: np.ndarray) -> np.ndarray:
        """``states`` (shape (n_x, n)) with the energy integrals' rows (zero)."""
        states = np.asarray(states, dtype=float)
        return np.vstack([states, np.zeros((self.step.size1_in(0) - self.n_x,
                                            states.shape[1]))])

    def states(self, start: np.ndarray, voltages_V: np.ndarray,
               durations_s: np.ndarray) -> np.ndarray:
        """The states (shape (n_x, n + 1)) from ``start`` through ``n`` intervals of the
        given voltages [V] and lengths [s]."""
        out = [np.asarray(start, dtype=float)]
        for volts, duration in zip(voltages_V, durations_s):
            end = self.step(self._full(out[-1][:, None]), volts, duration, self.parameters)
            out.append(np.asarray(end, dtype=float).ravel()[:self.n_x])
        return np.column_stack(out)

    def jacobians(self, starts: np.ndarray, voltages_V: np.ndarray,
                  durations_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``A_k`` (shape (n, n_x, n_x)) and ``B_k`` (shape (n, n_x)) of the ``n`` intervals
        from ``starts`` (shape (n_x, n)) under the given voltages [V] and lengths [s], by
        exact derivatives."""
        n_x = self.n_x
        x0, u, h = ca.MX.sym("x0", self.step.size1_in(0)), ca.MX.sym("u"), ca.MX.sym("h")
        p = ca.MX.sym("p", self.step.size1_in(3))
        xf = self.step(x0, u, h, p)[:n_x]
        jacobians = ca.Function("stance_jacobians", [x0, u, h, p],
                                [ca.jacobian(xf, x0)[:, :n_x], ca.jacobian(xf, u)])
        n = np.size(durations_s)
        a, b = jacobians.map(n)(self._full(starts), np.reshape(voltages_V, (1, n)),
                                np.reshape(durations_s, (1, n)),
                                np.repeat(self.parameters[:, None], n, axis=1))
        return np.asarray(a).reshape(n_x, n, n_x).transpose(1, 0, 2), np.asarray(b).T


def stance_linearisation(model: Model, hop: OptimalHop) -> tuple[np.ndarray, np.ndarray]:
    """``A_k`` (shape (n, n_x, n_x)) and ``B_k`` (shape (n, n_x)) of the optimal stance's
    interval maps, by exact derivatives of the optimiser's interval integrator (``n_x``: the
    declaration's states)."""
    stance = next(p for p in hop.phases if p.name == "stance")
    return StanceMaps.of(model, hop).jacobians(stance.nodes[:, :-1], stance.voltages_V,
                                               stance.durations_s)


def tracking_gains(design_model: Model, a: np.ndarray, b: np.ndarray, end: np.ndarray,
                   state_scale: Mapping[str, float] | None = None,
                   voltage_scale: float = DEFAULT_VOLTAGE_SCALE_V,
                   height_scale_m: float = DEFAULT_HEIGHT_SCALE_M) -> np.ndarray:
    """The tracker's gains ``K_k`` (shape (n, n_x)) [V per SI unit of each state] on a
    stance's interval maps ``a``, ``b`` (:meth:`StanceMaps.jacobians`) that end at the
    lift-off state ``end``, with the costs of :func:`design_profile_tracker` (its
    parameters)."""
    plan = hopper_of(design_model).optimal_hop
    scales = plan.tracking_scales if state_scale is None else state_scale
    names = shape_of(design_model).system(0).state_names
    height = apex_height_gradient(design_model, end)
    q = np.diag(1.0 / np.array([scales[name] for name in names], dtype=float) ** 2)
    return finite_horizon_lqr(a, b, q, 1.0 / voltage_scale ** 2,
                              q + np.outer(height, height) / height_scale_m ** 2)


def design_profile_tracker(model: Model, hop: OptimalHop,
                           state_scale: Mapping[str, float] | None = None,
                           voltage_scale: float = DEFAULT_VOLTAGE_SCALE_V,
                           height_scale_m: float = DEFAULT_HEIGHT_SCALE_M) -> ProfileTracker:
    """The time-varying LQR tracker of an optimal hop.

    Parameters
    ----------
    model : Model
        The design model (the one ``hop`` was solved for, before its design values).
    hop : OptimalHop
        A successful optimal hop.
    state_scale : mapping of str to float, optional
        The state error counted as one unit of cost at a node, by the declaration's state
        names [SI units]; by default the plan's
        :attr:`~leap_opt.core.hop_plan.HopPlan.tracking_scales`.
    voltage_scale : float
        The voltage correction counted as one unit of cost at a node [V].
    height_scale_m : float
        The error of the apex height predicted at lift-off counted as one unit of cost [m].

    Raises
    ------
    ValueError
        If ``hop`` did not succeed.
    """
    if not hop.success:
        raise ValueError(f"the optimal hop did not succeed ({hop.status}): nothing to track")
    a, b = stance_linearisation(model, hop)
    stance = next(p for p in hop.phases if p.name == "stance")
    design_model = with_design(model, hop.design)
    gains = tracking_gains(design_model, a, b, stance.nodes[:, -1], state_scale,
                           voltage_scale, height_scale_m)
    return ProfileTracker(hop.controller(), stance.nodes.copy(), gains,
                          float(field_value(design_model, hopper_of(model).optimal_hop.max_input)))


def finite_horizon_lqr(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: float,
                       terminal: np.ndarray) -> np.ndarray:
    """Gains ``K_k`` (shape (n, m)) of the discrete LQR with one input over ``n`` steps of
    ``x_{k+1} = A_k x_k + B_k u_k`` (``a`` shape (n, m, m), ``b`` shape (n, m)), stage cost
    ``x' Q x + r u^2`` and terminal cost ``x_n' terminal x_n``, by the backward Riccati
    recursion; ``u_k = -K_k x_k``."""
    riccati = np.asarray(terminal, dtype=float)
    gains = np.empty(b.shape)
    for k in range(a.shape[0] - 1, -1, -1):  # K_k, then the cost-to-go at step k
        bp = b[k] @ riccati
        gains[k] = bp @ a[k] / (r + bp @ b[k])
        riccati = q + a[k].T @ riccati @ (a[k] - np.outer(b[k], gains[k]))
        riccati = 0.5 * (riccati + riccati.T)
    return gains


def apex_height_gradient(model: Model, end: np.ndarray) -> np.ndarray:
    """The gradient of the apex height [m] with respect to the state ``end`` (the
    declaration's states), the hop closed from there as the kind's plan closes it after its
    last shot phase (:meth:`~leap_opt.core.hop_plan.HopPlan.finish`, the model's fields as
    numbers). The tracker takes it at lift-off: for the LEAP leg, the leg locked on its stop
    at once, a plastic impact (momentum kept) then a ballistic ascent."""
    probe = _FieldsProbe(model)
    state = probe.opti.variable(end.size)
    apex = hopper_of(model).optimal_hop.finish(probe, state).apex_height
    gradient = ca.Function("apex_height_gradient", [state], [ca.gradient(apex, state)])
    return np.asarray(gradient(end), dtype=float).ravel()


class _FieldsProbe:
    """What a plan's :meth:`~leap_opt.core.hop_plan.HopPlan.finish` reads of the
    transcription, for a closing outside it: a scratch ``opti`` (its constraints are dropped)
    and the model's fields as numbers."""

    def __init__(self, model: Model) -> None:
        self.model, self.opti, self.own = model, ca.Opti(), {}

    def field(self, path: str) -> float:
        """The model's value at ``path``."""
        return float(field_value(self.model, path))
