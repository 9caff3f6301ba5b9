"""The `nutmon` command line: predict, design, presets; bad input gives a clear error, no traceback."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from nutmon.service.cli import main
from nutmon.sim.analysis.predict import predict_phase
from nutmon.sim.files.spacecraft_file import load_spacecraft, parse_spacecraft_toml, preset_text

pytestmark = pytest.mark.bus  # Zenoh sessions or child processes


def strict_json(text: str):
    def refuse(name: str):
        raise ValueError(f"non-standard JSON constant {name}")

    return json.loads(text, parse_constant=refuse)


def test_predict_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["predict", "galileo-like"]) == 0
    out = capsys.readouterr().out
    assert 'Phase "science"' in out and 'Phase "orbit-insertion"' in out
    assert "time constant tau (lambda0)" in out and "Eq. 30 | eig Eqs. 7-9" in out
    assert out.count("PASS") == 8


def test_predict_json_matches_library(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["predict", "galileo-like", "--phase", "science", "--json"]) == 0
    doc = strict_json(capsys.readouterr().out)
    craft = load_spacecraft("galileo-like")
    pred = predict_phase(craft, craft.phase("science"))
    (phase,) = doc["phases"]
    assert phase["name"] == "science" and phase["requirements_met"] is True
    assert phase["prediction"]["tau_exact"] == pred.tau_exact
    assert phase["prediction"]["regime"] == "NOMINAL"
    assert doc["mass_properties"]["J"] == craft.mass_properties.J


def test_predict_what_if_undamped_gives_null_not_nan(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["predict", "galileo-like", "--phase", "science", "-b", "0", "--json", "--strict"]) == 1
    phase = strict_json(capsys.readouterr().out)["phases"][0]
    assert phase["prediction"]["tau_exact"] is None  # inf: undamped
    assert phase["prediction"]["regime"] == "UNDAMPED"
    assert phase["requirements_met"] is False


def test_predict_past_the_boundary_says_so(capsys: pytest.CaptureFixture[str]) -> None:
    from importlib import resources

    path = resources.files("nutmon.sim.scenarios").joinpath("big_boom.toml")
    assert main(["predict", str(path), "--json"]) == 0
    pred = strict_json(capsys.readouterr().out)["phases"][0]["prediction"]
    assert pred["regime"] == "STATIC_DIVERGENCE" and pred["stable_eq39"] is False
    assert pred["tau_eq30_lambda0"] is None and pred["b0"] is None  # meaningless there: null, not a number
    assert pred["divergence_time"] > 0


def test_predict_strict_fails_on_soft_spring(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["predict", "galileo-like", "--phase", "science", "-K", "10", "--strict"]) == 1
    assert "FAIL" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["predict", "galileo-like", "--phase", "cruise"], "no phase named 'cruise'"),
        (["predict", "missing.toml"], "does not exist"),
        (["predict", "galileo-like", "-K", "-5"], "--spring: must be a non-negative number"),
        (["design", "galileo-like", "--points", "3"], "--points: need at least 10"),
    ],
)
def test_bad_arguments_exit_2_with_message(argv, needle, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err


def test_bad_file_lists_problems(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(preset_text("galileo-like").replace("mass = 30.0", "mass = -30.0"))
    assert main(["predict", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "body2.mass: must be positive, got -30" in err


def test_design_writes_plots(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["design", "galileo-like", "-o", str(tmp_path / "d"), "--points", "400"]) == 0
    out = capsys.readouterr().out
    assert "a two-position spring is needed" in out
    pngs = sorted((tmp_path / "d").glob("*.png"))
    assert [p.name for p in pngs] == [
        "damping.png",
        "tradeoff_all_phases.png",
        "tradeoff_orbit-insertion.png",
        "tradeoff_science.png",
    ]
    for p in pngs:
        data = p.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000


def test_design_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["design", "--json", "--no-plots", "--points", "400"]) == 0
    doc = strict_json(capsys.readouterr().out)
    assert doc["spacecraft"] == "galileo-like" and doc["single_k_possible"] is False
    assert doc["low_spring"]["ok"] and doc["high_spring"]["ok"] and doc["stiction"]["ok"]
    assert doc["plots"] == []
    assert math.isclose(
        doc["phases"][0]["k_admissible"][0]["low"], doc["phases"][0]["k_min_wobble"], rel_tol=1e-9
    )


def test_presets_list_and_round_trip(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["presets"]) == 0
    assert capsys.readouterr().out.startswith("galileo-like: ")
    assert main(["presets", "galileo-like"]) == 0
    assert parse_spacecraft_toml(capsys.readouterr().out) == load_spacecraft("galileo-like")


def test_console_entry_point_help_and_clean_error() -> None:
    ok = subprocess.run(
        [sys.executable, "-m", "nutmon.service.cli", "--help"], capture_output=True, text=True
    )
    assert ok.returncode == 0
    for verb in ("predict", "design", "presets"):
        assert verb in ok.stdout
    bad = subprocess.run(
        [sys.executable, "-m", "nutmon.service.cli", "predict", "nope.toml"], capture_output=True, text=True
    )
    assert bad.returncode == 2 and "Traceback" not in bad.stderr and "does not exist" in bad.stderr


def test_up_status_line_says_held_tau_and_its_age_once() -> None:
    """The live status line of `nutmon up` on a stalled estimate: tau held, its age with one unit."""
    from nutmon.service.cli.up import _status
    from nutmon.service.monitor import MonitorSettings
    from nutmon.service.recording.offline import monitor_recording

    recording = Path(__file__).resolve().parents[1] / "recordings" / "stiction.mcap"
    last = None
    for key, msg in monitor_recording(recording, MonitorSettings()):
        if key.endswith("/estimate"):
            last = msg
    assert last is not None and last.tau_held
    line = _status(last, 3)
    assert f"(held, {last.tau_age:.4g} s old)" in line and " s s " not in line
    assert line.endswith("stalled  events 3")
    # on a terminal the line fits its width (a wrapped line is redrawn on a new row each time)
    for width in (80, 60, 30):
        fitted = _status(last, 3, width)
        assert len(fitted) < width and fitted.startswith(line[:20])
    assert "(Eq. 30: " not in _status(last, 3, 80) and _status(last, 3, 400) == line


def test_up_status_line_in_a_log_is_not_repeated_while_the_estimates_pause() -> None:
    """In a log (no terminal) `nutmon up` prints a status line every 5 s for a newer estimate only; on a
    terminal the line is redrawn every 0.25 s whatever."""
    from nutmon.service.cli.up import _status_due

    first, second = object(), object()
    assert not _status_due(None, None, 100.0, tty=False)
    assert _status_due(first, None, 5.1, tty=False)
    assert not _status_due(first, None, 4.9, tty=False)
    assert not _status_due(first, first, 60.0, tty=False)  # the same estimate: no second line
    assert _status_due(second, first, 5.1, tty=False)
    assert _status_due(first, first, 0.3, tty=True) and not _status_due(first, first, 0.2, tty=True)


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    from importlib.metadata import version

    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0 and capsys.readouterr().out.strip() == f"nutmon {version('nutmon')}"


def test_report_is_one_self_contained_html_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`nutmon report RUN.mcap`: the summary numbers (printed too), the figure inline as PNG data, the
    events in a table; the monitor is run offline for a recording without its outputs."""
    import base64
    import re

    out = tmp_path / "report.html"
    recordings = Path(__file__).resolve().parents[1] / "recordings"
    assert main(["report", str(recordings / "galileo_low_spin.mcap"), "-o", str(out)]) == 0
    text = out.read_text()
    printed = capsys.readouterr()
    assert "monitor ran offline" in printed.err
    assert re.search(r"predicted tau, exact\s+184\.3 s", printed.out)
    assert re.search(r"prediction inside the interval\s+yes", printed.out)
    (png,) = re.findall(r"src='data:image/png;base64,([^']+)'", text)
    assert base64.b64decode(png)[:8] == b"\x89PNG\r\n\x1a\n"
    assert "<h2>galileo-like</h2>" in text and "DAMPER_STALLED" in text
    assert "http" not in text.replace("http-equiv", "")  # nothing fetched from elsewhere
    assert main(["report", str(tmp_path / "missing.mcap"), "-o", str(out)]) == 2


