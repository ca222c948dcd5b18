"""The shipped models' numbers as they were recorded before the redesign (issue 21, guard 6).

``benchmarks/record_invariants.py`` ran the cases below with the code of the commit it names
and wrote what they computed to ``tests/data/invariants/<group>.json``, under the engine and the
environment (:func:`environment`: Python and the numerical libraries' versions) they ran in;
these tests compute them again on every engine available here and compare (and skip, saying
so, in an environment with no record). Numbers compare to 1e-9 relative, with an absolute floor
of 1e-12 in the quantity's SI unit for those near zero (event times in s, energies in J such as
the Kf - Kb mismatch that is zero where Kb = Kf, final states in m, m/s and A, voltages in V,
Floquet multipliers' imaginary parts); words (event kinds, statuses) and counts exactly. The
slow groups (the co-design, the optimal hop, the comparison, the calibration) keep their
numbers as printed: as the text the command shows, compared exactly.

A number is re-recorded only when it is meant to change (``docs/design.md``, "Invariants kept
across the redesign").
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import MODELS, PROBLEMS, require_compiled_engine

from leap_opt import Integration, SimulationResult, load_model, simulate
from leap_opt.control.controllers import Controller
from leap_opt.hoppers.leap.dynamics import STATE_NAMES
from leap_opt.hoppers.leap.model import Model, with_fields
from leap_opt.analysis.orbit import periodic_orbit
from leap_opt.studies.sweep import StiffnessGrid, SweepProblem, run_sweep

DATA = Path(__file__).resolve().parent / "data" / "invariants"
#: Relative and absolute (SI units) tolerances of a recorded number.
RTOL, ATOL = 1e-9, 1e-12


def plain(value: Any) -> Any:
    """``value`` as JSON holds it: numpy scalars and arrays as Python numbers and lists,
    complex numbers as [real, imaginary], tuples as lists, NaN as the string ``"nan"``, string
    subclasses (a :class:`~leap_opt.status.Status`) as strings."""
    if isinstance(value, str):  # a Status, numpy's str_
        return str(value)
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [plain(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (complex, np.complexfloating)):
        return [plain(value.real), plain(value.imag)]
    if isinstance(value, (float, np.floating)):
        return "nan" if math.isnan(value) else float(value)
    return value


def differences(actual: Any, recorded: Any, where: str = "") -> list[str]:
    """Where ``actual`` (plain data) differs from ``recorded``: floats beyond ``RTOL``
    relative (``ATOL`` absolute), anything else not equal; one line per difference."""
    if isinstance(recorded, dict) and isinstance(actual, dict):
        if set(actual) != set(recorded):
            return [f"{where}: keys {sorted(actual)} != recorded {sorted(recorded)}"]
        return [line for key in sorted(recorded)
                for line in differences(actual[key], recorded[key], f"{where}.{key}")]
    if isinstance(recorded, list) and isinstance(actual, list):
        if len(actual) != len(recorded):
            return [f"{where}: {len(actual)} items != recorded {len(recorded)}"]
        return [line for i, (a, r) in enumerate(zip(actual, recorded))
                for line in differences(a, r, f"{where}[{i}]")]
    if isinstance(recorded, float) and isinstance(actual, float):
        if abs(actual - recorded) <= max(RTOL * abs(recorded), ATOL):
            return []
        return [f"{where}: {actual!r} != recorded {recorded!r} "
                f"(relative {abs(actual / recorded - 1) if recorded else math.inf:.1e})"]
    if type(actual) is type(recorded) and actual == recorded:
        return []
    return [f"{where}: {actual!r} != recorded {recorded!r}"]


# --- the cases -----------------------------------------------------------------------------


def shipped_models() -> dict[str, Model]:
    """The models the invariants hold for: the shipped files, and Table I with a softer spring
    at the shipped damping ratio (650 and 300 N/m)."""
    table1 = load_model()
    return {"table1": table1,
            "table1_650_N_m": with_fields(table1, {"spring.stiffness_N_m": 650.0}),
            "table1_300_N_m": with_fields(table1, {"spring.stiffness_N_m": 300.0}),
            "constant_kf": load_model(MODELS / "leap_table1_constant_kf.yaml"),
            "hardware": load_model(MODELS / "leap_hardware.yaml")}


def run_numbers(run: SimulationResult) -> dict[str, Any]:
    """What a simulation is held to: the steady values, the hop count and bounces, every event
    (kind, time, value), the final state and the energy books."""
    return {"engine": run.solver.engine, "method": run.solver.method,
            "steady_state_height_m": run.steady_state_height_m,
            "steady_period_s": run.steady_period_s,
            "steady_energy_per_hop_J": run.steady_energy_per_hop_J,
            "hops": run.hops, "bounces": run.bounces,
            "event_kinds": [e.kind for e in run.events],
            "event_times_s": [e.time_s for e in run.events],
            "event_values": [e.value for e in run.events],
            "final_time_s": run.time_s[-1],
            "final_state": dict(zip(STATE_NAMES, run.states[-1])),
            "energy_J": run.energy.to_dict()}


def registry_controller(name: str, model: Model) -> tuple[Controller, tuple[float, float]]:
    """The controller ``name`` as ``compare-controllers`` designs it (the default comparison
    problem's sample rate and sensors) and the tolerances it runs at there."""
    from leap_opt.studies.comparison import load_comparison_problem
    from leap_opt.control.registry import CONTROLLERS, DesignContext
    problem, path = load_comparison_problem()
    entry = CONTROLLERS[name]
    controller, _ = entry.design(DesignContext(problem, path, model))
    return controller, entry.tolerances


def simulate_group(engine: str) -> dict[str, Any]:
    """3-s bang-bang runs of every model (CVODES), 2 s of Table I with IDAS, and 2 s of Table I
    with the sampled bang-bang law and with the current servo."""
    models = shipped_models()
    numbers = {name: run_numbers(simulate(model, duration=3.0,
                                          integration=Integration(engine=engine)))
               for name, model in models.items()}
    numbers["table1_idas"] = run_numbers(simulate(
        models["table1"], duration=2.0, integration=Integration(engine=engine, method="idas")))
    for name in ("sampled-bang-bang", "servo-bang-bang"):
        controller, (rtol, atol) = registry_controller(name, models["table1"])
        numbers[name] = run_numbers(simulate(
            models["table1"], controller, duration=2.0,
            integration=Integration(engine=engine, rtol=rtol, atol=atol)))
    return numbers


def orbit_group(engine: str) -> dict[str, Any]:
    """The periodic orbit of Table I: height, period, energy, Floquet multipliers (by size) and
    the height's gradient in the stiffness."""
    orbit = periodic_orbit(load_model(), integration=Integration(engine=engine))
    multipliers = sorted(map(complex, orbit.floquet_multipliers),
                         key=lambda z: (abs(z), z.real, z.imag))
    return {"status": str(orbit.status), "hops": orbit.hops,
            "apex_height_m": orbit.apex_height_m, "period_s": orbit.period_s,
            "stance_time_s": orbit.stance_time_s,
            "electrical_energy_per_hop_J": orbit.electrical_energy_per_hop_J,
            "floquet_multipliers": multipliers, "height_gradient": orbit.height_gradient}


def sweep_group(engine: str) -> dict[str, Any]:
    """A 3-point stiffness sweep of Table I at 10 % damping, 3-s trials."""
    problem = SweepProblem("invariants", stiffness_N_m=StiffnessGrid(400.0, 1200.0, 3),
                           damping_ratios=(0.10,), duration_s=3.0,
                           integrator=Integration(engine=engine))
    sweep = run_sweep(problem, load_model(), workers=1)
    return {name: sweep.column(name) for name in
            ("spring.stiffness_N_m", "height_m", "energy_per_hop_J", "period_s", "status")}


def codesign_group(engine: str) -> dict[str, Any]:
    """The shipped co-design (``problems/codesign.yaml``) at 10 % damping alone: the optimal
    stiffness, its height and its 5 % range as ``codesign`` prints them."""
    from leap_opt.studies.codesign import load_codesign_problem, run_codesign
    problem, _ = load_codesign_problem(PROBLEMS / "codesign.yaml")
    problem = dataclasses.replace(problem, damping_ratios=(0.10,),
                                  integrator=Integration(engine=engine))
    (result,) = run_codesign(problem, load_model(), workers=1)
    k = "spring.stiffness_N_m"
    return {"status": str(result.status), "stiffness_N_m": f"{result.design[k]:.0f}",
            "height_mm": f"{1000 * result.height_m:.2f}",
            "flat_range_N_m": [f"{v:.0f}" for v in result.flat_range]}


def optimal_hop_group(engine: str) -> dict[str, Any]:
    """The height-optimal hop of Table I with its transcription written out (20 + 95 + 5
    intervals, 4 Rosenbrock substeps each): status, the objective (the apex height), energy and
    phases as ``optimize`` prints them."""
    from leap_opt.optimal import Intervals, load_optimal_hop_problem, optimal_hop
    problem, _ = load_optimal_hop_problem(PROBLEMS / "optimal_hop.yaml")
    problem = dataclasses.replace(
        problem, objective="height", intervals=Intervals(flight_down=20, stance=95, flight_up=5),
        integrator="rosenbrock", substeps=4, flight_actuation=False,
        simulator=Integration(engine=engine))
    hop = optimal_hop(load_model(), problem, replay_hops=0)
    d = hop.durations_s
    return {"status": str(hop.status), "objective": hop.objective,
            "height_mm": f"{1000 * hop.height_m:.2f}",
            "energy_per_hop_J": f"{hop.energy_per_hop_J:.2f}",
            "copper_loss_per_hop_J": f"{hop.copper_loss_per_hop_J:.2f}",
            "period_s": f"{hop.period_s:.4f}",
            "durations_s": {name: f"{value:.4f}" for name, value in d.items()}}


def comparison_group(engine: str) -> dict[str, Any]:
    """The shipped comparison (``problems/compare_controllers.yaml``) cut to three controllers
    (bang-bang, the current servo, the apex regulator), 3-s runs and 2 sample phases: every
    column of its table as ``compare-controllers`` prints it."""
    from leap_opt.studies.comparison import compare_controllers, load_comparison_problem
    problem, path = load_comparison_problem(PROBLEMS / "compare_controllers.yaml")
    problem = dataclasses.replace(
        problem, controllers=("bang-bang", "servo-bang-bang", "apex-regulator"),
        duration_s=3.0, sample_phases=2,
        integrator=dataclasses.replace(problem.integrator, engine=engine))
    comparison = compare_controllers(problem, load_model(), problem_path=path, workers=1)
    rows = {}
    for row in comparison.rows:
        n = row.nominal
        rows[row.name] = {
            "status": str(row.status), "height_mm": f"{1000 * n.height_m:.2f}",
            "period_s": f"{n.period_s:.3f}", "energy_J_per_hop": f"{n.energy_per_hop_J:.2f}",
            "copper_J_per_hop": f"{n.copper_loss_per_hop_J:.2f}",
            "work_J_per_hop": f"{n.mechanical_work_per_hop_J:.2f}",
            "efficiency_percent": f"{100 * n.efficiency:.1f}",
            "peak_current_A": f"{n.peak_current_A:.2f}", "rms_current_A": f"{n.rms_current_A:.2f}",
            "force_error_N": f"{n.force_tracking_error_N:.2f}",
            "recovery_hops": "never" if row.recovery_hops is None else str(row.recovery_hops),
            "height_range_mm": [f"{1000 * n.height_min_m:.2f}", f"{1000 * n.height_max_m:.2f}"],
            "mismatched_height_mm": {case: f"{1000 * h:.2f}"
                                     for case, h in row.robustness.items()}}
    return rows


def calibration_group(engine: str) -> dict[str, Any]:
    """The hardware calibration (``problems/calibrate_hardware.yaml``, without the profile along
    the rail's friction, which refits the model per value and leaves the estimates as they
    are): every estimate, its standard error and its 95 % interval as ``calibrate`` prints
    them."""
    from leap_opt.studies.calibration import calibrate, load_calibration_problem
    problem, path = load_calibration_problem(PROBLEMS / "calibrate_hardware.yaml")
    problem = dataclasses.replace(problem, profile=None, integrator=dataclasses.replace(
        problem.integrator, engine=engine))
    result = calibrate(problem, load_model(), problem_path=path, curves=False)
    return {"status": str(result.status),
            "estimates": {e.path: {"value": f"{e.value:.4g}", "std_error": f"{e.std_error:.2g}",
                                   "interval_95": [f"{e.low:.4g}", f"{e.high:.4g}"],
                                   "at_bound": e.at_bound} for e in result.estimates}}


#: Every group: (its cases, whether it is slow).
GROUPS: dict[str, tuple[Callable[[str], dict[str, Any]], bool]] = {
    "simulate": (simulate_group, False), "orbit": (orbit_group, False),
    "sweep": (sweep_group, False), "codesign": (codesign_group, True),
    "optimal_hop": (optimal_hop_group, True), "comparison": (comparison_group, True),
    "calibration": (calibration_group, True)}
ENGINES = ("casadi", "compiled")


# --- the tests -----------------------------------------------------------------------------


def environment(engine: str) -> str:
    """What the last digits depend on besides leap-opt's code and the engine: Python and the
    numerical libraries, the kernels the BLAS picked for this processor (and for the compiled
    engine, the SUNDIALS it is built with). The CasADi engine's servo run moves by 1e-8
    between numpy 2.4 on Python 3.11 and numpy 2.5 on 3.13, and by 1e-9 to 1e-7 between
    OpenBLAS's kernels on one environment (its LQR gains differ in their last bit; 939 of the
    simulate group's numbers move with ``OPENBLAS_CORETYPE=Sandybridge`` on a Haswell-kernel
    machine): numbers are recorded, and compared, per environment."""
    import importlib
    from importlib.metadata import version

    from threadpoolctl import threadpool_info
    for module in ("numpy", "scipy.linalg"):  # their BLAS loaded, for threadpoolctl to find
        importlib.import_module(module)
    parts = [f"Python {sys.version_info.major}.{sys.version_info.minor}",
             *(f"{name} {version(name)}" for name in ("numpy", "scipy", "casadi", "control"))]
    kernels = sorted({f"{blas['internal_api']} {blas.get('architecture') or '?'}"
                      for blas in threadpool_info() if blas["user_api"] == "blas"})
    parts.append(f"BLAS {' + '.join(kernels) or 'none found'}")
    if engine == "compiled":
        from leap_opt.engines.build import find_sundials
        parts.append(f"SUNDIALS {find_sundials().version}")
    return ", ".join(parts)


def recorded(group: str, engine: str) -> dict[str, Any]:
    """The values recorded for ``group`` on ``engine`` in this environment (skips where it
    has none)."""
    path = DATA / f"{group}.json"
    records = json.loads(path.read_text())["engines"].get(engine, {})
    here = environment(engine)
    if here not in records:
        pytest.skip(f"{path.name} holds no {engine} numbers for {here} (only for: "
                    f"{'; '.join(records) or 'none'}); record them deliberately with "
                    f"benchmarks/record_invariants.py --only {group} --engine {engine}")
    return records[here]["values"]


#: The groups that take minutes on an engine, run only with ``LEAP_OPT_ALL_INVARIANTS=1``
#: (the recorder runs them).
MINUTES = {("calibration", "casadi"): "the calibration takes 9 minutes on the CasADi engine "
           "(measured on 2 busy cores; 15 s compiled)"}


def check_group(group: str, engine: str) -> None:
    """Compute ``group`` on ``engine`` and fail, naming every number that moved, unless it is
    as recorded."""
    if engine == "compiled":
        require_compiled_engine()
    if (group, engine) in MINUTES and not os.environ.get("LEAP_OPT_ALL_INVARIANTS"):
        pytest.skip(f"{MINUTES[group, engine]}: set LEAP_OPT_ALL_INVARIANTS=1 to run it")
    expected = recorded(group, engine)
    found = differences(plain(GROUPS[group][0](engine)), expected, group)
    assert not found, f"{len(found)} numbers changed:\n" + "\n".join(found[:40])


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("group", [g for g, (_, slow) in GROUPS.items() if not slow])
def test_the_numbers_are_as_recorded(group, engine):
    check_group(group, engine)


@pytest.mark.slow
@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("group", [g for g, (_, slow) in GROUPS.items() if slow])
def test_the_studies_print_as_recorded(group, engine):
    check_group(group, engine)


def test_the_comparison_is_strict():
    """The comparison itself: a difference of 1e-8 relative is found, one of 1e-10 is not,
    counts and words must be equal, and a missing event is a difference."""
    assert differences(1.0 + 1e-8, 1.0) and not differences(1.0 + 1e-10, 1.0)
    assert not differences(5e-13, 0.0) and differences(2e-12, 0.0)
    assert differences(3, 4) and differences("apex", "touchdown") and differences(1.0, 1)
    assert differences({"kinds": ["apex"]}, {"kinds": ["apex", "touchdown"]})
    assert plain({"z": np.complex128(1 + 2j), "x": np.nan}) == {"z": [1.0, 2.0], "x": "nan"}
