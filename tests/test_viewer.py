"""Rerun output: a reference recording converted to .rrd and read back with Rerun's own reader, and a live
view of a simulator over loopback written to .rrd."""

from __future__ import annotations

import dataclasses
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from rerun.chunk import RrdReader

from nutmon.schemas.bus import session_config
from nutmon.schemas.messages import Spring, Telemetry
from nutmon.service.monitor_node import MonitorNode
from nutmon.service.viewer import SHOWN
from nutmon.service.viewer import convert_recording as convert
from nutmon.sim.node import SimNode
from nutmon.sim.scenario import load_scenario
from support import free_port

RECORDINGS = Path(__file__).resolve().parents[1] / "recordings"
SCALARS = "Scalars:scalars"


def _chunks(path: Path) -> dict[str, list]:
    by_entity: dict[str, list] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        by_entity.setdefault(str(chunk.entity_path), []).append(chunk)
    return by_entity


def _scalars(chunks: list) -> tuple[np.ndarray, np.ndarray]:
    ts, vs = [], []
    for c in chunks:
        rb = c.to_record_batch()
        if SCALARS in rb.schema.names and "message_time" in rb.schema.names:
            t = rb.column("message_time").to_pylist()
            ts += [x.total_seconds() if hasattr(x, "total_seconds") else x * 1e-9 for x in t]
            vs += [v[0] for v in rb.column(SCALARS).to_pylist()]
    order = np.argsort(ts)
    return np.asarray(ts)[order], np.asarray(vs)[order]