def test_progress_is_rewritten_in_place_at_most_twice_a_second_and_ends_at_100() -> None:
    import io

    from nutmon.service.cli.progress import Progress

    now = [0.0]
    out = io.StringIO()
    with Progress("design x", 10, stream=out, clock=lambda: now[0]) as p:
        for i in range(1, 11):
            now[0] = 0.1 * i
            p.update(i)
    lines = out.getvalue().split("\r")[1:]
    assert len(lines) == 3  # at 0.1 s, at 0.6 s, and the close
    assert lines[0].startswith("design x:  10.0 % (1/10)") and lines[-1].startswith(
        "design x: 100.0 % (10/10)"
    )
    assert out.getvalue().endswith("\n")


def test_design_says_how_far_it_is(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["design", "galileo-like", "-o", str(tmp_path), "--points", "40"]) == 0
    err = capsys.readouterr().err
    assert "design galileo-like: 100.0 %" in err


def test_every_verb_is_its_modules_subcommand_and_a_command_builds_only_its_own() -> None:
    import argparse

    from nutmon.service.cli import VERBS, build_parser, verbs_needed

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    assert list(sub.choices) == list(VERBS)  # verb V's module (VERBS[V]) adds the subcommand V
    assert verbs_needed(["record", "-o", "run.mcap", "--connect", "tcp/127.0.0.1:7447"]) == ("record",)
    every = tuple(VERBS)
    assert verbs_needed(["--help"]) == every and verbs_needed(["-h", "monitor"]) == every
    assert verbs_needed(["nonsense"]) == every and verbs_needed([]) == every
    assert verbs_needed(["--version"]) == ()


