"""Errors that the command line turns into one-line messages and exit codes, and Ctrl-C.

``InputError`` is a user mistake (exit status 2); ``SolverError`` means the numerics could not
succeed and ``InfeasibleError`` that the problem has no solution (exit status 1). They carry
enough context to name the file and field at fault. ``Interrupted`` is Ctrl-C once the work is
stopped (exit status 130); :func:`interruptible` keeps a Ctrl-C that a compiled solver would
otherwise swallow, and :func:`first_interrupt_only` one that would land where Python can only
print it.
"""

from __future__ import annotations

import io
import os
import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

#: A file's path, or empty: where :func:`interruptible` says that a block of a solver has begun
#: (``inside IPOPT``, once per solver and process), for each Ctrl-C it notes, in which Python
#: function the signal was taken (``interrupted inside IPOPT in casadi.casadi.solve``), and
#: when the solver swallowed it (``IPOPT swallowed the interrupt: raised again``: the block
#: ended without the ``KeyboardInterrupt``, which it then raised). For tests that must
#: interrupt a solver while it runs; read when leap-opt is imported.
SOLVER_MARKER = os.environ.get("LEAP_OPT_SOLVER_MARKER", "")
_marked: set[str] = set()


def _mark(line: str) -> None:
    """Append ``line`` to :data:`SOLVER_MARKER` (flushed and closed at once)."""
    with open(SOLVER_MARKER, "a") as marker:
        marker.write(line + "\n")


class LeapOptError(Exception):
    """Base class of the errors leap-opt reports without a traceback."""

    exit_status = 1


class InputError(LeapOptError):
    """A bad input: a missing file, bad YAML, a wrong value or an unknown key.

    Parameters
    ----------
    source : str
        Where the input came from: a file path, or ``--set`` for command-line overrides.
    field : str
        Dotted path of the offending field (``spring.stiffness_N_m``); empty for the whole file.
    message : str
        What is wrong, e.g. ``must be > 0, got -3``.
    """

    exit_status = 2

    def __init__(self, source: str, field: str, message: str) -> None:
        self.source = source
        self.field = field
        self.message = message
        parts = [p for p in (source, field, message) if p]
        super().__init__(": ".join(parts))


class SolverError(LeapOptError):
    """The integrator (or another numerical method) failed; the message gives its reason."""

    exit_status = 1


class InfeasibleError(LeapOptError, ValueError):
    """The request has no solution: a height the supply cannot reach, say (a ``ValueError``
    too, as a wrong argument)."""

    exit_status = 1


class Interrupted(LeapOptError):
    """The user pressed Ctrl-C; the work done so far is kept (exit status 130)."""

    exit_status = 130


