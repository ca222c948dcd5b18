"""The compiled engine against the CasADi engine, and how the compiled one fails.

The two engines share the equations (:mod:`leap_opt.dynamics`) and the rules at a mode change
(:mod:`leap_opt.hybrid`), but nothing of their integration: CVODES/IDAS (6 or 7) with their own root
finding in C against CasADi's integrators with events located in Python. At tight tolerances
they must tell the same story, event by event.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from conftest import COMPILED_REQUIRED, MODELS, require_compiled_engine
from reference_scipy import force_constant

import leap_opt.integration as integration
from leap_opt import Integration, InputError, SolverError, load_model, simulate
from leap_opt.controllers import BangBang
from leap_opt.dynamics import STATE_NAMES, model_shape
from leap_opt.engines import build
from leap_opt.simulation import solver_for_model, start_state

TIGHT = dict(rtol=1e-8, atol=1e-10)
POINTS = [(300.0, 0.0), (600.0, 0.10), (771.0, 0.10), (1100.0, 0.05), (1600.0, 0.0),
          (2400.0, 0.10)]
LEAP_OPT = Path(sys.executable).with_name("leap-opt")


def test_the_compiled_engine_runs_where_it_must():
    """Under CI on Python >= 3.12 (sundials4py installed with leap-opt), or with a system
    SUNDIALS in $SUNDIALS_DIR, it is available and the automatic engine picks it."""
    if not COMPILED_REQUIRED:
        pytest.skip("only required under CI=true on Python >= 3.12 or with $SUNDIALS_DIR")
    assert integration.compiled_engine_problem() is None
    assert simulate(load_model(), duration=0.2).solver.engine == "compiled"


@pytest.mark.slow
@pytest.mark.parametrize("model_file", ["leap_table1.yaml", "leap_table1_constant_kf.yaml"])
def test_compiled_and_casadi_engines_tell_the_same_story(model_file):
    """Six springs per model, 3 s each at rtol 1e-8: the same events in the same order, at the
    same times (1e-6 s; measured <= 2e-8 s), the same steady height (1e-6; measured <= 3e-7)
    and both energy books closed (1e-6 of the input; measured <= 2e-7)."""
    require_compiled_engine()
    base = load_model(MODELS / model_file)
    for k, ratio in POINTS:
        model = base.with_spring(k, ratio)
        runs = [simulate(model, duration=3.0, integration=Integration(engine=e, **TIGHT))
                for e in ("compiled", "casadi")]
        compiled, casadi = runs
        assert compiled.solver.engine == "compiled" and casadi.solver.engine == "casadi"
        assert [e.kind for e in compiled.events] == [e.kind for e in casadi.events], (k, ratio)
        times = np.array([[a.time_s, b.time_s] for a, b in zip(compiled.events, casadi.events)])
        assert np.abs(times[:, 0] - times[:, 1]).max() <= 1e-6, (k, ratio)
        assert compiled.hops > 0
        assert compiled.steady_state_height_m == pytest.approx(casadi.steady_state_height_m,
                                                               rel=1e-6), (k, ratio)
        for run in runs:
            e = run.energy
            assert abs(e.residual_J) <= 1e-6 * e.electrical_in_J, (k, ratio, e.to_dict())


def test_each_engine_records_every_interval_every_event_and_the_end(engine):
    """Whatever the engine, the recorded trajectory holds a point in every output interval,
    every event and the end, and the coil force is Kf(q2) I at every point, with Kf(q2) the
    profile interpolated by the scipy reference (measured 1.8e-15 N on both engines)."""
    r = simulate(load_model(), duration=0.5, integration=Integration(engine=engine))
    assert r.time_s[0] == 0.0 and r.time_s[-1] == pytest.approx(0.5)
    assert np.all(np.diff(r.time_s) >= 0)
    bins = np.unique(np.floor(r.time_s[:-1] / 1e-3 + 1e-9))
    assert np.array_equal(bins, np.arange(500))
    assert {e.time_s for e in r.events} <= set(r.time_s)
    kf = force_constant(load_model(), r.states[:, 1])
    assert np.abs(r.states[:, 4]).max() > 1.0  # the coil is driven: the check has a force
    assert np.abs(r.signals["coil_force_N"] - kf * r.states[:, 4]).max() <= 1e-12


def test_both_engines_record_the_same_signals():
    """Half a second at rtol 1e-8 on each engine: the same signals by name, the same events at
    the same times (2e-7 s; measured 8.4e-8 s), and at every event and at the end every signal
    and state the same to 5e-5 of its largest size over the run (measured 1.6e-5: the current,
    and with it the coil force, at a lift-off; the positions and energies 4e-7); the discrete
    ones (voltage, contacts) exactly."""
    require_compiled_engine()
    runs = [simulate(load_model(), duration=0.5, integration=Integration(engine=e, **TIGHT))
            for e in ("compiled", "casadi")]
    compiled, casadi = runs
    assert sorted(compiled.signals) == sorted(casadi.signals)
    assert [e.kind for e in compiled.events] == [e.kind for e in casadi.events]
    rows = [np.array([np.nonzero(r.time_s == e.time_s)[0][-1] for e in r.events]
                     + [r.time_s.size - 1]) for r in runs]  # after each event, and the end
    times = [r.time_s[i] for r, i in zip(runs, rows)]
    assert len(rows[0]) > 10 and np.abs(times[0] - times[1]).max() <= 2e-7
    columns = {name: [np.asarray(r.signals[name], dtype=float) for r in runs]
               for name in compiled.signals}
    columns |= {name: [r.states[:, j] for r in runs] for j, name in enumerate(STATE_NAMES)}
    for name, (a, b) in columns.items():
        difference = np.abs(a[rows[0]] - b[rows[1]]).max()
        if name in ("voltage_V", "ground_contact", "max_stop_contact", "min_stop_contact"):
            assert difference == 0.0, name
        else:
            assert difference <= 5e-5 * max(np.abs(a).max(), 1e-12), (name, difference)


def test_a_cvodes_failure_is_a_solver_error_not_a_crash(engine):
    """A state the right-hand side cannot take (NaN) ends in a SolverError naming SUNDIALS's
    reason."""
    model = load_model()
    controller = BangBang()
    solver = solver_for_model(model, controller, Integration(engine=engine, rtol=1e-4,
                                                               atol=1e-5))
    x = start_state(model)
    start = solver.initial_state(model, controller, x)
    x[2] = np.nan
    start = dataclasses.replace(start, x=x)
    with pytest.raises(SolverError, match="cvodes failed: .*CV_"):
        solver.run(model, controller, start, 0.1)


@pytest.fixture
def fresh_engine_state(tmp_path, monkeypatch):
    """An empty engine cache and no memory of compilers, builds or solvers in this process
    (restored afterwards)."""
    monkeypatch.setenv("LEAP_OPT_CACHE", str(tmp_path / "cache"))

    def forget():
        build.find_compiler.cache_clear()
        build.find_sundials.cache_clear()
        integration.forget_solvers()
        integration._BUILD_FAILURES.clear()
        monkeypatch.setattr(integration, "_NOTICE_GIVEN", False)

    forget()
    yield tmp_path
    monkeypatch.undo()
    forget()


def _fake_compiler(folder: Path, body: str) -> Path:
    script = folder / "fake-cc"
    script.write_text("#!/bin/sh\n" + textwrap.dedent(body))
    script.chmod(0o755)
    return script


def test_a_failed_build_says_why_and_the_automatic_engine_falls_back(fresh_engine_state,
                                                                    monkeypatch, capsys):
    require_compiled_engine()
    cc = _fake_compiler(fresh_engine_state, """\
        if [ "$1" = "--version" ]; then echo "fake cc 1.0"; exit 0; fi
        echo "driver.c:1: error: the fake compiler refuses" >&2
        exit 1
        """)
    monkeypatch.setenv("CC", str(cc))
    build.find_compiler.cache_clear()
    with pytest.raises(InputError, match="building the engine failed .*the fake compiler "
                                         "refuses"):
        simulate(load_model(), duration=0.1, integration=Integration(engine="compiled"))
    result = simulate(load_model(), duration=0.1)
    assert result.solver.engine == "casadi"
    notice = capsys.readouterr().err
    assert "using the CasADi engine" in notice and "the fake compiler refuses" in notice


def test_every_part_of_the_driver_is_compiled_and_keys_the_cache(fresh_engine_state,
                                                                 monkeypatch):
    """The build compiles each ``*.c`` of the driver's folder, and a change to any of its files
    (a part or the header) gives a new cache entry (a fake compiler records its arguments)."""
    require_compiled_engine()
    log = fresh_engine_state / "cc.log"
    cc = _fake_compiler(fresh_engine_state, f"""\
        if [ "$1" = "--version" ]; then echo "fake cc 1.0"; exit 0; fi
        echo "$@" >> {log}
        while [ "$1" != "-o" ]; do shift; done
        echo library > "$2"
        """)
    monkeypatch.setenv("CC", str(cc))
    build.find_compiler.cache_clear()
    driver = fresh_engine_state / "driver"
    shutil.copytree(build.DRIVER, driver)
    monkeypatch.setattr(build, "DRIVER", driver)
    parts = sorted(path.name for path in driver.glob("*.c"))
    assert len(parts) >= 6 and (driver / "driver.h").is_file()
    first = build.build_library("/* model */", "/* header */")
    (command,) = log.read_text().splitlines()
    assert sorted(Path(arg).name for arg in command.split() if arg.endswith(".c")) == sorted(
        parts + ["leap_model.c"])
    folders = {first.path.parent}
    for name in ("driver.h", parts[0], parts[-1]):
        with open(driver / name, "a") as handle:
            handle.write("/* changed */\n")
        again = build.build_library("/* model */", "/* header */")
        assert again.built and again.path.parent not in folders, name
        folders.add(again.path.parent)


def test_no_compiler_is_exit_status_2_with_one_line(fresh_engine_state):
    require_compiled_engine()
    env = dict(os.environ, CC="/nonexistent/cc", LEAP_OPT_CACHE=str(fresh_engine_state))
    proc = subprocess.run([str(LEAP_OPT), "simulate", "--engine", "compiled", "--no-plot",
                           "--out", str(fresh_engine_state / "run")], capture_output=True,
                          text=True, env=env)
    assert proc.returncode == 2
    (line,) = proc.stderr.strip().splitlines()
    assert line.startswith("--engine: compiled: not available: no C compiler found")
    assert "Python >= 3.12" in line  # how to get it
    assert not (fresh_engine_state / "run").exists()
    auto = subprocess.run([str(LEAP_OPT), "simulate", "--duration", "0.2", "--no-plot",
                           "--json", "--out", str(fresh_engine_state / "auto")],
                          capture_output=True, text=True, env=env)
    assert auto.returncode == 0, auto.stderr
    assert '"engine": "casadi"' in auto.stdout
    assert "using the CasADi engine" in auto.stderr


def _height_in_a_new_process(cache: Path) -> str:
    script = ("import leap_opt\nfrom leap_opt import Integration\n"
              "r = leap_opt.simulate(leap_opt.load_model(), duration=0.5, "
              "integration=Integration(engine='compiled'))\nprint(repr(r.steady_state_height_m))")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          env=dict(os.environ, LEAP_OPT_CACHE=str(cache)), timeout=300)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


def test_a_corrupted_cache_entry_is_built_again(fresh_engine_state):
    """A truncated library (its checksum no longer matches) and a damaged one whose checksum
    was rewritten to match (it cannot be loaded) are both replaced by a new build in the next
    process that needs them. (A process never loads a library twice: each check is a new
    process, and the damage is written as a new file, as a crash or a bad disk would leave
    it, not into the mapped one.)"""
    require_compiled_engine()
    cache = fresh_engine_state / "cache"
    reference = _height_in_a_new_process(cache)
    (library,) = cache.rglob("libleap_engine.so")
    checksum = library.with_suffix(".sha256")
    for damage in ("truncated", "garbage with a matching checksum"):
        damaged = library.with_name("damaged")
        damaged.write_bytes(library.read_bytes()[:1000] if damage == "truncated"
                            else b"not a library" * 100)
        os.replace(damaged, library)
        if damage != "truncated":
            checksum.write_text(build._digest(library) + "\n")
        assert _height_in_a_new_process(cache) == reference, damage
        assert checksum.read_text().strip() == build._digest(library)
        assert library.stat().st_size > 10_000


@pytest.mark.slow
def test_processes_building_at_once_build_one_library(fresh_engine_state):
    """Three processes starting on an empty cache together: all run, one library is built
    (the others wait for it and load it), no temporary file is left behind, and nothing is
    said on stderr."""
    require_compiled_engine()
    script = ("import leap_opt\nfrom leap_opt import Integration\n"
              "r = leap_opt.simulate(leap_opt.load_model(), duration=0.2, "
              "integration=Integration(engine='compiled'))\nprint(r.hops, r.solver.engine)")
    env = dict(os.environ, LEAP_OPT_CACHE=str(fresh_engine_state / "shared"))
    procs = [subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, env=env) for _ in range(3)]
    outputs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0, 0], outputs
    assert len({out for out, _ in outputs}) == 1 and "compiled" in outputs[0][0]
    assert [err for _, err in outputs] == ["", "", ""]  # SUNDIALS says nothing (its logger)
    entries = list((fresh_engine_state / "shared" / "engine").iterdir())
    assert len(entries) == 1
    names = sorted(p.name for p in entries[0].iterdir())
    assert names == ["build.lock", "libleap_engine.sha256", "libleap_engine.so"]


def test_an_engine_gives_the_same_bits_whatever_it_ran_before(engine):
    """A study's points must not depend on which worker ran them after what (the local pool
    and a Dask cluster agree bit for bit): one mode's propagation with sensitivities, and a
    hop, repeated after other calls, give the same bits. (CasADi's sensitivity integrator
    started from its previous call's last step, and differed at 1e-13.)"""
    model = load_model()
    settings = Integration(engine=engine).with_tolerances(integration.PRECISE_TOLERANCES)
    solver = integration.solver_for(settings, model_shape(model), BangBang)
    state = solver.initial_state(model, BangBang(), start_state(model))
    p = solver.mode_parameters(model, BangBang(), state)
    dx, dp = np.eye(state.x.size)[:, :2], np.zeros((p.size, 2))

    def once() -> list[bytes]:
        xf, sens = solver.propagate(state.x, p, 0.05, dx, dp)
        run = solver.run(model, BangBang(), state, 0.6, output_interval_s=0.6)
        return [xf.tobytes(), sens.tobytes(), run.final.x.tobytes()]

    first = once()
    solver.propagate(1.1 * state.x, p, 0.2, dx, dp)  # something else in between
    solver.run(model.with_spring(500.0, 0.0), BangBang(), state, 0.3, output_interval_s=0.3)
    assert once() == first


def test_the_states_sensitivities_alone_are_the_full_ones_rows(engine):
    """Propagated without the energy integrals (what an orbit without design fields asks for),
    the sensitivities of the hopper's state are the full ones' state rows: exactly on the
    CasADi engine (one Jacobian, sliced); on the compiled engine, which integrates a smaller
    system, within 3e-3 of each column's largest entry over every mode of a hop, at the orbit
    tolerances (measured worst 1.1e-3; the full ones are themselves 1e-4 off a reference)."""
    model = load_model()
    settings = Integration(engine=engine).with_tolerances(integration.PRECISE_TOLERANCES)
    solver = integration.solver_for(settings, model_shape(model), BangBang)
    state = solver.initial_state(model, BangBang(), start_state(model))
    run = solver.run(model, BangBang(), state, 0.6, output_interval_s=0.6)
    n = len(STATE_NAMES)
    assert len(run.segments) > 10
    for seg in run.segments:
        dx = np.eye(solver.n_state)[:, :5]
        dp = np.zeros((seg.p.size, 5))
        dp[0, 4] = 1.0  # a parameter's direction too
        _, full = solver.propagate(seg.x0, seg.p, seg.t1 - seg.t0, dx, dp)
        _, alone = solver.propagate(seg.x0, seg.p, seg.t1 - seg.t0, dx[:n], dp)
        assert alone.shape == (n, 5)
        error = np.abs(alone - full[:n]).max(axis=0) / np.abs(full[:n]).max(axis=0)
        assert error.max() <= (0.0 if engine == "casadi" else 3e-3), seg.t0
