"""The compiled engine: CVODES / IDAS with their own root finding, in C.

CasADi generates C for the model's functions (:func:`generate_model`): the right-hand side and
its dense Jacobian, the energy integrals, the guards, the DAE residual and its Jacobian for
IDAS, and the state-with-energies system with its Jacobians for the sensitivities. Every model
value stays a parameter, so one build serves every model of the same shape (Kf profile size,
friction or none) and controller guards. ``driver.c`` runs SUNDIALS on them;
:mod:`leap_opt.engines.build` finds SUNDIALS and a compiler and keeps the library in a
per-user cache.

The hot path stays in C: contacts, apexes and the bang-bang law's switches (a controller that
declares ``compiled_law = "bang-bang"``) never return to Python. Any other controller is
called back, through the same :class:`~leap_opt.controllers.Controller` protocol, at its own
guards, at its clock times, and at the hopper events it hears (``hopper_events``; all three
when it does not say).

The recorded trajectory holds the points of the output grid (multiples of
``output_interval_s``), every event and the end.
"""

from __future__ import annotations

import bisect
import ctypes
import math
import tempfile
import weakref
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from ..controllers import Controller
from ..dynamics import MODE_NAMES, PHYSICAL_NAMES, QUAD_NAMES, STATE_NAMES, ModelShape, \
    physical_parameters
from ..errors import SolverError
from ..hybrid import (FIRE_TOL, Event, HybridRun, HybridSolver, HybridState, Lift, Segment,
                      _PendingLift)
from ..model import Model
from .build import Built, EngineUnavailable, build_library

#: Event kinds in the order of the driver's codes (``lift`` is Python's alone).
EVENT_KINDS = ("touchdown", "lift-off", "max_stop_contact", "max_stop_release",
               "min_stop_contact", "min_stop_release", "voltage_switch", "apex", "lift")
#: What the driver's ``leap_run`` returns.
_END, _PYTHON, _APEX, _FULL, _ERROR, _CHATTER = 0, 1, 2, 3, -1, -2
_LAW_PYTHON, _LAW_BANG_BANG = 0, 1
_HEAR = {"touchdown": 1, "lift-off": 1, "apex": 2}
_ABI = 3
_NE = len(STATE_NAMES) + len(QUAD_NAMES)  # the state and its energy integrals (the driver's NE)
_SEGMENTS, _EVENTS = 2048, 4096  # buffer sizes per call (a full buffer returns and resumes)


def generate_model(shape: ModelShape, controller_class: type) -> tuple[str, str]:
    """The C source and header of the model functions the driver calls (see the module
    docstring), for a model shape and the guards of a controller
    class. The integrated state is the hopper's with its energy integrals (``xe``)."""
    controller = object.__new__(controller_class)
    system = shape.system(controller.parameters_size)
    xe, p, rhs = system.xe, system.p, system.flow_with_integrals
    guards = system.guard_vector(controller.guards(system.x, system.controller_parameters))
    jacobian = ca.jacobian(rhs, xe)
    # the driver's block linear solver relies on it: the energy integrals do not feed back
    assert jacobian[:, system.n_state:].nnz() == 0
    dae = system.dae_form()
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
        ca.Function("leap_signals", [xe, p], [ca.vertcat(*system.outputs.values())]),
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
        ("ev_cap", ctypes.c_int), ("seg_cap", ctypes.c_int), ("resume", ctypes.c_int),
        ("max_events", ctypes.c_long),
        ("x", _double_p), ("p", _double_p), ("out_t", _double_p), ("out_x", _double_p),
        ("out_seg", _int_p), ("ev_t", _double_p), ("ev_value", _double_p), ("ev_kind", _int_p),
        ("seg_t0", _double_p), ("seg_t1", _double_p), ("seg_x0", _double_p),
        ("seg_x1", _double_p), ("seg_p", _double_p),
        ("seg_fired", ctypes.POINTER(ctypes.c_longlong)),
        ("n_out", ctypes.c_int), ("n_ev", ctypes.c_int), ("n_seg", ctypes.c_int),
        ("t", ctypes.c_double), ("fired", ctypes.c_longlong),
    ]


def _chattering(max_events: int, t: float) -> SolverError:
    return SolverError(f"more than {max_events} events by t = {t:.6g} s (chattering between "
                       "modes?)")


