"""The hinge identified from a nutation mode (sim/analysis/identify.py), against an independent truth:
the exact eigenvectors of Eqs. 7-9 at a hinge off its design values, inverted back."""

from __future__ import annotations

import numpy as np
import pytest

from nutmon.sim.analysis import theory
from nutmon.sim.analysis.exact import exact_modes, state_matrix
from nutmon.sim.analysis.identify import (
    hinge_amplitude_from_rates,
    hinge_from_impedance,
    impedance_from_eigenvalue,
    impedance_from_mode,
)
from nutmon.sim.files.spacecraft_file import load_spacecraft


def _cases():
    rng = np.random.default_rng(34)
    for preset in ("galileo-like", "thin-boom"):
        craft = load_spacecraft(preset)
        for phase in craft.phases:
            K0 = craft.hinge.k_low if phase.spring == "low" else craft.hinge.k_high
            for _ in range(4):
                # a hinge off design: K 0.5-2x, b 0.3-3x (a leak, a cold dashpot, a stiffer spring)
                yield (
                    preset,
                    craft,
                    phase.spin_rate,
                    K0 * 2 ** rng.uniform(-1, 1),
                    craft.hinge.damping * 10 ** rng.uniform(-0.5, 0.5),
                )


CASES = list(_cases())


def _exact_mode(mp, K: float, b: float, spin: float, scale: complex) -> tuple[complex, np.ndarray]:
    """The oscillatory exact mode of Eqs. 7-9: its eigenvalue (the state matrix's, 1/s) and eigenvector
    times `scale` (any complex scale: a fit's amplitude is c v); skips where there is none."""
    modes = exact_modes(mp, K, b, spin)
    if not np.isfinite(modes.oscillatory_eigenvalue):
        pytest.skip("no oscillatory mode")
    w, V = np.linalg.eig(state_matrix(mp, K, b, spin))
    i = int(np.argmin(np.abs(w - complex(modes.oscillatory_eigenvalue))))
    return complex(w[i]), V[:, i] * scale


@pytest.mark.parametrize(
    ("preset", "craft", "spin", "K", "b"), CASES, ids=[f"{c[0]}-{i}" for i, c in enumerate(CASES)]
)
def test_the_exact_mode_inverted_gives_back_the_hinge(preset, craft, spin, K, b) -> None:
    mp = craft.mass_properties
    s, v = _exact_mode(mp, K, b, spin, 0.3 - 2.0j)
    for z in (impedance_from_eigenvalue(mp, spin, s), impedance_from_mode(mp, spin, s, v[0], v[1], v[2])):
        K_id, b_id = hinge_from_impedance(s, z)
        assert K_id == pytest.approx(K, rel=1e-6)
        assert b_id == pytest.approx(b, rel=1e-6)


@pytest.mark.parametrize(
    ("preset", "craft", "spin", "K", "b"), CASES, ids=[f"{c[0]}-{i}" for i, c in enumerate(CASES)]
)
def test_the_gyros_alone_give_the_hinges_motion_in_the_exact_mode(preset, craft, spin, K, b) -> None:
    """Eq. 9 from the rates' amplitudes gives the exact eigenvector's hinge component (telemetry without
    a hinge channel); Eq. 46 gives the body-fixed torque's wobble hinge angle of Eq. 6's exact solution."""
    mp = craft.mass_properties
    s, v = _exact_mode(mp, K, b, spin, 1.7 + 0.4j)
    got = hinge_amplitude_from_rates(mp, spin, s, v[0], v[1], K, b)
    assert abs(got - v[2]) <= 1e-9 * abs(v[2])
    _, w_yw, beta_w = theory.wobble_dc(mp, K, spin, Tx=0.013, Ty=-0.02)
    assert theory.wobble_hinge_angle(mp, spin, float(w_yw), K) == pytest.approx(float(beta_w), rel=1e-12)


def test_a_mode_in_which_the_hinge_does_not_move_or_does_not_oscillate_identifies_nothing() -> None:
    mp = load_spacecraft("galileo-like").mass_properties
    assert np.isnan(impedance_from_mode(mp, 0.3, -0.01 + 0.2j, 1e-3, 1e-3, 0.0))
    K, b = hinge_from_impedance(-0.01 + 0.0j, 100.0 + 0.0j)
    assert np.isnan(K) and np.isnan(b)


