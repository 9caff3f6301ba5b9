"""Field-by-field reading of parsed TOML documents that collects every problem before failing."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from nutmon.schemas.errors import InputFileError

_INERTIA_REL_TOL = 1e-9  # products of inertia below this fraction of the trace count as zero


class Checker:
    """Collects problems while reading fields, so that one run reports all of them."""

    def __init__(self, top_keys: set[str] | frozenset[str] = frozenset()) -> None:
        self.problems: list[str] = []
        self.top_keys = top_keys  # for the hint when a top-level key lands inside a table

    def fail(self, path: str, message: str, rule: str | None = None) -> None:
        self.problems.append(f"{path}: {message}" + (f" [{rule}]" if rule else ""))

    def table(self, data: Any, path: str, required: bool = True) -> dict[str, Any] | None:
        if data is None:
            if required:
                self.fail(path, "required table missing")
            return None
        if not isinstance(data, dict):
            self.fail(path, f"must be a table, got {type(data).__name__}")
            return None
        return data

    def unknown(self, data: dict[str, Any], allowed: set[str], path: str) -> None:
        for key in sorted(set(data) - allowed):
            hint = (
                " (top-level keys must come before the first [table])"
                if path and key in self.top_keys
                else ""
            )
            self.fail(
                f"{path}.{key}" if path else key,
                f"unknown field (allowed: {', '.join(sorted(allowed))}){hint}",
            )

    def number(
        self,
        data: dict[str, Any],
        key: str,
        path: str,
        *,
        minimum: float | None = None,
        exclusive: bool = False,
        default: float | None = None,
        rule: str | None = None,
    ) -> float | None:
        where = f"{path}.{key}" if path else key
        if key not in data:
            if default is None:
                self.fail(where, "required field missing")
            return default
        value = data[key]
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.fail(where, f"must be a number, got {value!r}")
            return None
        value = float(value)
        if not math.isfinite(value):
            self.fail(where, f"must be finite, got {value}")
            return None
        if minimum is not None and (value <= minimum if exclusive else value < minimum):
            relation = "greater than" if exclusive else "at least"
            what = "positive" if (exclusive and minimum == 0) else f"{relation} {minimum:g}"
            self.fail(where, f"must be {what}, got {value:g}", rule)
            return None
        return value

    def vector(self, data: dict[str, Any], key: str, path: str, length: int) -> np.ndarray | None:
        where = f"{path}.{key}"
        if key not in data:
            self.fail(where, "required field missing")
            return None
        value = data[key]
        if (
            not isinstance(value, list)
            or len(value) != length
            or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in value)
        ):
            self.fail(where, f"must be a list of {length} numbers, got {value!r}")
            return None
        arr = np.asarray(value, dtype=float)
        if not np.all(np.isfinite(arr)):
            self.fail(where, f"must be finite, got {value!r}")
            return None
        return arr

    def inertia(self, data: dict[str, Any], path: str) -> np.ndarray | None:
        """An inertia matrix: 3 principal moments or a symmetric 3x3, positive definite, physical."""
        where = f"{path}.inertia"
        if "inertia" not in data:
            self.fail(where, "required field missing")
            return None
        value = data["inertia"]
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            self.fail(where, f"must be 3 numbers or a 3x3 table of numbers, got {value!r}")
            return None
        if arr.shape == (3,):
            arr = np.diag(arr)
        if arr.shape != (3, 3) or not np.all(np.isfinite(arr)):
            self.fail(where, f"must be 3 numbers or a 3x3 table of finite numbers, got {value!r}")
            return None
        scale = max(float(np.trace(np.abs(arr))), 1e-300)
        if np.max(np.abs(arr - arr.T)) > _INERTIA_REL_TOL * scale:
            self.fail(where, "must be symmetric")
            return None
        principal = np.linalg.eigvalsh(arr)
        if principal[0] <= 0:
            self.fail(where, f"must be positive definite (principal moments {principal.round(6).tolist()})")
            return None
        if principal[2] > principal[0] + principal[1] * (1 + 1e-9):
            self.fail(
                where,
                f"principal moments {principal.round(6).tolist()} break the triangle inequality "
                "(no rigid body has them)",
            )
            return None
        return arr


def read_input_text(path: Path, error: type[InputFileError], not_found_hint: str = "") -> str:
    """The text of an input file, or `error` naming the file: missing (with a hint), unreadable, not UTF-8."""
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error([f"(file): {path} does not exist{not_found_hint}"], str(path)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error([f"(file): cannot read {path}: {exc}"], str(path)) from None
