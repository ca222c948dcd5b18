"""The compiled engine: CVODES / IDAS with their own root finding, in C.

CasADi generates C for the model's functions (:mod:`leap_opt.engines.codegen`): the right-hand
side and its dense Jacobian, the energy integrals, the guards, the DAE residual and its
Jacobian for IDAS, and the state-with-energies system with its Jacobians for the
sensitivities. Every model value stays a parameter, so one build serves every model of the same
shape (Kf profile size, friction or none) and controller guards. The C driver (``driver/``)
runs SUNDIALS on them; :mod:`leap_opt.engines.build` finds SUNDIALS and a compiler and keeps the
library in a per-user cache.

The driver knows no hopper: the generated code gives it, beside the model's functions, the
dimensions and the transition tables of :mod:`leap_opt.core.transitions` (the guards' rules, their
event codes, links, values and resets, and the controller's switching law). The hot path stays
in C: contacts, apexes and a declared law's switches (a controller with a ``law``, such as the
bang-bang law) never return to Python. Any other controller is called back, through the same
:class:`~leap_opt.core.controller.Controller` protocol, at its own guards, at its clock times,
and at the hopper events it hears (``hopper_events``, a bit mask over the event codes for the
driver; all three when it does not say).

The recorded trajectory holds the points of the output grid (multiples of
``output_interval_s``), every event and the end.
"""

from __future__ import annotations

import bisect
import ctypes
import math
import weakref
from dataclasses import replace
from typing import Any

import numpy as np

from ..core.controller import Controller
from ..errors import SolverError
from ..core.hybrid import (Event, HybridRun, HybridSolver, HybridState, Lift, Segment, _PendingLift)
from ..core.hopper import Shape
from ..core.transitions import HOPPER_EVENTS
from .build import Built, EngineUnavailable, build_library
from .codegen import generate_model

#: What the driver's ``leap_run`` returns.
_END, _PYTHON, _RETURN, _FULL, _ERROR, _CHATTER = 0, 1, 2, 3, -1, -2
_ABI = 4
_SEGMENTS, _EVENTS = 2048, 4096  # buffer sizes per call (a full buffer returns and resumes)


_double_p = ctypes.POINTER(ctypes.c_double)
_int_p = ctypes.POINTER(ctypes.c_int)


