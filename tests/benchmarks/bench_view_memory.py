"""Memory of the live Rerun view on a long run: `nutmon sim` (accelerated) + `nutmon monitor` + `nutmon view`
over loopback Zenoh, with the resident size of every process sampled against message time.

Sinks: `web` (view -> `rerun --serve-web` child -> optionally a headless Chromium showing the web viewer),
`file` (view -> `-o live.rrd`). Reported per process: RSS at the start of the run, at the end, the peak, and
the growth per message-hour over the second half of the run (after the warm-up), in MB.

Run: .venv/bin/python tests/benchmarks/bench_view_memory.py [--hours 3] [--speed 100] [--sink web file]
     [--browser]   (the browser needs `chromium` on PATH; it runs headless with software rendering)
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import zenoh

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nutmon.schemas import codec
from nutmon.schemas.bus import session_config
from nutmon.service.cli.up import spawn_nutmon
from nutmon.service.cli.view import SERVER_MEMORY_LIMIT, web_viewer_url
from support import free_port

PAGE = 4096


def _rss_mb(pid: int) -> float:
    try:
        with open(f"/proc/{pid}/statm") as f:
            return int(f.read().split()[1]) * PAGE / 2**20
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return 0.0


def _children() -> dict[int, list[int]]:
    tree: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            except (FileNotFoundError, ProcessLookupError, IndexError, ValueError):
                continue
            tree.setdefault(ppid, []).append(int(entry))
    return tree


def _descendants(pid: int, tree: dict[int, list[int]]) -> list[int]:
    out, todo = [], list(tree.get(pid, []))
    while todo:
        p = todo.pop()
        out.append(p)
        todo.extend(tree.get(p, []))
    return out


def _cmdline(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace")
    except (FileNotFoundError, ProcessLookupError):
        return ""


def _chromium(url: str, profile: str, debug_port: int, size: str = "1600,1000") -> subprocess.Popen:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        raise SystemExit("--browser: chromium not found on PATH")
    flags = [
        "--headless=new",
        "--no-sandbox",
        "--enable-unsafe-swiftshader",
        "--use-angle=swiftshader",
        f"--remote-debugging-port={debug_port}",
        f"--window-size={size}",
        f"--user-data-dir={profile}",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
    ]
    return subprocess.Popen([exe, *flags, url], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _cpu_seconds(pid: int) -> float:
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return 0.0


def _wait_until_idle(browser: int, busy: float = 0.3, window: float = 10.0, limit: float = 1200.0) -> float:
    """Wall seconds until the browser's renderers use less than `busy` of a core over `window` s."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < limit:
        tree = _children()
        renderers = [k for k in _descendants(browser, tree) if "--type=renderer" in _cmdline(k)]
        before = sum(_cpu_seconds(k) for k in renderers)
        time.sleep(window)
        if sum(_cpu_seconds(k) for k in renderers) - before < busy * window:
            break
    return time.monotonic() - t0


def screenshot(debug_port: int, out: Path) -> None:
    """A PNG of the browser's page over the DevTools protocol (needs `pip install websocket-client`)."""
    import base64
    import json
    import urllib.request

    import websocket

    tabs = json.load(urllib.request.urlopen(f"http://127.0.0.1:{debug_port}/json"))
    page = next(t for t in tabs if t.get("type") == "page")
    ws = websocket.create_connection(page["webSocketDebuggerUrl"], timeout=60, suppress_origin=True)
    try:
        ws.send(json.dumps({"id": 1, "method": "Page.captureScreenshot", "params": {"format": "png"}}))
        while (msg := json.loads(ws.recv())).get("id") != 1:
            pass
    finally:
        ws.close()
    out.write_bytes(base64.b64decode(msg["result"]["data"]))
    print(f"  screenshot {out} ({out.stat().st_size} bytes)")


