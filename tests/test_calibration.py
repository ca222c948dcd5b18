"""Calibration: recovery of known models from synthetic measurements (the honest oracle), the
paper's Table II, bad data, and the hardware model against its own fitting targets.

Each recovery test generates data from a model with known values (with leap-opt's simulator or
orbits, and once with the independent scipy model of ``reference_scipy.py``), adds noise of
known size (seeded), fits the values back from a different start, and checks that the truth
lies within the reported 95 % intervals and that the intervals shrink as points are added.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import require_compiled_engine
from reference_scipy import simulate_reference

from leap_opt import load_model, load_problem_model, simulate
from leap_opt.studies.calibration import (CalibrationProblem, Dataset, FittedField, Noise,
                                          calibrate, load_calibration_problem, parabolic_profile,
                                          with_values)
from leap_opt.cli import main
from leap_opt.studies.codesign import load_codesign_problem, run_codesign
from leap_opt.engines.integration import Integration
from leap_opt.hoppers.leap.model import with_fields
from leap_opt.analysis.orbit import periodic_orbit

ROOT = Path(__file__).resolve().parent.parent
GAIN_A_V = 1 / 0.185  # a 185 mV/A Hall sensor


def write_csv(path: Path, columns: dict[str, np.ndarray]) -> Path:
    names = list(columns)
    rows = np.column_stack([columns[n] for n in names])
    path.write_text(",".join(names) + "\n" + "\n".join(",".join(f"{v:.10g}" for v in row)
                                                      for row in rows) + "\n")
    return path


def covers(fit, truth: dict[str, float]) -> None:
    for e in fit.estimates:
        assert e.low <= truth[e.path] <= e.high, (e, truth[e.path])


def widths(fit) -> np.ndarray:
    return np.array([e.high - e.low for e in fit.estimates])


def test_table2_statistics():
    """Table II's printed averages, -0.34 N and 0.35 N, from its twenty trials; the hardware
    problem fixes the stroke's breakaway at their mean magnitude."""
    lines = [line for line in (ROOT / "problems/data/leap_table2_breakaway.csv")
             .read_text().splitlines() if not line.startswith("#")]
    assert lines[0] == "negative_N,positive_N"
    data = np.loadtxt(lines[1:], delimiter=",")
    assert data.shape == (10, 2)
    assert round(data[:, 0].mean(), 2) == -0.34 and round(data[:, 1].mean(), 2) == 0.35
    problem, _ = load_calibration_problem(ROOT / "problems/calibrate_hardware.yaml")
    fixed = {f.path: f.value for f in problem.fixed}
    assert fixed["friction.stroke_breakaway_N"] == round(np.abs(data).mean(), 3)


FIELD_RANGE = {"coil.force_constant_N_A": (1.0, 10.0, 5.0), "friction.rail_sliding_N": (0.0, 2.0)}


def force_problem(path: Path, n: int, fields=("coil.force_constant_N_A",), sd=0.05, **extra):
    rng = np.random.default_rng(1)
    volts = np.linspace(0.05, 0.4, n)
    force = 5.2 * GAIN_A_V * volts + 0.16 + rng.normal(0, sd, n)
    write_csv(path, {"sensor_voltage_V": volts, "force_N": force})
    return CalibrationProblem(
        name="force sensor", fields=tuple(FittedField(p, *FIELD_RANGE[p]) for p in fields),
        data=(Dataset("force_sensor", path.name, Noise(force_N=sd), GAIN_A_V),), **extra)


def test_force_sensor_recovery(tmp_path):
    """Fig. 5's experiment: Kf through the sensor's gain, and the line fit's numbers."""
    fits = [calibrate(force_problem(tmp_path / f"f{n}.csv", n), load_model(),
                      problem_path=tmp_path / "p.yaml", curves=False) for n in (8, 32)]
    for fit in fits:
        covers(fit, {"coil.force_constant_N_A": 5.2})
        line = fit.line_fits[0]
        assert line.force_constant_N_A == pytest.approx(fit.estimates[0].value, rel=1e-9)
        assert line.bias_N == pytest.approx(0.16, abs=0.1) and line.r_squared > 0.99
    assert (widths(fits[1]) < 0.7 * widths(fits[0])).all()
    assert "reach past" not in fits[0].report()


