"""The series-elastic voice-coil hopper (models/series_elastic.py), a kind of hopper declared
outside the library, through the library unchanged: its energy books, an analytic limit (the
centre of mass in free fall), an independent scipy implementation of its equations, both
engines agreeing, its periodic orbit against a long simulation, a stiffness sweep and a
co-design of its series spring."""

from __future__ import annotations

import json
import sys
from dataclasses import replace

import numpy as np
import pytest
from conftest import MODELS, require_compiled_engine
from scipy.integrate import solve_ivp

from leap_opt import Integration, cli, load_model, simulate
from leap_opt.studies.codesign import CodesignProblem, DesignVariable, design_for_ratio
from leap_opt.errors import InputError
from leap_opt.core.hopper import hopper_of
from leap_opt.hoppers.leap.model import model_from_dict
from leap_opt.analysis.orbit import periodic_orbit
from leap_opt.studies.sweep import StiffnessGrid, SweepProblem, run_sweep

sys.path.insert(0, str(MODELS))
from series_elastic import SERIES_ELASTIC, SeriesElastic  # noqa: E402

MODEL_FILE = MODELS / "series_elastic.yaml"
TIGHT = Integration(rtol=1e-10, atol=1e-12)


@pytest.fixture(scope="module")
def model() -> SeriesElastic:
    """The shipped series-elastic model, read as the kind its file names."""
    return load_model(MODEL_FILE)


def test_the_model_file_names_its_kind_and_a_copy_keeps_it(model):
    assert hopper_of(model) is SERIES_ELASTIC and isinstance(model, SeriesElastic)
    assert model.to_dict()["hopper"] == "series_elastic:SERIES_ELASTIC"
    assert model_from_dict(model.to_dict()) == model


def test_the_model_is_leaps_with_a_slider_and_refuses_what_it_does_not_model(model):
    assert model.slider_mass_kg == 0.1 and model.spring.stiffness_N_m == 771
    with pytest.raises(ValueError, match="friction.stroke_sliding_N: the series-elastic"):
        replace(model, friction=replace(model.friction, stroke_sliding_N=0.3))
    with pytest.raises(ValueError, match="initial.torso_height_m: puts the foot"):
        replace(model, initial=replace(model.initial, torso_height_m=0.09))
    # through the model file: one line naming the source and the field
    for item, field in (("slider_mass_kg=-1", "slider_mass_kg"),
                        ("friction.rail_sliding_N=0.5", "friction.rail_sliding_N")):
        with pytest.raises(InputError) as error:
            load_model(MODEL_FILE, [item])
        assert error.value.source == "--set" and error.value.field == field


def test_the_energy_books_close(engine, model):
    """Every joule drawn is lost or stored, within 1e-3 of the input at the default
    tolerances."""
    result = simulate(model, duration=1.5, integration=Integration(engine=engine))
    audit = result.energy
    assert audit.sources[0] == "electrical_in_J" and audit.electrical_in_J > 10.0
    assert audit.copper_loss_J > 0 and audit.damper_loss_J > 0 and audit.contact_loss_J > 0
    assert abs(audit.residual_J) < 1e-3 * audit.electrical_in_J, audit


def test_a_constant_back_emf_books_its_mismatch_with_the_coils_input(model):
    """``coil.back_emf_V_s_m`` given: Kb is that constant, the Kf - Kb work is a source, and
    the books still close."""
    constant = replace(model, coil=replace(model.coil, back_emf_V_s_m=4.0))
    audit = simulate(constant, duration=1.0, integration=TIGHT).energy
    assert abs(audit.emf_mismatch_J) > 0.1
    assert abs(audit.residual_J) < 1e-6 * audit.electrical_in_J, audit