class MessageClock:
    """The latest message time seen on the bus (truth messages, 1 Hz of message time)."""

    def __init__(self, session: zenoh.Session) -> None:
        self.t = 0.0
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber("nutmon/*/truth", self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        t = float(codec.decode(sample.payload.to_bytes()).get("t", 0.0))
        with self._lock:
            self.t = max(self.t, t)

    def close(self) -> None:
        self._sub.undeclare()


def run_once(args: argparse.Namespace, sink: str) -> dict:
    hours, speed, browser, rate, shot = args.hours, args.speed, args.browser, args.rate, args.screenshot
    port = free_port()
    hub = f"tcp/127.0.0.1:{port}"
    peer = ["--connect", hub, "--listen", "tcp/127.0.0.1:0"]
    web_port, grpc_port, debug_port = free_port(), free_port(), free_port()
    tmp = tempfile.TemporaryDirectory()
    procs: dict[str, subprocess.Popen] = {}
    samples: list[tuple[float, dict[str, float]]] = []
    try:
        procs["monitor"] = spawn_nutmon(["monitor", "--quiet", "--listen", hub])
        time.sleep(1.5)
        view = ["view", "--rate", f"{rate:g}", *peer]
        if sink == "web":
            view += ["--web", "--web-port", str(web_port), "--grpc-port", str(grpc_port)]
            view += ["--server-memory-limit", args.server_memory_limit]
        else:
            view += ["-o", str(Path(tmp.name) / "live.rrd")]
        procs["view"] = spawn_nutmon(view)
        time.sleep(4.0)
        if browser and sink == "web":
            url = web_viewer_url("127.0.0.1", web_port, grpc_port)  # what nutmon view prints
            procs["browser"] = _chromium(url, str(Path(tmp.name) / "profile"), debug_port)
            time.sleep(20.0)  # the web viewer loads (wasm) before data flows
        with zenoh.open(session_config(connect=[hub])) as session:
            clock = MessageClock(session)
            procs["sim"] = spawn_nutmon(
                [
                    "sim",
                    "galileo_low_spin",
                    "--speed",
                    f"{speed:g}",
                    "--rate",
                    "10",
                    "--duration",
                    f"{hours * 3600:g}",
                    *peer,
                ]
            )
            while procs["sim"].poll() is None:
                tree = _children()
                row = {name: _rss_mb(p.pid) for name, p in procs.items() if name != "browser"}
                view_kids = _descendants(procs["view"].pid, tree)
                row["rerun server"] = sum(_rss_mb(k) for k in view_kids)
                if "browser" in procs:
                    kids = [procs["browser"].pid, *_descendants(procs["browser"].pid, tree)]
                    renderers = [_rss_mb(k) for k in kids if "--type=renderer" in _cmdline(k)]
                    row["browser renderer"] = max(renderers, default=0.0)
                    row["browser total"] = sum(_rss_mb(k) for k in kids)
                samples.append((clock.t, row))
                if len(samples) % 15 == 1:
                    print(
                        f"  t {clock.t:8.0f} s  " + "  ".join(f"{k} {v:.0f}" for k, v in row.items()),
                        flush=True,
                    )
                time.sleep(2.0)
            clock.close()
        time.sleep(3.0)  # the view drains what is queued
        if "browser" in procs:
            # the web viewer ingests behind the run (software rendering): wait until it idles
            caught_up = _wait_until_idle(procs["browser"].pid)
            tree = _children()
            kids = [procs["browser"].pid, *_descendants(procs["browser"].pid, tree)]
            renderers = [_rss_mb(k) for k in kids if "--type=renderer" in _cmdline(k)]
            samples[-1][1]["browser renderer"] = max(renderers, default=0.0)
            samples[-1][1]["browser total"] = sum(_rss_mb(k) for k in kids)
            print(f"  the browser caught up {caught_up:.0f} s after the run's end", flush=True)
            if shot is not None:
                screenshot(debug_port, shot)
        stop = time.monotonic()
        procs["view"].send_signal(signal.SIGINT)  # it flushes what it holds to the viewer, then exits
        _, err = procs["view"].communicate(timeout=600)
        rows = next((line for line in err.splitlines() if "rows logged" in line), err[-300:])
        rows += f"; the view stopped {time.monotonic() - stop:.1f} s after SIGINT"
        warnings = [line for line in err.splitlines() if "WARN" in line or "ERROR" in line]
        rows += "".join(f"\n  rerun: {line}" for line in warnings[:10])
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs.values():
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
        tmp.cleanup()
    return {"sink": sink, "samples": samples, "rows": rows, "speed": speed, "hours": hours}


def report(result: dict) -> None:
    samples = [(t, row) for t, row in result["samples"] if t > 0]
    if len(samples) < 4:
        print(f"{result['sink']}: too few samples ({len(samples)})")
        return
    t_end = samples[-1][0]
    print(
        f"\n== sink {result['sink']}: {t_end / 3600:.2f} h of message time at x{result['speed']:g}, "
        f"{len(samples)} samples; {result['rows']}"
    )
    print(f"{'process':18s} {'start MB':>9s} {'end MB':>8s} {'peak MB':>8s} {'MB/h (2nd half)':>16s}")
    for name in samples[0][1]:
        t = [s[0] for s in samples]
        v = [s[1].get(name, 0.0) for s in samples]
        half = [i for i, ti in enumerate(t) if ti >= t_end / 2]
        i0, i1 = half[0], half[-1]
        slope = (v[i1] - v[i0]) / max((t[i1] - t[i0]) / 3600, 1e-9)
        print(f"{name:18s} {v[0]:9.1f} {v[-1]:8.1f} {max(v):8.1f} {slope:16.1f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=3.0, help="message hours (default 3)")
    ap.add_argument("--speed", type=float, default=100.0, help="simulator speed (default 100)")
    ap.add_argument("--rate", type=float, default=10.0, help="view rows per entity per message second")
    ap.add_argument("--sink", nargs="+", default=["web", "file"], choices=["web", "file"])
    ap.add_argument("--browser", action="store_true", help="a headless Chromium shows the web viewer")
    ap.add_argument("--screenshot", type=Path, help="with --browser: a PNG of the web viewer at the end")
    ap.add_argument("--server-memory-limit", default=SERVER_MEMORY_LIMIT, help="passed to nutmon view")
    args = ap.parse_args()
    for sink in args.sink:
        report(run_once(args, sink))


if __name__ == "__main__":
    main()
