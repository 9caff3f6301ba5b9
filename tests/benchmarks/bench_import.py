"""How fast `nutmon import` reads tables: rows/s of CSV and Parquet, read and put on the time grid
(`read_columns` + `normalise`), and the whole import (with the MCAP recording written), medians of
repeats. Issue 35's goals: 200,000 rows/s for CSV and 1,000,000 for Parquet.

    python tests/benchmarks/bench_import.py [--rows N] [--repeats R]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nutmon.service.ingest import load_mapping, normalise, read_columns, write_recording
from nutmon.sim.files.spacecraft_file import load_spacecraft
from records import Record
from support import median_time

HERE = Path(__file__).resolve().parents[1] / "reference" / "basilisk_telemetry"


def make_tables(rows: int, where: Path) -> tuple[Path, Path]:
    """A CSV and a Parquet of `rows` samples at 10 Hz in the Basilisk files' layout."""
    import pyarrow as pa
    import pyarrow.csv as pcsv
    import pyarrow.parquet as pq

    rng = np.random.default_rng(1)
    t = np.datetime64("2026-03-01T00:00:00", "ns") + (np.arange(rows) * 100_000_000).astype("timedelta64[ns]")
    spin = 18.9
    phase = 0.23 * np.arange(rows) / 10.0
    table = pa.table({
        "utc": pa.array(np.datetime_as_string(t, unit="ms", timezone="UTC")),
        "gyro_a": 0.4 * np.sin(phase) + rng.normal(0, 6e-4, rows),
        "gyro_b": 0.4 * np.cos(phase) + rng.normal(0, 6e-4, rows),
        "gyro_c": spin + rng.normal(0, 6e-4, rows),
        "boom_angle": 0.1 * np.sin(phase + 0.3),
    })  # fmt: skip
    csv, parquet = where / "big.csv", where / "big.parquet"
    pcsv.write_csv(table, csv)
    pq.write_table(table, parquet)
    return csv, parquet


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rows", type=int, default=1_000_000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    mapping = load_mapping(HERE / "mapping.toml")
    craft = load_spacecraft(HERE / "rig_boom.toml")
    record = Record("import", {"rows": args.rows, "repeats": args.repeats})
    with tempfile.TemporaryDirectory() as tmp:
        csv, parquet = make_tables(args.rows, Path(tmp))
        for name, path in (("csv", csv), ("parquet", parquet)):
            read = median_time(lambda p=path: normalise(read_columns(p, mapping), mapping), args.repeats)
            out = Path(tmp) / f"{name}.mcap"

            def whole_import(p: Path = path, o: Path = out) -> None:
                write_recording(o, *normalise(read_columns(p, mapping), mapping), craft, mapping, {})

            whole = median_time(whole_import, args.repeats)
            size = out.stat().st_size / 1e6
            record.add(
                f"{name}: read and the time grid", args.rows / read, "rows/s", f"median of {args.repeats}"
            )
            goal = "goal >= 200,000" if name == "csv" else "goal >= 1,000,000"
            record.add(f"{name}: the whole import (recording written)", args.rows / whole, "rows/s", goal)
            print(
                f"{name:8} {args.rows} rows: read + grid {args.rows / read:12,.0f} rows/s ({read:.2f} s); "
                f"whole import {args.rows / whole:10,.0f} rows/s ({whole:.1f} s, {size:.0f} MB)"
            )

    record.write()


if __name__ == "__main__":
    main()