def test_it_broadcasts_over_many_modes_at_once() -> None:
    craft = load_spacecraft("galileo-like")
    mp = craft.mass_properties
    Ks = np.array([50.0, 90.0, 180.0])
    modes = exact_modes(mp, Ks, craft.hinge.damping, 0.33)
    K_id, b_id = hinge_from_impedance(
        modes.oscillatory_eigenvalue, impedance_from_eigenvalue(mp, 0.33, modes.oscillatory_eigenvalue)
    )
    np.testing.assert_allclose(K_id, Ks, rtol=1e-6)
    np.testing.assert_allclose(b_id, craft.hinge.damping, rtol=1e-6)


# --- the monitor's identification on the nonlinear simulation of a hinge off its design values -------


def _monitored_off_design(scenario: str, k_factor: float, b_factor: float, noise: float = 0.0):
    """The estimates and events of a run whose true hinge is K k_factor x, b b_factor x the design the
    monitor is told (no stiction: Coulomb friction is not the linear dashpot), the true (K, b) and the
    spacecraft."""
    import dataclasses
    import math

    import msgspec

    from nutmon.schemas.codec import to_builtins
    from nutmon.service.monitor import Monitor
    from nutmon.sim.dynamics.messages import config_message, telemetry_messages
    from nutmon.sim.dynamics.runner import Simulation
    from nutmon.sim.files.scenario import load_scenario

    design = load_scenario(scenario)
    sensors = msgspec.structs.replace(
        design.sensors, gyro_noise_density=noise / math.sqrt(design.sensors.rate_hz), hinge_noise=2.0 * noise
    )
    craft = design.spacecraft
    hinge = msgspec.structs.replace(craft.hinge, stiction_torque=0.0)
    design = dataclasses.replace(design, spacecraft=dataclasses.replace(craft, hinge=hinge), sensors=sensors)
    true_hinge = msgspec.structs.replace(
        hinge, k_low=hinge.k_low * k_factor, k_high=hinge.k_high * k_factor, damping=hinge.damping * b_factor
    )
    truth = dataclasses.replace(design, spacecraft=dataclasses.replace(craft, hinge=true_hinge))
    sim = Simulation(truth)
    monitor = Monitor()
    monitor.configure(config_message(Simulation(design), 0, "start"))
    estimates, events = [], []
    while not sim.done:
        for msg in telemetry_messages(design.craft_id, sim.advance(500)):
            out = monitor.telemetry(msg)
            estimates += [to_builtins(m) for _, m in out.estimates]
            events += [to_builtins(m) for _, m in out.events]
    spring = estimates[-1]["spring"]
    return estimates, events, true_hinge.spring(spring), true_hinge.damping, design.spacecraft


def _inside(x: float, interval) -> bool:
    lo, hi = interval
    return lo is not None and hi is not None and lo <= x <= hi


