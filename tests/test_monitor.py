"""The monitor on simulated data with known exact tau, the events each scenario must (and must not)
raise, and bad input handled without a crash."""

from __future__ import annotations

import dataclasses
import math

import msgspec
import pytest

from nutmon.schemas import codec
from nutmon.service.monitor import Monitor, MonitorSettings, check_telemetry
from nutmon.sim.analysis import theory
from nutmon.sim.analysis.exact import exact_modes
from nutmon.sim.dynamics.messages import config_message
from nutmon.sim.dynamics.runner import Simulation
from nutmon.sim.files.scenario import load_scenario
from support import contract_validator, monitor_offline, without_stiction

# Tolerances, per quantity (the truth is the exact linear analysis of Eqs. 7-9 or the nonlinear simulation)
TAU_NOISE_FREE_REL = 0.01  # converged tau vs exact, noise-free telemetry, by 3 tau
LAMBDA_REL = 0.01  # fitted nutation frequency vs exact
NUTATION_ANGLE_REL = 0.01  # the monitor's half-cone angle vs the simulated truth's over a cycle
TAU_SIGMA_REL_MAX = 0.05  # a noisy run's reported relative 1-sigma of tau at 2-4 tau
GROWTH_TIME_REL = (
    0.1  # divergence e-folding time from the real-mode fit of the wobble drift vs the exact root
)
WOBBLE_REL = 0.02  # measured wobble (beta_w, w_yw) vs Eqs. 46-48, and zeta from it vs Eq. 40
RESIDUAL_TRUTH_REL = 0.02  # stalled nutation angle vs the simulation's largest Z-to-H angle
SPIN_MEASURED_REL = 1e-6  # a prediction at the measured spin rate vs at the scenario's
SWITCH_TIME_S = 0.11  # s: the spring switch is seen within a sample (10 Hz) of its commanded time


def _at(estimates: list[dict], t: float) -> dict:
    return min(estimates, key=lambda e: abs(e["t"] - t))


def _names(events: list[dict], state: str | None = None) -> list[str]:
    return [e["name"] for e in events if state is None or e["state"] == state]


@pytest.fixture(scope="module")
def low_spin():
    sc = without_stiction(load_scenario("galileo_low_spin"))
    return sc, *monitor_offline(sc)


def test_noise_free_tau_within_one_percent_of_exact_by_three_tau(low_spin) -> None:
    sc, estimates, events = low_spin
    mp, K, b = sc.spacecraft.mass_properties, sc.spacecraft.hinge.k_low, sc.spacecraft.hinge.damping
    tau_exact = float(exact_modes(mp, K, b, sc.initial.spin_rate).tau)
    e = _at(estimates, 3 * tau_exact)
    assert e["state"] == "converged"
    assert e["tau"] == pytest.approx(tau_exact, rel=TAU_NOISE_FREE_REL)
    mp, K, b = sc.spacecraft.mass_properties, sc.spacecraft.hinge.k_low, sc.spacecraft.hinge.damping
    assert e["nutation_frequency"] == pytest.approx(
        exact_modes(mp, K, b, sc.initial.spin_rate).frequency, rel=LAMBDA_REL
    )
    assert not {"TAU_INCONSISTENT", "NUTATION_GROWING", "WOBBLE_DIVERGING", "DAMPER_STALLED"} & set(
        _names(events)
    )


def test_estimates_and_events_follow_the_contract(low_spin) -> None:
    _, estimates, events = low_spin
    for doc in estimates[::50] + estimates[-3:]:
        contract_validator("estimate").validate(doc)
        codec.encode(doc)  # strict JSON: no NaN or Infinity
    for doc in events:
        contract_validator("event").validate(doc)
    assert [e["seq"] for e in estimates] == list(range(len(estimates)))
    assert estimates[0]["state"] == "not_enough_data"


