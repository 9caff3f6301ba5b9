"""Your own telemetry in (service/ingest): tables of another simulator's runs, mapped from their own
units, axes and times, give the monitor what a nutmon recording of the same samples gives; untidy and
malformed files are handled as README.md there says.

The independent truth is Basilisk (tests/reference/basilisk_telemetry/: runs of a hinge whose true K
and b differ from the design the monitor is told, written as a ground archive would be).
"""

from __future__ import annotations

import gzip
import json
import math
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from nutmon.schemas.types import EventState, IdentificationState
from nutmon.service.cli import main
from nutmon.service.ingest import load_mapping, normalise, read_columns
from nutmon.service.ingest.offline import monitor_table
from nutmon.service.monitor import MonitorSettings
from nutmon.service.recording.mcap import read_messages, recording_info
from nutmon.service.recording.offline import monitor_recording
from nutmon.sim.analysis import theory
from nutmon.sim.analysis.exact import exact_tau
from nutmon.sim.files.spacecraft_file import load_spacecraft

HERE = Path(__file__).parent / "reference" / "basilisk_telemetry"
CASES = json.loads((HERE / "cases.json").read_text())
MAPPING = HERE / "mapping.toml"
CRAFT = HERE / "rig_boom.toml"


@cache  # a run's outputs are read, never changed: one monitor run per table and mapping per worker
def _run(path: Path, mapping: Path = MAPPING):
    """(estimates, events) of the monitor over a table."""
    _, outputs = monitor_table(path, load_mapping(mapping), load_spacecraft(CRAFT), MonitorSettings())
    estimates, events = [], []
    for key, msg in outputs:
        (estimates if key.endswith("/estimate") else events if key.endswith("/event") else []).append(msg)
    return estimates, events


# the tests that run the monitor over the Basilisk tables share one worker, and so `_run`'s cache
BASILISK = pytest.mark.xdist_group("basilisk-tables")


@BASILISK
@pytest.mark.parametrize("case", CASES["cases"], ids=[c["name"] for c in CASES["cases"]])
def test_another_simulators_broken_hinge_is_identified_and_said(case: dict) -> None:
    """Basilisk runs at 1e-5 rad/s: K and b within 5 % of the truth after 3 tau and their intervals
    holding it, the measured margin within 0.01 of Eq. 39's at the true K, and DAMPER_DEGRADED and
    SPRING_MISMATCH raised when and only when the hinge is off design (issue 34)."""
    estimates, events = _run(HERE / case["file"])
    craft = load_spacecraft(CRAFT)
    mp, spin = craft.mass_properties, CASES["spin_rate"]
    K, b = case["K"], case["b"]
    true_margin = float(theory.stability_margin(mp, K, spin, craft.j0))  # Eqs. 39-40 at the true K
    last = [
        e
        for e in estimates
        if e.identified is not None and e.identified.state == IdentificationState.IDENTIFIED
    ]
    assert last, "never identified"
    ident = last[-1].identified
    assert last[-1].t > 3 * 400.0
    assert abs(ident.k / K - 1) < 0.05 and ident.k_95[0] <= K <= ident.k_95[1], ident
    assert abs(ident.b / b - 1) < 0.05 and ident.b_95[0] <= b <= ident.b_95[1], ident
    assert abs(ident.margin - true_margin) < 0.01
    raised = {e.name for e in events if e.state == EventState.RAISED}
    design = CASES["design"]
    assert ("DAMPER_DEGRADED" in raised) == (abs(b / design["b"] - 1) > 0.1), raised
    assert ("SPRING_MISMATCH" in raised) == (abs(K / design["K"] - 1) > 0.1), raised
    assert "WOBBLE_DIVERGING" not in raised and "DAMPER_STALLED" not in raised


