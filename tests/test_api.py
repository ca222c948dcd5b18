"""The Python surface a notebook user meets: tables (``to_pandas``), reports, labels,
statuses, the controller registry, and what results look like at the prompt."""

from __future__ import annotations

import dataclasses
import json
import os
import pickle
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from leap_opt import InputError, Status, load_model, simulate
from leap_opt.studies.codesign import CONTROLLERS as CODESIGN_CONTROLLERS
from leap_opt.studies.comparison import ComparisonProblem
from leap_opt.control.controllers import VoltageProfile
from leap_opt.hoppers.leap.dynamics import QUAD_NAMES, STATE_NAMES
from leap_opt.io import RunFolder, to_json
from leap_opt.hoppers.leap.model import with_fields
from leap_opt.control.registry import (CODESIGN_LAWS, CONTROLLER_NAMES, CONTROLLERS,
                                       controller_entry, controllers_help)
from leap_opt.studies.sweep import StiffnessGrid, SweepProblem, run_sweep

LEAP_OPT = Path(sys.executable).with_name("leap-opt")


@pytest.fixture(scope="module")
def result():
    return simulate(load_model(), duration=1.0)


def test_a_run_as_tidy_tables(result):
    trajectory = result.to_pandas()
    assert len(trajectory) == result.time_s.size
    assert list(trajectory.columns[:1 + len(STATE_NAMES)]) == ["time_s", *STATE_NAMES]
    np.testing.assert_array_equal(trajectory["time_s"], result.time_s)
    np.testing.assert_array_equal(trajectory[STATE_NAMES[0]], result.states[:, 0])
    events = result.to_pandas("events")
    assert list(events["kind"]) == [e.kind for e in result.events]
    apexes = events[events["kind"] == "apex"]
    np.testing.assert_allclose(apexes["foot_height_m"], result.apex_heights_m)
    with pytest.raises(ValueError, match="table: must be one of trajectory, events"):
        result.to_pandas("states")


def test_signals_read_like_a_dict_and_pickle_as_one():
    """The derived signals are evaluated when first read (a trial read for its heights does
    not pay for them): the names, membership and a missing name behave as a dict's, and a
    pickled run carries them as a plain dict."""
    run = simulate(load_model(), duration=0.5)
    signals = run.signals
    names = list(signals)
    assert names[-len(QUAD_NAMES):] == list(QUAD_NAMES) and "voltage_V" in signals
    assert "no_such_signal" not in signals and len(signals) == len(names)
    with pytest.raises(KeyError):
        signals["no_such_signal"]
    again = pickle.loads(pickle.dumps(run))
    assert type(again.signals) is dict and list(again.signals) == names
    for name in names:
        np.testing.assert_array_equal(again.signals[name], signals[name])
    assert signals["ground_force_N"].max() > 0 and signals["ground_contact"].max() == 1.0


def test_the_energy_line_adds_up(result):
    """What came in equals the losses plus the stored change plus the residual, as printed."""
    line = result.energy.report()
    numbers = {name: float(value) for name, value in
               re.findall(r"([a-z][a-z -]*?) ([-+]?\d+\.\d+(?:e[-+]\d+)?)", line)}
    sources = numbers["electrical"] + numbers.get("lift", 0.0)
    sinks = (numbers["copper"] + numbers["damper"] + numbers["contacts"]
             + numbers["stored change"] + numbers["residual"])
    assert sources == pytest.approx(sinks, abs=3e-3)  # five terms rounded to 1e-3
    stored = (numbers["kinetic"] + numbers["gravity"] + numbers["spring"]
              + numbers["magnetic"])
    assert numbers["stored change"] == pytest.approx(stored, abs=2.5e-3)
    assert abs(numbers["stored change"]) > 0.01  # the term the old line left out matters


