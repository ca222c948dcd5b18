"""Input and output at the edges: YAML files in, run folders (CSV, JSON, PNG) out.

Every command writes into a *run folder*, and never into an existing one (a default name gets a
``-2``, ``-3`` ... suffix instead, and an explicit ``--out`` that exists is refused). A
:class:`RunFolder` is filled under a temporary name next to its final place and renamed when
complete, so it either holds a whole result or does not exist. A study's :class:`StudyFolder`
has its name from the start and grows as the study runs, so that a stopped run keeps what it
finished (its manifest says whether it is complete). Every file is written under a temporary
name and renamed, except a study's growing table, which is only appended to.
"""

from __future__ import annotations

import csv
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
from typing import Any, Callable, Mapping, Sequence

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


def data_frame(columns: Mapping[str, Any]) -> Any:
    """A pandas DataFrame of ``columns`` (name -> values; names carry units): the tidy table
    behind every result's ``to_pandas()``. pandas is imported here, on first use."""
    import pandas as pd
    return pd.DataFrame(dict(columns))


def chosen_frame(tables: Mapping[str, Callable[[], Mapping[str, Any]]], table: str) -> Any:
    """The DataFrame of ``tables[table]()`` (a result's tables by name, each a function
    giving its columns); ``ValueError`` naming the choices for an unknown ``table``."""
    if table not in tables:
        raise ValueError(f"table: must be one of {', '.join(tables)}, got {table!r}")
    return data_frame(tables[table]())



def recorded_path(path: str | Path) -> str | None:
    """How a manifest records a file it names: the absolute path (a manifest is read from
    anywhere, and does not say which folder its command ran in); None for no file (a model
    made in Python)."""
    return str(Path(path).resolve()) if str(path) else None


def run_inputs(problem: Any, model: Any, overrides: Sequence[str]) -> dict[str, Any]:
    """The ``inputs`` of a problem command's manifest: the files (:func:`recorded_path`), the
    ``--set`` overrides, the resolved model and problem (a
    :class:`~leap_opt.hoppers.leap.model.Model` and a :class:`~leap_opt.schema.ProblemFile`)."""
    return {"problem_file": recorded_path(problem.source),
            "model_file": recorded_path(model.source), "overrides": list(overrides),
            "model": model.to_dict(), "problem": problem.to_dict()}


def solver_record(integration: Any, **statistics: Any) -> dict[str, Any]:
    """The ``solver`` of a manifest (and of ``--json``): the settings an
    :class:`~leap_opt.engines.integration.Integration` ran with, its engine and tolerances resolved
    (:func:`~leap_opt.engines.integration.prepared`), then the command's ``statistics``."""
    settings = integration.to_dict()
    shadowed = sorted(set(settings) & set(statistics))
    if shadowed:
        raise ValueError(f"statistics {', '.join(shadowed)} would hide the integration's")
    return {**settings, **statistics}


#: The engines that can have run (``auto`` is a request).
RAN_ENGINES = ("compiled", "casadi")


def versions() -> dict[str, str]:
    """Versions of Python, leap-opt and the libraries that shape the numbers."""
    found = {"python": platform.python_version()}
    for name in ("leap-opt", "casadi", "numpy", "scipy", "control", "sundials4py"):
        try:
            found[name] = version(name)
        except PackageNotFoundError:
            found[name] = "not installed"
    return found


