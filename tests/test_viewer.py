"""Rerun output: a reference recording converted to .rrd and read back with Rerun's own reader, and a live
view of a simulator over loopback written to .rrd."""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from rerun.chunk import RrdReader

from nutmon.schemas.bus import session_config
from nutmon.schemas.messages import Telemetry
from nutmon.schemas.types import Spring
from nutmon.service.nodes.monitor_node import MonitorNode
from nutmon.service.view.rerun_view import SHOWN
from nutmon.service.view.rerun_view import convert_recording as convert
from nutmon.sim.files.scenario import load_scenario
from nutmon.sim.node import SimNode
from support import free_port

pytestmark = pytest.mark.bus  # Zenoh sessions or child processes

RECORDINGS = Path(__file__).resolve().parents[1] / "recordings"
SCALARS = "Scalars:scalars"
GALILEO = "/spacecraft/galileo-like"  # the entity tree of the galileo-like spacecraft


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
        "/telemetry/spin_rate",
        "/telemetry/beta_deg",
        "/nutation/estimate_deg",
        "/nutation/truth_deg",
        "/nutation/envelope_exact_deg",
        "/tau/estimate",
        "/tau/predicted_exact",
        "/wobble/rates/w_y",
        "/wobble/angles/beta_deg",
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
        entity = GALILEO + entity
        assert entity in chunks, entity
    t, _ = _scalars(chunks[GALILEO + "/telemetry/rates/w_y"])
    assert len(t) == 12000  # every telemetry sample
    assert t[0] == pytest.approx(0.1) and t[-1] == pytest.approx(1200.0)
    _, tau = _scalars(chunks[GALILEO + "/tau/predicted_exact"])
    assert tau[-1] == pytest.approx(184.32, rel=1e-3)
    _, margin = _scalars(chunks[GALILEO + "/margin/measured"])
    assert margin[-1] == pytest.approx(1 - 0.319 - 20.0 / 3894.46, abs=0.01)  # 1 - zeta - J0/(C-B)
    assert stats["monitor_offline"] and stats["truth"] == 1200
    assert len(RrdReader(str(path)).blueprints()) == 1  # the operator layout travels with the data


def test_live_view_writes_rrd(tmp_path: Path) -> None:
    import rerun as rr

    from nutmon.schemas import codec
    from nutmon.service.view.rerun_view import LiveLogger, blueprint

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
    t, _ = _scalars(chunks[GALILEO + "/telemetry/rates/w_x"])
    # rate limited: 2 rows per entity per second of message time, not the 10 Hz of the telemetry
    assert 200 <= len(t) <= 242 and np.all(np.diff(t) >= 0.5 - 1e-9)
    assert all(GALILEO + e in chunks for e in ("/tau/estimate", "/world/body", "/events"))
    assert "/fleet/summary" in chunks and "/fleet/events" in chunks


def _live_rrd(path: Path, speed: float, seconds: float = 1000.0, *more_runs: float) -> dict[str, list]:
    """Synthetic 10-Hz telemetry through a LiveLogger whose wall clock runs at 1/speed of message time;
    `more_runs`: the lengths (s) of runs that follow it, each from t = 0.1 s (a restarted simulator)."""
    import rerun as rr

    from nutmon.service.view.rerun_view import LiveLogger

    wall = [0.0]
    rec = rr.RecordingStream("nutmon", recording_id=f"speed-{speed:g}")
    rec.save(str(path))
    logger = LiveLogger(rec, rate_hz=10.0, clock=lambda: wall[0])
    wall_start = 0.0
    for run in (seconds, *more_runs):
        for i in range(1, int(run * 10) + 1):
            t = 0.1 * i
            wall[0] = wall_start + t / speed
            sample = Telemetry("x", t, i, (0.01 * np.sin(t), 0.0, 0.33), 1e-3, Spring.LOW, False)
            logger.add("nutmon/x/telemetry", sample)
        wall_start = wall[0]
    logger.flush()
    rec.flush()
    rec.disconnect()
    return _chunks(path)


