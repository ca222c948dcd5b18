"""Model files: the shipped ones load, every bad input is named by file and field."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from leap_opt import InputError, load_model, model_from_dict
from conftest import MODELS


def test_shipped_models_load_and_match_table1():
    bell = load_model()
    flat = load_model(MODELS / "leap_table1_constant_kf.yaml")
    for m in (bell, flat):
        assert (m.torso_mass_kg, m.foot_mass_kg, m.coil.max_voltage_V) == (1.145, 0.313, 22.2)
        assert m.stroke.max_m == m.spring.rest_length_m == 0.0635
        assert m.initial.torso_height_m - m.initial.stroke_m == pytest.approx(0.1)
    assert flat.coil.force_constant_profile == (1.0,) * 10
    profile = np.array(bell.coil.force_constant_profile)
    assert len(profile) == 10 and profile.max() == 1.0
    assert profile[0] < profile[4] and profile[-1] < profile[5]  # bell shaped, maximal mid-stroke
    # b = ratio * 2 sqrt(k m1)
    assert bell.damping_N_s_m == pytest.approx(0.1 * 2 * np.sqrt(771 * 1.145))


def test_round_trip_through_the_file_schema():
    m = load_model()
    assert model_from_dict(m.to_dict()) == m


def _error(path, overrides=()) -> str:
    with pytest.raises(InputError) as info:
        load_model(path, overrides)
    return str(info.value)


@pytest.mark.parametrize("edit, expected", [
    (lambda d: d["spring"].update(stiffness_N_m=-3), "spring.stiffness_N_m: must be > 0, got -3"),
    (lambda d: d.update(torso_mass_kg=-1.0), "torso_mass_kg: must be > 0, got -1"),
    (lambda d: d.update(foot_mass_kg="heavy"), "foot_mass_kg: must be a number, got 'heavy'"),
    (lambda d: d["spring"].update(stiffnes_N_m=3),
     "spring.stiffnes_N_m: unknown field; did you mean 'stiffness_N_m'?"),
    (lambda d: d.update(gravity=9.81), "gravity: unknown field; did you mean 'gravity_m_s2'?"),
    (lambda d: d["controller"].update(flight_threshold_m=0.07),
     "controller.flight_threshold_m: must lie inside the stroke"),
    (lambda d: d["initial"].update(torso_height_m=0.05), "initial.torso_height_m: puts the foot"),
    (lambda d: d["initial"].update(stroke_m=0.1), "initial.stroke_m: must lie within the stroke"),
    (lambda d: d["coil"].update(force_constant_profile=[1.0]),
     "coil.force_constant_profile: must have at least 2 entries"),
    (lambda d: d["coil"].update(force_constant_profile=[1.0, -0.5]),
     "coil.force_constant_profile[1]: must be > 0, got -0.5"),
    (lambda d: d["spring"].update(damping_N_s_m=2.0),
     "spring.damping_ratio: give exactly one of damping_ratio and damping_N_s_m"),
    (lambda d: d["spring"].pop("damping_ratio"),
     "spring.damping_ratio: give exactly one of damping_ratio and damping_N_s_m"),
    (lambda d: d.pop("ground"), "ground: missing required field"),
    (lambda d: d["stroke"].update(max_m=-1.0), "stroke.max_m: must be > min_m"),
])
def test_bad_model_values_name_file_and_field(table1, write_yaml, edit, expected):
    data = copy.deepcopy(table1)
    edit(data)
    path = write_yaml(data, "x.yaml")
    assert _error(path) .startswith(f"{path}: {expected}")


def test_missing_file_and_bad_yaml(tmp_path, write_yaml):
    missing = tmp_path / "nope.yaml"
    assert _error(missing) == f"{missing}: no such file"
    broken = write_yaml("name: [unclosed\n", "broken.yaml")
    assert _error(broken).startswith(f"{broken}: invalid YAML at line")
    scalar = write_yaml("42\n", "scalar.yaml")
    assert _error(scalar) == f"{scalar}: must be a mapping of fields at the top level"


@pytest.mark.parametrize("override, expected", [
    ("spring.stiffnes_N_m=600", "--set: spring.stiffnes_N_m: unknown field; did you mean "
                                "'stiffness_N_m'?"),
    ("spring.stiffness_N_m=-3", "--set: spring.stiffness_N_m: must be > 0, got -3"),
    ("spring.stiffness_N_m.x=1", "--set: spring.stiffness_N_m.x: is not a field"),
    ("coil.max_voltage_V=abc", "--set: coil.max_voltage_V: must be a number, got 'abc'"),
    ("controller.flight_threshold_m=0.09", "--set: controller.flight_threshold_m: must lie inside"),
    ("spring.stiffness_N_m", "--set: spring.stiffness_N_m: expected PATH=VALUE"),
])
def test_bad_overrides_name_set_and_field(override, expected):
    assert _error(None, [override]).startswith(expected)


def test_overrides_apply_and_damping_alternatives_replace_each_other():
    m = load_model(None, ["spring.stiffness_N_m=600", "spring.damping_N_s_m=3",
                          "coil.back_emf_V_s_m=4.5"])
    assert m.spring.stiffness_N_m == 600 and m.spring.damping_ratio is None
    assert m.damping_N_s_m == 3 and m.coil.back_emf_V_s_m == 4.5
    back = load_model(None, ["spring.damping_N_s_m=3", "spring.damping_ratio=0.05"])
    assert back.spring.damping_N_s_m is None and back.spring.damping_ratio == 0.05
