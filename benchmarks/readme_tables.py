"""Regenerate the README's measured controller table from the run that measures it.

Usage::

    python benchmarks/readme_tables.py [--accuracy FILE [FILE ...]] [--check]

Runs ``compare-controllers`` on the shipped problem and model (every controller, the
defaults, 2 workers) and rewrites the block of README.md between ``<!-- comparison table -->``
and ``<!-- end comparison table -->`` with its table and the work it took
(``bench_accuracy.comparison_table``); with ``--accuracy FILE`` (the JSON of
``bench_accuracy.py``, one or more runs) also the block ``<!-- accuracy table -->``: per
command and engine the numbers checked and the largest difference from the tight run against
its bound. ``--check`` changes nothing and exits with status 1 if a block differs (the
numbers move with the code: rerun this after a change that moves them).
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

from bench_accuracy import COMMANDS, ROOT, comparison_table  # benchmarks/: first on sys.path
import leap_opt
from leap_opt.studies.comparison import compare_controllers, load_comparison_problem

README = ROOT / "README.md"


def accuracy_table(paths: list[Path]) -> list[str]:
    """Per command and engine, the checks of ``bench_accuracy.py --json`` (of one or more
    runs; a later run's command and engine replace an earlier's) and the largest difference
    against its bound, as a Markdown table."""
    groups: dict[tuple[str, str], list[dict]] = {}
    for path in paths:
        found: dict[tuple[str, str], list[dict]] = {}
        for check in json.loads(path.read_text())["checks"]:
            found.setdefault((check["command"], check["engine"]), []).append(check)
        groups.update(found)
    lines = ["| command | engine | numbers checked | within their bounds | the largest share of "
             "its bound |", "| --- | --- | --- | --- | --- |"]
    order = sorted(groups, key=lambda key: (COMMANDS.index(key[0]), key[1] != "compiled"))
    for command, engine in order:
        checks = groups[command, engine]
        bounded = [c for c in checks if c["kind"] != "equal"]
        worst = max(bounded, key=lambda c: abs(c["difference"]) / c["bound"], default=None)
        share = "" if worst is None else (
            f"{worst['quantity'].replace('|', '')}: {worst['difference']:+.1e} against "
            f"{worst['bound']:.1e} ({'relative' if worst['kind'] == 'relative' else 'absolute'})")
        lines.append(f"| {command} | {engine} | {len(checks)} | "
                     f"{sum(c['ok'] for c in checks)} | {share} |")
    return lines


def replace_block(text: str, name: str, lines: list[str]) -> str:
    """``text`` with the block between ``<!-- NAME -->`` and ``<!-- end NAME -->`` replaced
    by ``lines``."""
    begin, end = f"<!-- {name} -->", f"<!-- end {name} -->"
    pattern = re.compile(re.escape(begin) + ".*?" + re.escape(end), re.S)
    if not pattern.search(text):
        raise SystemExit(f"{README}: no {begin} ... {end} block")
    return pattern.sub(lambda _: "\n".join([begin, *lines, end]), text)


def _without_work_time(text: str) -> str:
    """``text`` with the comparison's wall time (``(work 6.4 s``) left out."""
    return re.sub(r"\(work [0-9.]+ s", "(work", text)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--accuracy", type=Path, nargs="+", metavar="FILE",
                        help="bench_accuracy.py's JSON (of one or more runs), for the accuracy "
                        "table")
    parser.add_argument("--check", action="store_true",
                        help="exit 1 if the README's blocks are not what this run gives")
    args = parser.parse_args(argv)
    problem, path = load_comparison_problem()
    comparison = compare_controllers(problem, leap_opt.load_model(), problem_path=path,
                                     workers=2)
    text = README.read_text()
    updated = replace_block(text, "comparison table", comparison_table(comparison))
    if args.accuracy:
        updated = replace_block(updated, "accuracy table", accuracy_table(args.accuracy))
    if args.check:  # the numbers, not the work's wall time, which every run changes
        return 0 if _without_work_time(updated) == _without_work_time(text) else 1
    README.write_text(updated)
    print(f"rewrote the tables of {README}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