def test_the_centre_of_mass_falls_freely_until_touchdown(model):
    """Analytic limit: before the foot lands no outside force but gravity acts, so whatever
    the coil, the stops and the series spring do inside the leg (the spring's sag recoils, the
    slider leaves its stop), the centre of mass falls as ``h0 - g t^2 / 2``."""
    result = simulate(model, duration=0.2, integration=TIGHT)
    touchdown = next(e.time_s for e in result.events if e.kind == "touchdown")
    assert any(e.kind == "max_stop_release" and e.time_s < touchdown for e in result.events)
    m1, ms, m2 = model.torso_mass_kg, model.slider_mass_kg, model.foot_mass_kg
    names = result.state_names
    q1, q2, q3 = (result.states[:, names.index(n)] for n in ("q1_m", "q2_m", "q3_m"))
    centre = (m1 * q1 + ms * (q1 - q2) + m2 * (q1 - q3)) / (m1 + ms + m2)
    flight = result.time_s < touchdown
    t = result.time_s[flight]
    expected = centre[0] - 0.5 * model.gravity_m_s2 * t**2
    np.testing.assert_allclose(centre[flight], expected, rtol=0, atol=1e-9)


def scipy_flow(model: SeriesElastic, ground: float, max_stop: float, min_stop: float,
               voltage: float):
    """The leg's flow in one mode, written apart from the module in *absolute* coordinates
    ``z = [torso, slider, foot heights, their rates, current]`` (SI units)."""
    m1, ms, m2, g = (model.torso_mass_kg, model.slider_mass_kg, model.foot_mass_kg,
                     model.gravity_m_s2)
    k, l0, b = model.spring.stiffness_N_m, model.spring.rest_length_m, model.damping_N_s_m
    c, st, kg, vmax = model.coil, model.stroke, model.ground.stiffness_N_m, \
        model.ground.max_relaxation_speed_m_s
    nodes = np.linspace(st.min_m, st.max_m, len(c.force_constant_profile))
    profile = c.force_constant_N_A * np.asarray(c.force_constant_profile)

    def law(d: float, rate: float) -> float:  # eq (5)
        return kg * max(d, 0.0) * max(1 + rate / vmax, 0.0)

    def flow(_t: float, z: np.ndarray) -> np.ndarray:
        h1, hs, hf, u1, us, uf, current = z
        stroke, stroke_rate = h1 - hs, u1 - us
        kf = np.interp(stroke, nodes, profile)
        between = (kf * current + min_stop * law(st.min_m - stroke, -stroke_rate)
                   - max_stop * law(stroke - st.max_m, stroke_rate))  # up on the torso
        spring = k * (l0 - (hs - hf)) - b * (us - uf)  # up on the slider
        lift = ground * law(-hf, -uf)
        return np.array([u1, us, uf, between / m1 - g, (spring - between) / ms - g,
                         (lift - spring) / m2 - g,
                         (voltage - c.resistance_ohm * current - kf * stroke_rate)
                         / c.inductance_H])

    return flow


def test_an_independent_scipy_flow_agrees_in_every_mode_visited(model):
    """Between each pair of events the simulator's state is carried by ``solve_ivp`` of
    :func:`scipy_flow` from the first recorded point after the event to the last before the
    next: flight, stance, both stops, each voltage."""
    result = simulate(model, duration=0.6, integration=TIGHT)
    names = result.state_names
    q1, q2, q3, v1, v2, v3, current = (result.states[:, names.index(n)] for n in names)
    absolute = np.column_stack([q1, q1 - q2, q1 - q3, v1, v1 - v2, v1 - v3, current])
    times = [0.0, *(e.time_s for e in result.events), result.duration_s]
    modes, checked = set(), 0
    for start, stop in zip(times[:-1], times[1:]):
        inside = np.flatnonzero((result.time_s > start + 1e-7) & (result.time_s < stop - 1e-7))
        if inside.size < 2:
            continue
        first, last = inside[0], inside[-1]
        mode = tuple(float(result.signals[s][first]) for s in
                     ("ground_contact", "max_stop_contact", "min_stop_contact", "voltage_V"))
        solution = solve_ivp(scipy_flow(model, *mode), (result.time_s[first],
                                                         result.time_s[last]),
                             absolute[first], method="LSODA", rtol=1e-11, atol=1e-13)
        np.testing.assert_allclose(solution.y[:3, -1], absolute[last, :3], rtol=0, atol=1e-8)
        np.testing.assert_allclose(solution.y[3:6, -1], absolute[last, 3:6], rtol=0,
                                   atol=1e-6)
        np.testing.assert_allclose(solution.y[6, -1], absolute[last, 6], rtol=0, atol=1e-5)
        modes.add(mode)
        checked += 1
    assert checked >= 10
    assert {m[:3] for m in modes} >= {(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1)}, modes
    assert {m[3] for m in modes} == {-22.2, 0.0, 22.2}, modes


