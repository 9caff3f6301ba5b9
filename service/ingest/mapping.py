"""The mapping file of `nutmon import`: where each quantity is in a telemetry table, in what unit and
axes. Every key is documented in README.md beside this module; `load_mapping` checks them all and says
which one is wrong.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nutmon.schemas.errors import InputFileError
from nutmon.schemas.types import CRAFT_ID_PATTERN, Spring

__all__ = ["ANGLE_UNITS", "RATE_UNITS", "TIME_UNITS", "Mapping", "load_mapping", "mapping_from_document"]

RATE_UNITS = {"rad/s": 1.0, "deg/s": math.pi / 180.0, "rpm": 2.0 * math.pi / 60.0}  # to rad/s
ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180.0, "mrad": 1e-3}  # to rad
TIME_UNITS = {"s": 1_000_000_000, "ms": 1_000_000, "us": 1_000, "ns": 1}  # ns per unit
DUPLICATES = ("first", "last", "error")  # a time seen twice: keep the first row, the last, or refuse
DISORDER = ("sort", "error")  # rows out of time order: sort them (stable), or refuse


@dataclass(frozen=True)
class Mapping:
    """What `load_mapping` read. Times: `time_unit` None means ISO-8601 strings (a zone offset or Z; none
    is UTC), else numbers in that unit from `epoch_ns` (Unix ns). Rates: `rate_scale` to rad/s, then
    `to_body` (rows: the paper's X, Y, Z in the data's axes). Hinge: `hinge_scale` to rad (its sign
    included); `hinge_column` None: the data have no hinge channel (no `[hinge]` table). `rate_hz`: the
    sample rate (None: the median time step)."""

    time_column: str
    time_unit: str | None
    epoch_ns: int
    rate_columns: tuple[str, str, str]
    rate_scale: float
    to_body: tuple[tuple[float, float, float], ...]
    hinge_column: str | None
    hinge_scale: float
    rate_hz: float | None = None
    duplicates: str = "first"
    disorder: str = "sort"
    delimiter: str | None = None  # CSV: None sniffs it from the header line
    craft: str | None = None  # None: the spacecraft file's id
    spring: Spring = Spring.LOW
    locked: bool = False
    max_gap_s: float | None = None  # a step longer than this is a gap (None: any missing grid point)
    ccsds_definition: str | None = None  # CCSDS packets: the ccsdspy CSV packet definition (a path)
    ccsds_apid: int | None = None  # CCSDS packets: only this APID's (None: the stream holds one)

    @property
    def columns(self) -> tuple[str, ...]:
        """Every column the mapping reads, in the order time, rates, hinge (if any)."""
        hinge = () if self.hinge_column is None else (self.hinge_column,)
        return (self.time_column, *self.rate_columns, *hinge)


def load_mapping(path: str | Path) -> Mapping:
    """The mapping in a TOML file; InputFileError naming the file and each key that is wrong."""
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputFileError([f"cannot read it: {exc.strerror or exc}"], str(path)) from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputFileError([f"not TOML: {exc}"], str(path)) from None
    return mapping_from_document(doc, str(path), path.parent)


def mapping_from_document(doc: dict[str, Any], source: str = "mapping", base: Path | None = None) -> Mapping:
    """The mapping of a parsed TOML document (see `load_mapping`); a relative ccsds.definition is
    relative to `base` (the mapping file's folder)."""
    problems: list[str] = []
    known = {"time", "rates", "hinge", "rows", "craft", "csv", "ccsds"}
    problems += [
        f"{k}: unknown table or key (known: {', '.join(sorted(known))})" for k in doc if k not in known
    ]
    time = _table(doc, "time", problems)
    rates = _table(doc, "rates", problems)
    hinge = _table(doc, "hinge", problems, required=False)  # none: the data have no hinge channel
    rows = _table(doc, "rows", problems, required=False)
    craft = _table(doc, "craft", problems, required=False)
    csv = _table(doc, "csv", problems, required=False)
    ccsds = _table(doc, "ccsds", problems, required=False)
    _known(time, "time", {"column", "unit", "epoch", "rate_hz", "max_gap"}, problems)
    _known(rates, "rates", {"columns", "unit", "to_body"}, problems)
    _known(hinge, "hinge", {"column", "unit", "sign"}, problems)
    _known(rows, "rows", {"duplicates", "disorder"}, problems)
    _known(craft, "craft", {"id", "spring", "locked"}, problems)
    _known(csv, "csv", {"delimiter"}, problems)
    _known(ccsds, "ccsds", {"definition", "apid"}, problems)

    time_column = _string(time, "time.column", problems)
    time_unit = time.get("unit")
    epoch_ns = 0
    if time_unit is not None:
        if time_unit not in TIME_UNITS:
            problems.append(f"time.unit: {time_unit!r} is not one of {', '.join(TIME_UNITS)}")
        epoch = time.get("epoch")
        if epoch is None:
            problems.append(
                'time.epoch: required with time.unit (the UTC time of 0, e.g. "2026-01-01T00:00:00Z")'
            )
        else:
            epoch_ns = _epoch_ns(epoch, problems)
    elif "epoch" in time:
        problems.append("time.epoch: only with time.unit (ISO-8601 times carry their own date)")
    rate_hz = _positive(time, "rate_hz", "time.rate_hz", problems)
    max_gap = _positive(time, "max_gap", "time.max_gap", problems)

    columns = rates.get("columns")
    if not (
        isinstance(columns, list) and len(columns) == 3 and all(isinstance(c, str) and c for c in columns)
    ):
        problems.append("rates.columns: three column names (the gyro channels) are required")
        columns = ["", "", ""]
    rate_unit = rates.get("unit", "rad/s")
    if rate_unit not in RATE_UNITS:
        problems.append(f"rates.unit: {rate_unit!r} is not one of {', '.join(RATE_UNITS)}")
    to_body = _rotation(rates.get("to_body", [[1, 0, 0], [0, 1, 0], [0, 0, 1]]), problems)

    hinge_column = _string(hinge, "hinge.column", problems) if "hinge" in doc else None
    hinge_unit = hinge.get("unit", "rad")
    if hinge_unit not in ANGLE_UNITS:
        problems.append(f"hinge.unit: {hinge_unit!r} is not one of {', '.join(ANGLE_UNITS)}")
    sign = hinge.get("sign", 1)
    if sign not in (1, -1):
        problems.append(
            f"hinge.sign: {sign!r} is not 1 or -1 (-1: positive in the data tips the boom toward -Z)"
        )

    options = _options(rows, craft, csv, ccsds, base, problems)
    if problems:
        raise InputFileError(problems, source)
    return Mapping(
        time_column=time_column,
        time_unit=time_unit,
        epoch_ns=epoch_ns,
        rate_columns=(columns[0], columns[1], columns[2]),
        rate_scale=RATE_UNITS[rate_unit],
        to_body=to_body,
        hinge_column=hinge_column,
        hinge_scale=ANGLE_UNITS[hinge_unit] * sign,
        rate_hz=rate_hz,
        max_gap_s=max_gap,
        **options,
    )


def _options(
    rows: dict[str, Any],
    craft: dict[str, Any],
    csv: dict[str, Any],
    ccsds: dict[str, Any],
    base: Path | None,
    problems: list[str],
) -> dict[str, Any]:
    """The optional tables' keys ([rows], [craft], [csv], [ccsds]) as Mapping's fields."""
    duplicates = rows.get("duplicates", "first")
    if duplicates not in DUPLICATES:
        problems.append(f"rows.duplicates: {duplicates!r} is not one of {', '.join(DUPLICATES)}")
    disorder = rows.get("disorder", "sort")
    if disorder not in DISORDER:
        problems.append(f"rows.disorder: {disorder!r} is not one of {', '.join(DISORDER)}")
    spring = craft.get("spring", "low")
    if spring not in ("low", "high"):
        problems.append(f'craft.spring: {spring!r} is not "low" or "high"')
    locked = craft.get("locked", False)
    if not isinstance(locked, bool):
        problems.append("craft.locked: true or false")
    craft_id = craft.get("id")
    if craft_id is not None and not (
        isinstance(craft_id, str) and re.fullmatch(CRAFT_ID_PATTERN[1:-1], craft_id)
    ):
        problems.append(f"craft.id: {craft_id!r} is not a spacecraft id (letters, digits, _ and -)")
    delimiter = csv.get("delimiter")
    if delimiter is not None and not (isinstance(delimiter, str) and len(delimiter) == 1):
        problems.append("csv.delimiter: one character")
    definition = ccsds.get("definition")
    if definition is not None:
        if not (isinstance(definition, str) and definition):
            problems.append("ccsds.definition: the path of a ccsdspy CSV packet definition")
        else:
            path = Path(definition) if base is None or Path(definition).is_absolute() else base / definition
            definition = str(path)
            if not path.is_file():
                problems.append(f"ccsds.definition: {path}: no such file")
    apid = ccsds.get("apid")
    if apid is not None and (isinstance(apid, bool) or not isinstance(apid, int) or not 0 <= apid < 2048):
        problems.append("ccsds.apid: an APID, 0 to 2047")
    return {
        "duplicates": duplicates,
        "disorder": disorder,
        "delimiter": delimiter,
        "craft": craft_id,
        "spring": Spring(spring) if spring in ("low", "high") else Spring.LOW,
        "locked": locked,
        "ccsds_definition": definition,
        "ccsds_apid": apid,
    }


def _table(doc: dict[str, Any], name: str, problems: list[str], required: bool = True) -> dict[str, Any]:
    t = doc.get(name)
    if t is None:
        if required:
            problems.append(f"[{name}]: the table is required")
        return {}
    if not isinstance(t, dict):
        problems.append(f"{name}: a table ([{name}])")
        return {}
    return t


def _known(table: dict[str, Any], name: str, keys: set[str], problems: list[str]) -> None:
    problems += [
        f"{name}.{k}: unknown key (known: {', '.join(sorted(keys))})" for k in table if k not in keys
    ]


def _string(table: dict[str, Any], name: str, problems: list[str]) -> str:
    value = table.get(name.split(".")[-1])
    if not (isinstance(value, str) and value):
        problems.append(f"{name}: a column name is required")
        return ""
    return value


def _positive(table: dict[str, Any], key: str, name: str, problems: list[str]) -> float | None:
    value = table.get(key)
    if value is None:
        return None
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or not (math.isfinite(value) and value > 0)
    ):
        problems.append(f"{name}: a positive number")
        return None
    return float(value)


