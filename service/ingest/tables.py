"""Reading a telemetry table: CSV (any one-character delimiter, a header row, gzip by its name),
Parquet and NumPy `.npz`, the columns a `Mapping` names, as numpy arrays (pyarrow does the parsing).

A cell that is not a number (or a time) is an error naming the file, the row and the column; an empty
cell (or NaN, NA, null) is a missing value, kept as NaN for `samples.normalise` to count and drop.
"""

from __future__ import annotations

import csv
import gzip
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nutmon.schemas.errors import InputFileError
from nutmon.service.ingest.mapping import TIME_UNITS, Mapping

__all__ = ["FORMATS", "Columns", "read_columns", "table_columns", "table_format"]

FORMATS = ("csv", "parquet", "npz", "ccsds")
_NULLS = ["", "NaN", "nan", "NA", "N/A", "null", "NULL", "None"]
_DELIMITERS = (",", ";", "\t", "|")


@dataclass(frozen=True)
class Columns:
    """The mapped columns of a table: t_ns Unix ns (int64; times not given: INT64_MIN), rates (n, 3)
    and hinge (n,) in the data's own units and axes (NaN: missing), row (n,) each row's number in the
    file (1 = the first data row)."""

    t_ns: np.ndarray
    rates: np.ndarray
    hinge: np.ndarray | None  # None: no hinge channel
    row: np.ndarray

    def __len__(self) -> int:
        return len(self.t_ns)


MISSING_TIME = np.iinfo(np.int64).min  # a time cell that is empty


def table_format(path: Path) -> str:
    """The format of a file from its name: .csv (.csv.gz, .tsv, .txt), .parquet (.pq), .npz."""
    name = path.name.lower()
    for suffix, fmt in ((".csv", "csv"), (".tsv", "csv"), (".txt", "csv"), (".parquet", "parquet"),
                        (".pq", "parquet"), (".npz", "npz"), (".ccsds", "ccsds"), (".pkt", "ccsds"),
                        (".bin", "ccsds")):  # fmt: skip
        if name.endswith(suffix) or name.endswith(suffix + ".gz"):
            return fmt
    raise InputFileError([f"unknown format: name it .csv, .parquet, .npz or .bin ({', '.join(FORMATS)})"],
                         str(path))  # fmt: skip


def read_columns(path: str | Path, mapping: Mapping) -> Columns:
    """The mapped columns of a CSV, Parquet or .npz file; InputFileError naming the file, and where one
    applies the row and the column."""
    path = Path(path)
    if not path.is_file():
        raise InputFileError(["no such file"], str(path))
    fmt = table_format(path)
    try:
        if fmt == "npz":
            return _npz(path, mapping)

        if fmt == "ccsds":
            from nutmon.service.ingest.packets import read_packets

            table = read_packets(path, mapping)
        else:
            table = _csv(path, mapping) if fmt == "csv" else _parquet(path, mapping)
    except InputFileError:
        raise
    except (OSError, ValueError, EOFError) as exc:  # pyarrow's ArrowInvalid is a ValueError
        raise InputFileError([f"cannot read it as {fmt}: {exc}"], str(path)) from None
    return table_columns(table, mapping, str(path))


def table_columns(table, mapping: Mapping, source: str = "table") -> Columns:  # table: pyarrow.Table
    """The mapped columns of a pyarrow Table (a file's, or a pandas DataFrame's: `pa.Table.from_pandas`)."""
    import pyarrow as pa

    path = Path(source)
    _check_columns(list(table.column_names), mapping, path)
    if table.num_rows == 0:
        raise InputFileError(["no data rows"], source)
    n = table.num_rows
    rates = np.column_stack([_floats(table, c, path) for c in mapping.rate_columns])
    hinge = None if mapping.hinge_column is None else _floats(table, mapping.hinge_column, path)
    t_ns = _times(table.column(mapping.time_column), mapping, path, pa)
    return Columns(t_ns, rates, hinge, np.arange(1, n + 1))


def _check_columns(names: list[str], mapping: Mapping, path: Path) -> None:
    missing = [c for c in mapping.columns if c not in names]
    if missing:
        raise InputFileError(
            [
                f"column {c!r} (named in the mapping) is not in the file; its columns: {', '.join(names)}"
                for c in missing
            ],
            str(path),
        )