@contextmanager
def interruptible(solver: str) -> Iterator[None]:
    """A block whose Ctrl-C is never lost: CasADi's solvers (IPOPT, its integrators) turn a
    ``KeyboardInterrupt`` raised inside them into a failed solve and return. Within the block a
    Ctrl-C is noted as well as raised, and ``KeyboardInterrupt`` is raised again when the
    block ends, returning or raising, so that the interrupt is never reported as a solver
    failure (what the solver writes to ``sys.stderr`` while it unwinds is dropped).

    Only in the main thread, and only where SIGINT is handled (a worker that ignores it is left
    alone). Also a decorator (``@interruptible("IPOPT")``). ``solver`` names what the block
    runs; with ``$LEAP_OPT_SOLVER_MARKER`` set, the block reports to that file (see
    :data:`SOLVER_MARKER`)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.getsignal(signal.SIGINT)
    if not callable(previous):  # ignored, or not Python's to handle
        yield
        return
    noted: list[bool] = []
    stderr = sys.stderr

    def note(signum: int, frame: FrameType | None) -> None:
        try:
            previous(signum, frame)
        except KeyboardInterrupt:  # (not a Ctrl-C that a first_interrupt_only block ignores)
            noted.append(True)
            if SOLVER_MARKER and frame is not None:
                _mark(f"interrupted inside {solver} in {frame.f_globals.get('__name__')}."
                      f"{frame.f_code.co_name}")
            sys.stderr = io.StringIO()  # the solver's warnings as it unwinds: not for the user
            raise

    signal.signal(signal.SIGINT, note)
    if SOLVER_MARKER and solver not in _marked:
        _marked.add(solver)
        _mark(f"inside {solver}")
    try:
        yield
    except Exception:
        if noted:  # the failure the swallowed interrupt caused
            _swallowed(solver)
            raise KeyboardInterrupt from None
        raise
    finally:
        signal.signal(signal.SIGINT, previous)
        sys.stderr = stderr
    if noted:
        _swallowed(solver)
        raise KeyboardInterrupt


def _swallowed(solver: str) -> None:
    """A solver swallowed a Ctrl-C, which :func:`interruptible` raises again: a
    :func:`first_interrupt_only` block counts it as taken; report to :data:`SOLVER_MARKER`,
    if set."""
    if _first is not None:
        _first.taken()
    if SOLVER_MARKER:
        _mark(f"{solver} swallowed the interrupt: raised again")



#: How long after a Ctrl-C lands where Python can only print it :func:`first_interrupt_only`
#: delivers it again (s): long enough for the garbage collector's callbacks to end.
REDELIVERY_DELAY_S = 0.05


class _FirstInterrupt:
    """The state of the outermost :func:`first_interrupt_only` block: whether its Ctrl-C has
    been raised, and the redelivery of one that was not taken."""

    def __init__(self) -> None:
        self.raised = False
        self.active = True
        self.timer: threading.Timer | None = None

    def handle(self, signum: int, frame: FrameType | None) -> None:
        """The SIGINT handler: the first Ctrl-C raises, later ones are ignored."""
        if not self.raised:
            self.taken()
            raise KeyboardInterrupt

    def taken(self) -> None:
        """A ``KeyboardInterrupt`` is on its way: later Ctrl-Cs are ignored and a redelivery
        due is called off."""
        self.raised = True
        if self.timer is not None:
            self.timer.cancel()
            self.timer = None

    def dropped(self) -> None:
        """The ``KeyboardInterrupt`` was dropped where Python can only print it: deliver the
        signal again, as a real one (it wakes a blocking wait), once the main thread goes on."""
        self.raised = False
        self.timer = threading.Timer(REDELIVERY_DELAY_S, self._deliver)
        self.timer.daemon = True
        self.timer.start()

    def _deliver(self) -> None:
        if self.active and not self.raised:
            signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)


#: The outermost :func:`first_interrupt_only` block running, if any.
_first: _FirstInterrupt | None = None


@contextmanager
def first_interrupt_only(then_ignore: bool = False) -> Iterator[None]:
    """A block in which the first Ctrl-C raises ``KeyboardInterrupt`` and later ones are
    ignored: while a pool stops, a second Ctrl-C must neither hang it nor print a traceback.

    A ``KeyboardInterrupt`` that lands where Python can only print it (``Exception ignored
    in ...``: a garbage-collector callback, such as the one Dask's in-process scheduler
    installs, or a ``__del__``) is not printed; the signal is sent again 50 ms later, so that
    the first Ctrl-C is neither lost nor shown as a traceback (an :func:`interruptible` solver
    that raises the interrupt itself calls that off). If the block ends before it, the block
    raises the interrupt as it ends. Only in the main thread and where SIGINT is handled
    (elsewhere the block is left alone); the handlers are restored when it ends. Within
    another such block it changes nothing: the outer block's first Ctrl-C is the one (the
    command line holds one around a whole command, so that a second Ctrl-C during a study's
    clean-up, after its pool's block has ended, is ignored too). With ``then_ignore``, SIGINT
    stays ignored after a block that took a Ctrl-C: for a process that is about to exit (the
    ``leap-opt`` command), which a second Ctrl-C would otherwise kill while Python finalises,
    after the handlers are reset.
    """
    global _first
    if threading.current_thread() is not threading.main_thread() or _first is not None \
            or not callable(signal.getsignal(signal.SIGINT)):
        yield
        return
    block = _first = _FirstInterrupt()

    def unraisable(args: sys.UnraisableHookArgs) -> None:
        if args.exc_type is not None and issubclass(args.exc_type, KeyboardInterrupt):
            block.dropped()
        else:
            hook(args)

    previous, hook = signal.signal(signal.SIGINT, block.handle), sys.unraisablehook
    sys.unraisablehook = unraisable
    try:
        yield
    finally:
        block.active, _first = False, None
        due = block.timer is not None
        if due:
            block.timer.cancel()
        signal.signal(signal.SIGINT, signal.SIG_IGN if then_ignore and (block.raised or due)
                      else previous)
        sys.unraisablehook = hook
    if due:  # the body ended before the dropped Ctrl-C came again
        raise KeyboardInterrupt
