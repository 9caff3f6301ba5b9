"""Reference recordings replayed through the monitor (offline, and live over Zenoh for two of them), the
recorder under load and killed mid-run, bad files, and `nutmon up`."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh
from mcap.reader import make_reader

from nutmon.schemas import codec
from nutmon.schemas.bus import session_config
from nutmon.service.cli import main
from nutmon.service.cli.recording import ReplaySelection, replay
from nutmon.service.monitor import MonitorSettings
from nutmon.service.nodes.monitor_node import MonitorNode
from nutmon.service.nodes.recorder_node import RecorderNode
from nutmon.service.recording.mcap import (
    ReadReport,
    RecordingError,
    RecordingWriter,
    read_messages,
    recording_info,
    repair,
)
from nutmon.service.recording.offline import monitor_recording
from nutmon.sim.analysis import theory
from nutmon.sim.analysis.exact import exact_modes
from nutmon.sim.dynamics.messages import scenario_traffic
from nutmon.sim.dynamics.runner import Simulation
from nutmon.sim.files.scenario import load_scenario, shipped_scenarios
from support import free_port

pytestmark = pytest.mark.bus  # Zenoh sessions or child processes

TAU_REL = 0.02  # a converged tau from a reference recording (the preset has 0.02 N m of stiction) vs exact
SWITCH_TIME_S = 0.11  # s: a spring switch is seen within a sample (10 Hz)
WOBBLE_REL = 0.02  # BFT wobble w_yw (rad/s) vs Eq. 46
WOBBLE_AMPLIFICATION_REL = 0.03  # A_w11 and zeta measured from the wobble vs Eqs. 38, 40
TAL_WOBBLE_REL = 0.05  # TAL + BFT wobble during a burn vs Eqs. 46-48 (Eq. 48 is first order)


RECORDINGS = Path(__file__).resolve().parents[1] / "recordings"
_CACHE: dict[str, tuple[list[dict], list[dict]]] = {}


def offline(name: str) -> tuple[list[dict], list[dict]]:
    if name not in _CACHE:
        estimates, events = [], []
        for key, msg in monitor_recording(RECORDINGS / f"{name}.mcap", MonitorSettings()):
            doc = codec.to_builtins(msg)
            (estimates if key.endswith("/estimate") else events if key.endswith("/event") else []).append(doc)
        _CACHE[name] = (estimates, events)
    return _CACHE[name]


def _hinge_angle_at(name: str, t: float) -> float:
    """The hinge angle (rad) a reference recording's telemetry carries at the sample nearest t (s)."""
    if name not in _HINGE:
        with open(RECORDINGS / f"{name}.mcap", "rb") as f:
            docs = [
                json.loads(m.data)
                for _, c, m in make_reader(f).iter_messages()
                if c.topic.endswith("/telemetry")
            ]
        _HINGE[name] = [(d["t"], d["beta"]) for d in docs]
    return min(_HINGE[name], key=lambda p: abs(p[0] - t))[1]


_HINGE: dict[str, list[tuple[float, float]]] = {}


def raised(events: list[dict]) -> dict[str, dict]:
    out: dict[str, dict] = {}
    for e in events:
        if e["state"] == "raised":
            out.setdefault(e["name"], e)
    return out


def at(estimates: list[dict], t: float) -> dict:
    return min(estimates, key=lambda e: abs(e["t"] - t))


NEVER = {"NUTATION_GROWING", "BAD_MESSAGE", "SEQUENCE_GAP", "SEQUENCE_REPEATED", "TIME_BACKWARDS"}


def test_every_shipped_scenario_has_a_readable_reference_recording() -> None:
    for name in shipped_scenarios():
        info = recording_info(RECORDINGS / f"{name}.mcap")
        sc = load_scenario(name)
        assert not info.report.truncated and info.spacecraft == [sc.craft_id]
        assert info.scenario == sc.name
        assert info.channels[codec.telemetry_key(sc.craft_id)] == round(sc.duration * sc.sensors.rate_hz)
        assert info.gaps == {}
    assert sum(p.stat().st_size for p in RECORDINGS.glob("*.mcap")) < 20e6