def test_nutation_angle_is_the_half_cone_angle_of_the_truth() -> None:
    """On the high spring at science spin the nutation hardly decays: the truth's largest body-Z-to-H
    angle over a cycle is the cone's semi-major half-angle, which the estimate must equal."""
    sc = dataclasses.replace(without_stiction(load_scenario("spring_switch")), duration=250.0, events=())
    estimates, _ = monitor_offline(sc)
    block = Simulation(sc).advance(10**6)
    e = estimates[-1]
    period = 2 * math.pi / e["nutation_frequency"]
    truth_max = max(block.nutation_angle[block.t > block.t[-1] - period])
    assert e["nutation_angle"] == pytest.approx(truth_max, rel=NUTATION_ANGLE_REL)


def test_noisy_sensors_exact_tau_inside_the_reported_interval() -> None:
    sc = load_scenario("noisy_sensors")
    estimates, events = monitor_offline(sc)
    tau_exact = estimates[-1]["predicted"]["tau_exact"]
    for t in (2 * tau_exact, 3 * tau_exact, 4 * tau_exact):
        e = _at(estimates, t)
        lo, hi = e["tau_95"]
        assert lo <= tau_exact <= (hi if hi is not None else math.inf), (t, e["tau"], e["tau_95"])
        assert e["tau_sigma"] / e["tau"] < TAU_SIGMA_REL_MAX
    assert "TAU_INCONSISTENT" not in _names(events)


def test_unstable_appendage_raises_divergence_within_a_few_cycles() -> None:
    sc = load_scenario("unstable_appendage")
    _, events = monitor_offline(sc)
    h = sc.spacecraft.hinge
    exact = exact_modes(
        sc.spacecraft.mass_properties, h.spring(sc.initial.spring), h.damping, sc.initial.spin_rate
    )
    period = 2 * math.pi / float(exact.oscillatory_eigenvalue.imag)  # the oscillation the gyros see
    raised = {e["name"]: e for e in events if e["state"] == "raised"}
    assert raised["STABILITY_MARGIN_GONE"]["t"] < 5.0
    assert raised["WOBBLE_DIVERGING"]["t"] < 2 * period
    growth = raised["WOBBLE_DIVERGING"]["values"]["growth_time"]
    h = sc.spacecraft.hinge
    exact = exact_modes(
        sc.spacecraft.mass_properties, h.spring(sc.initial.spring), h.damping, sc.initial.spin_rate
    )
    assert growth == pytest.approx(float(exact.divergence_time), rel=GROWTH_TIME_REL)  # the real root > 0
    assert raised["WOBBLE_DIVERGING"]["severity"] == "FATAL"
    assert "NUTATION_GROWING" not in raised  # a static divergence, not a growing nutation


def test_stiction_stalls_the_damper_at_the_eq44_residual() -> None:
    sc = load_scenario("stiction")
    estimates, events = monitor_offline(sc)
    assert "DAMPER_STALLED" in _names(events, "raised")
    assert "RESIDUAL_NUTATION_HIGH" in _names(events, "raised")
    last = estimates[-1]
    mp = sc.spacecraft.mass_properties
    eq44 = float(
        theory.residual_nutation_stiction(mp, sc.initial.spin_rate, sc.spacecraft.hinge.stiction_torque)
    )
    cone = eq44 * float(theory.nutation_axis_ratio(mp))  # Eq. 44's axis as the cone's half-angle
    assert last["damper_stalled"] and last["state"] == "stalled" and last["tau_held"]
    # the monitor predicts at the spin rate it measures, within 1e-7 of the scenario's
    assert last["predicted"]["residual_nutation"] == pytest.approx(cone, rel=SPIN_MEASURED_REL)
    assert 0.5 * cone < last["residual_nutation"] < 2.0 * cone  # the paper's residual, roughly
    # the truth: the largest angle between body Z and H in the simulation over the last two cycles (the
    # cone's half-angle, the one definition of the nutation angle)
    block = Simulation(sc).advance(10**7)
    recent = block.t > block.t[-1] - 2 * (2 * math.pi / last["nutation_frequency"])
    truth = float(block.nutation_angle[recent].max())
    assert last["residual_nutation"] == pytest.approx(truth, rel=RESIDUAL_TRUTH_REL)
    assert last["nutation_angle"] == last["residual_nutation"]
    # the stall events report the same number as the estimates
    stall = next(e for e in events if e["name"] == "DAMPER_STALLED" and e["state"] == "raised")
    at_stall = _at(estimates, stall["t"])
    assert stall["values"]["nutation_angle"] == pytest.approx(at_stall["nutation_angle"], rel=0.05)