def test_the_engines_agree_on_the_events_and_the_apexes(model):
    require_compiled_engine()
    runs = [simulate(model, duration=1.5, integration=replace(TIGHT, engine=engine))
            for engine in ("compiled", "casadi")]
    assert [e.kind for e in runs[0].events] == [e.kind for e in runs[1].events]
    np.testing.assert_allclose([e.time_s for e in runs[0].events],
                               [e.time_s for e in runs[1].events], rtol=0, atol=1e-8)
    assert runs[0].apex_heights_m.size >= 3
    np.testing.assert_allclose(runs[0].apex_heights_m, runs[1].apex_heights_m, rtol=0,
                               atol=1e-9)


def test_the_periodic_orbit_is_stable_and_holds_the_simulated_height(engine, model):
    """The orbit's Floquet multipliers lie inside the unit circle (one per section
    coordinate), and its apex is the height a long simulation settles to."""
    orbit = periodic_orbit(model, gradient_fields=(), integration=Integration(engine=engine))
    assert orbit.stable, orbit.message
    assert orbit.floquet_multipliers.shape == (6,)
    assert np.max(np.abs(orbit.floquet_multipliers)) < 0.5
    run = simulate(model, duration=4.0, integration=Integration(engine=engine))
    settled = run.apex_heights_m[-3:]
    assert np.ptp(settled) < 2e-5  # settled (the largest multiplier is about 0.17)
    assert orbit.apex_height_m == pytest.approx(settled[-1], abs=2e-5)
    assert 0.02 < orbit.apex_height_m < 0.05


def test_a_stiffness_sweep_runs_on_the_series_spring(model):
    problem = SweepProblem("series", stiffness_N_m=StiffnessGrid(start=400.0, stop=1600.0,
                                                                 points=3),
                           damping_ratios=(0.1,), duration_s=2.0)
    sweep = run_sweep(problem, model, workers=1)
    assert sweep.failures == 0, [p.message for p in sweep.points]
    heights = sweep.column("height_m")
    # each point's height is that design's own simulation (the swept spring, not the file's)
    for k, height in zip(sweep.column("spring.stiffness_N_m"), heights):
        alone = simulate(model.with_spring(float(k), 0.1), duration=2.0)
        assert height == pytest.approx(alone.steady_state_height_m, abs=1e-9)
    assert len(set(np.round(heights, 6))) == 3


@pytest.mark.slow
def test_a_codesign_of_the_series_spring(model):
    """The best series spring at 10 % damping: higher than the file's 771 N/m and than its
    bracket's ends, each height a stable orbit's."""
    problem = CodesignProblem(name="series spring", damping_ratios=(0.1,),
                              design=(DesignVariable(path="spring.stiffness_N_m", min=300.0,
                                                     max=3000.0, tolerance=10.0),),
                              bracket_points=5)
    design = design_for_ratio(problem, model, 0.1)
    assert design.status == "optimal", design
    best_k = design.design["spring.stiffness_N_m"]
    assert 300.0 < best_k < 3000.0
    for k in (300.0, 771.0, 3000.0):
        orbit = periodic_orbit(model.with_spring(k, 0.1), gradient_fields=())
        assert design.height_m >= orbit.apex_height_m - 1e-6, k