def test_live_rows_depend_on_message_time_only_and_chunks_grow_with_speed(tmp_path: Path) -> None:
    real_time = _live_rrd(tmp_path / "x1.rrd", speed=1.0)
    fast = _live_rrd(tmp_path / "x100.rrd", speed=100.0)
    t1, v1 = _scalars(real_time["/spacecraft/x/telemetry/rates/w_x"])
    t100, v100 = _scalars(fast["/spacecraft/x/telemetry/rates/w_x"])
    assert len(t1) == 10000 and np.array_equal(t1, t100) and np.array_equal(v1, v100)
    rows_per_chunk = [
        len(t1) / len(real_time["/spacecraft/x/telemetry/rates/w_x"]),
        len(t100) / len(fast["/spacecraft/x/telemetry/rates/w_x"]),
    ]
    # real time: a send per 2 s of message time (20 rows); x100: one send per wall second (1000 rows)
    assert 18 <= rows_per_chunk[0] <= 21 and rows_per_chunk[1] >= 800


def test_a_restarted_run_is_plotted_from_its_first_sample(tmp_path: Path) -> None:
    """A simulator restarted after 200 s: its new run's samples are logged at once (0 of 2,000 were, until
    its clock passed the old run's end), at the same rate, on the same message-time timeline."""
    chunks = _live_rrd(tmp_path / "restart.rrd", 1.0, 200.0, 100.0)
    t, _ = _scalars(chunks["/spacecraft/x/telemetry/rates/w_x"])
    assert len(t) == 2000 + 1000
    times, runs = np.unique(np.round(t[t <= 100.05], 6), return_counts=True)
    assert len(times) == 1000 and set(runs) == {2}  # every time of the new run logged, beside the old run's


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


def _gone(marker: str, timeout: float = 10.0) -> bool:
    """True once no process has `marker` in its command line (within `timeout` s)."""
    deadline = time.monotonic() + timeout
    while _processes_with(marker) and time.monotonic() < deadline:
        time.sleep(0.2)
    return _processes_with(marker) == []