def test_spring_switch_rebaselines_the_predictions() -> None:
    sc = without_stiction(load_scenario("spring_switch"))
    estimates, events = monitor_offline(sc)
    changes = [e for e in events if e["name"] == "CONFIGURATION_CHANGED" and e["t"] > 1]
    assert len(changes) == 1 and changes[0]["t"] == pytest.approx(300.1, abs=SWITCH_TIME_S)
    before, after = _at(estimates, 290.0), _at(estimates, 300.0 + 3 * 184.0)
    assert before["predicted"]["K"] == sc.spacecraft.hinge.k_high and before["spring"] == "high"
    assert after["predicted"]["K"] == sc.spacecraft.hinge.k_low and after["spring"] == "low"
    assert after["window"]["start"] >= 300.0
    K_low, b = sc.spacecraft.hinge.k_low, sc.spacecraft.hinge.damping
    tau_exact = float(exact_modes(sc.spacecraft.mass_properties, K_low, b, sc.initial.spin_rate).tau)
    assert after["tau"] == pytest.approx(tau_exact, rel=TAU_NOISE_FREE_REL)


def test_thruster_step_measures_the_wobble_and_zeta() -> None:
    sc = load_scenario("thruster_step")
    estimates, events = monitor_offline(sc)
    craft, mp = sc.spacecraft, sc.spacecraft.mass_properties
    K, Om = craft.hinge.k_low, sc.initial.spin_rate
    _, w_yw, beta_w = (float(v) for v in theory.bft_wobble(mp, K, Om, 0.5, 0.0))
    e = estimates[-1]
    assert e["wobble"]["w_y"] == pytest.approx(w_yw, rel=WOBBLE_REL)
    assert e["wobble"]["beta"] == pytest.approx(beta_w, rel=WOBBLE_REL)
    assert e["zeta_from_wobble"] == pytest.approx(float(theory.stability_zeta(mp, K, Om)), rel=WOBBLE_REL)
    assert any(x["name"] == "ESTIMATOR_RESTARTED" and "wobble step" in x["text"] for x in events)
    assert not {"NUTATION_GROWING", "TAU_INCONSISTENT", "WOBBLE_DIVERGING"} & set(_names(events))
    tau_exact = float(exact_modes(mp, K, craft.hinge.damping, Om).tau)
    assert e["tau"] == pytest.approx(tau_exact, rel=TAU_NOISE_FREE_REL)


def test_the_same_messages_give_the_same_outputs() -> None:
    sc = dataclasses.replace(load_scenario("noisy_sensors"), duration=200.0)
    assert monitor_offline(sc) == monitor_offline(sc)


# --- bad input -------------------------------------------------------------------------------------


def _configured(name: str = "galileo_low_spin") -> tuple[Monitor, Simulation]:
    sim = Simulation(dataclasses.replace(load_scenario(name), duration=30.0))
    monitor = Monitor(MonitorSettings())
    monitor.configure(config_message(sim, 0, "start"))
    return monitor, sim


def _good(seq: int, t: float | None = None) -> dict:
    return {
        "craft": "galileo-like",
        "t": seq * 0.1 if t is None else t,
        "seq": seq,
        "rates": [0.001, 0.0, 0.33],
        "beta": 0.0,
        "spring": "low",
        "locked": False,
    }