def _untidy(tmp_path: Path) -> tuple[Path, Path, np.ndarray]:
    """The nominal run with 1 % of its rows missing, a few repeated and a few swapped, in another column
    order and delimiter; as CSV and Parquet. With the rows kept (the source's row numbers, sorted)."""
    rng = np.random.default_rng(35)
    with gzip.open(HERE / "nominal.csv.gz", "rt") as f:
        header, *lines = f.read().splitlines()
    n = len(lines)
    keep = np.sort(rng.choice(n, size=n - n // 100, replace=False))
    rows = [lines[i] for i in keep]
    for i in rng.choice(len(rows) - 1, size=20, replace=False):  # repeats
        rows.insert(int(i) + 1, rows[int(i)])
    for i in rng.choice(len(rows) - 1, size=10, replace=False):  # neighbours swapped
        rows[i], rows[i + 1] = rows[i + 1], rows[i]
    names = header.split(",")
    order = [4, 0, 3, 1, 2]  # another column order
    csv = tmp_path / "untidy.csv"
    csv.write_text(
        ";".join(names[j] for j in order)
        + "\n"
        + "\n".join(";".join(r.split(",")[j] for j in order) for r in rows)
        + "\n"
    )
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = list(zip(*(r.split(",") for r in rows), strict=True))
    table = pa.table(
        {
            names[0]: pa.array(cols[0]),
            **{names[j]: pa.array(np.array(cols[j], dtype=float)) for j in range(1, 5)},
        }
    )
    parquet = tmp_path / "untidy.parquet"
    pq.write_table(table, parquet)
    return csv, parquet, keep


def test_an_untidy_csv_and_parquet_give_what_a_recording_of_the_same_samples_gives(tmp_path: Path) -> None:
    csv, parquet, keep = _untidy(tmp_path)
    mapping = load_mapping(MAPPING)
    samples, summary = normalise(read_columns(csv, mapping), mapping)
    with gzip.open(HERE / "nominal.csv.gz", "rt") as f:
        n = len(f.read().splitlines()) - 1
    assert summary.kept == len(keep) and summary.repeated == 20 and summary.out_of_order >= 10
    assert summary.missing == n - len(keep) and summary.gaps > 0 and summary.conflicting == 0
    out = tmp_path / "run.mcap"
    assert (
        main(["import", str(csv), "--mapping", str(MAPPING), "--spacecraft", str(CRAFT), "-o", str(out)]) == 0
    )
    info = recording_info(out)
    assert info.channels  # the recorder's layout: a config and a telemetry channel
    msgs = list(read_messages(out))
    assert msgs[0].key.endswith("/config") and sum(m.key.endswith("/telemetry") for m in msgs) == len(keep)
    # the same samples, once read from the clean file directly: the same seqs and times
    clean, _ = normalise(read_columns(HERE / "nominal.csv.gz", mapping), mapping)
    assert np.array_equal(samples.seq, clean.seq[keep]) and np.array_equal(samples.t, clean.t[keep])
    finals = []
    for outputs in (
        monitor_recording(out, MonitorSettings()),
        monitor_table(csv, mapping, load_spacecraft(CRAFT), MonitorSettings())[1],
        monitor_table(parquet, mapping, load_spacecraft(CRAFT), MonitorSettings())[1],
    ):
        est = [m for k, m in outputs if k.endswith("/estimate") and m.tau is not None]
        finals.append((est[-1].tau, est[-1].tau_95))
    tau, (lo, hi) = finals[0]
    assert all(abs(f[0] / tau - 1) < 1e-9 for f in finals), finals
    truth = 481.69  # the exact tau of the design hinge (basilisk_hinged_boom.json, large_boom_3.15rpm)
    assert lo <= truth <= hi and math.isfinite(tau)


BAD_MAPPINGS = {
    "unknown key": ("[time]\ncolumn = 'utc'\ncolum = 'x'\n", "time.colum"),
    "a reflection": ("to_body = [[1,0,0],[0,1,0],[0,0,-1]]", "reflection"),
    "a unit": ("unit = 'furlong/s'", "rates.unit"),
    "missing column": ("columns = ['gyro_a', 'gyro_b', 'gyro_x']", "'gyro_x'"),
    "numbers without an epoch": ("[time]\ncolumn = 'utc'\nunit = 's'\n", "time.epoch"),
}


def _mapping_with(tmp_path: Path, change: str) -> Path:
    text = MAPPING.read_text()
    if change.startswith("[time]"):
        text = text.replace('[time]\ncolumn = "utc"              # ISO-8601 UTC strings\n', change)
    elif change.startswith("to_body"):
        text = text.replace("to_body = [[0, 1, 0], [-1, 0, 0], [0, 0, 1]]", change)
    elif change.startswith("unit"):
        text = text.replace('unit = "deg/s"', change)
    else:
        text = text.replace('columns = ["gyro_a", "gyro_b", "gyro_c"]', change)
    path = tmp_path / "map.toml"
    path.write_text(text)
    return path


def _bad_tables(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    with gzip.open(HERE / "nominal.csv.gz", "rt") as f:
        head = f.read().splitlines()[:200]
    out = {}

    def table(name: str, lines: list[str]) -> Path:
        p = tmp_path / f"{name}.csv"
        p.write_text("\n".join(lines) + ("\n" if lines else ""))
        return p

    bad = list(head)
    bad[57] = bad[57].replace(bad[57].split(",")[2], "0.37x", 1)
    out["a bad cell"] = (table("cell", bad), "row 57, column 'gyro_b'")
    bad = list(head)
    bad[90] = "2026-03-01 noon," + bad[90].split(",", 1)[1]
    out["a bad time"] = (table("time", bad), "row 90, column 'utc'")
    out["an empty file"] = (table("empty", []), "empty")
    out["a header only"] = (table("header", head[:1]), "no data rows")
    short = list(head)
    short[33] = ",".join(short[33].split(",")[:3])
    out["a short row"] = (table("short", short), "row 33")
    (tmp_path / "junk.parquet").write_bytes(b"PAR1" + b"\0" * 64)
    out["not parquet"] = (tmp_path / "junk.parquet", "cannot read it as parquet")
    out["an unknown format"] = (
        table("x", head).rename(tmp_path / "x.xlsx") or tmp_path / "x.xlsx",
        "unknown format",
    )
    out["no such file"] = (tmp_path / "nothing.csv", "no such file")
    return out


@pytest.mark.parametrize("what", list(BAD_MAPPINGS))
def test_a_mapping_that_does_not_fit_exits_2_naming_the_key_and_writes_nothing(
    tmp_path, capsys, what
) -> None:
    change, expected = BAD_MAPPINGS[what]
    out = tmp_path / "run.mcap"
    args = ["import", str(HERE / "nominal.csv.gz"), "--mapping", str(_mapping_with(tmp_path, change))]
    assert main([*args, "--spacecraft", str(CRAFT), "-o", str(out)]) == 2
    assert expected in capsys.readouterr().err
    assert not out.exists() and not list(tmp_path.glob("*.partial"))


def test_tables_that_do_not_fit_exit_2_naming_the_place_and_write_nothing(tmp_path, capsys) -> None:
    for what, (path, expected) in _bad_tables(tmp_path).items():
        out = tmp_path / "run.mcap"
        code = main(
            ["import", str(path), "--mapping", str(MAPPING), "--spacecraft", str(CRAFT), "-o", str(out)]
        )
        err = capsys.readouterr().err
        assert code == 2 and expected in err and str(path) in err, (what, err)
        assert not out.exists() and not list(tmp_path.glob("*.partial")), what
    # rates in deg/s that the mapping says are rad/s: beyond 10 rad/s, named
    wrong = _mapping_with(tmp_path, 'unit = "rad/s"')
    out = tmp_path / "run.mcap"
    assert (
        main(
            [
                "import",
                str(HERE / "nominal.csv.gz"),
                "--mapping",
                str(wrong),
                "--spacecraft",
                str(CRAFT),
                "-o",
                str(out),
            ]
        )
        == 2
    )
    assert "is rates.unit right?" in capsys.readouterr().err and not out.exists()


def test_the_tools_take_an_imported_recording_as_a_live_one(tmp_path: Path, capsys) -> None:
    """recording info, report and view read the imported file as they read the recorder's."""
    run = tmp_path / "stiff.mcap"
    args = ["--mapping", str(MAPPING), "--spacecraft", str(CRAFT), "-o", str(run)]
    assert main(["import", str(HERE / "stiff.csv.gz"), *args]) == 0
    # the monitor over the table directly, the spacecraft named as the issue names it (--spacecraft)
    direct = ["monitor", "--quiet", "--input", str(HERE / "stiff.csv.gz"), "--mapping", str(MAPPING)]
    assert main([*direct, "--spacecraft", str(CRAFT)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert main(["monitor", "--quiet", "--input", str(run)]) == 0
    assert capsys.readouterr().out.splitlines() == lines  # the imported recording's outputs, line for line
    assert main(["recording", "info", str(run)]) == 0
    info = capsys.readouterr().out
    assert "writer=nutmon import" in info and "model=measured" in info and "rows=24001" in info
    assert main(["report", str(run), "-o", str(tmp_path / "stiff.html")]) == 0
    html = (tmp_path / "stiff.html").read_text()
    assert "rig-boom" in html and "SPRING_MISMATCH" in html
    assert main(["view", str(run), "-o", str(tmp_path / "stiff.rrd")]) == 0
    assert (tmp_path / "stiff.rrd").stat().st_size > 10_000


def _packets(tmp_path: Path) -> tuple[Path, Path]:
    """The nominal run as CCSDS space packets (APID 100, float64 fields, time in s from an epoch),
    with its ccsdspy definition and a mapping; (packets, mapping)."""
    import ccsdspy

    definition = tmp_path / "nutation_tm.csv"
    definition.write_text(
        "name,data_type,bit_length\nTIME,float,64\nGYRO_A,float,64\nGYRO_B,float,64\nGYRO_C,float,64\nBOOM,float,64\n"
    )
    with gzip.open(HERE / "nominal.csv.gz", "rt") as f:
        _, *lines = f.read().splitlines()
    cells = [line.split(",") for line in lines]
    epoch = np.datetime64("2026-03-01T00:00:00", "ns")
    t = (np.array([c[0].rstrip("Z") for c in cells], dtype="datetime64[ns]") - epoch).astype(np.int64) / 1e9
    data = {
        "TIME": t,
        **{
            k: np.array([float(c[i]) for c in cells])
            for i, k in enumerate(("GYRO_A", "GYRO_B", "GYRO_C", "BOOM"), 1)
        },
    }
    packets = tmp_path / "nominal.bin"
    # packed here (ccsdspy's writer does not wrap the 14-bit sequence count): the primary header of a
    # telemetry packet of APID 100, unsegmented, then the fields big-endian
    n = len(t)
    rec = np.zeros(n, dtype=[("id", ">u2"), ("seq", ">u2"), ("len", ">u2")] + [(k, ">f8") for k in data])
    rec["id"], rec["seq"], rec["len"] = 100, (3 << 14) | (np.arange(n) & 0x3FFF), 40 - 1
    for k, v in data.items():
        rec[k] = v
    packets.write_bytes(rec.tobytes())
    decoded = ccsdspy.FixedLength.from_file(str(definition)).load(str(packets))  # the field's decoder agrees
    assert np.array_equal(decoded["GYRO_B"], data["GYRO_B"])
    mapping = tmp_path / "packets.toml"
    mapping.write_text(
        MAPPING.read_text()
        .replace(
            'column = "utc"              # ISO-8601 UTC strings',
            'column = "TIME"\nunit = "s"\nepoch = "2026-03-01T00:00:00Z"',
        )
        .replace('["gyro_a", "gyro_b", "gyro_c"]', '["GYRO_A", "GYRO_B", "GYRO_C"]')
        .replace('column = "boom_angle"', 'column = "BOOM"')
        + '\n[ccsds]\ndefinition = "nutation_tm.csv"\napid = 100\n'
    )
    return packets, mapping


def test_ccsds_packets_of_the_same_data_give_the_same_answers(tmp_path: Path) -> None:
    packets, mapping = _packets(tmp_path)
    craft = load_spacecraft(CRAFT)
    finals = []
    for path, m in ((HERE / "nominal.csv.gz", MAPPING), (packets, mapping)):
        _, outputs = monitor_table(path, load_mapping(m), craft, MonitorSettings())
        est = [msg for k, msg in outputs if k.endswith("/estimate") and msg.tau is not None]
        finals.append((est[-1].t, est[-1].tau, est[-1].identified.k))
    assert finals[0] == pytest.approx(finals[1], rel=1e-9)


def test_packets_that_do_not_frame_exit_2_naming_the_packet(tmp_path: Path, capsys) -> None:
    packets, mapping = _packets(tmp_path)
    data = packets.read_bytes()
    size = 6 + 40
    bad = {}
    bad["cut"] = (
        data[: -size // 2],
        f"packet {len(data) // size} at byte {(len(data) // size - 1) * size}: cut",
    )
    corrupt = bytearray(data)
    corrupt[99 * size + 5] ^= 0x10  # packet 100's length field
    bad["length"] = (bytes(corrupt), f"packet 100 at byte {99 * size} (APID 100) declares")
    bad["empty"] = (b"", "empty: no packets")
    for what, (content, expected) in bad.items():
        path = tmp_path / f"{what}.bin"
        path.write_bytes(content)
        out = tmp_path / "run.mcap"
        code = main(
            ["import", str(path), "--mapping", str(mapping), "--spacecraft", str(CRAFT), "-o", str(out)]
        )
        err = capsys.readouterr().err
        assert code == 2 and expected in err, (what, err)
        assert not out.exists()
    # a definition that is not there: the mapping is refused
    text = mapping.read_text().replace("nutation_tm.csv", "missing.csv")
    (tmp_path / "nodef.toml").write_text(text)
    code = main(
        [
            "import",
            str(packets),
            "--mapping",
            str(tmp_path / "nodef.toml"),
            "--spacecraft",
            str(CRAFT),
            "-o",
            str(tmp_path / "x.mcap"),
        ]
    )
    assert code == 2 and "ccsds.definition" in capsys.readouterr().err


def test_more_inputs_that_do_not_fit_exit_2_and_write_nothing(tmp_path: Path, capsys) -> None:
    """A repeat refused by the mapping's policy, a Parquet footer declaring 2 GB of metadata, numbers
    where ISO times are expected."""
    csv, parquet, _ = _untidy(tmp_path)
    strict = tmp_path / "strict.toml"
    strict.write_text(MAPPING.read_text() + '\n[rows]\nduplicates = "error"\n')
    huge = tmp_path / "huge.parquet"
    data = bytearray(parquet.read_bytes())
    data[-8:-4] = (2**31 - 1).to_bytes(4, "little")  # the footer's declared metadata length
    huge.write_bytes(bytes(data))
    numbers = tmp_path / "numbers.csv"
    numbers.write_text("utc,gyro_a,gyro_b,gyro_c,boom_angle\n0.0,0,0,18.9,0\n0.1,0,0,18.9,0\n")
    for path, mapping, expected in (
        (csv, strict, 'rows.duplicates = "error"'),
        (huge, MAPPING, "cannot read it as parquet"),
        (numbers, MAPPING, "is not an ISO-8601 time"),
    ):
        out = tmp_path / "run.mcap"
        code = main(
            ["import", str(path), "--mapping", str(mapping), "--spacecraft", str(CRAFT), "-o", str(out)]
        )
        err = capsys.readouterr().err
        assert code == 2 and expected in err and str(path) in err, (path, err)
        assert not out.exists()


@BASILISK
@pytest.mark.parametrize("name", ["nominal", "leak"])
def test_an_archive_without_a_hinge_channel_is_monitored_from_the_gyros_alone(
    tmp_path: Path, name: str, capsys
) -> None:
    """No [hinge] in the mapping: the telemetry says beta null, and the monitor reads the gyros alone.
    tau (and its interval) agree with the run that has the hinge angle; K and b come from the
    eigenvalue alone and still hold the truth (b about 6.5 % 1-sigma here against 1 % with the hinge
    angle: "converging", under the 5 % that DAMPER_DEGRADED waits for, yet far from the design when the
    dashpot leaks); no stall, no divergence and no wobble hinge angle is claimed."""
    case = next(c for c in CASES["cases"] if c["file"].startswith(name))
    mapping = tmp_path / "gyros.toml"
    text = MAPPING.read_text()
    mapping.write_text(text[: text.index("[hinge]")])
    assert load_mapping(mapping).hinge_column is None
    run = tmp_path / "gyros.mcap"
    data = HERE / case["file"]
    args = ["--mapping", str(mapping), "--spacecraft", str(CRAFT), "-o", str(run)]
    assert main(["import", str(data), *args]) == 0
    assert "no hinge channel: beta is null, the monitor reads the gyros alone" in capsys.readouterr().err
    telemetry = [m for m in read_messages(run) if m.key.endswith("/telemetry")]
    assert telemetry and all(b'"beta":null' in m.data for m in telemetry)

    with_hinge, _ = _run(data)
    gyros, events = _run(data, mapping)
    final, ref = gyros[-1], with_hinge[-1]
    assert final.tau is not None and ref.tau is not None
    assert abs(final.tau / ref.tau - 1) < 0.02
    craft = load_spacecraft(CRAFT)
    tau_true = float(exact_tau(craft.mass_properties, case["K"], case["b"], CASES["spin_rate"]))
    assert final.tau_95[0] <= tau_true <= final.tau_95[1]
    assert all(e.wobble.beta is None for e in gyros)
    assert final.nutation_angle == pytest.approx(ref.nutation_angle, rel=0.05)  # Eq. 9's beta in Eq. 19
    ident = final.identified
    # the eigenvalue alone: K as well as with the hinge angle, b several times wider (its shape is gone)
    assert ident is not None and ident.k is not None and ident.b is not None, ident
    assert "eigenvalue alone (no hinge angle)" in ident.reason
    assert ident.state in (IdentificationState.IDENTIFIED, IdentificationState.CONVERGING), ident
    assert ident.k_95[0] <= case["K"] <= ident.k_95[1] and ident.b_95[0] <= case["b"] <= ident.b_95[1]
    raised = {e.name for e in events if e.state == EventState.RAISED}
    assert "DAMPER_STALLED" not in raised and "WOBBLE_DIVERGING" not in raised
    leaking = case["b"] != CASES["design"]["b"]
    assert ("TAU_INCONSISTENT" in raised) == leaking, raised
    assert (ident.b_95[1] < craft.hinge.damping) == leaking  # the leak said, if not yet as an event
    if not leaking:
        return  # the tools once: they read the leak's recording as they read any
    for command in (["view", str(run), "-o", str(tmp_path / "g.rrd")],
                    ["export", str(run), "--format", "csv", "-o", str(tmp_path / "tables")]):  # fmt: skip
        assert main(command) == 0, command