def _as_a_background_job() -> None:
    """Start a child as `cmd &` in a shell without job control does: SIGINT ignored (inherited). A nutmon
    command must stop on SIGINT all the same (a supervisor's, `nutmon up`'s): it was lost before."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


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
        preexec_fn=_as_a_background_job,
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
        assert _gone(marker)
    finally:
        if view.poll() is None:
            view.kill()


def test_the_printed_web_address_opens_the_viewer_on_the_data() -> None:
    """`nutmon view --web` prints the page's address with the data's source in it (Rerun's `url`
    parameter: the gRPC proxy it serves); the bare page was Rerun's empty welcome screen. The page is
    served, and the source named is the server's."""
    import signal
    import socket
    import subprocess
    import sys
    import urllib.request
    from urllib.parse import parse_qs, urlsplit

    grpc, web, hub = free_port(), free_port(), free_port()
    argv = ["view", "--web", f"--web-port={web}", f"--grpc-port={grpc}", "--listen", f"tcp/127.0.0.1:{hub}"]
    view = subprocess.Popen(
        [sys.executable, "-m", "nutmon.service.cli", *argv], stderr=subprocess.PIPE, text=True
    )
    try:
        assert view.stderr is not None
        line = next(x for x in view.stderr if "web viewer at" in x)
        url = line.split("web viewer at ", 1)[1].split()[0]
        parts = urlsplit(url)
        assert (parts.hostname, parts.port) == ("127.0.0.1", web)
        assert parse_qs(parts.query)["url"] == [f"rerun+http://127.0.0.1:{grpc}/proxy"]
        with urllib.request.urlopen(url, timeout=30) as page:
            assert page.status == 200 and b"<html" in page.read(4096).lower()
        socket.create_connection(("127.0.0.1", grpc), timeout=10).close()
    finally:
        view.send_signal(signal.SIGINT)
        try:
            view.wait(timeout=30)
        finally:
            if view.poll() is None:
                view.kill()


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads /proc")
@pytest.mark.parametrize(
    ("when", "stop"), [("converting", "SIGTERM"), ("serving", "SIGTERM"), ("serving", "SIGINT")]
)
def test_a_recording_web_view_removes_its_temporary_rrd_on_a_signal(
    tmp_path: Path, stop: str, when: str
) -> None:
    """`nutmon view RUN.mcap --web` converts into a temporary .rrd and serves it: SIGTERM, like Ctrl-C,
    stops the server and removes the file, during the conversion or while serving."""
    import os
    import signal
    import subprocess
    import sys

    grpc, web = free_port(), free_port()
    marker = f"--port {grpc}"
    # the longest conversion to catch one in the middle; the shortest to get to serving soon
    name = "galileo_high_spin" if when == "converting" else "unstable_appendage"
    argv = ["view", str(RECORDINGS / f"{name}.mcap"), "--web", f"--web-port={web}"]
    view = subprocess.Popen(
        [sys.executable, "-m", "nutmon.service.cli", *argv, f"--grpc-port={grpc}"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=os.environ | {"TMPDIR": str(tmp_path)},
        preexec_fn=_as_a_background_job,
    )
    try:
        deadline = time.monotonic() + 60
        if when == "converting":
            while not any(tmp_path.glob("nutmon-view-*")) and time.monotonic() < deadline:
                time.sleep(0.05)
            assert view.poll() is None and any(tmp_path.glob("nutmon-view-*"))
        else:
            while not _processes_with(marker) and time.monotonic() < deadline:
                time.sleep(0.2)
            assert [p for p in _processes_with(marker) if p != view.pid], "the web server did not start"
            assert list(tmp_path.glob("nutmon-view-*/*.rrd"))
        view.send_signal(getattr(signal, stop))
        assert view.wait(timeout=30) == 0
        assert list(tmp_path.iterdir()) == []
        assert _gone(marker)
    finally:
        if view.poll() is None:
            view.kill()


def _texts(chunks: list, column: str) -> list[tuple[float, str]]:
    out = []
    for c in chunks:
        rb = c.to_record_batch()
        if column in rb.schema.names:
            times = rb.column("message_time").to_pylist() if "message_time" in rb.schema.names else None
            for i, v in enumerate(rb.column(column).to_pylist()):
                t = times[i].total_seconds() if times else math.nan
                out += [(t, x) for x in v]
    return sorted(out)


@pytest.fixture(scope="module")
def fleet_rrd(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """galileo_low_spin and unstable_appendage on one bus: one recording, two spacecraft."""
    from nutmon.service.recording.mcap import RecordingWriter, read_messages

    tmp = tmp_path_factory.mktemp("fleet")
    both = sorted(
        (
            m
            for name in ("galileo_low_spin", "unstable_appendage")
            for m in read_messages(RECORDINGS / f"{name}.mcap")
        ),
        key=lambda m: m.log_time,
    )
    writer = RecordingWriter(tmp / "fleet.mcap")
    for m in both:
        writer.add(m.key, m.data, m.log_time)
    writer.finish()
    stats = convert(tmp / "fleet.mcap", tmp / "fleet.rrd")
    return tmp / "fleet.rrd", stats


def test_each_spacecraft_has_its_own_tree_and_the_fleet_one_row_each(fleet_rrd) -> None:
    """Two spacecraft on one bus: nothing of one in the other's entities, its FATAL event in its own log
    and in the fleet's (named), and a fleet table that puts it first with that event."""
    path, stats = fleet_rrd
    chunks = _chunks(path)
    assert sorted(stats["spacecraft"]) == ["big-boom", "galileo-like"]
    galileo, boom = "/spacecraft/galileo-like", "/spacecraft/big-boom"
    t_g, _ = _scalars(chunks[galileo + "/telemetry/rates/w_x"])
    t_b, _ = _scalars(chunks[boom + "/telemetry/rates/w_x"])
    assert len(t_g) == 12000 and len(t_b) == 6000  # each its own samples, none of the other's
    _, tau_g = _scalars(chunks[galileo + "/tau/predicted_exact"])
    _, tau_b = _scalars(chunks[boom + "/tau/predicted_exact"])
    assert tau_g[-1] == pytest.approx(184.32, rel=1e-3) and tau_b[0] == pytest.approx(17.66, rel=1e-3)
    own = [x for _, x in _texts(chunks[galileo + "/events"], "TextLog:text")]
    theirs = [x for _, x in _texts(chunks[boom + "/events"], "TextLog:text")]
    fleet = [x for _, x in _texts(chunks["/fleet/events"], "TextLog:text")]
    assert not any("STABILITY_MARGIN_GONE" in x for x in own)
    assert any(x.startswith("STABILITY_MARGIN_GONE raised") for x in theirs)
    assert any(x.startswith("big-boom: STABILITY_MARGIN_GONE raised") for x in fleet)
    assert len(fleet) == len(own) + len(theirs)
    tables = _texts(chunks["/fleet/summary"], "TextDocument:text")
    assert len(tables) >= 1200 / 10  # a row every 10 s of message time
    last = tables[-1][1].splitlines()
    assert last[0].startswith("| spacecraft |") and len(last) == 4  # header, rule, two spacecraft
    assert last[2].startswith("| big-boom |") and "FATAL" in last[2]  # the worst first
    # the science phase ends at the stiction floor: stalled, tau 186.5 s [181.7, 191.7] against 184.3
    assert last[3].startswith("| galileo-like | stalled |") and "DAMPER_STALLED" in last[3]
    assert "| 184.3 |" in last[3]
    assert "| not_identifiable |" in last[3]  # the damper column: a stalled hinge shows no K or b


def test_the_blueprint_has_a_fleet_tab_and_a_tab_per_spacecraft() -> None:
    import rerun.blueprint as rrb

    from nutmon.service.view.rerun_view import blueprint

    def tab_names(bp: rrb.Blueprint) -> list[str]:
        tabs = bp.root_container
        assert isinstance(tabs, rrb.Tabs)
        return [str(c.name) for c in tabs.contents]

    assert tab_names(blueprint(["big-boom", "galileo-like"])) == ["fleet", "big-boom", "galileo-like"]
    assert tab_names(blueprint()) == ["fleet"]


@pytest.mark.xdist_group("default-hub")  # nutmon up and nutmon view on the default hub port
def test_a_viewer_started_before_nutmon_up_sees_the_system(tmp_path: Path) -> None:
    """The README's order: `nutmon view` first (it takes the default hub, 7447), then `nutmon up`, which
    joins that bus instead of failing on the taken port; the view gets the spacecraft's telemetry."""
    import os
    import subprocess
    import sys

    from nutmon.schemas.bus import HUB_PORT, port_free

    if not port_free(HUB_PORT):
        pytest.skip(f"something else holds the default hub port {HUB_PORT}")
    cli = [sys.executable, "-m", "nutmon.service.cli"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    view = subprocess.Popen(
        [*cli, "view", "-o", str(tmp_path / "live.rrd"), "--duration", "45"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        deadline = time.monotonic() + 30
        while port_free(HUB_PORT) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not port_free(HUB_PORT), "the viewer did not take the default hub"
        argv = [
            "up",
            "thruster_step",
            "--speed",
            "100",
            "--duration",
            "150",
            "-o",
            str(tmp_path / "run.mcap"),
        ]
        up = subprocess.run([*cli, *argv], capture_output=True, text=True, timeout=240, env=env)
        assert up.returncode == 0, up.stderr[-2000:]
        assert f"joining the bus already on tcp/127.0.0.1:{HUB_PORT}" in up.stdout
        view.send_signal(__import__("signal").SIGINT)
        view.wait(timeout=60)
    finally:
        if view.poll() is None:
            view.kill()
    chunks = _chunks(tmp_path / "live.rrd")
    t, _ = _scalars(chunks[GALILEO + "/telemetry/rates/w_x"])
    assert len(t) > 100 and t[-1] > 100.0


def test_every_presets_3d_sketch_fits_the_blueprints_camera() -> None:
    """The 3D view's eye is fixed in the blueprint; the scene is in units of the boom's reach, so every
    spacecraft fills it alike (the Galileo-like one was clipped at 15 m scale, a small one was a dot)."""
    from nutmon.service.view.rerun_view import _geometry
    from nutmon.sim.files.scenario import load_scenario, shipped_scenarios
    from nutmon.sim.files.spacecraft_file import PRESETS, load_spacecraft

    crafts = [(name, load_spacecraft(name)) for name in PRESETS]
    crafts += [(name, load_scenario(name).spacecraft) for name in shipped_scenarios()]
    for name, craft in crafts:
        hinge, boom, half = _geometry(craft)
        assert np.linalg.norm(hinge + boom) == pytest.approx(1.0), name
        assert 0.0 < half <= 0.3 and np.linalg.norm(hinge) < 1.0, name


def test_view_web_on_a_taken_port_is_refused_with_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    """Before anything is converted or served: it exited 1 (a recording) or 0 (live) when Rerun's
    server failed."""
    import socket

    from nutmon.service.cli import main

    with socket.socket() as holder:
        holder.bind(("127.0.0.1", 0))
        holder.listen()
        port = holder.getsockname()[1]
        recording = str(RECORDINGS / "unstable_appendage.mcap")
        for argv in (["view", recording, "--web"], ["view", "--web"]):
            assert main([*argv, "--web-port", str(port), "--grpc-port", str(free_port())]) == 2
            assert f"--web-port {port}: cannot listen" in capsys.readouterr().err
        assert main(["view", "--web", "--web-port", str(free_port()), "--grpc-port", str(port)]) == 2
        assert f"--grpc-port {port}" in capsys.readouterr().err


def test_the_3d_view_shows_the_present_and_the_cone_s_trace_not_a_fan_of_arrows(tmp_path: Path) -> None:
    """unstable_appendage (a diverging craft): the 3D view has no visible time range (its 300 s applied to
    every arrow: a fan of hundreds); the nutation cone's trace is one strip per frame, of the spin axis's
    tips over the 300 s before it, at most TRACE_POINTS points."""
    from nutmon.service.view.rerun_view import TRACE_POINTS, TRACE_SECONDS, convert_recording

    out = tmp_path / "ua.rrd"
    convert_recording(RECORDINGS / "unstable_appendage.mcap", out)
    chunks = _chunks(out)
    rows = []
    for c in chunks["/spacecraft/big-boom/world/cone_trace"]:
        rb = c.to_record_batch()
        if "LineStrips3D:strips" in rb.schema.names:
            times = [x.total_seconds() for x in rb.column("message_time").to_pylist()]
            rows += list(zip(times, rb.column("LineStrips3D:strips").to_pylist(), strict=True))
    rows.sort(key=lambda r: r[0])
    assert len(rows) > 500
    lengths = [len(strips[0]) for _, strips in rows]
    assert max(lengths) <= TRACE_POINTS + 1 and lengths[-1] > 50  # the last 300 s, thinned
    assert lengths[0] == 1 and lengths[len(rows) // 2] > lengths[5]  # it builds up from the start
    # the last strip reaches back TRACE_SECONDS: its first point is the spin axis of then
    t_end = rows[-1][0]
    first_tip = rows[-1][1][0][0]
    (then,) = [strips[0][-1] for t, strips in rows if abs(t - (t_end - TRACE_SECONDS)) < 0.5]
    assert np.allclose(first_tip, then, atol=1e-6)


def test_the_view_plots_the_identified_hinge_against_its_design(tmp_path: Path) -> None:
    """stiff_spring: the damper panel's K at 1.6x its design with a band around it, b at 1x, and the
    margin with the identified K beside the designed one."""
    out = tmp_path / "stiff_spring.rrd"
    convert(RECORDINGS / "stiff_spring.mcap", out)
    chunks = _chunks(out)
    r = "/spacecraft/galileo-like"
    _, k = _scalars(chunks[r + "/damper/K"])
    _, k_lo = _scalars(chunks[r + "/damper/K_lo95"])
    _, k_hi = _scalars(chunks[r + "/damper/K_hi95"])
    _, b = _scalars(chunks[r + "/damper/b"])
    assert k[-1] == pytest.approx(1.6, rel=0.01) and k_lo[-1] < k[-1] < k_hi[-1]
    assert b[-1] == pytest.approx(1.0, rel=0.01)
    _, identified = _scalars(chunks[r + "/margin/identified"])
    _, designed = _scalars(chunks[r + "/margin/predicted"])
    assert identified[-1] == pytest.approx(0.726, abs=0.002) and designed[-1] == pytest.approx(
        0.676, abs=0.002
    )