@pytest.mark.parametrize(
    ("mutate", "reason"),
    [
        (lambda d: d.pop("beta"), "missing required field `beta`"),
        (lambda d: d.update(extra=1), "unknown field `extra`"),
        (lambda d: d.update(rates=[1.0, 2.0]), "at `$.rates`"),
        (lambda d: d.update(beta="x"), "got `str` - at `$.beta`"),
        (lambda d: d.update(beta=float("nan")), "at `$.beta`"),
        (lambda d: d.update(seq=True), "Expected `int`, got `bool` - at `$.seq`"),
        (lambda d: d.update(rates=[0.0, 0.0, 1e6]), "<= 10.0 - at `$.rates[2]`"),
        (lambda d: d.update(spring="medium"), "at `$.spring`"),
        (lambda d: d.update(seq=-1), ">= 0 - at `$.seq`"),
        (lambda d: d.update(seq=2**64), "at `$.seq`"),
        (lambda d: d.update(t=float("inf")), "at `$.t`"),
        (lambda d: d.update(t=1e308), "at `$.t`"),
        (lambda d: d.update(craft="has space"), "at `$.craft`"),
    ],
)
def test_invalid_telemetry_is_rejected_with_a_reason(mutate, reason: str) -> None:
    monitor, _ = _configured()
    doc = _good(1)
    mutate(doc)
    assert reason in (check_telemetry(doc) or "")
    out = monitor.telemetry(doc)
    (event,) = [e for _, e in out.events]
    assert event.name == "BAD_MESSAGE" and reason in event.text
    assert monitor.rejected == 1
    good = monitor.telemetry(_good(2))  # still serving: the next good sample is taken
    assert [e for _, e in good.events if e.name == "BAD_MESSAGE"] == []
    assert monitor.crafts["galileo-like"].counters.received == 1


def test_payloads_from_the_bus_are_decoded_and_checked_in_one_pass() -> None:
    monitor, _ = _configured()
    for payload, reason in (
        (b"{broken", "malformed"),
        (b"[1, 2]", "Expected `object`"),
        (b'{"craft":"galileo-like","t":NaN}', "malformed"),
    ):
        (event,) = [e for _, e in monitor.telemetry_bytes(payload, "galileo-like").events]
        assert event.name == "BAD_MESSAGE" and reason in event.text
    other = codec.encode({**_good(1), "craft": "intruder"})
    (event,) = [e for _, e in monitor.telemetry_bytes(other, "galileo-like").events]
    assert "came on 'galileo-like'" in event.text
    first = monitor.telemetry_bytes(codec.encode(_good(1)), "galileo-like")
    assert first.events[0][1].name == "ESTIMATOR_RESTARTED"


def test_sequence_gaps_repeats_and_time_going_backwards() -> None:
    monitor, _ = _configured()
    names = []
    for doc in (_good(1), _good(2), _good(5), _good(5), _good(4), _good(6, t=0.3), _good(7)):
        names += [e.name for _, e in monitor.telemetry(doc).events]
    assert names.count("SEQUENCE_GAP") == 1  # 3 and 4 missing before 5 (4 came later: repeated)
    assert names.count("SEQUENCE_REPEATED") == 1  # two dropped, one report (throttled)
    assert names.count("TIME_BACKWARDS") == 1
    counters = monitor.crafts["galileo-like"].counters
    assert counters.missing_samples == 2 and counters.repeated == 2 and counters.backwards == 1
    assert counters.received == 7


def test_unknown_spacecraft_is_reported_once_and_held() -> None:
    monitor = Monitor()
    doc = {**_good(1), "craft": "stranger"}
    first = [e.name for _, e in monitor.telemetry(doc).events]
    second = monitor.telemetry({**doc, "seq": 2, "t": 0.2})
    assert first == ["UNKNOWN_SPACECRAFT"] and not second.events and not second.estimates
    assert monitor.unknown["stranger"].samples == 2


