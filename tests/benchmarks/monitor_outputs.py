"""The monitor's outputs over every reference recording, as SHA-256 digests: a behaviour snapshot.

A refactoring must leave them byte-identical; a change that is meant to alter the monitor's behaviour
rewrites them (`--write`) in the same commit, so the change is visible in review.

    python tests/benchmarks/monitor_outputs.py            # compare (exit 1 if any differ)
    python tests/benchmarks/monitor_outputs.py --write    # record the current outputs' digests
    python tests/benchmarks/monitor_outputs.py --keep DIR # also keep the JSON lines for a diff

Each digest is of `nutmon monitor --quiet --input recordings/NAME.mcap` (stdout, JSON lines).

The digests are of one machine's floating point: on another CPU or libm two of the eight recordings'
outputs differ in last bits (axial_burn and unstable_appendage, between the host the digests were
written on and an AMD EPYC one). On a new machine, take `--keep DIR` before a change and compare the
JSON lines after it. The digests were last written on an AMD EPYC host with AVX-512 (2026-12-20), on
which all eight earlier digests differed, when the command's lines became msgspec's text: every
document parsed equal to the one before. Rewritten 2026-12-22 (same host) for the monitor at the
stability boundary: every estimate gained growth_time_95 and zeta_from_wobble_95; the semantic changes
per recording are listed in the commit that rewrote them (and again, the same day, for the restart's fast
modes trimmed by their bias bound, the free-hinge test and growth at 3 sigma). Rewritten 2026-12-22 on
an Intel Xeon host with AVX-512 (where all eight earlier digests differed) for the hinge's
identification: every estimate gained `identified`; with it removed, every line of all eight parsed
equal to the previous commit's on that host; stiff_spring, stuck_spring and damper_leak added the
same day, and all rewritten for the newest third of the window identified apart (the others: last bits,
and where that third shows another hinge). damper_leak's rewritten 2026-12-22 (Intel) for the fit's
modes made for the identified hinge once it is off design (the others were the same). Rewritten again
that day (Intel): the identification made from the window's own fit, not a held one (axial_burn,
galileo_*, spring_switch: only `identified` differs); damper_leak restarted at 880 s on its changed
hinge (DAMPER_DEGRADED at 927 s, was 1013 s); unstable_appendage's growth times before its fit
converged (the drift fit's nuisance frequency fitted; its events the same). And again that day for
the cost: the hinge identified once per period or a tenth of the fit's span, the restart's fast modes
not looked for again once a window ten of their time constants long showed none (every `identified`
block moves; stiction's held tau 543 -> 524 s inside its [326, 1331]; damper_leak restarted at 919 s,
DAMPER_DEGRADED at 924 s; the other events the same). Rewritten 2026-12-22 on an AMD EPYC host (the
machine changed): on it, all eleven recordings' outputs were byte-identical between f9761c1 (the digests'
commit) and the commit that rewrote them (the import's chunks, the hinge-less monitor path, the view).
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import sys
import time
from pathlib import Path

from nutmon.service.cli import main as nutmon

ROOT = Path(__file__).resolve().parents[2]
DIGESTS = Path(__file__).with_name("monitor_outputs.sha256")


def outputs(recording: Path) -> bytes:
    """What `nutmon monitor --quiet --input RECORDING` prints."""
    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        rc = nutmon(["monitor", "--quiet", "--input", str(recording)])
    if rc != 0:
        raise SystemExit(f"{recording}: nutmon monitor exited {rc}")
    return buffer.getvalue().encode()


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--write", action="store_true", help="write the digests instead of comparing")
    parser.add_argument("--keep", type=Path, metavar="DIR", help="also write each output to DIR/NAME.jsonl")
    args = parser.parse_args()
    expected = {}
    if DIGESTS.exists():
        for line in DIGESTS.read_text().splitlines():
            digest, name = line.split()
            expected[name] = digest
    found, differ = {}, []
    for recording in sorted((ROOT / "recordings").glob("*.mcap")):
        t0 = time.perf_counter()
        data = outputs(recording)
        found[recording.stem] = hashlib.sha256(data).hexdigest()
        if args.keep:
            args.keep.mkdir(parents=True, exist_ok=True)
            (args.keep / f"{recording.stem}.jsonl").write_bytes(data)
        same = found[recording.stem] == expected.get(recording.stem)
        differ += [] if same else [recording.stem]
        lines = data.count(b"\n")
        verdict = "same" if same else "DIFFERENT"
        print(f"{recording.stem:20s} {lines:6d} lines {time.perf_counter() - t0:6.1f} s  {verdict}")
    if args.write:
        DIGESTS.write_text("".join(f"{d} {n}\n" for n, d in found.items()))
        print(f"wrote {DIGESTS}")
        return 0
    print("all identical" if not differ else f"different: {', '.join(differ)}")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