@pytest.mark.parametrize(
    ("k_factor", "b_factor", "noise", "raised"),
    [(1.0, 0.4, 0.0, {"DAMPER_DEGRADED"}), (1.6, 1.0, 1e-5, {"SPRING_MISMATCH"}), (1.0, 1.0, 1e-4, set())],
    ids=["damping-40pct", "spring-1.6x-noise-1e-5", "nominal-noise-1e-4"],
)
def test_the_monitor_identifies_a_hinge_off_design_and_the_margin_it_gives(
    k_factor, b_factor, noise, raised
) -> None:
    from nutmon.sim.analysis import theory

    estimates, events, K, b, craft = _monitored_off_design("galileo_low_spin", k_factor, b_factor, noise)
    # the damper's events when and only when the hinge is off its design (the margin stays well above
    # its warning here: 0.68-0.73)
    health = {"DAMPER_DEGRADED", "SPRING_MISMATCH", "MEASURED_MARGIN_LOW"}
    assert {e["name"] for e in events if e["state"] == "raised" and e["name"] in health} == raised
    last = estimates[-1]
    block = last["identified"]
    assert block["state"] == "identified", block["reason"]
    assert block["k"] == pytest.approx(K, rel=0.02) and _inside(K, block["k_95"])
    assert block["b"] == pytest.approx(b, rel=0.02) and _inside(b, block["b_95"])
    true_margin = float(theory.stability_margin(craft.mass_properties, K, last["spin_rate"], craft.j0))
    assert block["margin"] == pytest.approx(true_margin, abs=0.01) and _inside(
        true_margin, block["margin_95"]
    )
    # every identified estimate of the run holds the truth (the intervals are honest all along)
    held = [e["identified"] for e in estimates if e["identified"]["state"] == "identified"]
    assert held and all(_inside(K, i["k_95"]) and _inside(b, i["b_95"]) for i in held)
    # the what-ifs: the identified hinge now is the exact analysis at the true hinge
    now = next(w for w in block["what_if"] if w["case"] == "now")
    from nutmon.sim.analysis.exact import exact_modes

    assert now["tau_exact"] == pytest.approx(
        float(exact_modes(craft.mass_properties, K, b, now["spin_rate"]).tau), rel=0.02
    )
    assert {w["case"] for w in block["what_if"]} == {"now", "other_spring"} | {
        f"phase:{p.name}" for p in craft.phases
    }


def test_a_stalled_damper_gives_the_stiction_torque_and_a_locked_one_nothing() -> None:
    import dataclasses

    from nutmon.sim.files.scenario import Event, load_scenario
    from support import monitor_offline, without_stiction

    scenario = load_scenario("stiction")
    estimates, _ = monitor_offline(scenario)
    stalled = [e["identified"] for e in estimates if e["state"] == "stalled"]
    assert stalled and all(i["state"] == "not_identifiable" and i["k"] is None for i in stalled)
    final = stalled[-1]
    T = scenario.spacecraft.hinge.stiction_torque
    assert final["stiction_torque"] == pytest.approx(T, rel=0.05) and _inside(T, final["stiction_torque_95"])
    assert all(e["identified"]["stiction_torque"] is None for e in estimates if e["state"] != "stalled")
    # a locked damper has no spring or dashpot to identify
    locked = without_stiction(load_scenario("galileo_low_spin"))
    locked = dataclasses.replace(locked, events=(Event(0.0, "lockout", locked=True),))
    estimates, _ = monitor_offline(locked)
    blocks = [e["identified"] for e in estimates if e["locked"]]
    assert blocks and all(b["state"] == "not_identifiable" and "locked" in b["reason"] for b in blocks)


# --- the simulator breaks the hinge (hinge_fault events): the physics only ----------------------------


def test_a_hinge_fault_changes_the_physics_and_not_what_the_spacecraft_reports() -> None:
    import dataclasses

    from nutmon.sim.dynamics.messages import config_message
    from nutmon.sim.dynamics.runner import Simulation
    from nutmon.sim.files.scenario import Event, load_scenario
    from support import without_stiction

    base = without_stiction(load_scenario("galileo_low_spin"))
    leak = dataclasses.replace(base, events=(Event(0.0, "hinge_fault", damping=733.0),))
    sims = {name: Simulation(sc) for name, sc in (("design", base), ("leak", leak))}
    blocks = {name: sim.advance(6000) for name, sim in sims.items()}
    # the configuration is the design's in both; the motion differs (half the dashpot: a slower decay)
    assert config_message(sims["leak"], 0, "start").b == config_message(sims["design"], 0, "start").b
    energy = {name: b.energy[-1] - b.energy[0] for name, b in blocks.items()}
    assert abs(energy["leak"]) < abs(energy["design"])

    stuck = load_scenario("stuck_spring")
    sim = Simulation(stuck)
    sim.advance(3001)  # past the low-spring command at 300 s
    assert sim.spring == "low" and stuck.spacecraft.hinge.k_low == sim.K  # commanded, acked, reported
    assert sim.hinge.setting == "high" and stuck.spacecraft.hinge.k_high == sim.hinge.K  # the physics
    assert config_message(sim, 1, "spring").spring == "low"


