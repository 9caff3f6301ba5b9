"""`nutmon import DATA --mapping MAP.toml --spacecraft SC.toml -o RUN.mcap`: your own telemetry (CSV,
Parquet, .npz) as a recording like the recorder's, for `monitor --input`, `replay`, `view`, `report` and
Foxglove. The mapping's keys: service/ingest/README.md."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from nutmon.schemas.errors import UsageError
from nutmon.service.cli.progress import Progress

__all__ = ["PARSERS", "add_export_parser", "add_import_parser"]


def add_import_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "import",
        help="telemetry of your own (CSV, Parquet, .npz) as a nutmon recording",
        description="Reads a telemetry table, maps its columns (units, axes, time) as the mapping file "
        "says, puts the samples on nutmon's time grid (gaps kept and counted, repeats and disorder by the "
        "mapping's policy) and writes a recording like the recorder's, with the spacecraft file's "
        "description as its configuration. Exit 2, naming the file, row and column, when the data do not "
        "fit the mapping; nothing is written then.",
    )
    p.add_argument("data", type=Path, metavar="DATA", help="a .csv (.csv.gz, .tsv), .parquet or .npz file")
    p.add_argument("--mapping", type=Path, required=True, metavar="MAP.toml", help="where each quantity is")
    p.add_argument(
        "--spacecraft", required=True, metavar="SC.toml|PRESET", help="the spacecraft the data are of"
    )
    p.add_argument("-o", "--output", type=Path, required=True, metavar="RUN.mcap", help="the recording")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from nutmon.service.ingest import load_mapping, write_recording
    from nutmon.service.ingest.offline import read_samples
    from nutmon.sim.files.spacecraft_file import load_spacecraft

    if args.output.exists() and args.output.resolve() == args.data.resolve():
        raise UsageError([f"-o: {args.output} is the input; write another file"], "nutmon import")
    mapping = load_mapping(args.mapping)
    craft = load_spacecraft(args.spacecraft)
    samples, summary = read_samples(args.data, mapping)
    source = {"data": str(args.data), "mapping": str(args.mapping), "spacecraft": str(args.spacecraft)}
    with Progress(f"nutmon import: {args.output}", summary.span_s) as progress:
        n = write_recording(args.output, samples, summary, craft, mapping, source, progress.update)
        progress.update(summary.span_s)
    print(f"nutmon import: {args.output}: {n} messages ({mapping.craft or craft.id})", file=sys.stderr)
    for line in summary.lines():
        print(f"  {line}", file=sys.stderr)
    return 0


def add_export_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export",
        help="a recording's telemetry, estimates, events and housekeeping as CSV or Parquet tables",
        description="One table per message type (telemetry, estimate, event, housekeeping), one row per "
        "message, nested fields flattened (identified.k -> identified_k, an interval tau_95 -> "
        "tau_95_lo, tau_95_hi, rates -> rates_x, rates_y, rates_z), with each message's log time; units "
        "in the Parquet schema's field metadata, or in <table>.units.csv beside a CSV. A recording without "
        "monitor outputs has a telemetry table only: `nutmon monitor --input RUN.mcap -o OUT.mcap` adds "
        "them.",
    )
    p.add_argument("recording", type=Path, metavar="RUN.mcap", help="the recording to export")
    p.add_argument("--format", choices=("csv", "parquet"), default="parquet", help="default parquet")
    p.add_argument("-o", "--output", type=Path, metavar="DIR", help="default: RUN beside the recording")
    p.set_defaults(run=run_export)


def run_export(args: argparse.Namespace) -> int:
    from nutmon.schemas.errors import InputFileError, RecordingError
    from nutmon.service.recording.export import export_recording
    from nutmon.service.recording.mcap import ReadReport, damage_status

    out = args.output if args.output is not None else args.recording.with_suffix("")
    report = ReadReport()
    try:
        written = export_recording(args.recording, out, args.format, report)
    except RecordingError as exc:
        raise InputFileError([str(exc)], str(args.recording)) from None
    for path in written.values():
        print(f"nutmon export: {path}", file=sys.stderr)
    if not written:
        print(f"nutmon export: {args.recording} holds no telemetry or monitor outputs", file=sys.stderr)
    return damage_status("nutmon export", args.recording, report)


PARSERS = {"import": add_import_parser, "export": add_export_parser}