def test_reference_recordings_are_self_describing_mcap() -> None:
    with open(RECORDINGS / "stiction.mcap", "rb") as f:
        summary = make_reader(f).get_summary()  # the standard seeking reader: a finished file
    assert summary is not None
    schemas = {s.name: s for s in summary.schemas.values()}
    assert {"nutmon.telemetry", "nutmon.truth", "nutmon.config"} <= set(schemas)
    assert all(s.encoding == "jsonschema" for s in schemas.values())
    assert json.loads(schemas["nutmon.telemetry"].data)["$id"] == "nutmon/telemetry"
    assert {c.message_encoding for c in summary.channels.values()} == {"json"}


def test_make_reference_is_deterministic(tmp_path: Path) -> None:
    for out in ("a", "b"):
        assert main(["recording", "make-reference", "-o", str(tmp_path / out), "unstable_appendage"]) == 0
    assert (tmp_path / "a" / "unstable_appendage.mcap").read_bytes() == (
        tmp_path / "b" / "unstable_appendage.mcap"
    ).read_bytes()


def test_galileo_low_spin() -> None:
    estimates, events = offline("galileo_low_spin")
    e = at(estimates, 3 * 184.3)
    assert e["state"] == "converged" and e["tau"] == pytest.approx(e["predicted"]["tau_exact"], rel=TAU_REL)
    r = raised(events)
    assert set(r) <= {"DAMPER_STALLED"} and r["DAMPER_STALLED"]["t"] > 5 * 184.3  # the stiction floor, late


def test_galileo_high_spin() -> None:
    estimates, events = offline("galileo_high_spin")
    e = estimates[-1]
    assert e["predicted"]["wobble_amplification"] < 1.1
    # the preset's stiction (0.02 N m) adds Coulomb friction where the dashpot is far below its optimum:
    # the decay is faster than linear and speeds up as the amplitude falls (the truth's envelope: tau
    # 4600 s over the first 900 s, 3500 s over the last): one exponential does not explain it, and the
    # monitor says so instead of converging on a drifting value
    assert e["state"] == "model_mismatch" and e["tau_sigma_model"] > 0.5 * e["tau_sigma"]
    assert 0.6 < e["tau"] / e["predicted"]["tau_exact"] < 0.9
    assert set(raised(events)) <= {"TAU_INCONSISTENT"}


def test_spring_switch_rebaselines() -> None:
    estimates, events = offline("spring_switch")
    change = [e for e in events if e["name"] == "CONFIGURATION_CHANGED" and e["t"] > 1]
    assert len(change) == 1 and change[0]["t"] == pytest.approx(300.1, abs=SWITCH_TIME_S)
    before, after = at(estimates, 290), at(estimates, 300 + 3 * 184)
    assert before["predicted"]["tau_exact"] > 1e5 and after["predicted"]["tau_exact"] < 200
    assert after["tau"] == pytest.approx(after["predicted"]["tau_exact"], rel=TAU_REL)
    assert not NEVER & set(raised(events))


def test_stiction_stall_and_residual() -> None:
    estimates, events = offline("stiction")
    r = raised(events)
    assert {"DAMPER_STALLED", "RESIDUAL_NUTATION_HIGH"} <= set(r)
    last = estimates[-1]
    eq44 = last["predicted"]["residual_nutation"]
    assert 0.5 * eq44 < last["residual_nutation"] < 2 * eq44
    assert not NEVER & set(r)


