"""A headless-browser screenshot of `nutmon view RECORDING --web`: what the README's screenshots are.

    python tests/benchmarks/screenshot_view.py recordings/galileo_low_spin.mcap out.png [--wait 45]

Converts and serves the recording with `nutmon view --web`, opens Debian's Chromium headless on it
(software rendering), waits until the renderer is idle (or --wait s), and captures the page over the
DevTools protocol (needs `pip install websocket-client`). It opens the address `nutmon view` prints,
as a user would, and exits 1 unless the capture shows data: pixels of the w_x and w_y series' colours
(an empty welcome page has none). Not part of the test run (Chromium is not on a fresh machine).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_view_memory import _chromium, _wait_until_idle, screenshot

from nutmon.schemas.bus import free_port

SERIES_COLOURS = ((31, 119, 180), (255, 127, 14))  # w_x, w_y (rerun_view._STYLES)
MIN_DATA_PIXELS = 500  # the bare welcome page: 62 (its warning and a button); thruster_step: 3795


def data_pixels(png: Path) -> int:
    """Pixels within a small distance of the rate series' colours in a screenshot."""
    import matplotlib.image
    import numpy as np

    rgb = (matplotlib.image.imread(str(png))[..., :3] * 255).astype(int)
    return int(sum((np.abs(rgb - np.array(c)).sum(axis=-1) < 40).sum() for c in SERIES_COLOURS))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recording", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--wait", type=float, default=45.0, help="at least this many s before the capture")
    ap.add_argument("--size", default="1600,1000", help="the browser window, W,H (e.g. a laptop's 1280,720)")
    args = ap.parse_args()
    web, grpc, debug = free_port(), free_port(), free_port()
    argv = ["view", str(args.recording), "--web", f"--web-port={web}", f"--grpc-port={grpc}"]
    view = subprocess.Popen(
        [sys.executable, "-m", "nutmon.service.cli", *argv],
        stderr=subprocess.PIPE,
        text=True,
    )
    browser = None
    try:
        assert view.stderr is not None
        url = None
        for line in view.stderr:  # the conversion first; then the server is up
            if "web viewer at" in line:
                url = line.split("web viewer at ", 1)[1].split()[0]  # the printed address, as a user opens it
                break
        assert url is not None, "nutmon view printed no address"
        time.sleep(3.0)
        with tempfile.TemporaryDirectory() as profile:
            browser = _chromium(url, profile, debug, args.size)
            time.sleep(args.wait)
            print(f"  idle after {_wait_until_idle(browser.pid):.0f} s more")
            screenshot(debug, args.out)
        seen = data_pixels(args.out)
        print(f"  data on the page: {seen} pixels of the rate series' colours")
        if seen < MIN_DATA_PIXELS:
            print("  no data seen: the printed address shows an empty viewer", file=sys.stderr)
            return 1
    finally:
        if browser is not None:
            browser.terminate()
            browser.wait(timeout=30)
        view.terminate()
        view.wait(timeout=30)
    return 0


if __name__ == "__main__":
    sys.exit(main())