def test_intervals_past_the_bounds_are_flagged(tmp_path):
    """Data too noisy to pin Kf within its range: the report says its interval reaches past
    the fitted bounds, rather than printing it bare."""
    fit = calibrate(force_problem(tmp_path / "f.csv", 4, sd=20.0), load_model(),
                    problem_path=tmp_path / "p.yaml", curves=False)
    (kf,) = fit.estimates
    low, high = FIELD_RANGE["coil.force_constant_N_A"][:2]
    assert kf.low < low or kf.high > high
    assert ("the 95 % intervals of coil.force_constant_N_A reach past the fitted bounds"
            in fit.report())


def test_unidentifiable_fit_says_so_and_exits_1(tmp_path, capsys):
    """A field the data do not see (the rail, from bench data): not identifiable, exit 1,
    after writing what it has."""
    problem = force_problem(tmp_path / "f.csv", 8,
                            fields=("coil.force_constant_N_A", "friction.rail_sliding_N"))
    fit = calibrate(problem, load_model(), problem_path=tmp_path / "p.yaml", curves=False)
    assert fit.status == "failed" and "not identifiable" in fit.message
    assert "friction.rail_sliding_N" in fit.message
    (tmp_path / "p.yaml").write_text(
        "name: bench\nfields:\n  - {path: coil.force_constant_N_A, min: 1, max: 9}\n"
        "  - {path: friction.rail_sliding_N, min: 0, max: 2}\n"
        "data:\n  - {kind: force_sensor, file: f.csv, sd: {force_N: 0.05}, "
        f"sensor_gain_A_V: {GAIN_A_V}}}\n")
    out = tmp_path / "run"
    assert main(["calibrate", "--problem", str(tmp_path / "p.yaml"), "--out", str(out)]) == 1
    assert "not identifiable" in capsys.readouterr().err
    assert {"calibration.csv", "residuals.csv", "model.yaml", "manifest.json",
            "calibration.png"} <= {p.name for p in out.iterdir()}


def test_not_converged_exits_1_after_writing(tmp_path, capsys):
    write_csv(tmp_path / "f.csv", {"sensor_voltage_V": np.linspace(0.05, 0.4, 6),
                                   "force_N": np.linspace(1.5, 11.4, 6)})
    (tmp_path / "p.yaml").write_text(
        "name: bench\nmax_evaluations: 1\nfields:\n"
        "  - {path: coil.force_constant_N_A, min: 1, max: 9, start: 2}\n"
        "data:\n  - {kind: force_sensor, file: f.csv, sd: {force_N: 0.05}, "
        f"sensor_gain_A_V: {GAIN_A_V}}}\n")
    out = tmp_path / "run"
    assert main(["calibrate", "--problem", str(tmp_path / "p.yaml"), "--out", str(out),
                 "--json"]) == 1
    captured = capsys.readouterr()
    assert json.loads(captured.out)["status"] == "not converged"
    assert "not converged" in captured.err and (out / "model.yaml").exists()


TRUTH = {"friction.stroke_sliding_N": 0.3, "friction.rail_sliding_N": 0.8}


def _recover_trajectory(engine: str, tmp_path: Path, times_s: np.ndarray,
                        positions_m: np.ndarray) -> None:
    """Fit TRUTH back from (torso height, stroke) at ``times_s`` with 0.5 mm of seeded noise,
    sampled every 4th point and at every point: the truth inside the 95 % intervals of both
    fits, and 4 times the samples narrow every interval."""
    rng = np.random.default_rng(0)
    fits = []
    for every in (4, 1):
        columns = {"time_s": times_s[::every]}
        for j, name in enumerate(("torso_height_m", "stroke_m")):
            columns[name] = positions_m[::every, j] + rng.normal(0, 5e-4, columns["time_s"].size)
        write_csv(tmp_path / f"log{every}.csv", columns)
        problem = CalibrationProblem(
            name="trajectory", fields=tuple(FittedField(p, 0.0, 2.0, start=0.5) for p in TRUTH),
            data=(Dataset("trajectory", f"log{every}.csv",
                          Noise(torso_height_m=5e-4, stroke_m=5e-4)),),
            integrator=Integration(engine=engine))
        fits.append(calibrate(problem, load_model(), problem_path=tmp_path / "p.yaml",
                              curves=False))
    for fit in fits:
        assert fit.status == "ok", fit.message
        covers(fit, TRUTH)
    assert (widths(fits[1]) < 0.7 * widths(fits[0])).all()


