"""Scenario files (every validation path), the shipped scenarios, and the deterministic run."""

from __future__ import annotations

import copy
import dataclasses
import math
import tomllib
from importlib import resources
from pathlib import Path

import msgspec
import numpy as np
import pytest

from nutmon.sim.analysis import theory
from nutmon.sim.dynamics import nonlinear as dyn
from nutmon.sim.dynamics.runner import Simulation
from nutmon.sim.files.scenario import (
    Event,
    ScenarioFileError,
    load_scenario,
    scenario_from_dict,
    shipped_scenarios,
)
from support import IDENTITY_REL

SHIPPED = {
    "galileo_low_spin",
    "galileo_high_spin",
    "spring_switch",
    "stiction",
    "thruster_step",
    "axial_burn",
    "unstable_appendage",
    "noisy_sensors",
    "stiff_spring",
    "stuck_spring",
    "damper_leak",
}
BASE = tomllib.loads(resources.files("nutmon.sim.scenarios").joinpath("thruster_step.toml").read_text())


def doc() -> dict:
    return copy.deepcopy(BASE)


def problems(d: dict) -> list[str]:
    with pytest.raises(ScenarioFileError) as info:
        scenario_from_dict(d)
    return info.value.problems


def test_shipped_scenarios_cover_what_the_paper_analyses() -> None:
    assert set(shipped_scenarios()) == SHIPPED
    for name in SHIPPED:
        sc = load_scenario(name)
        assert sc.description and sc.duration > 0


def test_b0_damping_override_is_eq32() -> None:
    sc = load_scenario("galileo_low_spin")
    mp, K, Om = sc.spacecraft.mass_properties, sc.spacecraft.hinge.k_low, sc.initial.spin_rate
    assert sc.spacecraft.hinge.damping == pytest.approx(
        float(theory.damping_b0(mp, K, Om, theory.lambda_improved(mp, K, Om))), rel=IDENTITY_REL
    )


def test_initial_nutation_angle_sets_the_transverse_rates() -> None:
    sc = load_scenario("galileo_low_spin")
    sim = Simulation(sc)
    block = sim.advance(1)
    assert math.degrees(block.nutation_angle[0]) == pytest.approx(1.0, rel=2e-2)  # rigid-body definition


@pytest.mark.parametrize(
    ("mutate", "expected"),
    [
        (lambda d: d["scenario"].pop("duration"), "scenario.duration: required field missing"),
        (
            lambda d: d["scenario"].update(model="quantum"),
            'scenario.model: must be "nonlinear" or "linear", got \'quantum\'',
        ),
        (lambda d: d["scenario"].update(seed=-1), "scenario.seed: must be a non-negative integer"),
        (lambda d: d["scenario"].update(phase="cruise"), "scenario.phase: no phase named 'cruise'"),
        (lambda d: d["scenario"].update(spacecraft="nowhere-craft"), "scenario.spacecraft:"),
        (lambda d: d["scenario"].update(name=""), "scenario.name: must be a non-empty string"),
        (lambda d: d["scenario"].update(colour="red"), "scenario.colour: unknown field"),
        (lambda d: d["events"][0].update(type="explosion"), "events[0].type: must be one of"),
        (lambda d: d["events"][0].update(t=5000.0), "events[0].t: is after the end of the run"),
        (lambda d: d["events"][0].update(torque=[1.0]), "events[0].torque: must be a list of 3 numbers"),
        (
            lambda d: d["events"].append({"t": 1.0, "type": "burn", "acceleration": 0.1}),
            "events[1].duration: required field missing",
        ),
        (
            lambda d: d["events"].append({"t": 1.0, "type": "spring", "setting": "mid"}),
            "events[1].setting: must be",
        ),
        (
            lambda d: d["events"].append({"t": 1.0, "type": "lockout", "locked": "yes"}),
            "events[1].locked: must be true or false",
        ),
        (
            lambda d: d["events"].append(
                {"t": 1.0, "type": "spin", "torque_z": 1.0, "setting": "low", "duration": 1}
            ),
            "events[1].setting: unknown field",
        ),
        (
            lambda d: d.update(initial={"nutation_angle_deg": 75.0}),
            "initial.nutation_angle_deg: must be below 60",
        ),
        (
            lambda d: d.update(initial={"nutation_angle_deg": 1.0, "transverse_rates": [0.0, 0.0]}),
            "initial.transverse_rates: give either",
        ),
        (lambda d: d.update(initial={"spring": "medium"}), 'initial.spring: must be "low" or "high"'),
        (lambda d: d["sensors"].update(rate_hz=0), "sensors.rate_hz: must be positive"),
        (
            lambda d: d["sensors"].update(truth_rate_hz=100.0),
            "sensors.truth_rate_hz: must not exceed rate_hz",
        ),
        (lambda d: d["sensors"].update(gyro_bias=[0, 0]), "sensors.gyro_bias: must be a list of 3 numbers"),
        (lambda d: d["sensors"].update(hinge_noise=-1), "sensors.hinge_noise: must be at least 0"),
        (lambda d: d["hinge"].update(damping="lots"), "hinge.damping: must be a number"),
        (lambda d: d["hinge"].update(k_high=1.0), "hinge.k_high: must be at least k_low"),
        (lambda d: d.update(events={"t": 1}), "events: must be an array of tables"),
    ],
)
def test_bad_scenarios_name_the_field(mutate, expected: str) -> None:
    d = doc()
    mutate(d)
    found = problems(d)
    assert any(p.startswith(expected) for p in found), found


