"""The notebook API (service/notebook): its README's worked example runs as it stands and says what is
true of the Basilisk run it reads; a DataFrame, a table file and the imported recording give the same
estimates; `nutmon export` writes the tables `read_recording` reads."""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
from pathlib import Path

import pandas as pd
import pytest

from nutmon.service.cli import main
from nutmon.service.notebook import monitor_frame, read_recording

ROOT = Path(__file__).resolve().parents[1]
HERE = ROOT / "tests" / "reference" / "basilisk_telemetry"


def test_the_worked_example_runs_and_reads_the_broken_dashpot(monkeypatch) -> None:
    text = (ROOT / "service" / "notebook" / "README.md").read_text()
    code = re.search(r"```python\n(.*?)```", text, re.S)[1]
    monkeypatch.chdir(ROOT)
    out = io.StringIO()
    scope: dict = {}
    with contextlib.redirect_stdout(out):
        exec(compile(code, "notebook/README.md", "exec"), scope)
    printed = out.getvalue()
    assert "DAMPER_DEGRADED" in printed and "units: tau in s, b in N m s/rad" in printed
    last = scope["last"]
    true_b = next(
        c["b"] for c in json.loads((HERE / "cases.json").read_text())["cases"] if c["name"] == "leak"
    )
    assert last.identified_b_95_lo <= true_b <= last.identified_b_95_hi
    assert abs(last.identified_b / true_b - 1) < 0.05


def test_a_frame_a_file_and_the_imported_recording_give_the_same_estimates(tmp_path: Path) -> None:
    mapping, craft = HERE / "mapping.toml", HERE / "rig_boom.toml"
    df = pd.read_csv(HERE / "stiff.csv.gz")
    from_frame = monitor_frame(df, craft, mapping)["estimate"]
    from_file = monitor_frame(HERE / "stiff.csv.gz", craft, mapping)["estimate"]
    run = tmp_path / "stiff.mcap"
    assert (
        main(
            [
                "import",
                str(HERE / "stiff.csv.gz"),
                "--mapping",
                str(mapping),
                "--spacecraft",
                str(craft),
                "-o",
                str(run),
            ]
        )
        == 0
    )
    from_recording = monitor_frame(run)["estimate"]
    for other in (from_file, from_recording):
        pd.testing.assert_series_equal(from_frame["tau"], other["tau"])
        pd.testing.assert_series_equal(from_frame["identified_k"], other["identified_k"])
    with pytest.raises(ValueError, match="mapping"):
        monitor_frame(df, craft)


@pytest.mark.parametrize("fmt", ["parquet", "csv"])
def test_export_writes_the_tables_with_their_units(tmp_path: Path, fmt: str) -> None:
    run, monitored = tmp_path / "run.mcap", tmp_path / "monitored.mcap"
    args = ["--mapping", str(HERE / "mapping.toml"), "--spacecraft", str(HERE / "rig_boom.toml")]
    assert main(["import", str(HERE / "nominal.csv.gz"), *args, "-o", str(run)]) == 0
    assert main(["monitor", "--quiet", "--input", str(run), "-o", str(monitored)]) == 0
    out = tmp_path / "tables"
    assert main(["export", str(monitored), "--format", fmt, "-o", str(out)]) == 0
    frames = read_recording(monitored)
    assert set(frames) == {"telemetry", "estimate", "event", "housekeeping"}
    for name, df in frames.items():
        path = out / f"{name}.{fmt}"
        back = pd.read_parquet(path) if fmt == "parquet" else pd.read_csv(path)
        assert len(back) == len(df) and list(back.columns) == list(df.columns)
    assert frames["estimate"].attrs["units"]["tau_95_lo"] == "s"
    assert frames["telemetry"].attrs["units"]["rates_x"] == "rad/s"
    if fmt == "parquet":
        import pyarrow.parquet as pq

        field = pq.read_schema(out / "estimate.parquet").field("identified_k")
        assert field.metadata[b"unit"] == b"N m/rad"
    else:
        units = pd.read_csv(out / "estimate.units.csv").set_index("column")["unit"]
        assert units["identified_b"] == "N m s/rad"
    assert os.listdir(out)