def test_thruster_step_wobble_amplification() -> None:
    estimates, events = offline("thruster_step")
    sc = load_scenario("thruster_step")
    mp, K, Om = sc.spacecraft.mass_properties, sc.spacecraft.hinge.k_low, sc.initial.spin_rate
    _, w_yw, _ = (float(v) for v in theory.bft_wobble(mp, K, Om, 0.5, 0.0))
    rigid = 0.5 / (Om * (mp.C - mp.B))
    e = estimates[-1]
    assert e["wobble"]["w_y"] / rigid == pytest.approx(
        e["predicted"]["wobble_amplification"], rel=WOBBLE_AMPLIFICATION_REL
    )
    assert e["wobble"]["w_y"] == pytest.approx(w_yw, rel=WOBBLE_REL)
    assert e["zeta_from_wobble"] == pytest.approx(e["predicted"]["zeta"], rel=WOBBLE_AMPLIFICATION_REL)
    assert not raised(events)


def test_axial_burn_tal_and_bft_wobble() -> None:
    estimates, events = offline("axial_burn")
    sc = load_scenario("axial_burn")
    mp, K, Om = sc.spacecraft.mass_properties, sc.spacecraft.hinge.k_high, sc.initial.spin_rate
    tx = 0.001 * (mp.m1 + mp.m2) * 0.2  # the 1 mm thrust-line offset
    _, w_yw, beta_w = (
        float(v) for v in theory.wobble_dc(mp, K, Om, tx, 0.0, float(theory.tal_torque(mp, 0.2)))
    )
    e = at(estimates, 600.0)
    assert e["wobble"]["beta"] == pytest.approx(beta_w, rel=TAL_WOBBLE_REL)
    assert e["wobble"]["w_y"] == pytest.approx(w_yw, rel=TAL_WOBBLE_REL)
    restarts = [x["t"] for x in events if x["name"] == "ESTIMATOR_RESTARTED" and "wobble step" in x["text"]]
    assert any(60 < t < 120 for t in restarts) and any(660 < t < 720 for t in restarts)
    assert not NEVER & set(raised(events))


def test_unstable_appendage_diverges() -> None:
    estimates, events = offline("unstable_appendage")
    r = raised(events)
    sc = load_scenario("unstable_appendage")
    h = sc.spacecraft.hinge
    seen = exact_modes(
        sc.spacecraft.mass_properties, h.spring(sc.initial.spring), h.damping, sc.initial.spin_rate
    )
    # heavy damping past the boundary: the nutation is the decaying oscillation the gyros see; what
    # diverges is the boom's creep (another root), and the monitor says the model does not hold
    predicted = estimates[0]["predicted"]
    assert predicted["nutation_frequency"] == pytest.approx(float(seen.oscillatory_eigenvalue.imag), rel=1e-6)
    assert predicted["tau_exact"] == pytest.approx(float(seen.tau), rel=1e-6) and predicted["tau_exact"] > 0
    assert "TAU_INCONSISTENT" not in r and estimates[-1]["state"] == "diverging"
    period = 2 * math.pi / float(seen.oscillatory_eigenvalue.imag)  # the oscillation the gyros see
    assert r["STABILITY_MARGIN_GONE"]["t"] < 5 and r["WOBBLE_DIVERGING"]["t"] < 2 * period
    assert "NUTATION_GROWING" not in r
    # while the wobble diverges every estimate after the raise (the first a period later: one estimate
    # may precede the event at the same time) says so and carries the divergence's growth time, refined
    # (not the first value) and near the exact real root's; a tau only for a mode seen decaying
    diverging_from = r["WOBBLE_DIVERGING"]["t"]
    after = [e for e in estimates if e["t"] > diverging_from + 1.0]
    assert after and {e["state"] for e in after} == {"diverging"}
    growth = 1.0 / max(float(ev.real) for ev in seen.eigenvalues)
    assert all(e["growth_time"] is not None for e in after)
    assert len({e["growth_time"] for e in after}) > 1
    # judged while the linear analysis holds: the hinge within 5 deg (it reaches 36 deg by the end, where
    # the growth slows and the linear root says nothing)
    small = [e for e in after if abs(_hinge_angle_at("unstable_appendage", e["t"])) < math.radians(5.0)]
    assert small and small[-1]["t"] > diverging_from + 100.0
    assert small[-1]["growth_time"] == pytest.approx(growth, rel=0.01)
    for e in after:
        if e["tau"] is not None:
            assert e["tau"] == pytest.approx(predicted["tau_exact"], rel=0.2)


