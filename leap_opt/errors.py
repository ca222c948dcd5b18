"""Errors that the command line turns into one-line messages and exit codes.

``InputError`` is a user mistake (exit status 2); ``SolverError`` means the numerics could not
succeed and ``InfeasibleError`` that the problem has no solution (exit status 1). They carry
enough context to name the file and field at fault. ``Interrupted`` is Ctrl-C once the work is
stopped (exit status 130).
"""

from __future__ import annotations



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
