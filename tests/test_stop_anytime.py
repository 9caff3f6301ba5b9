"""Every long-running command stopped at any moment of its life exits promptly and cleanly.

A fault campaign over the stop signal's timing: each command (`nutmon up` too) is started and sent
SIGTERM (or SIGINT) after a delay drawn over its start-up and its steady state. Three failures of this
class were found one at a time by chance in CI before this suite existed: `nutmon view RUN.mcap --web`
exited -2 (an exception raised by the signal handler escaped its try), `nutmon up`'s recorder outlived
its killed parent by 3 s (a wait for an unreachable peer ignored the stop), and a recorder stopped
while its session opened was killed outright. What every stop must give, whenever it comes:

- the process exits within `EXIT_WITHIN_S`: with 0 once the command takes stops itself, with 128 + the
  signal before then (its imports, its set-up: nothing made yet), killed by the signal only before
  nutmon's own code runs;
- no traceback on stderr, no child process left behind;
- an output file, if one was made, is a finished MCAP (its summary readable) or .rrd.

`NUTMON_STOP_TRIALS=N` runs N delays per command (default 2; the campaign: 30).
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from mcap.reader import make_reader

from support import descendant_pids, free_port, process_alive

pytestmark = pytest.mark.bus  # Zenoh sessions or child processes

RECORDINGS = Path(__file__).resolve().parents[1] / "recordings"
# wall s from the signal to the exit: a hang guard (a node closing its session takes well under a second on a
# quiet machine; under load, many times that: the promptness itself is the benchmarks' to time)
EXIT_WITHIN_S = 20.0
TRIALS = int(os.environ.get("NUTMON_STOP_TRIALS", "2"))
MAX_DELAY_S = 3.0  # wall s: past every command's start-up here (imports, session, first work)


def _loopback() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


def _record(tmp: Path) -> tuple[list[str], Path | None]:
    out = tmp / "run.mcap"
    return ["record", "-o", str(out), "--listen", _loopback(), "--connect", _loopback()], out


def _monitor(tmp: Path) -> tuple[list[str], Path | None]:
    return ["monitor", "--quiet", "--listen", _loopback(), "--connect", _loopback()], None


def _router(tmp: Path) -> tuple[list[str], Path | None]:
    return ["router", "--listen", _loopback()], None


def _sim(tmp: Path) -> tuple[list[str], Path | None]:
    return ["sim", "galileo_low_spin", "--speed", "20", "--listen", _loopback()], None


def _view_live(tmp: Path) -> tuple[list[str], Path | None]:
    return ["view", "-o", str(tmp / "live.rrd"), "--listen", _loopback()], None


def _up(tmp: Path) -> tuple[list[str], Path | None]:
    out = tmp / "up.mcap"
    return ["up", "--speed", "20", "-o", str(out), "--port", str(free_port())], out


def _view_recording(tmp: Path) -> tuple[list[str], Path | None]:
    grpc, web = free_port(), free_port()
    rec = str(RECORDINGS / "galileo_high_spin.mcap")
    return ["view", rec, "--web", f"--web-port={web}", f"--grpc-port={grpc}"], None


COMMANDS: dict[str, Callable[[Path], tuple[list[str], Path | None]]] = {
    "record": _record,
    "monitor": _monitor,
    "router": _router,
    "sim": _sim,
    "view-live": _view_live,
    "view-recording": _view_recording,
    "up": _up,
}
MAX_DELAY_S_OF = {"up": 8.0}  # its nodes start one after the other: its steady state comes later


def _delays(name: str) -> list[float]:
    rng = random.Random(f"stop-{name}")  # the same delays every run: a failure can be rerun
    return [rng.uniform(0.05, MAX_DELAY_S_OF.get(name, MAX_DELAY_S)) for _ in range(TRIALS)]


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads /proc")
@pytest.mark.parametrize("name", list(COMMANDS))
def test_a_command_stopped_at_any_moment_exits_promptly_and_cleanly(name: str, tmp_path: Path) -> None:
    failures = []
    for i, delay in enumerate(_delays(name)):
        tmp = tmp_path / f"trial{i}"
        tmp.mkdir()
        argv, out = COMMANDS[name](tmp)
        sig = signal.SIGINT if i % 3 == 2 else signal.SIGTERM  # Ctrl-C too, now and then
        proc = subprocess.Popen(
            [sys.executable, "-m", "nutmon.service.cli", *argv],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            env=os.environ | {"TMPDIR": str(tmp)},
        )
        try:
            time.sleep(delay)
            kids = descendant_pids(proc.pid)
            sent = time.monotonic()
            proc.send_signal(sig)
            try:
                _, err = proc.communicate(timeout=EXIT_WITHIN_S + 10)
            except subprocess.TimeoutExpired:
                proc.kill()
                _, err = proc.communicate()
            took = time.monotonic() - sent
        finally:
            if proc.poll() is None:
                proc.kill()
        what = f"{name} {sig.name} at {delay:.2f} s"
        if took > EXIT_WITHIN_S:
            failures.append(f"{what}: exited after {took:.1f} s")
        # 0 once the command takes stops itself; 128 + the signal before then (its imports, its set-up);
        # killed by the signal only before nutmon's own code runs, when the command has said nothing
        if proc.returncode not in (0, 128 + sig, -sig) or (proc.returncode == -sig and "nutmon" in err):
            failures.append(f"{what}: exit {proc.returncode}: {err[-500:]}")
        if "Traceback" in err:
            failures.append(f"{what}: a traceback: {err[-1500:]}")
        deadline = time.monotonic() + 2.0
        while any(process_alive(k) for k in kids) and time.monotonic() < deadline:
            time.sleep(0.05)
        if left := [k for k in kids if process_alive(k)]:
            failures.append(f"{what}: children left {left}")
            for k in left:
                os.kill(k, signal.SIGKILL)
        if out is not None and out.exists() and proc.returncode == 0:
            try:
                with out.open("rb") as f:
                    make_reader(f).get_summary()
            except Exception as exc:  # any reader failure is the finding
                failures.append(f"{what}: {out.name} not a finished MCAP: {exc}")
        if name == "view-recording" and proc.returncode == 0 and any(tmp.glob("nutmon-view-*")):
            failures.append(f"{what}: its temporary .rrd left behind")
    assert not failures, "\n".join(failures)