def manifest(command: str, inputs: Mapping[str, Any], solver: Any,
             outputs: Sequence[str], results: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """What a run folder's ``manifest.json`` records: inputs, versions, solver statistics (and
    the headline results, if given).

    ``solver`` names the engine that ran and the tolerances it used (``engine``, ``rtol``,
    ``atol``; :func:`solver_record`): a ``ValueError`` otherwise.
    """
    if solver.get("engine") not in RAN_ENGINES or any(solver.get(key) is None
                                                      for key in ("rtol", "atol")):
        raise ValueError(f"a manifest's solver names the engine that ran (compiled or casadi) "
                         f"and its rtol and atol, not {solver}")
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


class _Folder:
    """What every run folder offers: files named in its manifest, tidy CSV, JSON."""

    path: Path | None
    files: list[str]
    #: What ``manifest.json`` holds, once written (:meth:`write_manifest`)
    record: dict[str, Any] | None = None

    def file(self, name: str) -> Path:
        """Path of a new file ``name`` inside the folder (recorded in the manifest)."""
        assert self.path is not None, "use the folder as a context manager"
        if name not in self.files:
            self.files.append(name)
        return self.path / name

    def write_csv(self, name: str, columns: Mapping[str, Sequence[Any]]) -> None:
        """A tidy CSV: one column per entry of ``columns`` (names carry units), written to a
        temporary file and renamed (a reader never sees half of it)."""
        target = self.file(name)
        partial = target.with_name(f".{name}.partial")
        with partial.open("w") as f:
            _write_rows(f, columns, header=True)
        os.replace(partial, target)

    def write_json(self, name: str, value: Any) -> None:
        """A JSON file of plain data, written to a temporary file and renamed."""
        self.write_text(name, to_json(value) + "\n")

    def write_text(self, name: str, text: str) -> None:
        """A text file, written to a temporary file and renamed."""
        target = self.file(name)
        partial = target.with_name(f".{name}.partial")
        partial.write_text(text)
        os.replace(partial, target)

    def write_manifest(self, command: str, inputs: Mapping[str, Any], solver: Any,
                       results: Mapping[str, Any] | None = None, **extra: Any) -> None:
        """``manifest.json`` (:func:`manifest`, with ``extra`` entries), listing the files
        written so far and itself: write it last."""
        self.file("manifest.json")
        self.record = {**manifest(command, inputs, solver, self.files, results), **extra}
        self.write_json("manifest.json", self.record)


class RunFolder(_Folder):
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

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        assert self.path is not None
        if exc_type is not None:
            shutil.rmtree(self.path, ignore_errors=True)
            return
        target = _default_target(self.command) if self.out is None else self.out
        if target.exists():
            shutil.rmtree(self.path, ignore_errors=True)
            raise InputError(str(target), "", "appeared while the run was writing; "
                             "refusing to overwrite it")
        os.rename(self.path, target)
        target.chmod(_folder_mode())  # mkdtemp made it its owner's alone
        self.final = target


class StudyFolder(_Folder):
    """The run folder of a study, filled while it runs, so that a stopped or killed run keeps
    what it finished and can be resumed.

    The folder gets its final name at once. ``manifest.json`` says ``"status": "running"`` from
    the start, ``incomplete`` once the run is stopped, ``complete`` at the end; the table grows
    a batch of rows at a time, each flushed to the operating system as it finishes (a process
    killed with ``kill -9`` loses only the points in flight). At the end the table is rewritten
    in study order.
    """

    def __init__(self, path: Path, created: bool = False) -> None:
        self.path = path
        self.final = path
        self.files = []
        self.created = created

    @classmethod
    def create(cls, command: str, out: str | Path | None = None) -> StudyFolder:
        """A new, empty folder (``results/<command>-<UTC time>`` by default); ``InputError``
        if ``out`` exists."""
        target = Path(out) if out is not None else _default_target(command)
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            target.mkdir()
        except FileExistsError:
            raise InputError(str(target), "", "already exists; refusing to overwrite it "
                             "(choose another --out, or continue it with --resume)") from None
        except OSError as exc:
            raise InputError(str(target), "", f"cannot create the run folder: "
                             f"{exc.strerror}") from None
        return cls(target, created=True)

    @classmethod
    def reopen(cls, path: str | Path) -> tuple[StudyFolder, dict[str, Any]]:
        """A folder an earlier run of a study left, with its manifest; ``InputError`` if it
        is none or is complete."""
        folder = Path(path)
        if not folder.is_dir():
            raise InputError(str(folder), "", "not a folder" if folder.exists()
                             else "no such folder")
        record_path = folder / "manifest.json"
        try:
            record = json.loads(record_path.read_text())
        except FileNotFoundError:
            raise InputError(str(folder), "", "is not a run folder (no manifest.json)") from None
        except (OSError, ValueError) as exc:
            raise InputError(str(record_path), "", f"cannot be read: {exc}") from None
        status = record.get("status")
        if status == "complete":
            raise InputError(str(folder), "", "is complete: there is nothing to resume")
        if status not in ("running", "incomplete"):
            raise InputError(str(record_path), "status", "is not a study's manifest")
        study = cls(folder)
        study.files = [f for f in record.get("outputs", []) if (folder / f).exists()]
        return study, record

    def append_csv(self, name: str, columns: Mapping[str, Sequence[Any]]) -> None:
        """Rows for the table ``name`` (its header first, if the file is new), flushed."""
        target = self.file(name)
        new = not target.exists() or target.stat().st_size == 0
        with target.open("a") as f:
            _write_rows(f, columns, header=new)
            f.flush()

    def abandon(self) -> None:
        """Remove the folder if this run created it and finished nothing in it (a study that
        could not start leaves no folder behind)."""
        assert self.path is not None
        if self.created and not any(self.read_csv(name) for name in self.files
                                    if name.endswith(".csv")):
            shutil.rmtree(self.path, ignore_errors=True)

    def read_csv(self, name: str) -> list[dict[str, str]]:
        """The complete rows of the table ``name`` (a last line cut short by a kill is left
        out)."""
        target = self.path / name
        if not target.exists():
            return []
        lines = target.read_text().split("\n")
        complete = lines[:-1]  # after the last newline: nothing, or a partial row
        rows = list(csv.DictReader(complete))
        width = len(complete[0].split(",")) if complete else 0
        return [row for row in rows if None not in row and len(row) == width]


def _folder_mode() -> int:
    """The mode a new folder gets from this process's umask (as ``mkdir`` would give it)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o777 & ~mask


def _default_target(command: str) -> Path:
    """``results/<command>-<UTC time>``, with ``-2``, ``-3`` ... if that exists."""
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%d-%H%M%S")
    base = RESULTS_ROOT / f"{command}-{stamp}"
    candidate, n = base, 1
    while candidate.exists():
        n += 1
        candidate = base.with_name(f"{base.name}-{n}")
    return candidate


def _write_rows(handle: Any, columns: Mapping[str, Sequence[Any]], header: bool) -> None:
    names = list(columns)
    writer = csv.writer(handle, lineterminator="\n")  # quotes a text with a comma
    if header:
        writer.writerow(names)
    for row in zip(*(np.asarray(columns[n]) for n in names)):
        writer.writerow([_csv_cell(v) for v in row])


def _csv_cell(value: Any) -> str:
    if isinstance(value, (float, np.floating)):
        return "" if not np.isfinite(value) else f"{value:.10g}"
    if isinstance(value, (bool, np.bool_)):
        return "1" if value else "0"
    return " ".join(str(value).split("\n"))  # one row per line, whatever a message holds
