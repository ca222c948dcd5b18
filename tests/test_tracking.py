"""Tracking an optimal hop (``leap_opt.control.tracking``): the linearisation against finite
differences, the Riccati recursion against python-control's ``dlqr``, the tracker on its own
model against the open-loop replay, and a mismatch it corrects."""

from __future__ import annotations

import control
import numpy as np
import pytest

from leap_opt import Integration, load_model, simulate
from leap_opt.hoppers.leap.dynamics import physical_parameters
from leap_opt.hoppers.leap.model import with_fields
from leap_opt.optimal import optimal_hop, phase_interval
from leap_opt.status import Status
from leap_opt.control.tracking import (design_profile_tracker, finite_horizon_lqr,
                                       stance_linearisation)


@pytest.fixture(scope="module")
def model():
    return load_model()


@pytest.fixture(scope="module")
def hop(model):
    return optimal_hop(model, replay_hops=0)


def from_apex(model, hop, **fields):
    """``model`` (with ``fields`` changed) starting at the optimal hop's apex."""
    return with_fields(model, {"initial.torso_height_m": model.stroke.max_m + hop.height_m,
                               **fields})


def test_linearisation_matches_finite_differences(model, hop):
    a, b = stance_linearisation(model, hop)
    stance = next(p for p in hop.phases if p.name == "stance")
    step = phase_interval(model, "stance", "rosenbrock", hop.solver["substeps"])
    p = physical_parameters(model)
    # small steps: the last interval ends near the extended stop, where Kf(q2) is clamped
    scales = np.array([1e-7, 1e-7, 1e-6, 1e-6, 1e-5])
    # (not at touchdown: there the penetration is zero, at the ground law's kink)
    for k in (5, 40, stance.durations_s.size - 1):
        x0 = np.concatenate([stance.nodes[:, k], [0.0, 0.0]])
        v, h = stance.voltages_V[k], stance.durations_s[k]

        def end(x, volts, h=h):
            return np.asarray(step(x, volts, h, p)).ravel()[:5]

        for j, d in enumerate(scales):
            dx = np.zeros(7)
            dx[j] = d
            column = (end(x0 + dx, v) - end(x0 - dx, v)) / (2 * d)
            np.testing.assert_allclose(a[k][:, j], column, rtol=1e-5, atol=1e-6)
        # a 1-mV step: with 0.1 mV the difference quotient of the stroke rate was off by
        # 1.7e-5 at one node (the map is piecewise smooth: Kf(q2) and the contact law have
        # kinks), with 1 mV and 10 mV it agreed with the exact value to 1e-6 at every node
        np.testing.assert_allclose(b[k], (end(x0, v + 1e-3) - end(x0, v - 1e-3)) / 2e-3,
                                   rtol=1e-5, atol=1e-9)


def test_riccati_recursion_converges_to_dlqr():
    rng = np.random.default_rng(3)
    a = np.eye(3) + 0.1 * rng.normal(size=(3, 3))
    b = rng.normal(size=3)
    q, r = np.diag([1.0, 2.0, 0.5]), 0.3
    gains = finite_horizon_lqr(np.repeat(a[None], 3000, axis=0), np.repeat(b[None], 3000, axis=0),
                               q, r, np.zeros((3, 3)))
    stationary, _, _ = control.dlqr(a, b[:, None], q, [[r]])
    np.testing.assert_allclose(gains[0], np.ravel(stationary), rtol=1e-8)
    assert not np.allclose(gains[-1], gains[0])  # the horizon's end is felt


def test_on_its_own_model_the_tracker_plays_the_profile(model, hop):
    tracker = design_profile_tracker(model, hop)
    start = from_apex(model, hop)
    precise = Integration(rtol=1e-6, atol=1e-8)
    tracked = simulate(start, tracker, duration=3.0, integration=precise)
    replayed = simulate(start, hop.controller(), duration=3.0, integration=precise)
    assert tracked.hops >= 8
    np.testing.assert_allclose(tracked.apex_heights_m, replayed.apex_heights_m[:tracked.hops],
                               rtol=2e-3)
    assert tracked.steady_state_height_m == pytest.approx(hop.height_m, rel=2e-3)


def test_tracker_holds_the_height_nearer_than_the_open_loop_with_a_stronger_coil(model, hop):
    tracker = design_profile_tracker(model, hop)
    stronger = from_apex(model, hop, **{"coil.force_constant_N_A":
                                        1.2 * model.coil.force_constant_N_A})
    tracked = simulate(stronger, tracker, duration=4.0).steady_state_height_m
    open_loop = simulate(stronger, hop.controller(), duration=4.0).steady_state_height_m
    assert abs(tracked - hop.height_m) < 0.25 * abs(open_loop - hop.height_m)


def test_a_failed_hop_cannot_be_tracked(model, hop):
    import dataclasses
    with pytest.raises(ValueError, match="nothing to track"):
        design_profile_tracker(model, dataclasses.replace(hop, status=Status.INFEASIBLE))
