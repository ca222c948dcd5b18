"""Software in the loop: an exported C library compiled on the host with the system compiler
and loaded with :mod:`ctypes`, as a law with the ``reset`` and ``step`` of
:class:`~leap_opt.control.servo.SampledLaw`, so that
:class:`~leap_opt.control.servo.BoardLoop` runs it in the simulator's sampled loop in place of
the Python law, through the same sensor models."""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
from pathlib import Path

from typing import TYPE_CHECKING

from ..errors import SolverError
from .design import ExportDesign

if TYPE_CHECKING:
    from .c_fixed import FixedFormat

#: The flags the library must compile with, warnings as errors.
C_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2")
#: What the undefined-behaviour sanitizer adds (a fault stops the program).
SANITIZE_FLAGS = ("-fsanitize=undefined", "-fno-sanitize-recover=undefined")


def compiler() -> str | None:
    """The system C compiler (``$CC``, else ``cc``), None if there is none."""
    return shutil.which(os.environ.get("CC", "cc"))


def library(design: ExportDesign, fixed: FixedFormat | None = None) -> tuple[str, str]:
    """The header's and the source's text: float32, or fixed point in ``fixed``'s formats."""
    if fixed is None:
        from . import c_float
        return c_float.header(design), c_float.source(design)
    from . import c_fixed
    return c_fixed.header(design, fixed), c_fixed.source(design, fixed)


def write_library(design: ExportDesign, folder: Path,
                  fixed: FixedFormat | None = None) -> tuple[Path, Path]:
    """Write ``<prefix>_controller.h`` and ``.c`` into ``folder`` (:func:`library`); their
    paths."""
    folder.mkdir(parents=True, exist_ok=True)
    h = folder / f"{design.prefix}_controller.h"
    c = folder / f"{design.prefix}_controller.c"
    header, source = library(design, fixed)
    h.write_text(header)
    c.write_text(source)
    return h, c


def compile_c(sources: list[Path], output: Path, *, shared: bool = True,
              sanitize: bool = False, include: Path | None = None) -> Path:
    """Compile ``sources`` with :data:`C_FLAGS` into a shared library (or, ``shared`` False,
    a program) at ``output``, headers looked for in ``include`` too;
    :class:`~leap_opt.errors.SolverError` with the compiler's messages if it fails or there is
    none."""
    cc = compiler()
    if cc is None:
        raise SolverError("no C compiler to build the export with (set CC or install cc)")
    flags = [*C_FLAGS, *(SANITIZE_FLAGS if sanitize else ()),
             *(("-shared", "-fPIC") if shared else ()),
             *(("-I", str(include)) if include is not None else ())]
    done = subprocess.run([cc, *flags, *map(str, sources), "-o", str(output)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        raise SolverError(f"{cc} failed: {' '.join(done.stderr.split())}")
    return output


class CLaw:
    """The exported law of ``design``, compiled into ``folder`` and loaded: a
    :class:`~leap_opt.control.servo.BoardLaw`. Its state is the C struct's bytes (hashable,
    so that it can sit in a simulator's branch).

    Parameters
    ----------
    design : ExportDesign
        What to export.
    folder : Path
        Where the sources and the library are written.
    fixed : FixedFormat, optional
        The fixed-point variant's formats (None: float32).
    """

    def __init__(self, design: ExportDesign, folder: Path,
                 fixed: FixedFormat | None = None) -> None:
        _, c = write_library(design, folder, fixed)
        shared = compile_c([c], folder / f"lib{design.prefix}_controller.so")
        self._lib = ctypes.CDLL(str(shared))
        number = ctypes.c_float if fixed is None else ctypes.c_int32
        kinds = {"uint32_t": ctypes.c_uint32, "float": number}
        self._State = type("State", (ctypes.Structure,), {"_fields_": [
            (name, kinds[ctype]) for ctype, name, _ in design.state_fields()]})
        #: volts a unit of the command's voltage
        self.volts_per_unit = 1.0 if fixed is None else 2.0**-fixed.volts_frac

        class Command(ctypes.Structure):
            _fields_ = [("volts", number), ("duty", ctypes.c_int32)]

        pointer = ctypes.POINTER(self._State)
        self._init = getattr(self._lib, f"{design.prefix}_init")
        self._init.argtypes, self._init.restype = [pointer], None
        self._step = getattr(self._lib, f"{design.prefix}_step")
        self._step.argtypes = [pointer, ctypes.c_uint32, ctypes.c_uint16]
        self._step.restype = Command
        self.state_size = ctypes.sizeof(self._State)

    def reset(self) -> bytes:
        """The state after ``init``."""
        state = self._State()
        self._init(ctypes.byref(state))
        return bytes(state)

    def command(self, state: bytes, encoder_counts: int,
                adc_code: int) -> tuple[float, int, bytes]:
        """One ``step``: the voltage [V], the PWM duty and the next state."""
        struct = self._State.from_buffer_copy(state)
        out = self._step(ctypes.byref(struct), encoder_counts, adc_code)
        return float(out.volts) * self.volts_per_unit, int(out.duty), bytes(struct)

    def step(self, state: bytes, encoder_counts: int, adc_code: int) -> tuple[float, bytes]:
        """One ``step``: the voltage [V] and the next state."""
        volts, _, state = self.command(state, encoder_counts, adc_code)
        return volts, state

    def counters(self, state: bytes) -> dict[str, int]:
        """The state's counters: steps since init and steps that saturated."""
        struct = self._State.from_buffer_copy(state)
        return {"samples": int(struct.samples), "saturated": int(struct.saturated)}


__all__ = ["CLaw", "C_FLAGS", "SANITIZE_FLAGS", "compile_c", "compiler", "library",
           "write_library"]