def test_noisy_sensors_interval() -> None:
    estimates, events = offline("noisy_sensors")
    e = estimates[-1]
    lo, hi = e["tau_95"]
    assert lo <= e["predicted"]["tau_exact"] <= hi
    assert not raised(events)


@pytest.mark.parametrize("name", ["spring_switch", "unstable_appendage"])
def test_live_replay_through_the_monitor_gives_the_offline_estimates(name: str) -> None:
    port = free_port()
    with (
        zenoh.open(session_config(listen=[f"tcp/127.0.0.1:{port}"])) as hub,
        zenoh.open(session_config(connect=[f"tcp/127.0.0.1:{port}"])) as mon_session,
    ):
        out = hub.declare_subscriber("nutmon/*/monitor/estimate", zenoh.handlers.FifoChannel(1 << 16))
        monitor = MonitorNode(mon_session)
        thread = threading.Thread(target=monitor.run, daemon=True)
        thread.start()
        time.sleep(0.5)
        sent, report = replay(hub, RECORDINGS / f"{name}.mcap", None, threading.Event(), progress=False)
        deadline = time.monotonic() + 30
        live = []
        expected, _ = offline(name)
        while time.monotonic() < deadline and len(live) < len(expected):
            while (s := out.try_recv()) is not None:
                live.append(codec.decode(s.payload.to_bytes()))
            time.sleep(0.05)
        monitor.stop()
        thread.join(timeout=10)
    assert not report.truncated and sent == report.messages
    assert live == expected