def test_every_argument_of_every_command_says_what_it_is() -> None:
    """`--help` of every verb explains each option and positional (and its %-formatting leaves no %%)."""
    import argparse

    from nutmon.service.cli import build_parser

    silent, texts = [], []

    def walk(parser: argparse.ArgumentParser, path: list[str]) -> None:
        texts.append(parser.format_help())
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, child in action.choices.items():
                    walk(child, [*path, name])
            elif not action.help and action.dest != "help":
                silent.append(" ".join([*path, *(action.option_strings or [action.dest])]))

    walk(build_parser(), ["nutmon"])
    assert silent == []
    assert len(texts) > 20 and not [t for t in texts if "%%" in t]


def test_a_node_does_not_import_what_only_other_verbs_need() -> None:
    """The recorder (and every other node) imports its own verb's module: not the monitor's numba and
    scipy, which importing every verb cost each process (107 MB, 0.8 s)."""
    code = (
        "import sys\n"
        "from nutmon.service.cli import verbs_needed, build_parser\n"
        "build_parser(verbs_needed(['record', '-o', 'x.mcap'])).parse_args(['record', '-o', 'x.mcap'])\n"
        "print(sorted(m for m in ('numba', 'scipy', 'rerun') if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def test_past_the_boundary_the_report_and_the_status_give_the_growth_and_no_tau_of_the_wrong_mode(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """unstable_appendage: a 97-s divergence beside a nutation of 18 s. The report's summary and the
    live status text give the divergence's e-folding time with its interval and the regime; no tau of
    a mode that is not decaying (the 791-s 'tau' of the creeping boom went)."""
    import re

    from nutmon.service.cli.up import _tau_text
    from nutmon.service.monitor import MonitorSettings
    from nutmon.service.recording.offline import monitor_recording

    recordings = Path(__file__).resolve().parents[1] / "recordings"
    assert main(["report", str(recordings / "unstable_appendage.mcap"), "-o", str(tmp_path / "r.html")]) == 0
    printed = capsys.readouterr().out
    growth = re.search(r"last divergence e-folding time\s+([\d.]+) s", printed)
    # (at the end the hinge is at 36 deg and the growth slows: the last value is longer than the linear
    # root's 96.6 s, as it should be)
    assert growth is not None and float(growth.group(1)) > 90.0 and "its 95 % interval" in printed
    path = recordings / "unstable_appendage.mcap"
    estimates = [m for k, m in monitor_recording(path, MonitorSettings()) if k.endswith("estimate")]
    last = estimates[-1]
    text = _tau_text(last)
    assert last.state == "diverging" and text.startswith("wobble diverging: e-folding")
    assert "STATIC_DIVERGENCE" in text and (last.tau is None or "decaying beside it" in text)
    assert all(e.tau is None or e.tau < 100.0 for e in estimates if e.state == "diverging")


def test_the_listing_commands_and_report_speak_json(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from nutmon.sim.files.scenario import load_scenario, shipped_scenarios

    assert main(["sim", "--list", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in rows] == list(shipped_scenarios())
    assert all(r["craft"] == load_scenario(r["name"]).craft_id for r in rows)
    assert main(["sim", "--list"]) == 0
    assert "unstable_appendage (craft big-boom, 600 s): " in capsys.readouterr().out
    assert main(["presets", "--json"]) == 0
    presets = json.loads(capsys.readouterr().out)
    assert {"name": "galileo-like", "title": load_spacecraft("galileo-like").name}.items() <= presets[
        0
    ].items()
    recording = Path(__file__).resolve().parents[1] / "recordings" / "noisy_sensors.mcap"
    assert main(["report", str(recording), "-o", str(tmp_path / "r.html"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    craft = doc["spacecraft"]["galileo-like"]
    lo, hi = craft["last_converged"]["tau_95"]
    assert (
        doc["complete"] and lo < craft["predicted"]["tau_exact"] < hi and craft["final_state"] == "converged"
    )


@pytest.mark.bus
def test_up_on_a_port_held_by_something_that_is_not_zenoh_says_so(monkeypatch: pytest.MonkeyPatch) -> None:
    """It was 63 s of silence, then a cryptic error; a Zenoh bus there is joined as before."""
    import socket

    import zenoh

    from nutmon.schemas.bus import session_config
    from nutmon.schemas.errors import UsageError
    from nutmon.service.cli import up
    from support import free_port

    monkeypatch.setattr(up, "JOIN_TIMEOUT", 1.0)
    with socket.socket() as holder:
        holder.bind(("127.0.0.1", 0))
        holder.listen()
        hub = f"tcp/127.0.0.1:{holder.getsockname()[1]}"
        with pytest.raises(UsageError, match="is taken by something that is not a Zenoh bus"):
            up._check_bus_there(session_config(connect=[hub]), hub)
    hub = f"tcp/127.0.0.1:{free_port()}"
    with zenoh.open(session_config(listen=[hub])):
        up._check_bus_there(session_config(connect=[hub]), hub)  # a bus: no error


def test_the_report_s_plots_read_right_across_a_spring_change_and_a_second_run() -> None:
    """spring_switch: tau's panel is logarithmic (on a linear axis to the locked phase's 5e5 s the
    converged 184 s lay flat on zero), no line is drawn across the estimator's restart at the switch,
    the fitted envelope covers only its own window, every panel's time axis is labelled; a craft's
    second run (its clock back at 0) is not joined to the end of its first."""
    import math

    import matplotlib.pyplot as plt
    import numpy as np

    from nutmon.service.monitor import MonitorSettings
    from nutmon.service.recording.offline import monitor_recording
    from nutmon.service.view.report import draw_figure, gather

    recording = Path(__file__).resolve().parents[1] / "recordings" / "spring_switch.mcap"
    outputs = [msg for _, msg in monitor_recording(recording, MonitorSettings())]
    (run,) = gather(outputs).values()
    fig = draw_figure(run)
    nutation, tau = fig.axes[0], fig.axes[1]
    assert tau.get_yscale() == "log"
    lo, hi = tau.get_ylim()
    assert lo < 184.0 and hi > 5e5
    (estimate,) = [ln for ln in tau.get_lines() if ln.get_label() == "tau, estimate"]
    t, v = np.asarray(estimate.get_xdata(), float), np.asarray(estimate.get_ydata(), float)
    restart = next(e.t for e in run.events if e.name == "ESTIMATOR_RESTARTED" and e.t > 100)
    before, after = t[t < restart][-1], t[t >= restart][0]
    assert math.isnan(v[t < restart][-1]) or math.isnan(v[t >= restart][0]), (before, after)
    (envelope,) = [ln for ln in nutation.get_lines() if str(ln.get_label()).startswith("fitted envelope")]
    assert min(envelope.get_xdata()) >= restart - 1e-9
    for ax in fig.axes[:4]:
        assert any(label.get_text() for label in ax.get_xticklabels()), ax.get_title()
    plt.close(fig)
    # the same craft run twice: the second run starts afresh
    twice = gather([*outputs, *outputs])["galileo-like"]
    fig = draw_figure(twice)
    (estimate,) = [ln for ln in fig.axes[0].get_lines() if ln.get_label() == "nutation angle, estimate"]
    t, v = np.asarray(estimate.get_xdata(), float), np.asarray(estimate.get_ydata(), float)
    rewind = int(np.argmax(np.diff(t) < 0)) + 1
    assert math.isnan(v[rewind - 1]) or math.isnan(v[rewind])
    plt.close(fig)
