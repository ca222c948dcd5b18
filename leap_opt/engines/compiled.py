"""The compiled engine: CVODES / IDAS with their own root finding, in C.

CasADi generates C for the model's functions (:func:`generate_model`): the right-hand side and
its dense Jacobian, the energy integrals, the guards, the DAE residual and its Jacobian for
IDAS, and the state-with-energies system with its Jacobians for the sensitivities. Every model
value stays a parameter, so one build serves every model with the same Kf profile size and
controller guards. ``driver.c`` runs SUNDIALS on them; :mod:`leap_opt.engines.build` finds
SUNDIALS and a compiler and keeps the library in a per-user cache.

The hot path stays in C: contacts, apexes and the bang-bang law's switches (a controller that
declares ``compiled_law = "bang-bang"``) never return to Python. Any other controller is
called back, through the same :class:`~leap_opt.controllers.Controller` protocol, at its own
guards, at its clock times, and at the hopper events it hears (``hopper_events``; all three
when it does not say).

The recorded trajectory holds the points of the output grid (multiples of
``output_interval_s``), every event and the end.
"""

from __future__ import annotations

import ctypes
import math
import tempfile
import weakref
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from ..controllers import Controller
from ..dynamics import (MODE_NAMES, PHYSICAL_NAMES, STATE_NAMES, HopperDynamics,
                        physical_parameters)
from ..errors import SolverError
from ..hybrid import (FIRE_TOL, Event, HybridRun, HybridSolver, HybridState, Lift, Segment,
                      _PendingLift, mode_parameters)
from ..model import Model
from .build import Built, EngineUnavailable, build_library

#: Event kinds in the order of the driver's codes.
EVENT_KINDS = ("touchdown", "lift-off", "max_stop_contact", "max_stop_release",
               "min_stop_contact", "min_stop_release", "voltage_switch", "apex")
#: What the driver's ``leap_run`` returns.
_END, _PYTHON, _APEX, _FULL, _ERROR, _CHATTER = 0, 1, 2, 3, -1, -2
_LAW_PYTHON, _LAW_BANG_BANG = 0, 1
_HEAR = {"touchdown": 1, "lift-off": 1, "apex": 2}
_ABI = 1
_NE = 10  # the state and its energy integrals
_SEGMENTS, _EVENTS = 2048, 4096  # buffer sizes per call (a full buffer returns and resumes)


def generate_model(n_profile: int, controller_class: type) -> tuple[str, str]:
    """The C source and header of the model functions the driver calls (see the module
    docstring), for a Kf profile of ``n_profile`` nodes and the guards of a controller
    class. The integrated state is the hopper's with its energy integrals (``xe``)."""
    controller = object.__new__(controller_class)
    dyn = HopperDynamics(n_profile, controller.parameters_size)
    xe, p, rhs = dyn.xe, dyn.p, dyn.ode_with_energy
    guards = dyn.guards(controller.guards(dyn.x, dyn.controller_parameters))
    jacobian = ca.jacobian(rhs, xe)
    # the driver's block linear solver relies on it: the energy integrals do not feed back
    assert jacobian[:, len(STATE_NAMES):].nnz() == 0
    dae = dyn.dae_form()
    y = ca.vertcat(xe, dae["z"])
    residual = ca.vertcat(dae["ode"], dae["alg"])
    functions = [
        ca.Function("leap_rhs", [xe, p], [rhs]),
        ca.Function("leap_jac", [xe, p], [ca.densify(jacobian)]),
        # shifted as the Python loops fire (below -FIRE_TOL): a guard resting at exactly zero
        # (the stroke on its extended stop in free fall, a foot placed on the ground) is then
        # active, not deactivated, and a mode just entered starts at 2 FIRE_TOL > 0
        ca.Function("leap_guards", [xe, p], [guards + FIRE_TOL]),
        ca.Function("leap_dae", [y, p], [residual]),
        ca.Function("leap_dae_jac", [y, p], [ca.densify(ca.jacobian(residual, y))]),
        ca.Function("leap_sensitivity_jac", [xe, p], [ca.densify(jacobian),
                                                      ca.densify(ca.jacobian(rhs, p))]),
        ca.Function("leap_signals", [xe, p], [ca.vertcat(*dyn.outputs().values())]),
    ]
    generator = ca.CodeGenerator("leap_model", {"with_header": True})
    for fn in functions:
        generator.add(fn)
    with tempfile.TemporaryDirectory() as folder:
        generator.generate(folder + "/")
        return (Path(folder, "leap_model.c").read_text(), Path(folder, "leap_model.h").read_text())