def test_a_stiffer_spring_than_its_setting_is_said_and_the_margin_measured() -> None:
    from nutmon.sim.analysis import theory
    from nutmon.sim.files.scenario import load_scenario
    from support import monitor_offline

    scenario = load_scenario("stiff_spring")
    estimates, events = monitor_offline(scenario)
    raised = {e["name"] for e in events if e["state"] == "raised"}
    assert "SPRING_MISMATCH" in raised and "DAMPER_DEGRADED" not in raised
    block = estimates[-1]["identified"]
    K = 144.0  # the fault's
    assert block["k"] == pytest.approx(K, rel=0.01) and _inside(K, block["k_95"])
    mp, spin = scenario.spacecraft.mass_properties, estimates[-1]["spin_rate"]
    margin = float(theory.stability_margin(mp, K, spin, scenario.spacecraft.j0))
    assert _inside(margin, block["margin_95"])
    assert not _inside(estimates[-1]["predicted"]["stability_margin"], block["margin_95"])


def test_the_report_shows_the_identified_hinge_against_its_design() -> None:
    """`nutmon report`: a panel of K and b over their design values (stiff_spring: K 1.6x, b 1x), and the
    last identification in the summary and its JSON."""
    from pathlib import Path

    import matplotlib.pyplot as plt
    import numpy as np

    from nutmon.service.monitor import MonitorSettings
    from nutmon.service.recording.offline import monitor_recording
    from nutmon.service.view.report import draw_figure, gather

    recording = Path(__file__).resolve().parents[1] / "recordings" / "stiff_spring.mcap"
    (run,) = gather(msg for _, msg in monitor_recording(recording, MonitorSettings())).values()
    fig = draw_figure(run)
    (panel,) = [ax for ax in fig.axes if ax.get_title().startswith("damper health")]
    lines = {str(ln.get_label()).split()[0]: np.asarray(ln.get_ydata(), float) for ln in panel.get_lines()}
    assert lines["K"][np.isfinite(lines["K"])][-1] == pytest.approx(1.6, rel=0.01)
    assert lines["b"][np.isfinite(lines["b"])][-1] == pytest.approx(1.0, rel=0.01)
    plt.close(fig)
    doc = run.summary_document()
    assert doc["identified"]["state"] == "identified" and doc["identified"]["k"] == pytest.approx(
        144.0, rel=0.01
    )
    assert any(label.startswith("hinge K identified") for label, _ in run.summary())


def test_a_spring_that_acked_its_command_and_stayed_is_said_to_be_the_other_setting() -> None:
    """stuck_spring: the low spring commanded and acked at 300 s, the spring stuck on high. The hinge
    moves far less than the low spring's forced response, but without stiction that is not a stall: the
    fit goes on, K reads as the high setting's, SPRING_MISMATCH says so."""
    from nutmon.sim.files.scenario import load_scenario
    from support import monitor_offline

    scenario = load_scenario("stuck_spring")
    estimates, events = monitor_offline(scenario)
    raised = [e for e in events if e["state"] == "raised"]
    assert not [e for e in raised if e["name"] == "DAMPER_STALLED"]
    (mismatch,) = [e for e in raised if e["name"] == "SPRING_MISMATCH"]
    assert mismatch["t"] > 300.0 and "reads as the other setting" in mismatch["text"]
    high = scenario.spacecraft.hinge.k_high
    assert _inside(high, estimates[-1]["identified"]["k_95"]) and estimates[-1]["spring"] == "low"


def test_basilisks_measured_nutation_inverted_gives_its_hinge() -> None:
    """An independent simulator's truth: Basilisk's fitted tau and lambda of the three reference cases
    (../shared/reference, a hub with a HingedRigidBodyStateEffector), inverted through the characteristic
    equation, give back the K and b it was run with: K within 1 % and b within 3 % (measured: K -0.8 %,
    -0.1 %, +0.5 %; b +2.7 % on the small boom, whose table gives tau to 4 digits, +1.6 %, +0.5 %).
    Basilisk's tau and lambda differ from the linear model's by 1e-4 to 3e-4; the inversion maps that to
    these per cents, which is why the monitor carries eps^2 of lambda in its covariance."""
    from support import REFERENCE_CASES, case_mass_properties

    for case in REFERENCE_CASES:
        mp = case_mass_properties(case)
        s = complex(-1.0 / case["basilisk"]["tau"], case["basilisk"]["lambda"])
        K, b = hinge_from_impedance(s, impedance_from_eigenvalue(mp, case["Omega"], s))
        assert float(K) == pytest.approx(case["K"], rel=0.01), case["name"]
        assert float(b) == pytest.approx(case["b"], rel=0.03), case["name"]


