"""Every validation path of the spacecraft TOML loader: bad input names the field and the rule."""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path

import pytest

from nutmon.sim.files.spacecraft_file import (
    SpacecraftFileError,
    load_spacecraft,
    parse_spacecraft_toml,
    preset_text,
    spacecraft_from_dict,
)
from nutmon.sim.model.spacecraft import RPM

PRESET = tomllib.loads(preset_text("galileo-like"))


def doc() -> dict:
    return copy.deepcopy(PRESET)


def problems(d: dict) -> list[str]:
    with pytest.raises(SpacecraftFileError) as info:
        spacecraft_from_dict(d)
    return info.value.problems


def one_problem(d: dict) -> str:
    found = problems(d)
    assert len(found) == 1, found
    return found[0]


def test_preset_loads_with_its_values() -> None:
    craft = load_spacecraft("galileo-like")
    assert craft.id == "galileo-like"
    assert "NOTIONAL" in preset_text("galileo-like") and "ASSUMED" in preset_text("galileo-like")
    assert [p.name for p in craft.phases] == ["science", "orbit-insertion"]
    assert craft.phases[0].spin_rate == pytest.approx(3.15 * RPM)
    assert craft.phases[1].spin_rate == pytest.approx(10.5 * RPM)
    assert craft.phases[1].requirements.max_wobble_amplification == 1.1
    assert craft.phases[1].requirements.max_residual_nutation == pytest.approx(
        math.radians(0.05)
    )  # inherited
    assert craft.phases[1].loads.axial_acceleration == 0.2
    assert craft.damping_phase.name == "science"
    assert craft.warnings == ()
    assert craft.body1.R1[1] == -1.6 and craft.body2.R2[1] == 6.5


@pytest.mark.parametrize(
    ("table", "key"),
    [
        ("body1", "mass"),
        ("body1", "inertia"),
        ("body1", "hinge_position"),
        ("body2", "mass"),
        ("body2", "inertia"),
        ("body2", "cm_from_hinge"),
        ("hinge", "k_low"),
        ("hinge", "k_high"),
        ("hinge", "damping"),
        ("hinge", "stiction_torque"),
        ("requirements", "max_wobble_amplification"),
        ("requirements", "max_time_constant"),
        ("requirements", "max_residual_nutation_deg"),
    ],
)
def test_missing_field(table: str, key: str) -> None:
    d = doc()
    del d[table][key]
    assert one_problem(d) == f"{table}.{key}: required field missing"


@pytest.mark.parametrize("table", ["body1", "body2", "hinge", "requirements", "spacecraft"])
def test_missing_table(table: str) -> None:
    d = doc()
    del d[table]
    assert f"{table}: required table missing" in problems(d)


@pytest.mark.parametrize("table", ["body1", "body2", "hinge"])
def test_empty_table_reports_each_missing_field(table: str) -> None:
    d = doc()
    expected = len(d[table])
    d[table] = {}
    found = problems(d)
    assert len(found) == expected and all(p.startswith(f"{table}.") for p in found), found


def test_missing_phase_fields_and_phases() -> None:
    d = doc()
    del d["phases"][0]["spin_rate_rpm"]
    assert one_problem(d) == "phases[0].spin_rate_rpm: required field missing"
    d = doc()
    del d["phases"]
    assert one_problem(d).startswith("phases: required")
    d = doc()
    d["phases"] = []
    assert one_problem(d).startswith("phases: must be a non-empty array")


@pytest.mark.parametrize("table", ["body1", "body2"])
def test_negative_or_zero_mass(table: str) -> None:
    d = doc()
    d[table]["mass"] = -5.0
    assert one_problem(d) == f"{table}.mass: must be positive, got -5"
    d[table]["mass"] = 0
    assert one_problem(d) == f"{table}.mass: must be positive, got 0"


