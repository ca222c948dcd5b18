"""The transition rules as data (leap_opt.transitions): the hopper's table resolved, the
bang-bang law as data against eq (6), bad rules refused when the solver is built, and a
declared reset applied alike by the Python rules and the C driver's."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import require_compiled_engine

import leap_opt.transitions as transitions
from leap_opt import Integration, load_model
from leap_opt.controllers import COMPRESS, EXTEND, OFF, BangBang, bang_bang_branch
import leap_opt.dynamics as dynamics
from leap_opt.dynamics import LEAP_RULES, MODE_NAMES, PHYSICAL_NAMES, HopperDynamics, State, \
    model_shape
from leap_opt.engines import ENGINE_CLASSES
from leap_opt.engines.compiled import generate_model
from leap_opt.servo import SampledLoop
from leap_opt.simulation import start_state
from leap_opt.system import DescriptionError
from leap_opt.transitions import ENGINE_EVENTS, GuardRule, RuleError

SHAPE = model_shape(load_model())


def _resolved(controller_class: type = BangBang) -> transitions.Transitions:
    controller = object.__new__(controller_class)
    return transitions.Transitions(SHAPE.system(controller.parameters_size), controller)


@pytest.fixture
def declared(monkeypatch):
    """Declare the hopper with other rules and resets for one test: ``declared(rules,
    resets)`` (the hybrid systems built before and after it are the shipped ones)."""
    def declare(rules, resets=None):
        monkeypatch.setattr(dynamics, "LEAP_RULES", rules)
        if resets is not None:
            monkeypatch.setattr(dynamics, "LEAP_RESETS", resets)
        dynamics._system.cache_clear()
    yield declare
    dynamics._system.cache_clear()


def test_the_hoppers_rules_resolve_to_its_mode_flags_and_event_codes():
    """Each contact's guard toggles its own flag of ``MODE_NAMES`` (rows counted from the
    parameter layout of leap_opt.dynamics), the ground arms the apex when it releases, the apex
    disarms it and records the foot height; the law's guards are the law's."""
    tr = _resolved()
    mode0 = len(PHYSICAL_NAMES) + SHAPE.profile_nodes
    row = {name: mode0 + i for i, name in enumerate(MODE_NAMES)}
    assert tr.guard_names == ("ground", "max_stop", "min_stop", "flight_threshold",
                              "stroke_reversal", "apex")
    assert tr.guard_rule == [0, 1, 2, transitions.LAW_GUARD, transitions.LAW_GUARD, 3]
    assert tr.flags == [row["ground_contact"], row["max_stop_contact"], row["min_stop_contact"],
                        None]
    assert [tr.event_kinds[k] for k in tr.on] == ["touchdown", "max_stop_contact",
                                                  "min_stop_contact", "apex"]
    assert [tr.event_kinds[k] for k in tr.off[:3]] == ["lift-off", "max_stop_release",
                                                       "min_stop_release"]
    # the rules' kinds, then what the engines record themselves
    assert tr.event_kinds[-len(ENGINE_EVENTS):] == ENGINE_EVENTS
    assert tr.event_kinds[tr.law_event] == "voltage_switch"
    assert tr.links[0] == ((row["apex_armed"], 0.0, 1.0),)
    assert tr.links[3] == ((row["apex_armed"], 0.0, 0.0),)
    assert tr.law_branch == mode0 + len(MODE_NAMES) + 1 and tr.law_drives == row["voltage_V"]
    x = np.arange(11.0)
    assert tr.value(3, x, lambda: np.zeros(tr.values_fn.size1_in(1))) == x[0] - x[1]
    assert np.isnan(tr.value(0, x, lambda: np.zeros(tr.values_fn.size1_in(1))))
    assert _resolved(SampledLoop).guard_rule == [0, 1, 2, 3]  # no law, no guards of its own


@pytest.mark.parametrize("q2_m", [0.02, 0.07])
@pytest.mark.parametrize("rate_m_s", [-0.3, 0.0, 0.4])
def test_the_bang_bang_law_as_data_is_eq_6(q2_m, rate_m_s):
    """The law's table gives eq (6)'s branch (:func:`bang_bang_branch`, written out apart) on
    each side of the threshold, and the reversal swaps compression and extension."""
    model = load_model()
    x = np.array([q2_m, rate_m_s])  # what the law reads: the stroke and its rate
    assert BangBang.reads == ("q2_m", "q2_dot_m_s")
    law = BangBang()
    expected = bang_bang_branch(model, q2_m, rate_m_s)
    below = q2_m < model.controller.flight_threshold_m
    if below:  # the threshold crossed downwards, from flight
        assert law.after_event(0, x, OFF) == expected
    else:
        assert law.after_event(0, x, COMPRESS) == law.after_event(0, x, EXTEND) == OFF
    assert law.after_event(1, x, COMPRESS) == EXTEND and law.after_event(1, x, EXTEND) == COMPRESS
    assert law.after_event(1, x, OFF) == OFF


def test_the_generated_tables_hold_the_dimensions_and_the_law():
    """The header the driver is built with gives the dimensions (the IDAS seed rows are the
    rates' of q1 and q2 in the explicit form) and the law; a controller without one has none."""
    source, header = generate_model(SHAPE, BangBang)
    tr = _resolved()
    for line in ("#define LEAP_NS 5", "#define LEAP_NE 11", "#define LEAP_NZ 2",
                 "#define LEAP_N_RULES 4", "#define LEAP_N_SWITCHES 5",
                 f"#define LEAP_LAW_BRANCH {tr.law_branch}"):
        assert line + "\n" in header
    assert f"const int leap_z_seed[] = {{{State.Q1_DOT}, {State.Q2_DOT}}};" in source
    assert "const int leap_guard_rule[] = {0, 1, 2, -2, -2, 3};" in source
    _, header = generate_model(SHAPE, SampledLoop)
    assert "#define LEAP_LAW_BRANCH -1\n" in header and "#define LEAP_N_SWITCHES 0\n" in header


@pytest.mark.parametrize("rule, item", [
    (GuardRule("knee", "touchdown"), "rule 'knee': no guard 'knee'"),
    (GuardRule("ground", "touchdown", "knee_contact"), "rule 'ground': no mode flag "
                                                        "'knee_contact'"),
    (GuardRule("ground", "touchdown", "k"), "rule 'ground': no mode flag 'k'"),
    (GuardRule("apex", "apex", value="knee_angle"), "rule 'apex': no signal 'knee_angle'"),
    (GuardRule("apex", "apex", reset="impact"), "rule 'apex': no reset 'impact'"),
    (GuardRule("apex", "peak"), "rules: 0 rules record an 'apex'"),
    (GuardRule("ground", "touchdown", "ground_contact"), "rule 'ground': a rule has an off kind"),
    (GuardRule("apex", "apex", links=(("armed", 0.0, 0.0),)), "rule 'apex': no mode flag "
                                                                "'armed'"),
])
def test_a_rule_naming_an_unknown_item_fails_when_the_solver_is_built(declared, rule, item):
    """One message naming the system, the rule and the item, a ``ValueError`` and a
    ``DescriptionError`` (``RuleError``), raised by the solver's construction (the CasADi
    engine's: the rules are resolved before any build)."""
    # in place of the rule of the same guard (of the apex's, for a guard the hopper lacks)
    guard = rule.guard if rule.guard in {r.guard for r in LEAP_RULES} else "apex"
    declared(tuple(rule if r.guard == guard else r for r in LEAP_RULES))
    settings = Integration(engine="casadi", rtol=1e-4, atol=1e-5)
    with pytest.raises(RuleError) as caught:
        ENGINE_CLASSES["casadi"](settings, SHAPE, BangBang)
    assert str(caught.value).startswith("LEAP hopper: " + item)
    assert "\n" not in str(caught.value)
    assert isinstance(caught.value, ValueError) and isinstance(caught.value, DescriptionError)


@pytest.mark.parametrize("rules, message", [
    (LEAP_RULES[:3], "guard 'apex': has no rule"),
    (LEAP_RULES + LEAP_RULES[:1], "rule 'ground': is the guard's second rule"),
])
def test_every_guard_has_one_rule(declared, rules, message):
    """Every guard of the system says what its crossing does, once."""
    declared(rules)
    with pytest.raises(RuleError, match="^LEAP hopper: " + message):
        ENGINE_CLASSES["casadi"](Integration(engine="casadi", rtol=1e-4, atol=1e-5), SHAPE,
                                 BangBang)


def test_a_law_naming_an_unknown_guard_or_row_fails():
    bad_guard = dataclasses.replace(BangBang.law, guards=("flight_threshold", "knee"))
    bad_row = dataclasses.replace(BangBang.law, switches=(dataclasses.replace(
        BangBang.law.switches[0], row="knee_rate"),))
    for law, item in ((bad_guard, "the law: no controller guard 'knee'"),
                      (bad_row, "the law: no state row 'knee_rate'")):
        controller = type("Bad", (BangBang,), {"law": law})
        with pytest.raises(RuleError, match=item):
            _resolved(controller)


#: A reset for the test: at each apex the torso is raised by 5 mm, its rates unchanged.
RAISE_M = 0.005


def _raised(dyn: HopperDynamics):
    return dyn.x + RAISE_M * np.eye(dyn.x.shape[0])[:, State.Q1]


def test_a_declared_reset_is_applied_alike_in_python_and_in_c(declared):
    """A reset declared on the apex's rule (the torso raised by 5 mm): on both engines the
    recorded state right after each apex is the crossing's state raised by exactly 5 mm, and
    the two engines' events agree (kinds exactly, times to 1e-6 s over 1.5 s at rtol 1e-8: the
    engines' agreement without a reset, test_engines.py)."""
    require_compiled_engine()
    apex = dataclasses.replace(LEAP_RULES[3], reset="raise")
    declared(LEAP_RULES[:3] + (apex,), {"raise": _raised})
    model, controller = load_model(), BangBang()
    runs = []
    for engine in ("compiled", "casadi"):
        solver = ENGINE_CLASSES[engine](Integration(engine=engine, rtol=1e-8, atol=1e-10),
                                        SHAPE, BangBang)
        start = solver.initial_state(model, controller, start_state(model))
        run = solver.run(model, controller, start, 1.5)
        ends = [s for s in run.segments if s.fired and solver.guard_names[s.fired[0]] == "apex"]
        assert len(ends) >= 2, engine
        for s in ends:
            assert s.after.x[State.Q1] - s.x1[State.Q1] == pytest.approx(RAISE_M, abs=1e-15)
            assert np.array_equal(s.after.x[1:], s.x1[1:])
        runs.append(run)
    compiled, casadi = runs
    assert [e.kind for e in compiled.events] == [e.kind for e in casadi.events]
    times = np.array([[a.time_s, b.time_s] for a, b in zip(compiled.events, casadi.events)])
    assert np.abs(times[:, 0] - times[:, 1]).max() <= 1e-6