#: ctypes pointer types by numpy dtype (looked up: building them costs microseconds a call)
_POINTERS = {np.dtype(float): _double_p, np.dtype(np.intc): _int_p,
             np.dtype(np.longlong): ctypes.POINTER(ctypes.c_longlong)}


def _pointer(array: np.ndarray) -> Any:
    return array.ctypes.data_as(_POINTERS[array.dtype])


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
                                       ctypes.c_int, ctypes.c_int, _double_p, _double_p,
                                       _double_p, _double_p]
    library.leap_statistics.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_long)]
    library.leap_signals_at.restype = ctypes.c_int
    library.leap_signals_at.argtypes = [ctypes.c_void_p, ctypes.c_int, _double_p, _int_p,
                                        _double_p, _double_p]
    library.leap_sundials_version.restype = ctypes.c_int
    return library


def load_library(shape: ModelShape, controller_class: type) -> tuple[ctypes.CDLL, Built]:
    """The engine library for a model shape, built first if the cache has none. A cached copy
    that cannot be loaded is removed and built once more.

    Raises
    ------
    EngineUnavailable
        If it cannot be built or loaded; the message says why.
    """
    source, header = generate_model(shape, controller_class)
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


class _Record:
    """The arrays one run is recorded into: the driver appends to them (points, events,
    segments with their parameter vectors), and so does the run for what Python decides.
    They grow when a run needs more; the driver returns before it would overflow them."""

    def __init__(self, n_p: int) -> None:
        self.n_p = n_p
        self.run = _Run()
        self.x, self.p = np.zeros(_NE), np.zeros(n_p)
        self.run.x, self.run.p = _pointer(self.x), _pointer(self.p)
        self.points = self.events = self.segments = 0
        self._grow(4096, _EVENTS, _SEGMENTS)

    def start(self) -> None:
        """Empty, for a new run."""
        r = self.run
        r.n_out = r.n_ev = r.n_seg = 0

    def _grow(self, points: int, events: int, segments: int) -> None:
        r = self.run
        used = (r.n_out, r.n_ev, r.n_seg)

        def grown(old: np.ndarray | None, rows: int, used_rows: int, shape: tuple = (),
                  dtype: Any = float) -> np.ndarray:
            new = np.zeros((rows, *shape), dtype)
            if old is not None:
                new[:used_rows] = old[:used_rows]
            return new

        if points > self.points:
            self.points = max(points, 2 * self.points)
            self.out_t = grown(getattr(self, "out_t", None), self.points, used[0])
            self.out_x = grown(getattr(self, "out_x", None), self.points, used[0], (_NE,))
            self.out_seg = grown(getattr(self, "out_seg", None), self.points, used[0],
                                 dtype=np.intc)
            r.out_t, r.out_x, r.out_seg = (_pointer(a) for a in (self.out_t, self.out_x,
                                                                  self.out_seg))
            r.out_cap = self.points
        if events > self.events:
            self.events = max(events, 2 * self.events)
            self.ev_t = grown(getattr(self, "ev_t", None), self.events, used[1])
            self.ev_value = grown(getattr(self, "ev_value", None), self.events, used[1])
            self.ev_kind = grown(getattr(self, "ev_kind", None), self.events, used[1],
                                 dtype=np.intc)
            r.ev_t, r.ev_value, r.ev_kind = (_pointer(a) for a in (self.ev_t, self.ev_value,
                                                                    self.ev_kind))
            r.ev_cap = self.events
        if segments > self.segments:
            self.segments = max(segments, 2 * self.segments)
            names = ("seg_t0", "seg_t1", "seg_x0", "seg_x1", "seg_p", "seg_fired")
            shapes = ((), (), (_NE,), (_NE,), (self.n_p,), ())
            for name, shape in zip(names, shapes):
                dtype = np.longlong if name == "seg_fired" else float
                setattr(self, name, grown(getattr(self, name, None), self.segments, used[2],
                                          shape, dtype))
                setattr(r, name, _pointer(getattr(self, name)))
            r.seg_cap = self.segments

    def reserve(self, points: int) -> None:
        """Room for ``points`` more points, and for a call's events and segments."""
        r = self.run
        self._grow(r.n_out + points + 2 * _SEGMENTS, r.n_ev + _EVENTS, r.n_seg + _SEGMENTS)

    def add_point(self, t: float, x: np.ndarray, row: int) -> None:
        """A point Python recorded, with the parameter vector ``row`` (see :meth:`table`)."""
        r = self.run
        self._grow(r.n_out + 1, 0, 0)
        self.out_t[r.n_out], self.out_x[r.n_out], self.out_seg[r.n_out] = t, x, row
        r.n_out += 1

    def add_events(self, events: list[Event]) -> None:
        """Events Python decided on, after the driver's so far."""
        r = self.run
        self._grow(0, r.n_ev + len(events), 0)
        for e in events:
            self.ev_t[r.n_ev] = e.time_s
            self.ev_kind[r.n_ev] = EVENT_KINDS.index(e.kind)
            self.ev_value[r.n_ev] = e.value
            r.n_ev += 1

    def event_list(self) -> list[Event]:
        """Every event, in order."""
        n = self.run.n_ev
        kinds = [EVENT_KINDS[k] for k in self.ev_kind[:n].tolist()]
        return [Event(t, kind, v) for t, kind, v in zip(self.ev_t[:n].tolist(), kinds,
                                                        self.ev_value[:n].tolist())]