@pytest.mark.parametrize(
    ("inertia", "message"),
    [
        ([100.0, -1.0, 100.0], "must be positive semi-definite"),
        ([[100.0, 80.0, 0.0], [80.0, 50.0, 0.0], [0.0, 0.0, 120.0]], "must be positive semi-definite"),
        ([[100.0, 1.0, 0.0], [2.0, 50.0, 0.0], [0.0, 0.0, 120.0]], "must be symmetric"),
        ([10.0, 10.0, 100.0], "triangle inequality"),
        ([1.0, 2.0], "must be 3 numbers or a 3x3 table"),
        ("heavy", "must be 3 numbers or a 3x3 table"),
        ([1.0, float("nan"), 2.0], "3x3 table of finite numbers"),
    ],
)
def test_bad_inertia(inertia, message: str) -> None:
    d = doc()
    d["body1"]["inertia"] = inertia
    found = one_problem(d)
    assert found.startswith("body1.inertia: ") and message in found


def test_hinge_point_must_give_R1x_zero_D5() -> None:
    d = doc()
    d["body1"]["hinge_position"] = [0.3, 1.6, 0.0]
    assert one_problem(d).endswith("[D5]") and one_problem(d).startswith("body1.hinge_position: x must be 0")


def test_appendage_cm_restrictions_R2_R3() -> None:
    d = doc()
    d["body2"]["cm_from_hinge"] = [0.1, 6.5, 0.0]
    assert one_problem(d).endswith("[R2: R2x = 0]")
    d = doc()
    d["body2"]["cm_from_hinge"] = [0.0, 6.5, 0.2]
    assert one_problem(d).endswith("[R3: R2z = 0]")
    d = doc()
    d["body2"]["cm_from_hinge"] = [0.0, 0.0, 0.0]
    assert "y must be non-zero" in one_problem(d)


def test_appendage_inertia_restrictions_R1_R4_D1() -> None:
    d = doc()
    d["body2"]["inertia"] = [[250.0, 0.0, 3.0], [0.0, 10.0, 0.0], [3.0, 0.0, 250.0]]
    assert one_problem(d).endswith("[R4: I2xz = 0]")
    d = doc()
    d["body2"]["inertia"] = [[250.0, 0.2, 0.0], [0.2, 0.5, 0.0], [0.0, 0.0, 250.0]]
    assert one_problem(d).endswith("[D1, R1]") and "principal axis" in one_problem(d)
    d = doc()
    d["body2"]["inertia"] = [250.0, 300.0, 250.0]
    assert one_problem(d).endswith("[D1, R1]") and "smallest moment" in one_problem(d)


def test_spin_axis_must_be_the_max_inertia_axis_D3() -> None:
    d = doc()
    d["body1"]["inertia"] = [4000.0, 9000.0, 5200.0]
    found = one_problem(d)
    assert found.startswith("body1.inertia: the spin axis Z must be the composite maximum-inertia axis")
    assert found.endswith("[D3]")
    d = doc()  # max axis tilted off Z by products of inertia (Z still the largest diagonal)
    d["body1"]["inertia"] = [[4000.0, 0.0, 0.0], [0.0, 3500.0, 400.0], [0.0, 400.0, 5200.0]]
    assert one_problem(d).endswith("[D3]")


def test_R7_large_product_of_inertia_is_a_warning_not_an_error() -> None:
    d = doc()
    d["body1"]["inertia"] = [[4000.0, 150.0, 0.0], [150.0, 3500.0, 0.0], [0.0, 0.0, 5200.0]]
    craft = spacecraft_from_dict(d)
    assert len(craft.warnings) == 1 and craft.warnings[0].startswith("R7: composite I_xy = 150")
    assert craft.mass_properties.Ixy == 150.0


def test_hinge_values() -> None:
    d = doc()
    d["hinge"]["k_high"] = 10.0
    assert one_problem(d) == "hinge.k_high: must be at least k_low (10 < 90)"
    d = doc()
    d["hinge"]["damping"] = -1
    assert one_problem(d) == "hinge.damping: must be at least 0, got -1"
    d = doc()
    d["hinge"]["stiction_torque"] = "small"
    assert one_problem(d) == "hinge.stiction_torque: must be a number, got 'small'"
    d = doc()
    d["hinge"]["k_low"] = True
    assert one_problem(d) == "hinge.k_low: must be a number, got True"
    d = doc()
    d["j0"] = -3.0
    assert one_problem(d) == "j0: must be at least 0, got -3"