def test_unusable_config_is_an_event_not_a_crash() -> None:
    monitor = Monitor()
    out = monitor.configure(
        {"craft": "x", "t": 0.0, "spacecraft": {"body1": {}}, "spring": "low", "locked": False}
    )
    (event,) = [e for _, e in out.events]
    assert event.name == "BAD_MESSAGE" and "unusable config" in event.text
    assert "x" not in monitor.crafts


@pytest.mark.parametrize(
    "mutate",
    [
        lambda d: d.update(t="abc"),
        lambda d: d.update(t=None),
        lambda d: d.update(t=[1]),
        lambda d: d.update(spring="medium"),
        lambda d: d.update(spacecraft=[]),
        lambda d: d.update(sample_rate=0),
        lambda d: d.pop("K"),
    ],
)
def test_a_malformed_config_is_a_bad_message_and_the_monitor_goes_on(mutate) -> None:
    monitor, sim = _configured()
    doc = codec.to_builtins(config_message(sim, 1, "query"))
    mutate(doc)
    (event,) = [e for _, e in monitor.configure_bytes(codec.encode(doc), "galileo-like").events]
    assert event.name == "BAD_MESSAGE" and "config" in event.text
    good = monitor.telemetry(_good(1))  # the craft is still served with its description
    assert [e.name for _, e in good.events] == ["ESTIMATOR_RESTARTED"]


def test_a_config_is_accepted_only_on_its_own_craft_key() -> None:
    monitor, sim = _configured()
    before = monitor.crafts["galileo-like"]
    spoof = codec.encode(config_message(sim, 1, "start"))  # names galileo-like
    (event,) = [e for _, e in monitor.configure_bytes(spoof, "evil").events]
    assert event.name == "BAD_MESSAGE" and "came on 'evil'" in event.text
    assert monitor.crafts["galileo-like"] is before and "evil" not in monitor.crafts


def _names_of(out) -> list[str]:
    return [e.name for _, e in out.events]


def test_a_restarted_simulator_is_recognised_by_its_run_id_on_the_first_sample() -> None:
    monitor, _ = _configured()
    for i in range(1, 201):
        monitor.telemetry({**_good(i), "run": "run-a"})
    first = monitor.telemetry({**_good(0, t=0.0), "run": "run-b"})  # seq and t start again
    assert _names_of(first)[:2] == ["SEQUENCE_RESYNCED", "ESTIMATOR_RESTARTED"]
    later = [n for i in range(1, 50) for n in _names_of(monitor.telemetry({**_good(i), "run": "run-b"}))]
    assert "SEQUENCE_REPEATED" not in later and "TIME_BACKWARDS" not in later
    assert monitor.crafts["galileo-like"].counters.rejected == 0


def test_without_a_run_id_a_restart_costs_at_most_two_dropped_samples() -> None:
    monitor, _ = _configured()
    for i in range(1, 201):
        monitor.telemetry(_good(i))
    names = [n for i in range(0, 20) for n in _names_of(monitor.telemetry(_good(i)))]
    assert (
        names.count("SEQUENCE_REPEATED") == 1 and names.count("SEQUENCE_RESYNCED") == 1
    )  # 2 dropped, 1 report
    assert monitor.crafts["galileo-like"].counters.rejected == 2


def test_one_wild_sequence_number_does_not_blind_the_spacecraft() -> None:
    monitor, _ = _configured()
    for i in range(1, 101):
        monitor.telemetry(_good(i))
    assert "SEQUENCE_GAP" in _names_of(monitor.telemetry(_good(101 + 10**9, t=10.11)))
    names = [n for i in range(102, 130) for n in _names_of(monitor.telemetry(_good(i, t=i * 0.1 + 0.02)))]
    assert names.count("SEQUENCE_RESYNCED") == 1 and names.count("SEQUENCE_REPEATED") == 1
    tracker = monitor.crafts["galileo-like"].input
    assert tracker.last_seq == 129  # tracking follows the real sequence again


