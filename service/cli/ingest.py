"""`nutmon import DATA --mapping MAP.toml --spacecraft SC.toml -o RUN.mcap`: your own telemetry (CSV,
Parquet, .npz) as a recording like the recorder's, for `monitor --input`, `replay`, `view`, `report` and
Foxglove. The mapping's keys: service/ingest/README.md."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from nutmon.schemas.errors import UsageError
from nutmon.service.cli.progress import Progress

__all__ = ["PARSERS", "add_import_parser"]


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


PARSERS = {"import": add_import_parser}
