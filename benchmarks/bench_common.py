"""What every benchmark script shares: timing one call, naming the measured source tree, the
common command-line options, and an earlier commit checked out beside this tree."""

from __future__ import annotations

import argparse
import platform
import subprocess
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import leap_opt
from leap_opt.engines.integration import compiled_engine_problem


def timed(fn: Callable[..., Any], *args: Any, **kwargs: Any) -> tuple[float, Any]:
    """(wall time [s], result) of one call."""
    started = time.perf_counter()
    value = fn(*args, **kwargs)
    return time.perf_counter() - started, value


def source_state() -> str:
    """The commit of the measured leap-opt tree, and whether its package has local changes."""
    root = Path(leap_opt.__file__).resolve().parent.parent
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"],
                              capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "leap_opt"],
                               capture_output=True, text=True, check=True).stdout.split("\n")
    except (OSError, subprocess.CalledProcessError):
        return "not a git checkout"
    changed = [line[3:] for line in dirty if line.strip()]
    return head + (f" + uncommitted changes in {', '.join(changed)}" if changed else "")


def engines_here() -> list[str]:
    """The engines to measure: both, or the CasADi one alone where the compiled one cannot
    run."""
    return ["casadi"] if compiled_engine_problem() else ["compiled", "casadi"]


def header(engines: list[str]) -> str:
    """The first line of a benchmark's output: what was measured, on what."""
    return (f"leap-opt {leap_opt.__version__}, Python {platform.python_version()}, "
            f"{source_state()}; engines: {', '.join(engines)}")


def parser(description: str, repeats_help: str | None) -> argparse.ArgumentParser:
    """An argument parser with the options of every benchmark: ``--quick``, ``--json FILE``
    and, for one that repeats its runs, ``--repeats N`` (described by ``repeats_help``)."""
    result = argparse.ArgumentParser(description=description)
    result.add_argument("--quick", action="store_true", help="shrink everything (smoke run)")
    result.add_argument("--json", type=Path, metavar="FILE", help="also write the numbers here")
    if repeats_help is not None:
        result.add_argument("--repeats", type=int, help=repeats_help)
    return result


@contextmanager
def checked_out(tree: Path, rev: str, folder: Path) -> Iterator[Path]:
    """``rev`` of the repository at ``tree`` checked out into ``folder`` (a git worktree,
    detached), removed again at the end; yields ``folder``."""
    subprocess.run(["git", "-C", str(tree), "worktree", "add", "--detach", "-q", str(folder),
                    rev], check=True)
    try:
        yield folder
    finally:
        subprocess.run(["git", "-C", str(tree), "worktree", "remove", "--force", str(folder)],
                       check=True)
