"""Building the compiled engine: SUNDIALS and a C compiler found, the library built once per
machine into a per-user cache.

SUNDIALS (>= 6, with CVODES and IDAS) is looked for, in this order:

1. the ``sundials4py`` wheel (SUNDIALS's official Python bindings, a dependency of leap-opt on
   Python >= 3.12), which installs SUNDIALS's headers and static libraries at the root of
   ``site-packages``;
2. ``$SUNDIALS_DIR``, ``$CONDA_PREFIX``, ``/usr/local`` and ``/usr`` (a prefix with
   ``include/cvodes/cvodes.h`` and the libraries in ``lib``, ``lib64`` or the multiarch
   folder). SUNDIALS installs no pkg-config files, so there is nothing else to ask.

Tested: SUNDIALS 7.9.0 (the wheel), 6.7.0 (built from source) and Debian 12's 6.4.1 packages
(CI runs the engine's tests on the first and the last). The driver's few differences between 6
and 7 (the communicator, the error handler, the logger) are ``#if`` on
``SUNDIALS_VERSION_MAJOR``.

The C compiler is ``$CC``, else the first of ``cc``, ``gcc`` and ``clang`` on the ``PATH``.

The library is keyed by a hash of everything that goes into it (every file of the driver, the
generated model's C source, the compiler's version, SUNDIALS's version and location, the
flags): a changed model or compiler gives a new entry, never a stale one. It is built in a
temporary file beside its final place and renamed into it, under a lock, so that several
worker processes starting together build it once and none loads a half-written file. Beside it a
checksum is kept; an entry whose checksum does not match (a truncated or corrupted file) is
built again.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import time
from contextlib import contextmanager
from dataclasses import dataclass
from functools import lru_cache
from importlib import metadata
from pathlib import Path
from typing import Iterator

#: The driver's folder, shipped beside this module: its parts (``*.c``) and their header.
DRIVER = Path(__file__).with_name("driver")
#: SUNDIALS libraries the driver links, in link order (``core`` exists from SUNDIALS 7 on).
LIBRARIES = ("cvodes", "idas", "sunlinsoldense", "sunmatrixdense", "nvecserial", "core")
#: Compiler flags (part of the cache key). The library exports the driver's ``LEAP_API``
#: functions alone: calls inside it (to the model's functions and, linked from static archives,
#: SUNDIALS's own) then bind directly instead of through the PLT. Measured on the 10-s trial
#: with the sundials4py archives: 10.6 ms against 12.5 ms (medians of 6 alternating processes).
CFLAGS = ("-O2", "-fPIC", "-shared", "-std=c99", "-w", "-fvisibility=hidden",
          "-Wl,--exclude-libs,ALL")
#: How to get the compiled engine, for messages.
HOW_TO_GET_IT = ("use Python >= 3.12, where pip installs SUNDIALS with leap-opt (sundials4py), "
                 "or install SUNDIALS >= 6 (Debian, Ubuntu: apt install libsundials-dev) and, "
                 "outside /usr and /usr/local, set SUNDIALS_DIR to its prefix")


class EngineUnavailable(Exception):
    """The compiled engine cannot be built or loaded here; the message says why."""


@dataclass(frozen=True)
class Sundials:
    """Where SUNDIALS is: its headers, what to link, its version and where it came from."""

    include_dir: Path
    link_args: tuple[str, ...]
    version: str
    origin: str


def _version(include_dir: Path) -> str:
    config = include_dir / "sundials" / "sundials_config.h"
    for line in config.read_text(errors="replace").splitlines():
        if line.startswith("#define SUNDIALS_VERSION "):
            return line.split('"')[1]
    raise EngineUnavailable(f"{config} names no SUNDIALS_VERSION")


def _checked(include_dir: Path, link_args: tuple[str, ...], origin: str) -> Sundials:
    version = _version(include_dir)
    if int(version.split(".")[0]) < 6:
        raise EngineUnavailable(f"SUNDIALS {version} from {origin} is too old (>= 6 needed)")
    return Sundials(include_dir, link_args, version, origin)


def _from_wheel() -> Sundials | None:
    try:
        files = metadata.files("sundials4py") or []
    except metadata.PackageNotFoundError:
        return None
    header = next((f for f in files if str(f).endswith("include/cvodes/cvodes.h")), None)
    if header is None:
        return None
    include_dir = Path(header.locate()).parent.parent
    archives = {Path(str(f)).name: Path(f.locate()) for f in files if str(f).endswith(".a")}
    link = tuple(str(archives[f"libsundials_{name}.a"]) for name in LIBRARIES
                 if f"libsundials_{name}.a" in archives)
    if not any(arg.endswith("libsundials_cvodes.a") for arg in link):
        return None
    return _checked(include_dir, link, f"sundials4py {metadata.version('sundials4py')}")


def _from_prefix(prefix: Path, origin: str) -> Sundials | None:
    include_dir = prefix / "include"
    if not (include_dir / "cvodes" / "cvodes.h").is_file():
        return None
    for lib in (prefix / "lib", prefix / "lib64", *sorted((prefix / "lib").glob("*-linux-gnu"))):
        found = [name for name in LIBRARIES
                 if any((lib / f"libsundials_{name}{ext}").exists() for ext in (".so", ".dylib",
                                                                                ".a"))]
        if "cvodes" in found and "idas" in found:
            link = (f"-L{lib}", f"-Wl,-rpath,{lib}", *(f"-lsundials_{name}" for name in found))
            return _checked(include_dir, link, f"{origin} ({prefix})")
    return None


@lru_cache(maxsize=1)
def find_sundials() -> Sundials:
    """SUNDIALS to build against (see the module docstring); ``EngineUnavailable`` if none."""
    found = _from_wheel()
    if found is not None:
        return found
    prefixes = [(os.environ.get("SUNDIALS_DIR"), "$SUNDIALS_DIR"),
                (os.environ.get("CONDA_PREFIX"), "$CONDA_PREFIX"),
                ("/usr/local", "system"), ("/usr", "system")]
    for prefix, origin in prefixes:
        if prefix:
            found = _from_prefix(Path(prefix), origin)
            if found is not None:
                return found
    raise EngineUnavailable("no SUNDIALS >= 6 with CVODES and IDAS found")


@lru_cache(maxsize=1)
def find_compiler() -> tuple[str, str]:
    """The C compiler's command and its version line; ``EngineUnavailable`` if there is none
    (or on Windows, where the engine is not built)."""
    if os.name != "posix":
        raise EngineUnavailable("the compiled engine is built on Linux and macOS only")
    names = [os.environ["CC"]] if os.environ.get("CC") else ["cc", "gcc", "clang"]
    for name in names:
        path = shutil.which(name)
        if path:
            try:
                done = subprocess.run([path, "--version"], capture_output=True, text=True,
                                      timeout=30)
            except (OSError, subprocess.TimeoutExpired):
                continue
            if done.returncode == 0:
                return path, (done.stdout.splitlines() or ["unknown"])[0]
    raise EngineUnavailable("no C compiler found (set CC, or install cc, gcc or clang)")


def cache_root() -> Path:
    """The per-user cache: ``$LEAP_OPT_CACHE``, else ``$XDG_CACHE_HOME/leap-opt``, else
    ``~/.cache/leap-opt``."""
    if os.environ.get("LEAP_OPT_CACHE"):
        return Path(os.environ["LEAP_OPT_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "leap-opt"


@contextmanager
def _locked(path: Path) -> Iterator[None]:
    """An exclusive lock on ``path`` between processes (POSIX ``flock``)."""
    import fcntl  # POSIX only, like the engine's build (see find_compiler)
    with open(path, "a+") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@dataclass(frozen=True)
class Built:
    """A library in the cache: its path, whether this call built it, and how long that took."""

    path: Path
    built: bool
    build_time_s: float


def build_library(model_source: str, model_header: str) -> Built:
    """The engine library for one generated model (built if the cache has no good copy).

    Raises
    ------
    EngineUnavailable
        Without SUNDIALS or a compiler, or when the compiler fails (its message included).
    """
    sundials = find_sundials()
    compiler, compiler_version = find_compiler()
    driver = {path.name: path.read_text() for path in sorted(DRIVER.glob("*.[ch]"))}
    key = hashlib.sha256("\0".join((
        *(f"{name}\0{text}" for name, text in driver.items()), model_source, model_header,
        compiler, compiler_version, sundials.version, str(sundials.include_dir),
        *sundials.link_args, *CFLAGS)).encode()).hexdigest()[:20]
    folder = cache_root() / "engine" / key
    library = folder / "libleap_engine.so"
    checksum = folder / "libleap_engine.sha256"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise EngineUnavailable(f"cannot create the engine cache {folder}: {exc.strerror}") \
            from None

    def good() -> bool:
        return (library.is_file() and checksum.is_file()
                and checksum.read_text().strip() == _digest(library))

    if good():
        return Built(library, False, 0.0)
    with _locked(folder / "build.lock"):
        if good():  # another process built it while this one waited
            return Built(library, False, 0.0)
        started = time.perf_counter()
        with tempfile.TemporaryDirectory(dir=folder, prefix=".build-") as scratch:
            work = Path(scratch)
            (work / "leap_model.c").write_text(model_source)
            (work / "leap_model.h").write_text(model_header)
            for name, text in driver.items():
                (work / name).write_text(text)
            output = work / "libleap_engine.so"
            parts = [str(work / name) for name in driver if name.endswith(".c")]
            command = [compiler, *CFLAGS, f"-I{sundials.include_dir}", f"-I{work}", *parts,
                       str(work / "leap_model.c"), "-o", str(output), *sundials.link_args, "-lm"]
            try:
                done = subprocess.run(command, capture_output=True, text=True, timeout=600)
            except (OSError, subprocess.TimeoutExpired) as exc:
                raise EngineUnavailable(f"the C compiler could not run: {exc}") from None
            if done.returncode != 0:
                detail = (done.stderr or done.stdout).strip().splitlines()
                raise EngineUnavailable(f"building the engine failed ({compiler}): "
                                        + " | ".join(detail[-3:]))
            digest = _digest(output)
            os.replace(output, library)
        (folder / ".sha256.tmp").write_text(digest + "\n")
        os.replace(folder / ".sha256.tmp", checksum)
        return Built(library, True, time.perf_counter() - started)


def describe() -> str:
    """One line: what the compiled engine is built with here (or why it cannot be)."""
    try:
        sundials = find_sundials()
        compiler, version = find_compiler()
    except EngineUnavailable as exc:
        return f"unavailable: {exc}"
    return f"SUNDIALS {sundials.version} from {sundials.origin}; {version}"


__all__ = ["Built", "EngineUnavailable", "HOW_TO_GET_IT", "Sundials", "build_library",
           "cache_root", "describe", "find_compiler", "find_sundials"]