def _csv(path: Path, mapping: Mapping):  # -> pyarrow.Table
    import pyarrow as pa
    import pyarrow.csv as pcsv

    opener = gzip.open if path.name.lower().endswith(".gz") else open
    with opener(path, "rt", encoding="utf-8", errors="replace", newline="") as f:  # type: ignore[operator]
        header = f.readline().rstrip("\r\n")
    if not header:
        raise InputFileError(["empty: no header row"], str(path))
    delimiter = mapping.delimiter or max(_DELIMITERS, key=header.count)
    names = [n.strip() for n in next(csv.reader([header], delimiter=delimiter))]  # quoted names too
    _check_columns(names, mapping, path)
    types = {c: pa.float64() for c in mapping.columns[1:]}  # the rates and the hinge
    types[mapping.time_column] = pa.string() if mapping.time_unit is None else pa.float64()
    try:
        return pcsv.read_csv(
            path,
            parse_options=pcsv.ParseOptions(delimiter=delimiter),
            convert_options=pcsv.ConvertOptions(
                include_columns=list(mapping.columns),
                column_types=types,
                null_values=_NULLS,
                strings_can_be_null=True,
                quoted_strings_can_be_null=True,
            ),
        )
    except pa.ArrowInvalid as exc:
        problem = _csv_problem(str(exc), names)
        m = re.match(r"In CSV column #(\d+): CSV conversion error", problem)
        if m:  # the threaded reader does not say the row: find it in that column, read as text
            problem = _first_bad_cell(path, delimiter, names[int(m[1])]) or problem
        m = re.search(r"Expected (\d+) columns, got (\d+): (.*)", str(exc))
        if m:
            problem = f"{_row_of(path, m[3])}{m[2]} fields where the header has {m[1]}"
        raise InputFileError([problem], str(path)) from None


def _first_bad_cell(path: Path, delimiter: str, name: str) -> str | None:
    """Where a column first holds a cell that is not a number: "row N, column 'name': ..."."""
    import pyarrow as pa
    import pyarrow.csv as pcsv

    col = pcsv.read_csv(
        path,
        parse_options=pcsv.ParseOptions(delimiter=delimiter),
        convert_options=pcsv.ConvertOptions(
            include_columns=[name],
            column_types={name: pa.string()},
            null_values=_NULLS,
            strings_can_be_null=True,
        ),
    ).column(name)
    for i, cell in enumerate(col.to_pylist()):
        if cell is None:
            continue
        try:
            float(cell)
        except ValueError:
            return f"row {i + 1}, column {name!r}: {cell!r} is not a number"
    return None


def _row_of(path: Path, line: str) -> str:
    """ "row N: " of the first data row that is `line` (a parse error quotes the row, not its number)."""
    opener = gzip.open if path.name.lower().endswith(".gz") else open
    with opener(path, "rt", encoding="utf-8", errors="replace", newline="") as f:  # type: ignore[operator]
        for i, text in enumerate(f):
            if i and text.rstrip("\r\n") == line.rstrip("\r\n"):
                return f"row {i}: "
    return ""


def _csv_problem(text: str, names: list[str]) -> str:
    """pyarrow's conversion error as row and column ("In CSV column #2: Row #5: ...")."""
    m = re.search(r"column #(\d+): Row #(\d+): CSV conversion error to (\w+): invalid value '([^']*)'", text)
    if m:
        col, row, kind, value = int(m[1]), int(m[2]), m[3], m[4]
        name = names[col] if col < len(names) else f"#{col}"
        # pyarrow counts the header as row 1: the data row is one less
        return f"row {row - 1}, column {name!r}: {value!r} is not a number ({kind})"
    m = re.search(r"Row #(\d+): Expected (\d+) columns, got (\d+)", text)
    if m:
        return f"row {int(m[1]) - 1}: {m[3]} fields where the header has {m[2]}"
    return text.splitlines()[0]


def _parquet(path: Path, mapping: Mapping):  # -> pyarrow.Table
    import pyarrow.parquet as pq

    names = pq.read_schema(path).names
    _check_columns(names, mapping, path)
    return pq.read_table(path, columns=list(mapping.columns))


def _floats(table, name: str, path: Path) -> np.ndarray:  # table: pyarrow.Table
    import pyarrow as pa
    import pyarrow.compute as pc

    col = table.column(name)
    if not (pa.types.is_floating(col.type) or pa.types.is_integer(col.type)):
        raise InputFileError([f"column {name!r}: {col.type} values, not numbers"], str(path))
    return np.asarray(pc.fill_null(col.cast(pa.float64()), np.nan), dtype=float)


