"""The exported C variants as rows of the controller comparison: every exportable controller of
the registry (:data:`~leap_opt.control.registry.EXPORTABLE`) in every variant of the export
(:data:`~leap_opt.embedded.design.VARIANTS`), derived here, none declared by hand.

A row is named ``NAME:c-VARIANT`` (``servo-bang-bang:c-fixed``, a name a shell and a
comma-separated ``--controllers`` take as it is) and shown in tables as
``servo-bang-bang (C, fixed-point)``. Its design is the controller's, then its law exported
(:func:`~leap_opt.embedded.export.exported_loop`: the fixed variant's Q formats from a Python
run's ranges, once per comparison); its controller the board's loop with the C law in place of
the Python one, compiled in the design step (into the per-user cache, from which the worker
processes that run it load it)."""

from __future__ import annotations

import functools
from typing import Any

from ..control.controllers import Controller
from ..control.registry import (CONTROLLERS, EXPORTABLE, ControllerEntry, DesignContext, Factory,
                                controllers_help)
from ..control.servo import SampledLoop
from ..errors import InputError
from .design import VARIANT_LABELS, VARIANTS


def _exported(design: Factory, name: str, variant: str,
              context: DesignContext) -> tuple[Controller, dict[str, Any]]:
    """The loop ``design`` makes, its law exported as C in ``variant``; its figures and the
    export's. ``ValueError`` if the law cannot be exported so (the row's design fails, the
    comparison goes on)."""
    from .export import exported_loop
    loop, figures = design(context)
    assert isinstance(loop, SampledLoop), f"{name} is marked exportable"
    try:
        board, exported = exported_loop(loop, name, variant, integration=context.integration)
    except InputError as exc:
        raise ValueError(exc.message) from None
    return board, {**figures, **exported}


def _row(entry: ControllerEntry, variant: str) -> ControllerEntry:
    """``entry``'s export in ``variant`` as a comparison row."""
    return ControllerEntry(
        f"{entry.name}:c-{variant}", f"{entry.name} with its law exported as C ({variant}) "
        "in the board's loop", entry.options,
        functools.partial(_exported, entry.design, entry.name, variant),
        tolerances=entry.tolerances, not_exportable="it is an export already",
        label=f"{entry.name} (C, {VARIANT_LABELS[variant]})", reads_rail=entry.reads_rail)


#: The exportable controllers' C variants as comparison rows, by name (``NAME:c-VARIANT``).
EXPORTED_ROWS: dict[str, ControllerEntry] = {row.name: row for row in (
    _row(CONTROLLERS[name], variant) for name in EXPORTABLE for variant in VARIANTS)}
#: What a comparison can compare: the registry's controllers, then the exports' rows.
COMPARABLE: dict[str, ControllerEntry] = {**CONTROLLERS, **EXPORTED_ROWS}


def comparable_help() -> str:
    """The controllers' help line (:func:`~leap_opt.control.registry.controllers_help`) and
    the exports' rows, each with its name in tables."""
    return (f"{controllers_help()}; and each exportable controller with its law exported as C: "
            + ", ".join(f"{row.name} ({row.label})" for row in EXPORTED_ROWS.values()))


__all__ = ["COMPARABLE", "EXPORTED_ROWS", "comparable_help"]