def test_a_damper_that_leaks_mid_run_is_said_to_be_degraded_within_three_time_constants() -> None:
    """damper_leak: b0 halved at 600 s, the configuration the design's. The whole window still averages
    the two hinges; its newest third identifies the leaked one apart, and DAMPER_DEGRADED follows within
    3 tau (the leaked hinge's) of the leak, with the truth inside the interval; nothing before it."""
    from nutmon.sim.analysis.exact import exact_modes
    from nutmon.sim.files.scenario import load_scenario
    from support import monitor_offline

    scenario = load_scenario("damper_leak")
    estimates, events = monitor_offline(scenario)
    (leak,) = [e for e in scenario.events if e.kind == "hinge_fault"]
    tau = float(
        exact_modes(
            scenario.spacecraft.mass_properties,
            scenario.spacecraft.hinge.k_low,
            leak.damping,
            scenario.initial.spin_rate,
        ).tau
    )
    (raised,) = [e for e in events if e["name"] == "DAMPER_DEGRADED" and e["state"] == "raised"]
    assert leak.t < raised["t"] < leak.t + 3.0 * tau
    assert _inside(leak.damping, (raised["values"]["b_lo"], raised["values"]["b_hi"]))
    before = [
        e["identified"] for e in estimates if e["t"] < leak.t and e["identified"]["state"] == "identified"
    ]
    design = scenario.spacecraft.hinge.damping
    assert before and all(_inside(design, i["b_95"]) for i in before)


def test_the_fit_follows_the_identified_hinges_modes_only_once_the_data_exclude_the_design() -> None:
    """hinge_moved: the identified (K, b) once the design is outside the 95 % intervals and off by more
    than the share; identified_modes: that hinge's other (boom) modes, not the design's."""
    from nutmon.schemas.messages import Identified
    from nutmon.schemas.types import IdentificationState
    from nutmon.service.monitor.damper import hinge_moved
    from nutmon.service.monitor.fit_window import identified_modes, make_baseline
    from nutmon.service.monitor.settings import MonitorSettings

    def ident(k: float, k_95: tuple[float, float], b: float, b_95: tuple[float, float], state=None):
        none = (None, None)
        return Identified(
            state or IdentificationState.IDENTIFIED, "", k, k_95, b, b_95, None, none, None, none, None, none,
            None, [],
        )  # fmt: skip

    design = (100.0, 1000.0)
    assert hinge_moved(ident(70.0, (69.0, 71.0), 1000.0, (990.0, 1010.0)), design, 0.05) == (70.0, 1000.0)
    assert hinge_moved(ident(70.0, (60.0, 101.0), 1000.0, (990.0, 1010.0)), design, 0.05) is None  # holds it
    assert hinge_moved(ident(97.0, (96.5, 97.5), 1000.0, (990.0, 1010.0)), design, 0.05) is None  # 3 %: close
    converging = ident(70.0, (69.0, 71.0), 1000.0, (990.0, 1010.0), IdentificationState.CONVERGING)
    assert hinge_moved(converging, design, 0.05) is None

    craft, settings = load_spacecraft("galileo-like"), MonitorSettings()
    spin, K = craft.phases[0].spin_rate, craft.hinge.k_low
    base = make_baseline(craft, K, False, spin, settings)
    soft = identified_modes(craft.mass_properties, base, 0.7 * K, craft.hinge.damping, settings)
    exact = exact_modes(craft.mass_properties, 0.7 * K, craft.hinge.damping, spin).eigenvalues
    assert soft is not None and len(soft) == len(base.other_modes)
    for z in soft:  # the soft hinge's own modes, and not the design's
        assert np.min(np.abs(np.asarray(exact) - z)) < 1e-9 * abs(z)
        assert np.min(np.abs(np.asarray(base.other_modes) - z)) > 1e-3 * abs(z)