def _epoch_ns(value: object, problems: list[str]) -> int:
    import datetime as dt

    text = value.isoformat() if isinstance(value, dt.datetime) else value  # TOML's own datetime, or a string
    if not isinstance(text, str):
        problems.append("time.epoch: an ISO-8601 UTC time")
        return 0
    try:
        t = dt.datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError:
        problems.append(f"time.epoch: {text!r} is not an ISO-8601 time")
        return 0
    if t.tzinfo is None:
        t = t.replace(tzinfo=dt.UTC)
    delta = t - dt.datetime(1970, 1, 1, tzinfo=dt.UTC)
    return (delta.days * 86_400 + delta.seconds) * 1_000_000_000 + delta.microseconds * 1_000


def _rotation(value: object, problems: list[str]) -> tuple[tuple[float, float, float], ...]:
    """A proper rotation (orthonormal, determinant +1): an axis order, its signs, or an alignment."""
    identity = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    try:
        m = np.array(value, dtype=float)
    except (TypeError, ValueError):
        problems.append("rates.to_body: a 3x3 matrix of numbers")
        return identity
    if m.shape != (3, 3) or not np.all(np.isfinite(m)):
        problems.append("rates.to_body: a 3x3 matrix of numbers")
        return identity
    if not np.allclose(m @ m.T, np.eye(3), atol=1e-6):
        problems.append("rates.to_body: not a rotation (its rows must be orthogonal unit vectors)")
        return identity
    if np.linalg.det(m) < 0:
        problems.append("rates.to_body: a reflection (determinant -1): one axis has the wrong sign")
        return identity
    return tuple(tuple(float(x) for x in row) for row in m)  # type: ignore[return-value]