def test_scenario_file_paths(tmp_path: Path) -> None:
    with pytest.raises(ScenarioFileError, match="does not exist"):
        load_scenario(tmp_path / "none.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[scenario\n")
    with pytest.raises(ScenarioFileError, match="TOML syntax"):
        load_scenario(bad)
    craft = tmp_path / "craft.toml"
    craft.write_text(resources.files("nutmon.sim.scenarios").joinpath("big_boom.toml").read_text())
    own = tmp_path / "own.toml"
    own.write_text('[scenario]\nname = "x"\nspacecraft = "craft.toml"\nphase = "low-spin"\nduration = 10.0\n')
    assert load_scenario(own).spacecraft.id == "big-boom"  # a relative spacecraft path is beside the file


def _short(name: str, duration: float = 60.0, **sensors) -> Simulation:
    sc = load_scenario(name)
    sc = dataclasses.replace(sc, duration=duration, sensors=msgspec.structs.replace(sc.sensors, **sensors))
    return Simulation(sc)


def test_run_is_reproducible_bit_for_bit_however_it_is_chunked() -> None:
    whole = _short("noisy_sensors").advance(10**6)
    sim = _short("noisy_sensors")
    parts = [sim.advance(n) for n in (1, 7, 100, 3, 10**6)]
    for field in ("rates_meas", "beta_meas", "rates", "beta", "energy", "quaternion"):
        joined = np.concatenate([getattr(p, field) for p in parts])
        assert np.array_equal(joined, getattr(whole, field)), field
    again = _short("noisy_sensors").advance(10**6)
    assert np.array_equal(again.rates_meas, whole.rates_meas)
    other_seed = Simulation(dataclasses.replace(_short("noisy_sensors").scenario, seed=99))
    assert not np.array_equal(other_seed.advance(10**6).rates_meas, whole.rates_meas)


def test_sensor_noise_bias_and_quantisation() -> None:
    block = _short("noisy_sensors", duration=300.0).advance(10**6)
    spec = _short("noisy_sensors").scenario.sensors
    err = block.rates_meas - block.rates
    np.testing.assert_allclose(
        np.mean(err, axis=0), spec.gyro_bias, atol=4 * spec.gyro_sigma / np.sqrt(len(err)) + 1e-6
    )
    assert np.std(err[:, 0]) == pytest.approx(spec.gyro_sigma, rel=0.05)
    counts = block.rates_meas / spec.gyro_quantization
    assert np.allclose(counts, np.round(counts), atol=1e-6)
    hinge_counts = block.beta_meas / spec.hinge_quantization
    assert np.allclose(hinge_counts, np.round(hinge_counts), atol=1e-6)


def test_samples_are_on_the_message_clock() -> None:
    sim = _short("galileo_low_spin", duration=10.0)
    block = sim.advance(10**6)
    assert len(block) == 100 and block.seq[0] == 1 and block.seq[-1] == 100
    np.testing.assert_allclose(block.t, block.seq * 0.1)
    assert np.count_nonzero(block.truth) == 10  # 1 Hz truth
    assert sim.done and len(sim.advance(5)) == 0