def test_monitor_input_prints_the_live_payloads_as_json_lines(capsys: pytest.CaptureFixture[str]) -> None:
    """`nutmon monitor --input` prints each output as {"key": ..., "message": ...} whose message is byte
    for byte the payload the live monitor publishes (`encode_fast`), and parses to the plain document."""
    path = RECORDINGS / "spring_switch.mcap"
    assert main(["monitor", "--quiet", "--input", str(path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    outputs = list(monitor_recording(path, MonitorSettings()))
    assert len(lines) == len(outputs) > 100
    for line, (key, msg) in zip(lines, outputs, strict=True):
        head = '{"key":' + json.dumps(key) + ',"message":'
        assert line.startswith(head) and line.endswith("}")
        assert line[len(head) : -1].encode() == codec.encode_fast(msg)
        assert json.loads(line) == {"key": key, "message": codec.to_builtins(msg)}


@contextlib.contextmanager
def _recorder_on_a_bus(path: Path, stop_after: float, expect: int | None = None) -> Iterator[zenoh.Session]:
    """A recorder node writing `path` on a loopback bus; yields another session on that bus. On exit,
    `stop_after` s for the last messages to arrive (with `expect`, until the recorder has written that
    many or 60 s passed: a loaded machine's recorder may trail the puts), then the recorder stops and
    finishes the file."""
    port = free_port()
    with (
        zenoh.open(session_config(listen=[f"tcp/127.0.0.1:{port}"])) as rec_session,
        zenoh.open(session_config(connect=[f"tcp/127.0.0.1:{port}"])) as other,
    ):
        recorder = RecorderNode(rec_session, path)
        thread = threading.Thread(target=recorder.run, daemon=True)
        thread.start()
        recorder.ready.wait(5)
        time.sleep(0.5)
        try:
            yield other
        finally:
            time.sleep(stop_after)
            deadline = time.monotonic() + 60.0
            while expect is not None and recorder.writer.counts.total() < expect:
                if time.monotonic() > deadline:
                    break
                time.sleep(0.1)
            recorder.stop()
            thread.join(timeout=30)


def test_recorder_under_load_loses_nothing(tmp_path: Path) -> None:
    path = tmp_path / "load.mcap"
    n = 100_000
    # the recorder may trail the puts on a loaded machine: the test is that it loses nothing, so it is
    # stopped once it has written them all (or after 60 s), not 1 s after the last put
    with _recorder_on_a_bus(path, stop_after=1.0, expect=n) as pub_session:
        pub = pub_session.declare_publisher(
            "nutmon/load/telemetry", congestion_control=zenoh.CongestionControl.BLOCK
        )
        t0 = time.monotonic()
        for i in range(n):
            pub.put(
                b'{"craft":"load","t":%d.0,"seq":%d,"rates":[0,0,0.3],"beta":0,"spring":"low","locked":false}'
                % (i, i)
            )
        rate = n / (time.monotonic() - t0)
    seqs = [m.sequence for m in read_messages(path)]
    assert seqs == list(range(n)), f"{len(seqs)} of {n} recorded at {rate:.0f} msg/s"


def test_recorder_killed_mid_run_is_recoverable(tmp_path: Path) -> None:
    port = free_port()
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "nutmon.service.cli",
            "record",
            "-o",
            str(path),
            "--listen",
            f"tcp/127.0.0.1:{port}",
        ],
        stderr=subprocess.DEVNULL,
    )
    try:
        time.sleep(2.0)
        with zenoh.open(session_config(connect=[f"tcp/127.0.0.1:{port}"])) as s:
            time.sleep(0.5)
            pub = s.declare_publisher("nutmon/k/telemetry", congestion_control=zenoh.CongestionControl.BLOCK)
            sent_at = []
            t0 = time.monotonic()
            i = 0
            while time.monotonic() - t0 < 4.0:  # 1 kHz for 4 s
                pub.put(
                    codec.encode(
                        {
                            "craft": "k",
                            "t": i / 1000,
                            "seq": i,
                            "rates": [0, 0, 0.3],
                            "beta": 0.0,
                            "spring": "low",
                            "locked": False,
                        }
                    )
                )
                sent_at.append(time.monotonic())
                i += 1
                time.sleep(0.001)
            t_kill = time.monotonic()
            proc.send_signal(signal.SIGKILL)
            proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    with pytest.raises(Exception), open(path, "rb") as f:  # noqa: B017 (the seeking reader cannot open a cut file)
        list(make_reader(f).iter_messages())
    fixed = tmp_path / "fixed.mcap"
    report = repair(path, fixed)
    assert report.truncated
    recovered = [m.sequence for m in read_messages(fixed)]
    assert recovered == list(range(len(recovered)))  # a clean prefix
    older_than_a_second = sum(1 for t in sent_at if t < t_kill - 1.0)
    assert len(recovered) >= older_than_a_second
    with open(fixed, "rb") as f:
        assert sum(1 for _ in make_reader(f).iter_messages()) == len(recovered)  # finished properly


def test_bad_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = tmp_path / "notes.mcap"
    text.write_text("hello")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        list(read_messages(text))
    assert main(["recording", "info", str(text)]) == 2
    assert "not an MCAP file" in capsys.readouterr().err
    assert main(["monitor", "--input", str(text)]) == 2
    cut = tmp_path / "cut.mcap"
    cut.write_bytes((RECORDINGS / "unstable_appendage.mcap").read_bytes()[:200_000])
    info = recording_info(cut)
    assert info.report.truncated and 0 < sum(info.channels.values()) < 6601
    # a channel with invalid messages: the offline monitor reports them and goes on
    mixed = tmp_path / "mixed.mcap"
    writer = RecordingWriter(mixed)
    sim = Simulation(dataclasses.replace(load_scenario("galileo_low_spin"), duration=5.0))
    for key, msg in scenario_traffic(sim):
        writer.add(key, codec.encode(msg), round(msg.t * 1e9))
        if key.endswith("telemetry") and msg.seq == 10:
            broken = {**codec.to_builtins(msg), "seq": 10_000, "rates": "broken"}
            writer.add(key, codec.encode(broken), round(msg.t * 1e9))
    writer.finish()
    outs = list(monitor_recording(mixed, MonitorSettings()))
    bad = [d for k, d in outs if k.endswith("/event") and d.name == "BAD_MESSAGE"]
    assert len(bad) == 1 and "rates" in bad[0].text
    assert sum(1 for k, _ in outs if k.endswith("/estimate")) == 5


def test_recording_info_command(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["recording", "info", str(RECORDINGS / "spring_switch.mcap"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["scenario"] == "spring-switch" and doc["spacecraft"] == ["galileo-like"]
    assert doc["duration_s"] == pytest.approx(1499.9) and not doc["truncated"]


@pytest.mark.xdist_group("default-hub")  # nutmon up and nutmon view on the default hub port
def test_nutmon_up_runs_the_live_system(tmp_path: Path) -> None:
    out = tmp_path / "up.mcap"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "nutmon.service.cli",
            "up",
            "thruster_step",
            "--speed",
            "100",
            "--duration",
            "200",
            "-o",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=240,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "Summary" in proc.stdout and "last estimate" in proc.stdout
    assert "  hinge: K " in proc.stdout and "(design 90) N m/rad" in proc.stdout  # the damper's health
    assert "  measured margin " in proc.stdout
    info = recording_info(out)
    assert not info.report.truncated and info.gaps == {}
    keys = set(info.channels)
    for topic in ("telemetry", "truth", "config", "monitor/estimate", "monitor/event"):
        assert f"nutmon/galileo-like/{topic}" in keys
    assert info.channels["nutmon/galileo-like/telemetry"] == 2000


def _same_document(a: object, b: object, where: str, rel: float = 1e-12) -> None:
    """`a` equals `b` field for field, floats to `rel` (relative): the last bits of a transcendental
    function (the truth's nutation angle is an arccos) differ between CPUs and libm builds, and a committed
    recording must not fail on a machine that is not the one it was made on. Anything a change in the code
    makes differ (a key, a time, a count, a value beyond rounding) still fails."""
    if isinstance(a, float) and isinstance(b, float):
        assert abs(a - b) <= rel * max(abs(a), abs(b)), f"{where}: {a!r} != {b!r}"
    elif isinstance(a, dict) and isinstance(b, dict):
        assert a.keys() == b.keys(), f"{where}: fields {sorted(a.keys() ^ b.keys())}"
        for k in a:
            _same_document(a[k], b[k], f"{where}.{k}", rel)
    elif isinstance(a, list) and isinstance(b, list):
        assert len(a) == len(b), f"{where}: {len(a)} != {len(b)} items"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same_document(x, y, f"{where}[{i}]", rel)
    else:
        assert type(a) is type(b) and a == b, f"{where}: {a!r} != {b!r}"


def test_same_document_tells_rounding_from_a_change() -> None:
    _same_document({"t": 1.0, "w": [0.1, 3]}, {"t": 1.0, "w": [0.1 * (1 + 2e-16), 3]}, "m")
    for other in ({"t": 1.0, "w": [0.1 * (1 + 1e-9), 3]}, {"t": 1.0, "w": [0.1, 4]}, {"t": 1.0, "w": [0.1]}):
        with pytest.raises(AssertionError):
            _same_document({"t": 1.0, "w": [0.1, 3]}, other, "m")
    with pytest.raises(AssertionError):
        _same_document({"n": 1}, {"n": 1.0}, "m")  # an int that became a float is a change


def test_the_simulator_still_writes_the_committed_reference_traffic(tmp_path: Path) -> None:
    """Every message of a regenerated reference recording is the committed one: the same keys, times and
    sequence numbers, byte for byte where it can be (the schemas embedded in the file may change; the
    traffic may not, unless the recordings are remade), and where bytes differ, the same document to
    rounding (`_same_document`: this divergent run's arccos differed in its last bit on another CPU)."""
    assert main(["recording", "make-reference", "-o", str(tmp_path), "unstable_appendage"]) == 0
    made = list(read_messages(tmp_path / "unstable_appendage.mcap"))
    committed = list(read_messages(RECORDINGS / "unstable_appendage.mcap"))
    assert len(made) == len(committed)
    for m, c in zip(made, committed, strict=True):
        assert (m.key, m.log_time, m.publish_time, m.sequence) == (
            c.key,
            c.log_time,
            c.publish_time,
            c.sequence,
        )
        if m.data != c.data:
            _same_document(codec.decode(m.data), codec.decode(c.data), f"{m.key} at {m.log_time} ns")


def test_replay_of_some_keys_counts_its_progress_over_those_keys(capsys: pytest.CaptureFixture[str]) -> None:
    """`replay --only /telemetry` ends at 100 % of what it replays (it ended at 90.9 %: the total counted
    every key)."""
    port = free_port()
    with zenoh.open(session_config(listen=[f"tcp/127.0.0.1:{port}"])) as hub:
        path = RECORDINGS / "unstable_appendage.mcap"
        sent, _ = replay(hub, path, None, threading.Event(), ReplaySelection(only="/telemetry"))
    total = sum(1 for m in read_messages(path) if "/telemetry" in m.key)
    assert sent == total
    assert (
        capsys.readouterr().err.split("\r")[-1].startswith(f"replay {path.name}: 100.0 % ({total}/{total})")
    )


EPOCH_2026_NS = 1_767_225_600 * 1_000_000_000


def test_reference_recordings_carry_epoch_times_the_version_and_what_ran() -> None:
    """Foxglove-ready: log_time = publish_time = 2026-01-01T00:00:00Z + message time (it showed 1970), the
    library string has the version, and metadata records say what wrote the file and what ran."""
    from nutmon.schemas.version import nutmon_version

    path = RECORDINGS / "spring_switch.mcap"
    for m in read_messages(path):
        t = codec.decode(m.data)["t"]
        assert m.log_time == m.publish_time == EPOCH_2026_NS + round(t * 1e9)
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().library == f"nutmon {nutmon_version()}"
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert metadata["nutmon.recording"]["writer"] == "nutmon recording make-reference"
    assert metadata["nutmon.recording"]["start_wall_time"] == "2026-01-01T00:00:00.000Z"
    assert metadata["nutmon.run"] | {"spacecraft_name": ""} == {
        "craft": "galileo-like",
        "run": "",
        "scenario": "spring-switch",
        "spacecraft_name": "",
        "model": "nonlinear",
        "first_message_time_s": "0.0",
    }


def test_a_live_recording_has_wall_clock_times_and_its_runs_in_metadata(tmp_path: Path) -> None:
    """The recorder: log_time its receive time, publish_time the sample's Zenoh timestamp (the sender's
    clock), both Unix ns, publish before log; one nutmon.run record per run id; repair copies them all."""
    from nutmon.sim.node import SimNode

    path = tmp_path / "live.mcap"
    before = time.time_ns()
    with _recorder_on_a_bus(path, stop_after=1.0) as sim_session:
        ids = []
        for _ in range(2):  # two runs of the simulator, each with its own run id
            node = SimNode(
                sim_session, dataclasses.replace(load_scenario("galileo_low_spin"), duration=5.0), None
            )
            node.run()
            ids.append(node.run_id)
    after = time.time_ns()
    report = ReadReport()
    messages = list(read_messages(path, report))
    assert len(messages) > 100
    for m in messages:
        assert before <= m.publish_time <= m.log_time + 50_000_000 and m.log_time <= after
    runs = [d for name, d in report.metadata if name == "nutmon.run"]
    assert [(d["craft"], d["run"], d["scenario"]) for d in runs] == [
        ("galileo-like", run, "galileo-low-spin") for run in ids
    ]
    (recording,) = [d for name, d in report.metadata if name == "nutmon.recording"]
    assert recording["writer"] == "nutmon record" and before <= int(recording["start_wall_time_ns"]) <= after
    fixed = tmp_path / "fixed.mcap"
    repair(path, fixed)
    copied = ReadReport()
    assert [(m.log_time, m.publish_time) for m in read_messages(fixed, copied)] == [
        (m.log_time, m.publish_time) for m in messages
    ]
    assert copied.metadata == report.metadata


def test_recordings_carry_foxglove_frame_transforms_valid_against_the_well_known_schema() -> None:
    """Beside nutmon's channels: the attitude (world -> body) and the boom hinge (body -> boom) as
    foxglove.FrameTransform, one pair per truth sample, every message valid against the well-known JSON
    Schema; the transforms are the truth's. Readers and replay leave the derived channel out."""
    import jsonschema

    from nutmon.service.recording.mcap import FRAME_TRANSFORM, frame_transform_schema

    path = RECORDINGS / "galileo_low_spin.mcap"
    schema = json.loads(frame_transform_schema())
    # Foxglove's SDK declares what a transform must hold; a schema without it admits empty messages
    assert set(schema["required"]) == {
        "timestamp",
        "parent_frame_id",
        "child_frame_id",
        "translation",
        "rotation",
    }
    assert schema["properties"]["translation"]["required"] == ["x", "y", "z"]
    assert schema["properties"]["rotation"]["required"] == ["x", "y", "z", "w"]
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        assert (
            json.loads(
                summary.schemas[
                    next(iter(c.schema_id for c in summary.channels.values() if c.topic.endswith("/tf")))
                ].data
            )
            == schema
        )  # the file carries the schema as shipped
    (tf,) = [c for c in summary.channels.values() if c.topic == "/nutmon/galileo-like/tf"]
    assert summary.schemas[tf.schema_id].name == FRAME_TRANSFORM and tf.message_encoding == "json"
    report = ReadReport()
    truth = [codec.decode(m.data) for m in read_messages(path, report) if m.schema == "truth"]
    frames = [json.loads(m.data) for m in read_messages(path, include_derived=True) if m.key.endswith("/tf")]
    assert report.derived == {"/nutmon/galileo-like/tf": 2 * len(truth)} and len(frames) == 2 * len(truth)
    validator = jsonschema.Draft202012Validator(schema)
    for doc in frames:
        validator.validate(doc)
        assert set(doc) == {"timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"}
        q = doc["rotation"]
        assert math.isclose(math.hypot(q["x"], q["y"], q["z"], q["w"]), 1.0, rel_tol=1e-9)
    hinge = load_scenario("galileo_low_spin").spacecraft.body1.hinge_position
    for k in (0, len(truth) // 2, len(truth) - 1):
        body, boom = frames[2 * k], frames[2 * k + 1]
        w, x, y, z = truth[k]["quaternion"]
        assert (body["parent_frame_id"], body["child_frame_id"]) == ("world", "galileo-like/body")
        assert body["rotation"] == {"x": x, "y": y, "z": z, "w": w}
        assert (boom["parent_frame_id"], boom["child_frame_id"]) == ("galileo-like/body", "galileo-like/boom")
        assert [boom["translation"][a] for a in "xyz"] == pytest.approx(list(hinge))
        assert 2 * math.atan2(boom["rotation"]["x"], boom["rotation"]["w"]) == pytest.approx(truth[k]["beta"])
        stamp = body["timestamp"]
        assert stamp["sec"] * 10**9 + stamp["nsec"] == EPOCH_2026_NS + round(truth[k]["t"] * 1e9)


def test_a_recording_of_the_linear_model_has_no_empty_frame_channel(tmp_path: Path) -> None:
    """The linear model's truth has no attitude: no foxglove.FrameTransform is derived, and no channel
    for it is registered (an empty one would show in Foxglove as a topic without messages)."""
    for model, expected in (("linear", set()), ("nonlinear", {"/nutmon/galileo-like/tf"})):
        path = tmp_path / f"{model}.mcap"
        writer = RecordingWriter(path)
        sim = Simulation(dataclasses.replace(load_scenario("galileo_low_spin"), duration=5.0, model=model))
        for key, msg in scenario_traffic(sim):
            writer.add(key, codec.encode(msg), round(msg.t * 1e9))
        writer.finish()
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
        assert summary is not None
        assert {c.topic for c in summary.channels.values() if c.topic.endswith("/tf")} == expected, model