_double_p = ctypes.POINTER(ctypes.c_double)
_int_p = ctypes.POINTER(ctypes.c_int)


class _Run(ctypes.Structure):
    """The driver's ``Run`` (the same fields in the same order)."""

    _fields_ = [
        ("t0", ctypes.c_double), ("t_stop", ctypes.c_double), ("out_dt", ctypes.c_double),
        ("apex_return_after", ctypes.c_double), ("law_voltage", ctypes.c_double),
        ("law", ctypes.c_int), ("hear", ctypes.c_int), ("out_cap", ctypes.c_int),
        ("ev_cap", ctypes.c_int), ("seg_cap", ctypes.c_int), ("max_events", ctypes.c_long),
        ("x", _double_p), ("p", _double_p), ("out_t", _double_p), ("out_x", _double_p),
        ("out_seg", _int_p), ("ev_t", _double_p), ("ev_value", _double_p), ("ev_kind", _int_p),
        ("seg_t0", _double_p), ("seg_t1", _double_p), ("seg_x0", _double_p),
        ("seg_x1", _double_p), ("seg_p", _double_p),
        ("seg_fired", ctypes.POINTER(ctypes.c_longlong)),
        ("n_out", ctypes.c_int), ("n_ev", ctypes.c_int), ("n_seg", ctypes.c_int),
        ("t", ctypes.c_double), ("fired", ctypes.c_longlong),
    ]


def _pointer(array: np.ndarray) -> Any:
    return array.ctypes.data_as(ctypes.POINTER(np.ctypeslib.as_ctypes_type(array.dtype)))


def _load(built: Built) -> ctypes.CDLL:
    library = ctypes.CDLL(str(built.path))
    library.leap_abi.restype = ctypes.c_int
    if library.leap_abi() != _ABI:
        raise EngineUnavailable(f"{built.path} is a library of another leap-opt version")
    library.leap_session_new.restype = ctypes.c_void_p
    library.leap_session_new.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_int,
                                         ctypes.c_double, ctypes.c_double, ctypes.c_long,
                                         ctypes.c_char_p, ctypes.c_int]
    library.leap_session_free.argtypes = [ctypes.c_void_p]
    library.leap_message.restype = ctypes.c_char_p
    library.leap_message.argtypes = [ctypes.c_void_p]
    library.leap_run.restype = ctypes.c_int
    library.leap_run.argtypes = [ctypes.c_void_p, ctypes.POINTER(_Run)]
    library.leap_propagate.restype = ctypes.c_int
    library.leap_propagate.argtypes = [ctypes.c_void_p, _double_p, _double_p, ctypes.c_double,
                                       ctypes.c_int, _double_p, _double_p, _double_p, _double_p]
    library.leap_statistics.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_long)]
    library.leap_signals_at.restype = ctypes.c_int
    library.leap_signals_at.argtypes = [ctypes.c_void_p, ctypes.c_int, _double_p, _int_p,
                                        _double_p, _double_p]
    library.leap_sundials_version.restype = ctypes.c_int
    return library


def load_library(n_profile: int, controller_class: type) -> tuple[ctypes.CDLL, Built]:
    """The engine library for a model shape, built first if the cache has none. A cached copy
    that cannot be loaded is removed and built once more.

    Raises
    ------
    EngineUnavailable
        If it cannot be built or loaded; the message says why.
    """
    source, header = generate_model(n_profile, controller_class)
    built = build_library(source, header)
    try:
        return _load(built), built
    except (OSError, AttributeError, EngineUnavailable) as exc:
        built.path.unlink(missing_ok=True)  # a damaged entry: build it again
        rebuilt = build_library(source, header)
        try:
            return _load(rebuilt), rebuilt
        except (OSError, AttributeError) as again:
            raise EngineUnavailable(f"the built engine {rebuilt.path} cannot be loaded: "
                                    f"{again} (first attempt: {exc})") from None