SAMPLES_S = np.arange(0.01, 1.0, 0.005)


def test_trajectory_recovery(engine, tmp_path):
    """A recorded second of hopping (torso height and stroke, noise 0.5 mm) made by leap-opt
    itself gives back the stroke's and the rail's sliding friction; 4 times the samples,
    narrower intervals."""
    run = simulate(with_fields(load_model(), TRUTH), duration=1.0,
                   integration=Integration(engine=engine, rtol=1e-8, atol=1e-10))
    positions = np.column_stack([np.interp(SAMPLES_S, run.time_s, run.states[:, j])
                                 for j in (0, 1)])
    _recover_trajectory(engine, tmp_path, SAMPLES_S, positions)


@pytest.mark.slow
def test_trajectory_recovery_from_the_reference(engine, tmp_path):
    """The same recovery from data leap-opt did not make: the second of hopping from the
    independent scipy model (``reference_scipy``, rtol 1e-6: its positions are 1e-8 m from
    leap-opt's at rtol 1e-8, far below the 0.5 mm noise)."""
    reference = simulate_reference(with_fields(load_model(), TRUTH), 1.0, rtol=1e-6,
                                   atol=1e-9, sample_times_s=SAMPLES_S)
    assert np.array_equal(reference.sample_times_s, SAMPLES_S)
    _recover_trajectory(engine, tmp_path, SAMPLES_S, reference.samples[:, :2])


@pytest.mark.slow
def test_heights_recovery(tmp_path):
    """Fig. 8's experiment on a model with known rail friction and force-stroke fall-off:
    steady heights over the spring (noise 0.3 mm) give both back, with the orbit's exact
    gradient for the friction; 13 springs instead of 7 narrow the intervals."""
    require_compiled_engine()  # some 400 orbits: a minute on the CasADi engine
    truth = {"friction.rail_sliding_N": 0.6, "coil.force_constant_profile": 0.6}
    model = with_values(load_model(), truth)
    rng = np.random.default_rng(2)
    fits = []
    for points in (7, 13):
        k = np.linspace(400, 1000, points)
        h = np.array([periodic_orbit(with_fields(model, {"spring.stiffness_N_m": v}))
                      .apex_height_m for v in k])
        write_csv(tmp_path / f"h{points}.csv",
                  {"stiffness_N_m": k, "height_m": h + rng.normal(0, 3e-4, points)})
        problem = CalibrationProblem(
            name="heights", fields=(FittedField("friction.rail_sliding_N", 0.0, 3.0, start=1.0),
                                    FittedField("coil.force_constant_profile", 0.2, 1.0,
                                                start=0.9)),
            data=(Dataset("heights", f"h{points}.csv", Noise(height_m=3e-4)),))
        fits.append(calibrate(problem, load_model(), problem_path=tmp_path / "p.yaml",
                              curves=False))
    for fit in fits:
        assert fit.status == "ok", fit.message
        covers(fit, truth)
    assert (widths(fits[1]) < widths(fits[0])).all()


def test_parabolic_profile():
    assert parabolic_profile(0.5, 3) == (0.5, 1.0, 0.5)
    ends = parabolic_profile(0.7, 10)
    assert ends[0] == ends[-1] == pytest.approx(0.7) and max(ends) < 1


BAD_DATA = [
    ("stiffness_N_m,height\n600,0.03\n", "height: unknown column"),
    ("stiffness_N_m\n600\n", "height_m: missing column"),
    ("stiffness_N_m,height_m\n600,nan\n", "row 2: height_m: must be finite"),
    ("stiffness_N_m,height_m\n600,0.03\n700,-0.01\n", "row 3: height_m: must be >= 0"),
    ("stiffness_N_m,height_m\n600,x\n", "row 2: height_m: not a number"),
    ("stiffness_N_m,height_m\n", "no data rows"),
]


