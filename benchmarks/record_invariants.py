"""Record the shipped models' numbers that ``tests/test_invariants.py`` keeps.

Usage::

    python benchmarks/record_invariants.py [--only GROUP[,GROUP]] [--engine auto|casadi|compiled]

Runs the cases of ``tests/test_invariants.py`` (its ``GROUPS``: simulate, orbit, sweep, codesign,
optimal_hop, comparison, calibration) with the code of this checkout and writes
``tests/data/invariants/<group>.json``: sorted keys, floats as ``repr`` gives them, the values
under the engine that ran and the environment (``engines.<engine>.<environment>.values``: the
Python and library versions the last digits depend on), with the commit (``git rev-parse
HEAD``), the date and the Python they were recorded with. Another engine's or environment's
values in an existing file are kept. The compiled engine needs Python >= 3.12 (or
``$SUNDIALS_DIR``).

Run it deliberately, never from the tests, and only where a number is *meant* to change (say
so in the commit): the files are what proves that a rewrite changed no number
(``docs/design.md``, "Invariants kept across the redesign").
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

import test_invariants as invariants  # noqa: E402  (the cases live with the test)

from leap_opt.errors import InputError  # noqa: E402
from leap_opt.engines.integration import Integration, resolve_engine  # noqa: E402


def commit() -> str:
    """The checkout's commit (``git rev-parse HEAD``), marked when leap_opt has local
    changes."""
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True,
                          text=True, check=True).stdout.strip()
    dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "leap_opt"],
                           capture_output=True, text=True, check=True).stdout.strip()
    return head + (" + uncommitted changes in leap_opt" if dirty else "")


def dumps(value: Any, indent: str = "") -> str:
    """JSON text of plain data: sorted keys one per line, a list of numbers or words wrapped
    at 100 columns, floats as ``repr`` gives them (as :func:`json.dumps` writes them)."""
    inner = indent + " "
    if isinstance(value, dict):
        if not value:
            return "{}"
        items = [f"{inner}{json.dumps(k)}: {dumps(value[k], inner)}" for k in sorted(value)]
        return "{\n" + ",\n".join(items) + f"\n{indent}}}"
    if isinstance(value, list) and any(isinstance(v, (dict, list)) for v in value):
        return "[\n" + ",\n".join(inner + dumps(v, inner) for v in value) + f"\n{indent}]"
    if isinstance(value, list):
        lines = [""]
        for text in map(json.dumps, value):
            if lines[-1] and len(inner) + len(lines[-1]) + len(text) + 2 > 100:
                lines.append("")
            lines[-1] += (", " if lines[-1] else "") + text
        return "[" + f",\n{inner}".join(lines) + "]"
    return json.dumps(value)


def record(group: str, engine: str) -> Path:
    """Compute ``group`` on ``engine`` and merge it into its file; return the file."""
    path = invariants.DATA / f"{group}.json"
    data = json.loads(path.read_text()) if path.exists() else {"group": group, "engines": {}}
    started = time.perf_counter()
    values = invariants.plain(invariants.GROUPS[group][0](engine))
    data["engines"].setdefault(engine, {})[invariants.environment(engine)] = {
        "commit": commit(), "recorded": datetime.date.today().isoformat(),
        "python": platform.python_version(), "values": values}
    path.parent.mkdir(parents=True, exist_ok=True)
    text = dumps(data) + "\n"
    assert json.loads(text) == data  # what the test reads is what was computed
    path.write_text(text)
    print(f"{group}: {engine} engine, {time.perf_counter() - started:.1f} s -> "
          f"{path.relative_to(ROOT)}")
    return path


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", help="groups, comma-separated (default: all): "
                        + ", ".join(invariants.GROUPS))
    parser.add_argument("--engine", choices=("auto", *invariants.ENGINES), default="auto",
                        help="auto (default): the compiled engine where it runs, else CasADi's")
    args = parser.parse_args()
    groups = list(invariants.GROUPS) if args.only is None else args.only.split(",")
    unknown = [g for g in groups if g not in invariants.GROUPS]
    if unknown:
        print(f"--only: unknown group {unknown[0]!r} (choose from "
              f"{', '.join(invariants.GROUPS)})", file=sys.stderr)
        return 2
    # the engine that runs, under its own name (refuses the compiled one where it cannot run)
    try:
        engine = resolve_engine(Integration(engine=args.engine))
    except InputError as error:
        print(error, file=sys.stderr)
        return 2
    for group in groups:
        record(group, engine)
    return 0


if __name__ == "__main__":
    sys.exit(main())
