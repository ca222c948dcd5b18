"""Input and output at the edges: YAML files in, run folders (CSV, JSON, PNG) out.

Every command writes into a *run folder*. It is filled under a temporary name next to its final
place and renamed when complete, so a folder either holds a whole result or does not exist; an
existing folder is never overwritten (a default name gets a ``-2``, ``-3`` ... suffix instead,
and an explicit ``--out`` that exists is refused).
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import re
import shutil
import sys
import tempfile
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from types import TracebackType
from typing import Any, Mapping, Sequence

import numpy as np
import yaml

from .errors import InputError

#: Where run folders go unless ``--out`` names one.
RESULTS_ROOT = Path("results")


def shipped_file(folder: str, name: str) -> Path:
    """A file of the repository's ``models/`` or ``problems/`` folder.

    From the source tree (a clone, an editable install), else from the copy that a regular
    install puts in ``<prefix>/share/leap-opt/``.
    """
    source = Path(__file__).resolve().parent.parent / folder / name
    installed = Path(sys.prefix) / "share" / "leap-opt" / folder / name
    return installed if not source.exists() and installed.exists() else source


class _Loader(yaml.SafeLoader):
    """YAML's safe loader, reading ``1e-3`` and ``5e3`` as numbers (as YAML 1.2 does; PyYAML's
    YAML 1.1 rules would make them strings)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."))


def parse_yaml(text: str) -> Any:
    """Parse YAML text (``yaml.YAMLError`` on bad syntax)."""
    return yaml.load(text, Loader=_Loader)


def read_yaml(path: str | Path) -> dict[str, Any]:
    """Parse a YAML file into a mapping; ``InputError`` naming the file on any failure."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(str(path), "", "no such file") from None
    except UnicodeDecodeError:
        raise InputError(str(path), "", "is not a UTF-8 text file") from None
    except OSError as exc:
        raise InputError(str(path), "", f"cannot read: {exc.strerror}") from None
    try:
        data = parse_yaml(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or "syntax error"
        raise InputError(str(path), "", f"invalid YAML{where}: {problem}") from None
    if not isinstance(data, dict):
        raise InputError(str(path), "", "must be a mapping of fields at the top level")
    return data


def _jsonable(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def to_json(value: Any) -> str:
    """JSON text of nested plain data (NumPy values converted, NaN and inf as null)."""
    return json.dumps(_jsonable(value), indent=2, allow_nan=False)


def versions() -> dict[str, str]:
    """Versions of Python, leap-opt and the libraries that shape the numbers."""
    found = {"python": platform.python_version()}
    for name in ("leap-opt", "casadi", "numpy", "matplotlib", "pyyaml", "tqdm"):
        try:
            found[name] = version(name)
        except PackageNotFoundError:
            found[name] = "not installed"
    return found


def manifest(command: str, inputs: Mapping[str, Any], solver: Any,
             outputs: Sequence[str], results: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """What a run folder's ``manifest.json`` records: inputs, versions, solver statistics (and
    the headline results, if given)."""
    record = {
        "command": command,
        "argv": sys.argv,
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "versions": versions(),
        "platform": platform.platform(),
        "inputs": inputs,
        "solver": solver,
        "outputs": list(outputs),
    }
    if results is not None:
        record["results"] = dict(results)
    return record


class RunFolder:
    """A results folder written atomically; use as a context manager.

    Parameters
    ----------
    command : str
        Names the default folder: ``results/<command>-<UTC time>``.
    out : path, optional
        The folder to create instead; it must not exist yet.
    """

    def __init__(self, command: str, out: str | Path | None = None) -> None:
        self.command = command
        self.out = Path(out) if out is not None else None
        if self.out is not None and self.out.exists():
            raise InputError(str(self.out), "", "already exists; refusing to overwrite it "
                             "(choose another --out)")
        self.files: list[str] = []
        self.path: Path | None = None
        self.final: Path | None = None

    def __enter__(self) -> RunFolder:
        parent = self.out.parent if self.out is not None else RESULTS_ROOT
        try:
            parent.mkdir(parents=True, exist_ok=True)
            self.path = Path(tempfile.mkdtemp(prefix=f".{self.command}-", dir=parent))
        except OSError as exc:
            raise InputError(str(self.out or RESULTS_ROOT), "",
                             f"cannot create the run folder: {exc.strerror}") from None
        return self

    def _target(self) -> Path:
        if self.out is not None:
            return self.out
        stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%d-%H%M%S")
        base = RESULTS_ROOT / f"{self.command}-{stamp}"
        candidate, n = base, 1
        while candidate.exists():
            n += 1
            candidate = base.with_name(f"{base.name}-{n}")
        return candidate

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        assert self.path is not None
        if exc_type is not None:
            shutil.rmtree(self.path, ignore_errors=True)
            return
        target = self._target()
        if target.exists():
            shutil.rmtree(self.path, ignore_errors=True)
            raise InputError(str(target), "", "appeared while the run was writing; "
                             "refusing to overwrite it")
        os.rename(self.path, target)
        self.final = target

    def file(self, name: str) -> Path:
        """Path of a new file ``name`` inside the folder (recorded in the manifest)."""
        assert self.path is not None, "use RunFolder as a context manager"
        self.files.append(name)
        return self.path / name

    def write_csv(self, name: str, columns: Mapping[str, Sequence[Any]]) -> None:
        """A tidy CSV: one column per entry of ``columns`` (names carry units)."""
        names = list(columns)
        data = [np.asarray(columns[n]) for n in names]
        rows = zip(*data)
        with self.file(name).open("w") as f:
            f.write(",".join(names) + "\n")
            for row in rows:
                f.write(",".join(_csv_cell(v) for v in row) + "\n")

    def write_json(self, name: str, value: Any) -> None:
        """A JSON file of plain data."""
        self.file(name).write_text(to_json(value) + "\n")

    def write_manifest(self, command: str, inputs: Mapping[str, Any], solver: Any,
                       results: Mapping[str, Any] | None = None) -> None:
        """``manifest.json`` (:func:`manifest`), listing the files written so far and itself:
        write it last."""
        self.write_json("manifest.json", manifest(command, inputs, solver,
                                                  self.files + ["manifest.json"], results))


def _csv_cell(value: Any) -> str:
    if isinstance(value, (float, np.floating)):
        return "" if not np.isfinite(value) else f"{value:.10g}"
    if isinstance(value, (bool, np.bool_)):
        return "1" if value else "0"
    return str(value)