@pytest.mark.parametrize("text, expected", BAD_DATA)
def test_bad_data_exits_2_naming_file_row_and_column(tmp_path, capsys, text, expected):
    (tmp_path / "d.csv").write_text(text)
    (tmp_path / "p.yaml").write_text(
        "name: bad\nfields:\n  - {path: friction.rail_sliding_N, min: 0, max: 2}\n"
        "data:\n  - {kind: heights, file: d.csv}\n")
    assert main(["calibrate", "--problem", str(tmp_path / "p.yaml"),
                 "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "d.csv" in err and expected in err, err
    assert not (tmp_path / "run").exists()


BAD_PROBLEMS = [
    ("fields:\n  - {path: spring.stiffnes_N_m, min: 1, max: 2}\ndata:\n"
     "  - {kind: heights, file: d.csv}\n", "fields[0].path: spring.stiffnes_N_m: unknown field"),
    ("fields:\n  - {path: name, min: 1, max: 2}\ndata:\n  - {kind: heights, file: d.csv}\n",
     "fields[0].path: name is not a number field"),
    ("fields:\n  - {path: friction.rail_sliding_N, min: 0, max: 2}\n"
     "  - {path: coil.force_constant_N_A, min: 1, max: 9}\ndata:\n"
     "  - {kind: heights, file: one.csv}\n", "1 data residuals and 0 priors cannot determine 2"),
    ("fields:\n  - {path: friction.rail_sliding_N, min: 0, max: 2}\ndata:\n"
     "  - {kind: heights, file: missing.csv}\n", "missing.csv: no such file"),
    ("fields:\n  - {path: friction.rail_sliding_N, min: 0, max: 2}\ndata:\n"
     "  - {kind: trajectory, file: log.csv}\n", "row 4: time_s: duplicate time 0.1 s"),
    ("fields:\n  - {path: friction.rail_sliding_N, min: 0, max: 2}\ndata:\n"
     "  - {kind: trajectory, file: log2.csv}\n", "give each its sd (missing: stroke_m, torso"),
    ("fields:\n  - {path: friction.rail_sliding_N, min: 0, max: 2}\ndata:\n"
     "  - {kind: height, file: d.csv}\n", "data[0].kind: must be one of"),
]


@pytest.mark.parametrize("text, expected", BAD_PROBLEMS)
def test_bad_problem_exits_2(tmp_path, capsys, text, expected):
    (tmp_path / "d.csv").write_text("stiffness_N_m,height_m\n600,0.03\n700,0.03\n")
    (tmp_path / "one.csv").write_text("stiffness_N_m,height_m\n600,0.03\n")
    (tmp_path / "log.csv").write_text("time_s,stroke_m\n0.0,0.06\n0.1,0.06\n0.1,0.05\n")
    (tmp_path / "log2.csv").write_text("time_s,stroke_m,torso_height_m\n0.0,0.06,0.16\n")
    (tmp_path / "p.yaml").write_text("name: bad\n" + text)
    assert main(["calibrate", "--problem", str(tmp_path / "p.yaml"),
                 "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and expected in err, err


def test_set_of_a_fitted_field_is_refused(capsys, tmp_path):
    """Refused before any work (no folder), in one line naming --set, the field and why."""
    out = tmp_path / "run"
    assert main(["calibrate", "--set", "friction.rail_sliding_N=1", "--out", str(out)]) == 2
    assert capsys.readouterr().err == ("--set: friction.rail_sliding_N: is fitted: the "
                                       "calibration chooses it within the problem's bounds "
                                       "(change them there)\n")
    assert not out.exists()


@pytest.mark.slow
def test_hardware_model_reaches_its_calibration_targets():
    """The fit reached its targets, which is not a validation: ``leap_hardware.yaml`` was fitted
    to the paper's two hardware numbers, the peak near 600 N/m and the 35 mm hop, with sds of
    25 N/m and 2 mm (``problems/calibrate_hardware.yaml``), so this only checks that the shipped
    model still lies within those sds (measured 624.39 N/m and 33.9 mm, near the edges). That
    the calibration recovers a model is tested above, from synthetic data with a known truth,
    including data made by the independent scipy model."""
    problem, _ = load_codesign_problem(ROOT / "problems/codesign.yaml")
    problem = replace(problem, damping_ratios=(0.10,))
    model = load_model(ROOT / "models/leap_hardware.yaml")
    assert model.spring.damping_ratio == 0.10
    (result,) = run_codesign(problem, model, workers=1)
    assert result.design["spring.stiffness_N_m"] == pytest.approx(600, abs=25)
    assert result.height_m == pytest.approx(0.035, abs=0.002)


def test_a_problem_reads_its_data_relative_to_itself_from_any_folder(tmp_path, monkeypatch):
    """A problem file read in one folder and fitted from another: its dataset is found next
    to it, without naming the problem's path again (not in the current folder)."""
    folder = tmp_path / "problems"
    (folder / "data").mkdir(parents=True)
    write_csv(folder / "data" / "f.csv", {"sensor_voltage_V": np.linspace(0.05, 0.4, 8),
                                          "force_N": 5.2 * GAIN_A_V * np.linspace(0.05, 0.4, 8)})
    (folder / "p.yaml").write_text(
        "name: bench\nmodel: ../leg.yaml\nfields:\n  - {path: coil.force_constant_N_A, min: 1, "
        "max: 9, start: 2}\ndata:\n  - {kind: force_sensor, file: data/f.csv, sd: {force_N: "
        f"0.05}}, sensor_gain_A_V: {GAIN_A_V}}}\n")
    (tmp_path / "leg.yaml").write_text((ROOT / "models/leap_table1.yaml").read_text())
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    problem, path = load_calibration_problem(folder / "p.yaml")
    assert problem.source == str(path) == str(folder / "p.yaml")
    model = load_problem_model(problem)
    assert Path(model.source) == tmp_path / "leg.yaml"
    fit = calibrate(problem, model, curves=False)
    assert fit.residuals["file"] == [str(folder / "data" / "f.csv")] * 8
    assert fit.estimates[0].value == pytest.approx(5.2, rel=1e-6)  # noiseless data
    # a problem made in Python names its paths relative to the current folder
    (elsewhere / "data").mkdir()
    (elsewhere / "data" / "f.csv").write_text((folder / "data" / "f.csv").read_text())
    made = replace(problem, source="")
    assert calibrate(made, model, curves=False).residuals["file"] == ["data/f.csv"] * 8


def _readme_block(marker: str) -> str:
    """The README's Python block that contains ``marker``."""
    text = (ROOT / "README.md").read_text()
    blocks = [b.split("```", 1)[0] for b in text.split("```python\n")[1:]]
    (block,) = [b for b in blocks if marker in b]
    return block


@pytest.mark.slow
def test_the_readmes_calibration_block_runs_from_another_folder(monkeypatch, tmp_path):
    """The README's lines run as written from a folder that is not the repository's: the
    problem resolves its dataset and model against its own file, not against the current
    folder. The fit is shortened (one
    evaluation, no profile) by the loader the block calls; the paths stay the shipped ones.
    On the compiled engine (about a minute on the CasADi one, which the fast test above
    covers)."""
    import leap_opt

    require_compiled_engine()
    shipped = leap_opt.load_calibration_problem
    loaded = []

    def shortened(*args):
        problem, path = shipped(*args)
        loaded.append(path)
        return replace(problem, profile=None, max_evaluations=1), path

    monkeypatch.setattr(leap_opt, "load_calibration_problem", shortened)
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    exec(_readme_block("calibrate(problem, model)"), scope)
    assert loaded == [ROOT / "problems" / "calibrate_hardware.yaml"]
    fit = scope["fit"]
    assert fit.problem.source == str(loaded[0])
    data = str(ROOT / "problems" / "data" / "leap_paper_hardware.csv")
    assert fit.residuals["file"] == [data, data]  # the peak's stiffness and height
    assert scope["model"].source == str(ROOT / "models" / "leap_table1.yaml")
    assert fit.evaluations >= 1 and len(fit.to_pandas()) == 2