def test_requirements_values() -> None:
    d = doc()
    d["requirements"]["max_wobble_amplification"] = 0.9
    assert one_problem(d) == "requirements.max_wobble_amplification: must be greater than 1, got 0.9"
    d = doc()
    d["phases"][1]["requirements"]["max_time_constant"] = 0
    assert one_problem(d) == "phases[1].requirements.max_time_constant: must be positive, got 0"


def test_phase_values() -> None:
    d = doc()
    d["phases"][0]["spring"] = "medium"
    assert one_problem(d) == 'phases[0].spring: must be "low" or "high", got \'medium\''
    d = doc()
    d["phases"][1]["name"] = "science"
    assert one_problem(d) == "phases[1].name: duplicate phase name 'science'"
    d = doc()
    d["phases"][1]["optimize_damping"] = True
    assert one_problem(d) == "phases: optimize_damping may be true for one phase only"
    d = doc()
    d["phases"][0]["optimize_damping"] = "yes"
    assert one_problem(d) == "phases[0].optimize_damping: must be true or false, got 'yes'"
    d = doc()
    d["phases"][0]["spin_rate_rpm"] = -3
    assert one_problem(d) == "phases[0].spin_rate_rpm: must be positive, got -3"
    d = doc()
    d["phases"][1]["loads"]["transverse_torque"] = [1.0]
    assert one_problem(d).startswith("phases[1].loads.transverse_torque: must be a list of 2 numbers")
    d = doc()
    d["phases"][0]["name"] = ""
    assert one_problem(d) == "phases[0].name: must be a non-empty string, got ''"


def test_spacecraft_id() -> None:
    d = doc()
    d["spacecraft"]["id"] = "has space"
    assert one_problem(d).startswith("spacecraft.id: must be a non-empty string of letters")
    d = doc()
    d["spacecraft"] = {}
    assert one_problem(d).startswith("spacecraft.id: must be a non-empty string")


def test_unknown_fields_are_rejected_with_a_hint_for_misplaced_top_level_keys() -> None:
    d = doc()
    d["body1"]["masss"] = 3.0
    assert one_problem(d).startswith("body1.masss: unknown field (allowed: hinge_position, inertia, mass)")
    d = doc()
    d["hinge"]["j0"] = d.pop("j0")
    assert one_problem(d).endswith("(top-level keys must come before the first [table])")
    d = doc()
    d["extra"] = 1
    assert one_problem(d).startswith("extra: unknown field")


def test_all_problems_are_reported_at_once() -> None:
    d = doc()
    d["body1"]["mass"] = -1
    d["body2"]["cm_from_hinge"] = [0.0, 6.5, 1.0]
    del d["hinge"]["damping"]
    assert len(problems(d)) == 3


def test_toml_syntax_error_and_files(tmp_path: Path) -> None:
    with pytest.raises(SpacecraftFileError, match=r"\(TOML syntax\)"):
        parse_spacecraft_toml("[body1\nmass = 3")
    with pytest.raises(SpacecraftFileError, match="does not exist"):
        load_spacecraft(tmp_path / "nope.toml")
    with pytest.raises(SpacecraftFileError, match="does not exist"):
        load_spacecraft("galileo-unlike")
    bad = tmp_path / "bin.toml"
    bad.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(SpacecraftFileError, match="cannot read"):
        load_spacecraft(bad)
    good = tmp_path / "g.toml"
    good.write_text(preset_text("galileo-like"))
    assert load_spacecraft(good) == load_spacecraft("galileo-like")


def test_error_message_names_source_and_lists_problems() -> None:
    d = doc()
    d["body1"]["mass"] = -1
    with pytest.raises(SpacecraftFileError) as info:
        spacecraft_from_dict(d, "my.toml")
    assert str(info.value).startswith("my.toml: 1 problem(s):\n  body1.mass: must be positive")
