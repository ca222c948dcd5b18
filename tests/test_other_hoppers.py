"""Hoppers other than the LEAP leg run through the library unchanged: a kicked bouncing ball
(tests/bouncing_ball.py, a rigid impact: a non-identity reset) simulated on both engines
against its closed form, its energy books closed, its periodic orbit and Floquet multiplier
against the analytic ones; its model files name its kind."""

from __future__ import annotations

import math

import numpy as np
import pytest
from bouncing_ball import BALL, BouncingBall

from leap_opt import InputError, Integration, Lift, load_model, simulate
from leap_opt.control.controllers import Passive
from leap_opt.core.hopper import file_key, hopper_of
from leap_opt.hoppers.leap.model import with_fields
from leap_opt.analysis.orbit import periodic_orbit

TIGHT = dict(rtol=1e-10, atol=1e-12)


def closed_form_apexes(ball: BouncingBall, hops: int) -> tuple[np.ndarray, np.ndarray]:
    """The first ``hops`` apex times [s] and heights [m] from the drop."""
    g, times, heights = ball.gravity_m_s2, [], []
    t, h = 0.0, ball.drop_height_m
    for _ in range(hops):
        fall = math.sqrt(2 * h / g)
        h = ball.next_apex_m(h)
        t += fall + math.sqrt(2 * h / g)
        times.append(t)
        heights.append(h)
    return np.array(times), np.array(heights)


def test_a_registered_kind_is_found_by_its_models_class():
    assert hopper_of(BouncingBall()) is BALL
    with pytest.raises(TypeError, match="float is no kind of hopper"):
        hopper_of(1.0)


@pytest.mark.parametrize("method", ["cvodes", "idas"])
def test_the_ball_hops_as_its_closed_form_on_both_engines(engine, method):
    """CVODES, and IDAS on the flow as a DAE without algebraic variables (the ball declares
    no algebraic form)."""
    ball = BouncingBall()
    result = simulate(ball, Passive(), duration=3.0,
                      integration=Integration(engine=engine, method=method, **TIGHT))
    kinds = [e.kind for e in result.events]
    assert kinds[:4] == ["touchdown", "apex", "touchdown", "apex"]
    times, heights = closed_form_apexes(ball, result.apex_heights_m.size)
    assert result.apex_heights_m.size >= 5
    np.testing.assert_allclose(result.apex_heights_m, heights, rtol=1e-8)
    np.testing.assert_allclose(result.apex_times_s, times, rtol=0, atol=1e-8)
    # the hops approach the steady one
    assert abs(result.apex_heights_m[-1] - ball.steady_apex_m) < \
        abs(result.apex_heights_m[0] - ball.steady_apex_m)
    # the impacts' work, booked by the reset, closes the books
    audit = result.energy
    assert audit.sources == ("impact_work_J",) and audit.impact_work_J > 0.5
    assert abs(audit.residual_J) <= 1e-6 * audit.impact_work_J
    assert result.state_names == ("height_m", "speed_m_s")


def test_a_lift_raises_the_ball_and_books_its_work(engine):
    """A lift at the first apex after 0.3 s: the ball falls from the lift's height, and the
    work is the weight times the rise."""
    ball = BouncingBall()
    lift = Lift(0.3, 0.2)
    result = simulate(ball, Passive(), duration=1.0, lift=lift,
                      integration=Integration(engine=engine, **TIGHT))
    lifted = next(i for i, e in enumerate(result.events) if e.kind == "lift")
    before = result.events[lifted - 1]
    assert before.kind == "apex" and before.time_s >= 0.3
    weight = ball.mass_kg * ball.gravity_m_s2
    assert result.energy.lift_work_J == pytest.approx(weight * (0.2 - before.value), rel=1e-12)
    following = [e for e in result.events[lifted:] if e.kind == "apex"][0]
    assert following.value == pytest.approx(ball.next_apex_m(0.2), rel=1e-8)
    assert abs(result.energy.residual_J) <= 1e-6 * result.energy.impact_work_J


def test_the_balls_periodic_orbit_and_multiplier_are_the_analytic_ones(engine):
    """The orbit's apex, period and Floquet multiplier against the closed form: the reset's
    Jacobian enters the general saltation matrix (with the identity reset's rule the
    multiplier would be 1, not e)."""
    ball = BouncingBall()
    orbit = periodic_orbit(ball, Passive(), gradient_fields=(), tol=1e-10,
                           integration=Integration(engine=engine, method="cvodes", **TIGHT))
    assert orbit.stable, orbit.message
    assert orbit.apex_height_m == pytest.approx(ball.steady_apex_m, rel=1e-6)
    assert orbit.period_s == pytest.approx(2 * ball.steady_speed_m_s / ball.gravity_m_s2,
                                           rel=1e-6)
    assert orbit.floquet_multipliers.shape == (1,)
    assert abs(orbit.floquet_multipliers[0]) == pytest.approx(ball.restitution, rel=1e-6)


def test_a_model_file_names_its_kind_and_keeps_it(tmp_path):
    """``hopper: module:NAME`` makes a model file load as that kind (the module found beside
    the file); its copies (``with_fields``) and its dictionary keep the kind."""
    (tmp_path / "my_ball.py").write_text("from bouncing_ball import BALL\n")
    path = tmp_path / "ball.yaml"
    path.write_text("hopper: my_ball:BALL\nname: my ball\nrestitution: 0.6\n")
    ball = load_model(path)
    assert type(ball) is BouncingBall and ball.restitution == 0.6
    assert file_key(ball) == "my_ball:BALL"
    softer = with_fields(ball, {"restitution": 0.5})
    assert type(softer) is BouncingBall and softer.restitution == 0.5
    assert hopper_of(softer) is BALL


@pytest.mark.parametrize("key, message", [
    ("BALL", "'BALL' must be module:NAME"),
    ("no_such_module:BALL", "cannot import 'no_such_module'"),
    ("bouncing_ball:BouncingBall", "bouncing_ball:BouncingBall is not a kind of hopper"),
    ("bouncing_ball:BALLS", "the module 'bouncing_ball' ("),
])
def test_a_wrong_kind_is_one_line_naming_the_file_and_the_key(tmp_path, key, message):
    path = tmp_path / "ball.yaml"
    path.write_text(f"hopper: {key}\n")
    with pytest.raises(InputError) as raised:
        load_model(path)
    assert raised.value.field == "hopper" and message in str(raised.value)
    assert str(path) in str(raised.value) and "\n" not in str(raised.value)


def test_a_misspelt_kind_key_is_offered_the_right_one(tmp_path):
    path = tmp_path / "ball.yaml"
    path.write_text("hoper: bouncing_ball:BALL\nname: my ball\n")
    with pytest.raises(InputError, match="hoper: unknown field; did you mean 'hopper'"):
        load_model(path)