class _Buffers:
    """Output arrays the driver fills, kept between calls and grown when a run needs more."""

    def __init__(self, n_p: int) -> None:
        self.n_p = n_p
        self.out_cap = 0
        self.x = np.zeros(_NE)
        self.p = np.zeros(n_p)
        self.ev_t, self.ev_value = np.zeros(_EVENTS), np.zeros(_EVENTS)
        self.ev_kind = np.zeros(_EVENTS, np.intc)
        self.seg_t0, self.seg_t1 = np.zeros(_SEGMENTS), np.zeros(_SEGMENTS)
        self.seg_x0, self.seg_x1 = np.zeros((_SEGMENTS, _NE)), np.zeros((_SEGMENTS, _NE))
        self.seg_p = np.zeros((_SEGMENTS, n_p))
        self.seg_fired = np.zeros(_SEGMENTS, np.longlong)
        self.run = _Run()
        r = self.run
        r.x, r.p = _pointer(self.x), _pointer(self.p)
        r.ev_t, r.ev_value, r.ev_kind = (_pointer(a) for a in (self.ev_t, self.ev_value,
                                                                self.ev_kind))
        r.seg_t0, r.seg_t1, r.seg_x0, r.seg_x1, r.seg_p, r.seg_fired = (
            _pointer(a) for a in (self.seg_t0, self.seg_t1, self.seg_x0, self.seg_x1,
                                  self.seg_p, self.seg_fired))
        r.ev_cap, r.seg_cap = _EVENTS, _SEGMENTS
        self.reserve(1024)

    def reserve(self, points: int) -> None:
        """Room for at least ``points`` recorded points."""
        if points <= self.out_cap:
            return
        self.out_cap = max(points, 2 * self.out_cap)
        self.out_t = np.zeros(self.out_cap)
        self.out_x = np.zeros((self.out_cap, _NE))
        self.out_seg = np.zeros(self.out_cap, np.intc)
        r = self.run
        r.out_t, r.out_x, r.out_seg = (_pointer(a) for a in (self.out_t, self.out_x,
                                                              self.out_seg))
        r.out_cap = self.out_cap


class _Chunk:
    """What one driver call produced (copies)."""

    def __init__(self, b: _Buffers, branch: Any) -> None:
        r = b.run
        n, e, s = r.n_out, r.n_ev, r.n_seg
        self.out_t, self.out_x, self.out_seg = (b.out_t[:n].copy(), b.out_x[:n].copy(),
                                                b.out_seg[:n].copy())
        self.seg_t0, self.seg_t1 = b.seg_t0[:s].copy(), b.seg_t1[:s].copy()
        self.seg_x0, self.seg_x1 = b.seg_x0[:s].copy(), b.seg_x1[:s].copy()
        self.seg_p, self.seg_fired = b.seg_p[:s].copy(), b.seg_fired[:s].copy()
        self.p_after = b.p.copy()  # the mode in force at the call's end
        self.events = [Event(float(b.ev_t[i]), EVENT_KINDS[b.ev_kind[i]], float(b.ev_value[i]))
                       for i in range(e)]
        self.branch = branch  # the Python controller's branch during the call

    def param_rows(self) -> np.ndarray:
        """The call's parameter vectors (rows): its segments', then the one in force at its
        end; ``out_seg`` indexes them."""
        return np.vstack([self.seg_p, self.p_after[None, :]])