class CompiledSolver(HybridSolver):
    """The compiled engine (see the module docstring)."""

    engine = "compiled"

    def __init__(self, settings: Any, shape: ModelShape, controller_class: type) -> None:
        super().__init__(settings, shape, controller_class)
        self.library, self.built = load_library(shape, controller_class)
        self.n_p = self.system.p.shape[0]
        self.mode0 = len(PHYSICAL_NAMES) + shape.profile_nodes
        error = ctypes.create_string_buffer(600)
        method = ("cvodes", "idas").index(settings.method)
        self.session = self.library.leap_session_new(
            method, self.n_p, len(self.guard_names), self.mode0, settings.rtol, settings.atol,
            settings.max_steps, error, len(error))
        if not self.session:
            raise EngineUnavailable(error.value.decode(errors="replace"))
        weakref.finalize(self, self.library.leap_session_free, self.session)
        self.record = _Record(self.n_p)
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
        physical = physical_parameters(model)
        record = self.record
        record.start()
        r = record.run
        r.out_dt, r.law, r.hear = output_interval_s, law, sum({_HEAR[k] for k in heard})
        r.law_voltage = model.coil.max_voltage_V
        r.max_events = self.settings.max_events
        state = start
        x, p = start.x.astype(float), self.mode_parameters(model, controller, start, physical)
        pending = _PendingLift(model, lift)
        t = 0.0
        extra = [p]  # the parameter vectors of the points Python records (rows -1, -2, ...)
        record.add_point(t, x, -1)
        branches = [(0, state.branch)]  # the Python controller's branch from each segment on
        switch_at = controller.next_time_event(state.branch)
        r.resume = 0  # the first call starts the integrator
        while t < duration * (1 - 1e-15):
            t_stop = min(duration, switch_at)
            decided: list[Event] = []
            if t_stop - t <= 1e-12 * max(1.0, t):  # a clock event now: nothing to integrate
                t, status, r.resume = t_stop, _END, 0
            else:
                record.reserve(int((t_stop - t) / output_interval_s) + 2)
                record.x[:] = x
                record.p[:] = p
                r.t0, r.t_stop = t, t_stop
                r.apex_return_after = 0.0 if stop_at_apex else (
                    pending.lift.after_s if pending.lift is not None else math.inf)
                status = self.library.leap_run(self.session, ctypes.byref(r))
                r.resume = int(status == _END)  # the integrator is where it stopped, in p
                self.calls += 1
                if status == _ERROR:
                    raise SolverError(f"{self.settings.method} failed: {self._message()}")
                if status == _CHATTER:
                    raise _chattering(self.settings.max_events, r.t)
                t, x, p = float(r.t), record.x.copy(), record.p.copy()
                state = self._state(p, state.branch, x, law)
            apex = status == _APEX
            if status == _PYTHON:
                crossed = tuple(i for i in range(len(self.guard_names)) if r.fired >> i & 1)
                state, apex = self.apply_crossings(model, controller, t, x, crossed, state,
                                                   decided, pending)
            elif status == _APEX and pending.due(t):
                state = HybridState(pending.apply(t, x, decided), state.contacts, state.armed,
                                    state.branch)
            elif status == _END and t >= switch_at * (1 - 1e-15):
                state = self.apply_clock(model, controller, t, state, decided)
                if r.resume and np.array_equal(
                        self.mode_parameters(model, controller, state, physical), p):
                    # the same mode goes on (a sampled loop holding its voltage): the
                    # integrator continues without a restart (see the driver's resume)
                    if state.branch != branches[-1][1]:
                        branches.append((r.n_seg, state.branch))
                    switch_at = controller.next_time_event(state.branch)
                    continue
                r.resume = 0
            else:  # the end, full buffers, or an apex with nothing to do: the driver recorded it
                if apex and stop_at_apex:
                    break
                continue
            record.add_events(decided)
            if r.n_ev > self.settings.max_events:
                raise _chattering(self.settings.max_events, t)
            x = state.x
            p = self.mode_parameters(model, controller, state, physical)
            extra.append(p)
            record.add_point(t, x, -len(extra))
            if state.branch != branches[-1][1]:
                branches.append((r.n_seg, state.branch))
            if apex and stop_at_apex:
                break
            switch_at = controller.next_time_event(state.branch)
        return self._result(record, p, extra, state, t, pending.work_J, branches, law)

    def _result(self, record: _Record, p: np.ndarray, extra: list[np.ndarray],
                final: HybridState, t: float, lift_work_J: float,
                branches: list[tuple[int, Any]], law: int) -> HybridRun:
        """The run from its record: points, the parameter table (the segments', then ``p``, the
        one in force at the end, then Python's), events, branches; segments built on
        demand."""
        r = record.run
        n, segments = r.n_out, r.n_seg
        index = record.out_seg[:n].copy()
        index[index < 0] = segments - index[index < 0]  # -1 -> segments + 1, ...
        table = np.vstack([record.seg_p[:segments], p, *extra]).T
        seg = {name: getattr(record, name)[:segments].copy()
               for name in ("seg_t0", "seg_t1", "seg_x0", "seg_x1", "seg_p", "seg_fired")}
        if law == _LAW_BANG_BANG:
            values = seg["seg_p"][:, self.mode0 + len(MODE_NAMES) + 1]
            changed = np.nonzero(np.diff(values, prepend=values[:1]))[0]
            history = [(0.0, branches[0][1])] + [(float(seg["seg_t0"][i]), int(round(values[i])))
                                                 for i in changed]
        else:  # a Python controller's branch changes between segments
            history = [(float(seg["seg_t0"][first]) if first < segments else t, branch)
                       for first, branch in branches]
            history[0] = (0.0, history[0][1])
        return HybridRun(record.out_t[:n].copy(), record.out_x[:n].copy().T, table, index,
                         record.event_list(), final, t, lift_work_J, history,
                         lambda: _segments(seg, branches, final, law, self))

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
        n, m = dx.shape
        if n not in (len(STATE_NAMES), _NE):
            raise ValueError(f"dx has {n} rows: the state's {len(STATE_NAMES)} or {_NE}")
        x0 = np.ascontiguousarray(x0, dtype=float)
        p = np.ascontiguousarray(p, dtype=float)
        dx_t = np.ascontiguousarray(dx.T, dtype=float)
        dp_t = np.ascontiguousarray(dp.T, dtype=float)
        xf, dxf = np.zeros(_NE), np.zeros((m, n))
        flag = self.library.leap_propagate(self.session, _pointer(x0), _pointer(p),
                                           float(span_s), m, n, _pointer(dx_t), _pointer(dp_t),
                                           _pointer(xf), _pointer(dxf))
        if flag != 0:
            raise SolverError(f"cvodes failed: {self._message()}")
        return xf, dxf.T


def _segments(seg: dict[str, np.ndarray], branches: list[tuple[int, Any]], final: HybridState,
              law: int, solver: CompiledSolver) -> list[Segment]:
    """The run's segments from the driver's records: each ends in the state the next one starts
    in (the run's final state for the last)."""
    count = seg["seg_t0"].size
    firsts = [first for first, _ in branches]
    segments = []
    for k in range(count):
        bits = int(seg["seg_fired"][k])
        fired = tuple(j for j in range(len(solver.guard_names)) if bits >> j & 1)
        if k + 1 < count:
            p_next = seg["seg_p"][k + 1]
            branch = branches[bisect.bisect_right(firsts, k + 1) - 1][1]
            after = solver._state(p_next, branch, seg["seg_x0"][k + 1], law)
        else:
            p_next, after = seg["seg_p"][k], final
        segments.append(Segment(float(seg["seg_t0"][k]), seg["seg_x0"][k], seg["seg_p"][k],
                                float(seg["seg_t1"][k]), seg["seg_x1"][k], fired, after, p_next))
    return segments