def test_the_commands_run_on_its_model_file(tmp_path, capsys, write_yaml):
    """``simulate`` and ``sweep`` with ``--model models/series_elastic.yaml``: the tidy CSV
    has the leg's own columns and the manifest names the kind's file key."""
    out = tmp_path / "run"
    assert cli.main(["simulate", "--model", str(MODEL_FILE), "--duration", "0.8", "--no-plot",
                     "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["hops"] >= 1
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["inputs"]["model"]["hopper"] == "series_elastic:SERIES_ELASTIC"
    header = (out / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert {"q3_m", "q3_dot_m_s", "slider_height_m", "spring_force_N"} <= set(header)
    problem = write_yaml({"name": "series sweep", "stiffness_N_m": {"start": 600, "stop": 1200,
                                                                   "points": 2},
                          "damping_ratios": [0.1], "duration_s": 0.8})
    assert cli.main(["sweep", "--model", str(MODEL_FILE), "--problem", str(problem),
                     "--workers", "1", "--out", str(tmp_path / "sweep")]) == 0
    assert "series-elastic hopper" in capsys.readouterr().out


def test_the_retracted_stop_carries_the_torso_not_the_coil(model):
    """Why the series leg has no plan of an optimal hop yet (docs/design.md, "Optimal
    control"): over a steady hop (apex to apex, the torso's rate back to itself) the torso's
    momentum balance, ``<coil> + <stop> = m1 g`` (time averages [N]), closes, and the stop
    carries the weight: the coil's steady most, ``Kf Vmax / R``, is below ``m1 g``, so a plan
    with the stops only as bounds (the LEAP plan's) has no hop but the null one."""
    result = simulate(model, duration=4.0, integration=TIGHT, output_interval_s=1e-4)
    start, end = [e.time_s for e in result.events if e.kind == "apex"][-2:]
    hop = (result.time_s >= start) & (result.time_s <= end)
    t = result.time_s[hop]
    coil, stop = (np.trapezoid(result.signals[name][hop], t) / (end - start)
                  for name in ("coil_force_N", "stop_force_N"))
    weight = model.torso_mass_kg * model.gravity_m_s2
    rate = result.states[hop, result.state_names.index("q1_dot_m_s")]
    assert abs(rate[-1] - rate[0]) < 1e-4  # a steady hop
    assert coil + stop == pytest.approx(weight, rel=1e-2)  # measured 0.3 % (the sampling)
    assert (model.coil.force_constant_N_A * model.coil.max_voltage_V
            / model.coil.resistance_ohm) < weight
    assert stop > 0.95 * weight and abs(coil) < 0.05 * weight  # measured 11.65 and -0.46 N


def test_the_optimal_hop_refuses_a_kind_without_a_plan(tmp_path, capsys):
    """The series leg declares no plan of an optimal hop (its phases and their conditions):
    ``optimize`` on it is bad input, one line naming the model file and its ``hopper`` key (it
    once solved LEAP's equations with the series leg's values)."""
    status = cli.main(["optimize", "--model", str(MODEL_FILE), "--out", str(tmp_path / "o")])
    assert status == 2
    lines = [line for line in capsys.readouterr().err.strip().splitlines()
             if not line.startswith("leap-opt: using the CasADi engine")]
    assert len(lines) == 1 and "series_elastic.yaml" in lines[0] and "hopper" in lines[0]
    assert "the series-elastic hopper has no plan of an optimal hop" in lines[0]


def test_compare_controllers_refuses_the_optimal_ones_and_names_the_others(tmp_path, capsys):
    """The default comparison includes the optimal controllers: refused before any design
    runs, with the ``--controllers`` that would compare the rest."""
    status = cli.main(["compare-controllers", "--model", str(MODEL_FILE),
                       "--out", str(tmp_path / "c")])
    assert status == 2
    lines = [line for line in capsys.readouterr().err.strip().splitlines()
             if not line.startswith("leap-opt: using the CasADi engine")]
    assert len(lines) == 1 and "series_elastic.yaml: hopper:" in lines[0]
    assert lines[0].endswith(", which optimal-replay, sampled-optimal-replay, "
                             "optimal-tracking and sampled-optimal-tracking need; compare the "
                             "others with --controllers bang-bang,sampled-bang-bang,"
                             "servo-bang-bang,apex-regulator,sampled-apex-regulator")
    assert not (tmp_path / "c").exists()