class CompiledSolver(HybridSolver):
    """The compiled engine (see the module docstring)."""

    engine = "compiled"

    def __init__(self, settings: Any, n_profile: int, controller_class: type) -> None:
        super().__init__(settings, n_profile, controller_class)
        self.library, self.built = load_library(n_profile, controller_class)
        self.n_p = self.dynamics.p.shape[0]
        self.mode0 = len(PHYSICAL_NAMES) + n_profile
        error = ctypes.create_string_buffer(600)
        method = ("cvodes", "idas").index(settings.method)
        self.session = self.library.leap_session_new(
            method, self.n_p, len(self.guard_names), self.mode0, settings.rtol, settings.atol,
            settings.max_steps, error, len(error))
        if not self.session:
            raise EngineUnavailable(error.value.decode(errors="replace"))
        weakref.finalize(self, self.library.leap_session_free, self.session)
        self.buffers = _Buffers(self.n_p)
        self.sundials_version = self.library.leap_sundials_version()

    @property
    def steps(self) -> int:
        """Internal steps of every integration so far (runs and sensitivities)."""
        counts = (ctypes.c_long * 7)()
        self.library.leap_statistics(self.session, counts)
        return int(counts[0] + counts[6])

    def _message(self) -> str:
        return self.library.leap_message(self.session).decode(errors="replace")

    def _state(self, p: np.ndarray, branch: Any, x: np.ndarray, law: int) -> HybridState:
        """The hybrid state of the mode ``p`` (the branch from ``p`` for the C law)."""
        m = self.mode0
        if law == _LAW_BANG_BANG:
            branch = int(round(p[m + len(MODE_NAMES) + 1]))
        return HybridState(x, (bool(p[m] > 0.5), bool(p[m + 1] > 0.5), bool(p[m + 2] > 0.5)),
                           bool(p[m + 4] > 0.5), branch)

    def run(self, model: Model, controller: Controller, start: HybridState, duration: float,
            *, output_interval_s: float = 1e-3, stop_at_apex: bool = False,
            lift: Lift | None = None) -> HybridRun:
        """See :meth:`HybridSolver.run` and the module docstring."""
        law = _LAW_BANG_BANG if getattr(controller, "compiled_law", None) == "bang-bang" \
            else _LAW_PYTHON
        heard = getattr(controller, "hopper_events", frozenset(_HEAR))
        hear = sum({_HEAR[k] for k in heard})
        physical = physical_parameters(model)
        b = self.buffers
        r = b.run
        r.out_dt, r.law, r.hear = output_interval_s, law, hear
        r.law_voltage = model.coil.max_voltage_V
        state = start
        x, p = start.x.astype(float), mode_parameters(model, controller, start, physical)
        pending = _PendingLift(model, lift)
        t = 0.0
        times, states, tables, indexes = [np.zeros(1)], [x[None, :]], [p[None, :]], [[0]]
        rows = 1  # parameter vectors so far
        events: list[Event] = []
        chunks: list[_Chunk] = []
        switch_at = controller.next_time_event(state.branch)
        while t < duration * (1 - 1e-15):
            t_stop = min(duration, switch_at)
            if t_stop - t <= 1e-12 * max(1.0, t):  # a clock event now: nothing to integrate
                state = self.apply_clock(model, controller, t_stop, state, events)
                t, x = t_stop, state.x
                p = mode_parameters(model, controller, state, physical)
                switch_at = controller.next_time_event(state.branch)
                continue
            b.reserve(int((t_stop - t) / output_interval_s) + 3 * _SEGMENTS + 16)
            b.x[:] = x
            b.p[:] = p
            r.t0, r.t_stop = t, t_stop
            r.apex_return_after = 0.0 if stop_at_apex else (
                pending.lift.after_s if pending.lift is not None else math.inf)
            r.max_events = self.settings.max_events - len(events)
            status = self.library.leap_run(self.session, ctypes.byref(r))
            self.calls += 1
            if status == _ERROR:
                raise SolverError(f"{self.settings.method} failed: {self._message()}")
            if status == _CHATTER:
                raise SolverError(f"more than {self.settings.max_events} events by t = "
                                  f"{r.t:.6g} s (chattering between modes?)")
            chunk = _Chunk(b, state.branch)
            chunks.append(chunk)
            events += chunk.events
            times.append(chunk.out_t)
            states.append(chunk.out_x)
            tables.append(chunk.param_rows())
            indexes.append(rows + chunk.out_seg)
            rows += tables[-1].shape[0]
            t, x, p = float(r.t), b.x.copy(), b.p.copy()
            state = self._state(p, state.branch, x, law)
            apex, changed = status == _APEX, True
            if status == _PYTHON:
                crossed = tuple(i for i in range(len(self.guard_names)) if r.fired >> i & 1)
                state, apex = self.apply_crossings(model, controller, t, x, crossed, state,
                                                   events, pending)
                if len(events) > self.settings.max_events:
                    raise SolverError(f"more than {self.settings.max_events} events by t = "
                                      f"{t:.6g} s (chattering between modes?)")
            elif status == _APEX and pending.due(t):
                state = HybridState(pending.apply(t, x, events), state.contacts, state.armed,
                                    state.branch)
            elif status == _END and t >= switch_at * (1 - 1e-15):
                state = self.apply_clock(model, controller, t, state, events)
            else:  # the end, full buffers, or an apex with nothing to do: the driver recorded it
                changed = False
            if changed:
                x = state.x
                p = mode_parameters(model, controller, state, physical)
                times.append(np.array([t]))
                states.append(x[None, :])
                tables.append(p[None, :])
                indexes.append([rows])
                rows += 1
            if apex and stop_at_apex:
                break
            switch_at = controller.next_time_event(state.branch)
        final = state
        segments = lambda: _segments(chunks, final, law, self)  # noqa: E731
        return HybridRun(np.concatenate(times), np.vstack(states).T, np.vstack(tables).T,
                         np.concatenate(indexes).astype(np.intc), events, final, t,
                         pending.work_J, self._branches(chunks, start, law), segments)

    def _branches(self, chunks: list[_Chunk], start: HybridState,
                  law: int) -> list[tuple[float, Any]]:
        """The controller's branches with their start times: from the branch parameter of
        every segment for the C law, from the calls for a Python controller (whose branch
        changes only between calls)."""
        if law == _LAW_BANG_BANG:
            starts = np.concatenate([c.seg_t0 for c in chunks])
            values = np.concatenate([c.seg_p[:, self.mode0 + len(MODE_NAMES) + 1]
                                     for c in chunks])
            changed = np.nonzero(np.diff(values, prepend=values[:1]))[0]
            return [(0.0, start.branch)] + [(float(starts[i]), int(round(values[i])))
                                            for i in changed]
        branches = [(0.0, start.branch)]
        for c in chunks:
            if c.seg_t0.size and c.branch != branches[-1][1]:
                branches.append((float(c.seg_t0[0]), c.branch))
        return branches

    def signals(self, run: HybridRun) -> np.ndarray:
        """The derived signals at every recorded point of ``run``, evaluated in C."""
        x_rows = np.ascontiguousarray(run.states.T, dtype=float)
        table_rows = np.ascontiguousarray(run.param_table.T, dtype=float)
        index = np.ascontiguousarray(run.param_index, dtype=np.intc)
        out = np.zeros((x_rows.shape[0], len(self.signal_names)))
        if self.library.leap_signals_at(self.session, x_rows.shape[0], _pointer(x_rows),
                                        _pointer(index), _pointer(table_rows), _pointer(out)):
            raise SolverError("evaluating the signals failed")
        return out.T

    def propagate(self, x0: np.ndarray, p: np.ndarray, span_s: float, dx: np.ndarray,
                  dp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """See :meth:`HybridSolver.propagate`."""
        if self.settings.method != "cvodes":
            raise ValueError("sensitivities are computed with cvodes")
        m = dx.shape[1]
        x0 = np.ascontiguousarray(x0, dtype=float)
        p = np.ascontiguousarray(p, dtype=float)
        dx_t = np.ascontiguousarray(dx.T, dtype=float)
        dp_t = np.ascontiguousarray(dp.T, dtype=float)
        xf, dxf = np.zeros(_NE), np.zeros((m, _NE))
        flag = self.library.leap_propagate(self.session, _pointer(x0), _pointer(p),
                                           float(span_s), m, _pointer(dx_t), _pointer(dp_t),
                                           _pointer(xf), _pointer(dxf))
        if flag != 0:
            raise SolverError(f"cvodes failed: {self._message()}")
        return xf, dxf.T


def _segments(chunks: list[_Chunk], final: HybridState, law: int,
              solver: CompiledSolver) -> list[Segment]:
    """The run's segments from the driver's records: each ends in the state the next one starts
    in (the run's final state for the last)."""
    rows = [(c, k) for c in chunks for k in range(c.seg_t0.size)]
    segments = []
    for i, (c, k) in enumerate(rows):
        if i + 1 < len(rows):
            nc, nk = rows[i + 1]
            p_next = nc.seg_p[nk]
            after = solver._state(p_next, nc.branch, nc.seg_x0[nk], law)
        else:
            p_next, after = c.p_after, final
        fired = tuple(j for j in range(len(solver.guard_names)) if int(c.seg_fired[k]) >> j & 1)
        segments.append(Segment(float(c.seg_t0[k]), c.seg_x0[k], c.seg_p[k], float(c.seg_t1[k]),
                                c.seg_x1[k], fired, after, p_next))
    return segments