@pytest.fixture(scope="module")
def thruster_rrd(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("rrd") / "thruster_step.rrd"
    stats = convert(RECORDINGS / "thruster_step.mcap", out)
    return out, stats


def test_recording_converts_to_rrd_with_the_expected_entities(thruster_rrd) -> None:
    path, stats = thruster_rrd
    chunks = _chunks(path)
    for entity in (
        "/telemetry/rates/w_x",
        "/telemetry/rates/w_y",
        "/telemetry/rates/w_z",
        "/telemetry/beta_deg",
        "/nutation/estimate_deg",
        "/nutation/truth_deg",
        "/nutation/envelope_exact_deg",
        "/tau/estimate",
        "/tau/predicted_exact",
        "/wobble/w_y",
        "/margin/predicted",
        "/margin/measured",
        "/events",
        "/world/body",
        "/world/body/boom",
        "/world/H",
        "/world/spin_axis",
        "/world/cone_trace",
        "/world/body/bus",
    ):
        assert entity in chunks, entity
    t, _ = _scalars(chunks["/telemetry/rates/w_y"])
    assert len(t) == 12000  # every telemetry sample
    assert t[0] == pytest.approx(0.1) and t[-1] == pytest.approx(1200.0)
    _, tau = _scalars(chunks["/tau/predicted_exact"])
    assert tau[-1] == pytest.approx(184.32, rel=1e-3)
    _, margin = _scalars(chunks["/margin/measured"])
    assert margin[-1] == pytest.approx(1 - 0.319 - 20.0 / 3894.46, abs=0.01)  # 1 - zeta - J0/(C-B)
    assert stats["monitor_offline"] and stats["truth"] == 1200
    assert len(RrdReader(str(path)).blueprints()) == 1  # the operator layout travels with the data


def test_live_view_writes_rrd(tmp_path: Path) -> None:
    import rerun as rr

    from nutmon.schemas import codec
    from nutmon.service.viewer import LiveLogger, blueprint

    port = free_port()
    out = tmp_path / "live.rrd"
    scenario = dataclasses.replace(load_scenario("galileo_low_spin"), duration=120.0)
    rec = rr.RecordingStream("nutmon", recording_id="live-test")
    rec.save(str(out), default_blueprint=blueprint())
    logger = LiveLogger(rec, rate_hz=2.0)
    with (
        zenoh.open(session_config(listen=[f"tcp/127.0.0.1:{port}"])) as hub,
        zenoh.open(session_config(connect=[f"tcp/127.0.0.1:{port}"])) as mon_session,
        zenoh.open(session_config(connect=[f"tcp/127.0.0.1:{port}"])) as view_session,
    ):
        sub = view_session.declare_subscriber("nutmon/**", zenoh.handlers.FifoChannel(1 << 16))
        monitor = MonitorNode(mon_session)
        threading.Thread(target=monitor.run, daemon=True).start()
        time.sleep(0.5)
        sim_thread = threading.Thread(target=SimNode(hub, scenario, speed=60.0).run, daemon=True)
        sim_thread.start()
        t_end = time.monotonic() + 15
        while time.monotonic() < t_end and (sim_thread.is_alive() or sub.try_recv() is not None):
            while (s := sub.try_recv()) is not None:
                key = str(s.key_expr)
                if codec.schema_for_key(key) in SHOWN:
                    logger.add(key, codec.decode_for_key(key, s.payload.to_bytes()))
            time.sleep(0.01)
        monitor.stop()
    logger.flush()
    rec.flush()
    rec.disconnect()
    chunks = _chunks(out)
    t, _ = _scalars(chunks["/telemetry/rates/w_x"])
    # rate limited: 2 rows per entity per second of message time, not the 10 Hz of the telemetry
    assert 200 <= len(t) <= 242 and np.all(np.diff(t) >= 0.5 - 1e-9)
    assert "/tau/estimate" in chunks and "/world/body" in chunks and "/events" in chunks


def _live_rrd(path: Path, speed: float, seconds: float = 1000.0) -> dict[str, list]:
    """Synthetic 10-Hz telemetry through a LiveLogger whose wall clock runs at 1/speed of message time."""
    import rerun as rr

    from nutmon.service.viewer import LiveLogger

    wall = [0.0]
    rec = rr.RecordingStream("nutmon", recording_id=f"speed-{speed:g}")
    rec.save(str(path))
    logger = LiveLogger(rec, rate_hz=10.0, clock=lambda: wall[0])
    for i in range(1, int(seconds * 10) + 1):
        t = 0.1 * i
        wall[0] = t / speed
        sample = Telemetry("x", t, i, (0.01 * np.sin(t), 0.0, 0.33), 1e-3, Spring.LOW, False)
        logger.add("nutmon/x/telemetry", sample)
    logger.flush()
    rec.flush()
    rec.disconnect()
    return _chunks(path)


def test_live_rows_depend_on_message_time_only_and_chunks_grow_with_speed(tmp_path: Path) -> None:
    real_time = _live_rrd(tmp_path / "x1.rrd", speed=1.0)
    fast = _live_rrd(tmp_path / "x100.rrd", speed=100.0)
    t1, v1 = _scalars(real_time["/telemetry/rates/w_x"])
    t100, v100 = _scalars(fast["/telemetry/rates/w_x"])
    assert len(t1) == 10000 and np.array_equal(t1, t100) and np.array_equal(v1, v100)
    rows_per_chunk = [
        len(t1) / len(real_time["/telemetry/rates/w_x"]),
        len(t100) / len(fast["/telemetry/rates/w_x"]),
    ]
    # real time: a send per 2 s of message time (20 rows); x100: one send per wall second (1000 rows)
    assert 18 <= rows_per_chunk[0] <= 21 and rows_per_chunk[1] >= 800


def _processes_with(text: str) -> list[int]:
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
                state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
            except OSError:
                continue
            if text in cmd and state != "Z":
                pids.append(int(entry.name))
    return pids


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads /proc")
@pytest.mark.parametrize("stop", ["SIGINT", "SIGKILL"])
def test_live_web_view_leaves_no_server_behind(stop: str) -> None:
    import signal
    import subprocess
    import sys

    grpc, web, hub = free_port(), free_port(), free_port()
    marker = f"--port {grpc}"
    view = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "nutmon.service.cli",
            "view",
            "--web",
            "--web-port",
            str(web),
            "--grpc-port",
            str(grpc),
            "--listen",
            f"tcp/127.0.0.1:{hub}",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 30
        while not _processes_with(marker) and time.monotonic() < deadline:
            time.sleep(0.2)
        servers = [p for p in _processes_with(marker) if p != view.pid]
        assert servers, "the web server did not start"
        time.sleep(1.0)
        view.send_signal(getattr(signal, stop))
        view.wait(timeout=30)
        deadline = time.monotonic() + 10
        while _processes_with(marker) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert _processes_with(marker) == []
    finally:
        if view.poll() is None:
            view.kill()