def test_a_sample_whose_time_goes_back_does_not_move_the_sequence() -> None:
    monitor, _ = _configured()
    for i in range(1, 11):
        monitor.telemetry(_good(i))
    assert _names_of(monitor.telemetry(_good(10**6, t=0.5))) == ["TIME_BACKWARDS"]
    assert monitor.crafts["galileo-like"].input.last_seq == 10
    assert _names_of(monitor.telemetry(_good(11))) == []  # neither repeated nor a gap


def test_a_second_source_on_the_same_key_is_one_report_with_a_count_not_a_flood() -> None:
    """A replay onto a running monitor: every replayed sample is older than the live ones."""
    monitor, _ = _configured()
    names, held = [], []
    for i in range(1, 301):  # 30 s of live telemetry, a replayed sample after each live one
        names += _names_of(monitor.telemetry(_good(1000 + i, t=100.0 + 0.1 * i)))
        out = monitor.telemetry(_good(i, t=0.1 * i))
        names += _names_of(out)
        held += [e.values.suppressed for _, e in out.events if e.name == "SEQUENCE_REPEATED"]
    assert names.count("SEQUENCE_REPEATED") == 3  # one per 10 s of message time, not 300
    assert held[1:] == [99, 99] and "SEQUENCE_RESYNCED" not in names  # the live source keeps the tracking
    assert monitor.crafts["galileo-like"].counters.repeated == 300


def test_a_spacecraft_file_wins_over_the_bus_description() -> None:
    """--spacecraft-file pins the description: the simulator's config (another inertia here) does not
    replace it, and it is said once that the two differ (the hinge state comes with the telemetry)."""
    sim = Simulation(dataclasses.replace(load_scenario("galileo_low_spin"), duration=30.0))
    from_file = sim.scenario.spacecraft
    bus = codec.to_builtins(config_message(sim, 0, "start"))
    bus["spacecraft"]["body2"]["mass"] *= 1.1
    monitor = Monitor(MonitorSettings())
    first = [e.text for _, e in monitor.pin("galileo-like", from_file).events]
    assert first == ["configuration received"]
    texts = [e.text for _, e in monitor.configure(bus).events]
    assert texts == ["the bus's spacecraft description differs from --spacecraft-file's: the file's is kept"]
    assert monitor.crafts["galileo-like"].craft == from_file
    assert not [e for _, e in monitor.configure({**bus, "seq": 1, "t": 5.0}).events]  # said once
    same = codec.to_builtins(config_message(sim, 2, "query"))
    assert not monitor.configure(same).events and monitor.crafts["galileo-like"].craft == from_file


@pytest.mark.parametrize("snr_min", [5.0, 1.0])
def test_no_frequency_scan_once_the_nutation_is_in_the_noise(monkeypatch, snr_min: float) -> None:
    """A profile scan (O(window x frequencies)) looks for a nutation the fit lost; once the recent cycles
    are below snr_min there is none to find, and a fleet that damps at once would scan at once. The
    noisy-sensors craft damps into its gyro noise after about 5,500 s: with the default snr_min it never
    scans; with snr_min 1 (recent cycles at 1.3-2.9 sigma pass) the same run does, which shows the fit is
    lost there and the gate is what keeps the scans away."""
    from nutmon.service.monitor import fit_window

    scans: list[float | None] = []
    original = fit_window.profile_scan

    def counting(*args, **kwargs):
        import sys

        scans.append(sys._getframe(1).f_locals["self"].snr)
        return original(*args, **kwargs)

    monkeypatch.setattr(fit_window, "profile_scan", counting)
    sc = load_scenario("noisy_sensors")
    sc = dataclasses.replace(
        sc, duration=7200.0, sensors=msgspec.structs.replace(sc.sensors, truth_rate_hz=0.1)
    )
    monitor_offline(sc, MonitorSettings(snr_min=snr_min))
    assert all(snr is None or snr >= snr_min for snr in scans), scans
    assert (len(scans) > 0) == (snr_min < 5.0), scans