def test_a_sweep_as_a_table():
    problem = SweepProblem("two", stiffness_N_m=StiffnessGrid(600, 800, 2),
                           damping_ratios=(0.1,), duration_s=1.0)
    sweep = run_sweep(problem, load_model(), workers=1)
    table = sweep.to_pandas()
    assert list(table["spring.stiffness_N_m"]) == [600, 800]
    assert list(table["status"]) == ["ok", "ok"] and list(table["message"]) == ["", ""]
    np.testing.assert_array_equal(table["height_m"], sweep.column("height_m"))
    assert json.loads(to_json(sweep.to_dict()))["points"][1]["status"] == "ok"
    assert "2 points" in repr(sweep) and len(repr(sweep)) < 120


def test_a_label_says_which_file_and_what_differs():
    model = load_model()
    assert "differs" not in model.label and model.source.endswith("leap_table1.yaml")
    assert model.source in model.label
    softer = with_fields(model, {"spring.stiffness_N_m": 600.0})
    assert softer.label.endswith("differs in spring.stiffness_N_m 600 (shipped 771))")
    renamed = dataclasses.replace(model, name="my leg")
    assert "differs" not in renamed.label  # nothing shipped to compare with


def test_statuses_are_words_in_json_and_know_what_they_mean():
    assert json.loads(to_json({"status": Status.NOT_STABLE})) == {"status": "not a stable orbit"}
    assert Status.OK == "ok" and Status("infeasible") is Status.INFEASIBLE
    assert Status.ACCEPTABLE.succeeded and not Status.NOT_CONVERGED.succeeded
    assert Status.NOT_CONVERGED.has_result and not Status.FAILED.has_result


def test_one_registry_feeds_comparison_codesign_and_command_line():
    assert CONTROLLER_NAMES == tuple(CONTROLLERS)
    assert tuple(CODESIGN_LAWS) == CODESIGN_CONTROLLERS == ("bang-bang", "optimal")
    for entry in CONTROLLERS.values():
        assert entry.description and callable(entry.design)
        assert f"{entry.name}: {entry.description}" in controllers_help()
    with pytest.raises(ValueError, match="pid"):
        ComparisonProblem("x", controllers=("bang-bang", "pid"))
    with pytest.raises(InputError) as error:
        controller_entry("pid")
    assert (error.value.source, error.value.field, error.value.message) == (
        "--controllers", "", f"unknown controller 'pid' (choose from {', '.join(CONTROLLERS)})")
    assert str(error.value) == f"--controllers: {error.value.message}"
    shown = subprocess.run([str(LEAP_OPT), "compare-controllers", "--help"],
                           capture_output=True, text=True, check=True,
                           env={**os.environ, "COLUMNS": "400"}).stdout
    for name in CONTROLLER_NAMES:
        assert f"{name}: {CONTROLLERS[name].description}" in " ".join(shown.split())


def test_reprs_fit_on_a_line():
    profile = VoltageProfile.from_arrays([[0.01] * 20, [0.001] * 95, [0.01] * 5],
                                         [[0.0] * 20, np.linspace(-22, 22, 95), [5.0] * 5])
    assert repr(profile) == ("VoltageProfile(20 + 95 + 5 intervals over flight_down, stance, "
                             "flight_up; -22 .. 22 V)")


def test_run_folders_are_readable_by_others(tmp_path):
    mask = os.umask(0o022)
    try:
        with RunFolder("simulate", tmp_path / "run") as run:
            run.write_csv("x.csv", {"a": [1]})
    finally:
        os.umask(mask)
    assert (tmp_path / "run").stat().st_mode & 0o777 == 0o755
    assert (tmp_path / "run" / "x.csv").stat().st_mode & 0o777 == 0o644


def test_the_package_namespace_is_its_public_surface():
    """``dir(leap_opt)``: the names of ``__all__`` and the submodules, nothing borrowed (such
    as ``importlib.metadata``'s ``PackageNotFoundError`` and ``version``)."""
    import inspect

    import leap_opt

    public = {name for name in dir(leap_opt)
              if not name.startswith("_") and not inspect.ismodule(getattr(leap_opt, name))}
    assert public == set(leap_opt.__all__) - {"__version__"}
    assert "PackageNotFoundError" not in dir(leap_opt) and "version" not in dir(leap_opt)
