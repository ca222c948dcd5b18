"""Software in the loop: an exported C library compiled on the host with the system compiler
and loaded with :mod:`ctypes`, as a law with the ``reset`` and ``step`` of
:class:`~leap_opt.control.servo.SampledLaw`, so that
:class:`~leap_opt.control.servo.BoardLoop` runs it in the simulator's sampled loop in place of
the Python law, through the same sensor models."""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import SolverError
from .design import ExportDesign

if TYPE_CHECKING:
    from .c_fixed import FixedFormat

#: The flags the library must compile with, warnings as errors.
C_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2")
#: What the undefined-behaviour sanitizer adds (a fault stops the program; GCC's leaves out the
#: conversions of floats out of an integer's range unless asked).
SANITIZE_FLAGS = ("-fsanitize=undefined,float-cast-overflow",
                  "-fno-sanitize-recover=undefined,float-cast-overflow")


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
              sanitize: bool = False, include: Path | None = None,
              flags: tuple[str, ...] = C_FLAGS) -> Path:
    """Compile ``sources`` with ``flags`` (:data:`C_FLAGS`) into a shared library (or,
    ``shared`` False, a program) at ``output``, headers looked for in ``include`` too;
    :class:`~leap_opt.errors.SolverError` with the compiler's messages if it fails or there is
    none."""
    cc = compiler()
    if cc is None:
        raise SolverError("no C compiler to build the export with (set CC or install cc)")
    options = [*flags, *(SANITIZE_FLAGS if sanitize else ()),
               *(("-shared", "-fPIC") if shared else ()),
               *(("-I", str(include)) if include is not None else ())]
    done = subprocess.run([cc, *options, *map(str, sources), "-o", str(output)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        raise SolverError(f"{cc} failed: {' '.join(done.stderr.split())}")
    return output


class CLaw:
    """The exported law of ``design``, compiled and loaded: a
    :class:`~leap_opt.control.servo.BoardLaw`. Its state is the C struct's bytes (hashable,
    so that it can sit in a simulator's branch).

    It carries its C text and flags, not the library: it pickles (the comparison runs it on
    worker processes) and compiles, at its first ``reset`` or ``step`` in a process, into
    ``folder`` or else the per-user cache (:func:`cached_library`: a subfolder keyed by the
    code's hash, where another process finds it built).

    Parameters
    ----------
    design : ExportDesign
        What to export.
    folder : Path, optional
        Where the library is built, in a subfolder per code (by default the cache).
    fixed : FixedFormat, optional
        The fixed-point variant's formats (None: float32).
    """

    def __init__(self, design: ExportDesign, folder: Path | None = None,
                 fixed: FixedFormat | None = None) -> None:
        self.prefix = design.prefix
        self.header, self.source = library(design, fixed)
        self.flags = C_FLAGS
        formats = None if fixed is None else fixed.fractions
        #: the state struct's fields, ``(C type, name)``
        self.fields = tuple((ctype, name) for ctype, name, _ in design.state_fields(formats))
        #: the counters among them (:meth:`counters`)
        self.counter_names = tuple(name for name in ("samples", "saturated", "apexes")
                                   if name in {field for _, field in self.fields})
        self.fixed_point = fixed is not None
        #: volts a unit of the command's voltage
        self.volts_per_unit = 1.0 if fixed is None else 2.0**-fixed.volts_frac
        self.folder = folder
        self._bound: tuple[Any, Any, Any] | None = None
        self.state_size = ctypes.sizeof(self._structs()[0])

    def _structs(self) -> tuple[Any, Any]:
        """The ctypes structures of the state and of the command."""
        number = ctypes.c_int32 if self.fixed_point else ctypes.c_float
        kinds = {"uint32_t": ctypes.c_uint32, "int32_t": ctypes.c_int32,
                 "float": ctypes.c_float}
        state = type("State", (ctypes.Structure,), {"_fields_": [
            (name, kinds[ctype]) for ctype, name in self.fields]})
        command = type("Command", (ctypes.Structure,), {"_fields_": [
            ("volts", number), ("duty", ctypes.c_int32)]})
        return state, command

    def __getstate__(self) -> dict[str, Any]:
        """The text and flags, without the loaded library (which does not pickle)."""
        return {**self.__dict__, "_bound": None}

    def _loaded(self) -> tuple[Any, Any, Any]:
        """``(State, init, step)`` of the library, compiled and loaded at the first call."""
        if self._bound is None:
            files = {f"{self.prefix}_controller.h": self.header,
                     f"{self.prefix}_controller.c": self.source}
            shared = cached_library(files, f"lib{self.prefix}_controller.so", self.flags,
                                    root=self.folder)
            lib = ctypes.CDLL(str(shared))
            state, command = self._structs()
            pointer = ctypes.POINTER(state)
            init = getattr(lib, f"{self.prefix}_init")
            init.argtypes, init.restype = [pointer], None
            step = getattr(lib, f"{self.prefix}_step")
            step.argtypes = [pointer, ctypes.c_uint32, ctypes.c_uint16, ctypes.c_uint32]
            step.restype = command
            self._bound = (state, init, step)
        return self._bound

    def reset(self) -> bytes:
        """The state after ``init``."""
        state_type, init, _ = self._loaded()
        state = state_type()
        init(ctypes.byref(state))
        return bytes(state)

    def command(self, state: bytes, encoder_counts: int, adc_code: int,
                rail_counts: int = 0) -> tuple[float, int, bytes]:
        """One ``step``: the voltage [V], the PWM duty and the next state."""
        state_type, _, step = self._loaded()
        struct = state_type.from_buffer_copy(state)
        out = step(ctypes.byref(struct), encoder_counts, adc_code, rail_counts)
        return float(out.volts) * self.volts_per_unit, int(out.duty), bytes(struct)

    def step(self, state: bytes, encoder_counts: int, adc_code: int,
             rail_counts: int = 0) -> tuple[float, bytes]:
        """One ``step``: the voltage [V] and the next state."""
        volts, _, state = self.command(state, encoder_counts, adc_code, rail_counts)
        return volts, state

    def counters(self, state: bytes) -> dict[str, int]:
        """The state's counters: steps since init, steps that saturated, and the apex
        regulator's apexes (hop voltages set since init)."""
        struct = self._loaded()[0].from_buffer_copy(state)
        return {name: int(getattr(struct, name)) for name in self.counter_names}


def _built(files: dict[str, str], folder: Path, name: str, flags: tuple[str, ...]) -> Path:
    """``files`` (name: text) written and compiled with ``flags`` into ``folder / name``: in
    a scratch folder of its own, the library renamed into place at once, so that processes
    building the same library together neither read a half-written file nor load one."""
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder, prefix=".build-") as scratch:
        for file, text in files.items():
            (Path(scratch) / file).write_text(text)
        sources = [Path(scratch) / f for f in files if f.endswith(".c")]
        built = compile_c(sources, Path(scratch) / name, flags=flags)
        os.replace(built, folder / name)
    return folder / name


def cached_library(files: dict[str, str], name: str, flags: tuple[str, ...] = C_FLAGS,
                   root: Path | None = None) -> Path:
    """The shared library of ``files`` (name: C text) compiled with ``flags``, from
    ``root / <hash>`` (by default the per-user cache's ``c-law``,
    :func:`~leap_opt.engines.build.cache_root`), built there if absent (:func:`_built`). The
    key hashes the files without their provenance comment (its date changes at every export,
    the code does not), the flags and the compiler's path; a library of other code is another
    file (a process that loaded one path is given that library again for it)."""
    from ..engines.build import cache_root
    code = {file: _without_provenance(text) for file, text in files.items()}
    key = hashlib.sha256(json.dumps([code, flags, compiler()]).encode()).hexdigest()[:32]
    folder = (cache_root() / "c-law" if root is None else root) / key
    if not (folder / name).is_file():
        try:
            _built(files, folder, name, flags)
        except OSError as exc:
            raise SolverError(f"cannot build the C law in {folder}: {exc.strerror}") from None
    return folder / name


def _without_provenance(text: str) -> str:
    """``text`` without its leading comment block (the provenance), if it has one."""
    if text.startswith("/*") and "*/" in text:
        return text[text.index("*/") + 2:]
    return text


__all__ = ["CLaw", "C_FLAGS", "SANITIZE_FLAGS", "cached_library", "compile_c", "compiler",
           "library", "write_library"]