def _times(col, mapping: Mapping, path: Path, pa) -> np.ndarray:  # col: pyarrow.ChunkedArray
    """Unix ns (int64) of a time column: ISO-8601 strings (or a timestamp column), or numbers in the
    mapping's unit from its epoch."""
    import pyarrow.compute as pc

    if pa.types.is_timestamp(col.type):
        ts = col if col.type.tz is not None else col.cast(pa.timestamp(col.type.unit, tz="UTC"))
        out = np.asarray(pc.fill_null(ts.cast(pa.timestamp("ns", tz="UTC")).cast(pa.int64()), MISSING_TIME))
        return out.astype(np.int64)
    if mapping.time_unit is None:
        if not pa.types.is_string(col.type) and not pa.types.is_large_string(col.type):
            raise InputFileError(
                [f"column {mapping.time_column!r}: {col.type} values; ISO-8601 strings expected "
                 "(or give time.unit and time.epoch for numbers)"], str(path),
            )  # fmt: skip
        return _iso_times(col, mapping.time_column, path, pa)
    if not (pa.types.is_floating(col.type) or pa.types.is_integer(col.type)):
        raise InputFileError([f"column {mapping.time_column!r}: {col.type} values, not numbers"], str(path))
    if pa.types.is_integer(col.type):  # exact: no float rounding of ns times
        v = np.asarray(pc.fill_null(col.cast(pa.int64()), MISSING_TIME), dtype=np.int64)
        ok = v != MISSING_TIME
        out = np.full(len(v), MISSING_TIME, dtype=np.int64)
        out[ok] = mapping.epoch_ns + v[ok] * TIME_UNITS[mapping.time_unit]
        return out
    v = np.asarray(pc.fill_null(col.cast(pa.float64()), np.nan), dtype=float)
    out = np.full(len(v), MISSING_TIME, dtype=np.int64)
    ok = np.isfinite(v)
    out[ok] = mapping.epoch_ns + np.round(v[ok] * TIME_UNITS[mapping.time_unit]).astype(np.int64)
    return out


def _iso_times(col, name: str, path: Path, pa) -> np.ndarray:
    """ISO-8601 strings (a zone offset or Z; none: UTC) to Unix ns; the first that is not one named."""
    import pyarrow.compute as pc

    arr = col.combine_chunks()
    for tz in ("UTC", None):  # with their zone; then, if they have none, as UTC
        try:
            ts = arr.cast(pa.timestamp("ns", tz=tz))
            return np.asarray(pc.fill_null(ts.cast(pa.int64()), MISSING_TIME), dtype=np.int64)
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
            continue
    # find the first bad one by halving (a cast per step): its row and value
    lo, hi = 0, len(arr)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        try:
            arr.slice(lo, mid - lo).cast(pa.timestamp("ns", tz="UTC"))
            lo = mid
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
            try:
                arr.slice(lo, mid - lo).cast(pa.timestamp("ns"))
                lo = mid
            except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
                hi = mid
    raise InputFileError(
        [f"row {lo + 1}, column {name!r}: {arr[lo].as_py()!r} is not an ISO-8601 time "
         "(all times must share one form: with a zone, or all without)"], str(path),
    )  # fmt: skip


def _npz(path: Path, mapping: Mapping) -> Columns:
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as exc:
        raise InputFileError([f"cannot read it as npz: {exc}"], str(path)) from None
    with data:
        names = list(data.files)
        _check_columns(names, mapping, path)
        cols = {c: data[c] for c in mapping.columns}
    n = len(cols[mapping.time_column])
    for c, v in cols.items():
        if v.ndim != 1 or len(v) != n:
            raise InputFileError(
                [f"array {c!r}: shape {v.shape}, not ({n},) like {mapping.time_column!r}"], str(path)
            )
        if c != mapping.time_column and v.dtype.kind not in "fiu":
            raise InputFileError([f"array {c!r}: {v.dtype} values, not numbers"], str(path))
    if n == 0:
        raise InputFileError(["no data rows"], str(path))
    import pyarrow as pa

    t = cols[mapping.time_column]
    t_col = pa.chunked_array([pa.array(t.astype(str) if t.dtype.kind == "U" else t)])
    if t.dtype.kind == "M":  # numpy datetime64: UTC
        t_col = pa.chunked_array([pa.array(t.astype("datetime64[ns]"))])
    t_ns = _times(t_col, mapping, path, pa)
    rates = np.column_stack([np.asarray(cols[c], dtype=float) for c in mapping.rate_columns])
    hinge = None if mapping.hinge_column is None else np.asarray(cols[mapping.hinge_column], dtype=float)
    return Columns(t_ns, rates, hinge, np.arange(1, n + 1))