class _Run(ctypes.Structure):
    """The driver's ``Run`` (the same fields in the same order)."""

    _fields_ = [
        ("t0", ctypes.c_double), ("t_stop", ctypes.c_double), ("out_dt", ctypes.c_double),
        ("return_after", ctypes.c_double), ("law_amplitude", ctypes.c_double),
        ("return_guard", ctypes.c_int), ("out_cap", ctypes.c_int), ("ev_cap", ctypes.c_int),
        ("seg_cap", ctypes.c_int), ("resume", ctypes.c_int), ("hear", ctypes.c_longlong),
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
    library.leap_session_new.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int,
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


def load_library(shape: Shape, controller_class: type) -> tuple[ctypes.CDLL, Built]:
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

    def __init__(self, n_e: int, n_p: int, kinds: tuple[str, ...]) -> None:
        self.n_e, self.n_p = n_e, n_p
        #: the event kinds by the driver's codes (:attr:`Transitions.event_kinds`)
        self.kinds = kinds
        self.run = _Run()
        self.x, self.p = np.zeros(n_e), np.zeros(n_p)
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
            self.out_x = grown(getattr(self, "out_x", None), self.points, used[0], (self.n_e,))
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
            shapes = ((), (), (self.n_e,), (self.n_e,), (self.n_p,), ())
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
            self.ev_kind[r.n_ev] = self.kinds.index(e.kind)
            self.ev_value[r.n_ev] = e.value
            r.n_ev += 1

    def event_list(self) -> list[Event]:
        """Every event, in order."""
        n = self.run.n_ev
        kinds = [self.kinds[k] for k in self.ev_kind[:n].tolist()]
        return [Event(t, kind, v) for t, kind, v in zip(self.ev_t[:n].tolist(), kinds,
                                                        self.ev_value[:n].tolist())]


class CompiledSolver(HybridSolver):
    """The compiled engine (see the module docstring)."""

    engine = "compiled"

    def __init__(self, settings: Any, shape: Shape, controller_class: type) -> None:
        super().__init__(settings, shape, controller_class)
        self.library, self.built = load_library(shape, controller_class)
        self.n_p = self.system.p.shape[0]
        error = ctypes.create_string_buffer(600)
        method = ("cvodes", "idas").index(settings.method)
        self.session = self.library.leap_session_new(
            method, self.n_p, len(self.guard_names), settings.rtol, settings.atol,
            settings.max_steps, error, len(error))
        if not self.session:
            raise EngineUnavailable(error.value.decode(errors="replace"))
        weakref.finalize(self, self.library.leap_session_free, self.session)
        self.record = _Record(self.n_state, self.n_p, self.transitions.event_kinds)
        self.sundials_version = self.library.leap_sundials_version()

    @property
    def steps(self) -> int:
        """Internal steps of every integration so far (runs and sensitivities)."""
        counts = (ctypes.c_long * 7)()
        self.library.leap_statistics(self.session, counts)
        return int(counts[0] + counts[6])

    def _message(self) -> str:
        return self.library.leap_message(self.session).decode(errors="replace")

    def _state(self, p: np.ndarray, branch: Any, x: np.ndarray) -> HybridState:
        """The hybrid state of the mode ``p`` (the branch from ``p`` for a declared law)."""
        tr = self.transitions
        if tr.law is not None:
            branch = int(round(p[tr.law_branch]))
        return HybridState(x, tuple(bool(p[tr.flag_rows[name]] > 0.5)
                                    for name in self.system.flags), branch)

    def run(self, model: Any, controller: Controller, start: HybridState, duration: float,
            *, output_interval_s: float = 1e-3, stop_at_apex: bool = False,
            lift: Lift | None = None) -> HybridRun:
        """See :meth:`HybridSolver.run` and the module docstring."""
        heard = getattr(controller, "hopper_events", HOPPER_EVENTS)
        physical = self.shape.parameters(model)
        record = self.record
        record.start()
        r = record.run
        r.out_dt, r.hear = output_interval_s, self.transitions.heard_mask(heard)
        # a declared law's voltage is its branch times an amplitude (for eq (6): Vmax)
        r.law_amplitude = controller.voltage(model, 1) if self.transitions.law is not None \
            else 0.0
        r.return_guard = self.transitions.apex_guard
        r.max_events = self.settings.max_events
        state = start
        x, p = start.x.astype(float), self.mode_parameters(model, controller, start, physical)
        pending = _PendingLift(self, lift)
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
                r.return_after = 0.0 if stop_at_apex else (
                    pending.lift.after_s if pending.lift is not None else math.inf)
                status = self.library.leap_run(self.session, ctypes.byref(r))
                r.resume = int(status == _END)  # the integrator is where it stopped, in p
                self.calls += 1
                if status == _ERROR:
                    raise SolverError(f"{self.settings.method} failed: {self._message()}")
                if status == _CHATTER:
                    raise _chattering(self.settings.max_events, r.t)
                t, x, p = float(r.t), record.x.copy(), record.p.copy()
                state = self._state(p, state.branch, x)
            apex = status == _RETURN
            if status == _PYTHON:
                crossed = tuple(i for i in range(len(self.guard_names)) if r.fired >> i & 1)
                state, apex = self.apply_crossings(model, controller, t, x, crossed, state,
                                                   decided, pending)
            elif status == _RETURN and pending.due(t):
                state = replace(state, x=pending.apply(t, x, p, decided))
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
        return self._result(record, p, extra, state, t, pending.work_J, branches)

    def _result(self, record: _Record, p: np.ndarray, extra: list[np.ndarray],
                final: HybridState, t: float, lift_work_J: float,
                branches: list[tuple[int, Any]]) -> HybridRun:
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
        if self.transitions.law is not None:
            values = seg["seg_p"][:, self.transitions.law_branch]
            changed = np.nonzero(np.diff(values, prepend=values[:1]))[0]
            history = [(0.0, branches[0][1])] + [(float(seg["seg_t0"][i]), int(round(values[i])))
                                                 for i in changed]
        else:  # a Python controller's branch changes between segments
            history = [(float(seg["seg_t0"][first]) if first < segments else t, branch)
                       for first, branch in branches]
            history[0] = (0.0, history[0][1])
        return HybridRun(record.out_t[:n].copy(), record.out_x[:n].copy().T, table, index,
                         record.event_list(), final, t, lift_work_J, history,
                         lambda: _segments(seg, branches, final, self))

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
        n_x, n_e = self.system.n_state, self.n_state
        if n not in (n_x, n_e):
            raise ValueError(f"dx has {n} rows: the state's {n_x} or {n_e}")
        x0 = np.ascontiguousarray(x0, dtype=float)
        p = np.ascontiguousarray(p, dtype=float)
        dx_t = np.ascontiguousarray(dx.T, dtype=float)
        dp_t = np.ascontiguousarray(dp.T, dtype=float)
        xf, dxf = np.zeros(n_e), np.zeros((m, n))
        flag = self.library.leap_propagate(self.session, _pointer(x0), _pointer(p),
                                           float(span_s), m, n, _pointer(dx_t), _pointer(dp_t),
                                           _pointer(xf), _pointer(dxf))
        if flag != 0:
            raise SolverError(f"cvodes failed: {self._message()}")
        return xf, dxf.T


def _segments(seg: dict[str, np.ndarray], branches: list[tuple[int, Any]], final: HybridState,
              solver: CompiledSolver) -> list[Segment]:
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
            after = solver._state(p_next, branch, seg["seg_x0"][k + 1])
        else:
            p_next, after = seg["seg_p"][k], final
        segments.append(Segment(float(seg["seg_t0"][k]), seg["seg_x0"][k], seg["seg_p"][k],
                                float(seg["seg_t1"][k]), seg["seg_x1"][k], fired, after, p_next))
    return segments