def test_spring_event_and_command_take_effect_between_samples() -> None:
    sim = _short("spring_switch", duration=400.0)
    block = sim.advance(10**6)
    switch = np.argmax(~block.spring_high)
    assert block.t[switch] == pytest.approx(300.0 + 0.1)  # the first sample integrated on the low spring
    assert np.all(block.spring_high[:switch]) and not np.any(block.spring_high[switch:])
    assert sim.command_spring("high") == (True, "spring set to high (K = 15000 N m/rad)", True)
    assert sim.command_spring("medium")[0] is False
    assert sim.command_lockout("yes")[0] is False  # type: ignore[arg-type]


def test_lockout_is_an_impact_that_keeps_the_angular_momentum() -> None:
    sim = _short("galileo_low_spin", duration=100.0)
    sim.advance(200)
    h_before = dyn.angular_momentum_body(sim.params, sim.x)
    assert sim.x[8] != 0.0
    assert sim.command_lockout(True)[0]
    np.testing.assert_allclose(dyn.angular_momentum_body(sim.params, sim.x), h_before, rtol=1e-12)
    block = sim.advance(100)
    assert np.all(block.beta_rate == 0.0) and np.all(block.locked) and np.ptp(block.beta) == 0.0
    assert np.all(block.hinge_mode == dyn.LOCKED)
    sim.command_lockout(False)
    assert np.ptp(sim.advance(200).beta) > 0


def test_linear_model_run_matches_the_nonlinear_run_at_small_amplitude() -> None:
    sc = _short("thruster_step", duration=300.0).scenario
    craft = sc.spacecraft  # the linear model has no stiction: compare without it
    sc = dataclasses.replace(
        sc,
        spacecraft=dataclasses.replace(
            craft, hinge=msgspec.structs.replace(craft.hinge, stiction_torque=0.0)
        ),
    )
    nonlinear = Simulation(sc).advance(10**6)
    linear = Simulation(dataclasses.replace(sc, model="linear")).advance(10**6)
    scale = np.max(np.abs(nonlinear.rates[:, :2]))
    assert np.max(np.abs(linear.rates[:, :2] - nonlinear.rates[:, :2])) < 2e-3 * scale
    assert np.max(np.abs(linear.beta - nonlinear.beta)) < 5e-3 * np.max(np.abs(nonlinear.beta))  # 2nd order
    assert np.all(np.isnan(linear.quaternion))


def test_unstable_appendage_diverges_statically() -> None:
    block = _short("unstable_appendage", duration=300.0).advance(10**6)
    beta = np.abs(block.beta)
    assert beta[-1] > 20 * beta[len(beta) // 10] > 0
    # a static divergence: beta drifts one way, it does not oscillate with growing amplitude
    late = block.beta[len(block.beta) // 2 :]
    assert np.all(np.sign(late) == np.sign(late[-1]))


def test_spin_torque_event_changes_the_spin_rate_in_both_models() -> None:
    base = _short("galileo_low_spin", duration=60.0)
    sc = dataclasses.replace(base.scenario, events=(Event(t=10.0, kind="spin", duration=20.0, torque_z=5.0),))
    mp = sc.spacecraft.mass_properties
    expected = 5.0 * 20.0 / mp.C  # rad/s: T_z dt / C
    for model in ("nonlinear", "linear"):
        block = Simulation(dataclasses.replace(sc, model=model)).advance(10**6)
        gain = block.rates[-1, 2] - block.rates[0, 2]
        assert gain == pytest.approx(expected, rel=0.02), model


def test_wobble_split_leaves_a_nutation_that_obeys_eqs_7_to_9() -> None:
    from nutmon.sim.dynamics.linear import LinearStepper, wobble_split

    craft = load_scenario("galileo_low_spin").spacecraft
    mp, K, b, Om = (
        craft.mass_properties,
        craft.hinge.k_low,
        1466.0,
        load_scenario("galileo_low_spin").initial.spin_rate,
    )
    T = np.array([0.4, -0.2, 1.5])
    x0 = np.array([0.003, -0.001, 0.002, 0.0])
    forced = LinearStepper.build(mp, K, b, Om, 0.1).run(x0, T, 500)
    _, nut0 = wobble_split(mp, K, Om, x0, T)
    _, nutation = wobble_split(mp, K, Om, forced, T)
    free = LinearStepper.build(mp, K, b, Om, 0.1).run(nut0, np.zeros(3), 500)  # Eqs. 7-9: no forcing
    np.testing.assert_allclose(nutation, free, atol=1e-12)
