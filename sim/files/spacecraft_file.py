"""The spacecraft TOML format: parse and validate into `Spacecraft`, or say exactly what is wrong.

`spacecraft_from_dict` is pure (a parsed TOML document in, a `Spacecraft` out); `load_spacecraft`
is the thin reader of a file or a built-in preset. Bad input raises `SpacecraftFileError`, whose
message lists every problem found as `field: what is wrong [rule]`. Units are SI, except the
spin rate (rpm) and the residual-nutation requirement (deg), as the keys say.

The format (all fields required unless marked optional):

    [spacecraft]  id, name, description (optional)
    [body1]       mass, inertia, hinge_position          # kg, kg m^2 (3 principal or 3x3), m
    [body2]       mass, inertia, cm_from_hinge           # kg, kg m^2 (3 principal or 3x3), m
    [hinge]       k_low, k_high, damping, stiction_torque  # N m/rad, N m/rad, N m s/rad, N m
    j0 = 0.0      # optional, kg m^2 (Eq. 38)
    [requirements] max_wobble_amplification, max_time_constant, max_residual_nutation_deg
    [[phases]]    name, spin_rate_rpm, spring ("low" | "high"), optimize_damping (optional),
                  [phases.requirements] (optional overrides), [phases.loads] (optional:
                  transverse_torque = [Tx, Ty] N m, axial_acceleration m/s^2)
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from nutmon.schemas.documents import (
    Body1Table,
    Body2Table,
    Inertia,
    Loads,
    PhaseTable,
    RequirementsOverride,
    RequirementsTable,
    SpacecraftDocument,
    SpacecraftTable,
)
from nutmon.schemas.errors import InputFileError
from nutmon.schemas.types import Vector3
from nutmon.sim.files.tables import Problems, problem, read_input_text, read_table, value_or_none
from nutmon.sim.model.spacecraft import (
    RPM,
    Body1,
    Body2,
    Phase,
    Requirements,
    Spacecraft,
    composite_inertia,
    mass_properties,
)

__all__ = [
    "PAPER_RULES",
    "PRESETS",
    "SpacecraftFileError",
    "inertia_matrix",
    "load_spacecraft",
    "parse_spacecraft_toml",
    "preset_text",
    "spacecraft_from_dict",
    "spacecraft_from_document",
    "spacecraft_to_document",
]

PRESETS = {"galileo-like": "galileo_like.toml", "thin-boom": "thin_boom.toml"}
_TOP_KEYS = frozenset({"spacecraft", "body1", "body2", "hinge", "j0", "requirements", "phases"})
_INERTIA_REL_TOL = 1e-9  # products of inertia below this fraction of the trace count as zero
_MAX_SPIN_AXIS_TILT_DEG = 1.0  # D3: composite max-inertia axis must lie within this of body Z
_R7_RATIO = 0.05  # R7: |I_xy| << C - A, C - B; warn above this ratio


class SpacecraftFileError(InputFileError):
    """A spacecraft description that cannot be used."""


# --- the paper's rules: what a type cannot say ----------------------------------------------------------


def inertia_matrix(value: Any) -> tuple[np.ndarray | None, str | None]:
    """An inertia matrix from 3 principal moments or a 3x3 table: symmetric, positive semi-definite
    (a thin boom has I2yy = 0), obeying the triangle inequality (a rigid body); (matrix, None) or (None,
    what is wrong). Only the composite inertia must be positive definite (checked with D3)."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return None, f"must be 3 numbers or a 3x3 table of numbers, got {value!r}"
    if arr.shape == (3,):
        arr = np.diag(arr)
    if arr.shape != (3, 3) or not np.all(np.isfinite(arr)):
        return None, f"must be 3 numbers or a 3x3 table of finite numbers, got {value!r}"
    scale = max(float(np.trace(np.abs(arr))), 1e-300)
    if np.max(np.abs(arr - arr.T)) > _INERTIA_REL_TOL * scale:
        return None, "must be symmetric"
    principal = np.linalg.eigvalsh(arr)
    # positive semi-definite: a line mass (the paper's long thin boom, I2yy = 0) has a zero moment
    if principal[0] < -_INERTIA_REL_TOL * scale:
        return None, f"must be positive semi-definite (principal moments {principal.round(6).tolist()})"
    if principal[2] > principal[0] + principal[1] * (1 + 1e-9):
        moments = principal.round(6).tolist()
        return None, f"principal moments {moments} break the triangle inequality (no rigid body has them)"
    return arr, None


def _small(x: float, scale: float) -> bool:
    return abs(x) <= 1e-9 * max(1.0, scale)


# (rule, field, the check: None if it holds, else what is wrong); the first failure of a field is reported
PaperRule = tuple[str | None, str, Callable[[dict[str, np.ndarray]], str | None]]
PAPER_RULES: tuple[PaperRule, ...] = (
    (
        "D5",
        "body1.hinge_position",
        lambda v: (
            None
            if _small(v["hinge"][0], float(np.abs(v["hinge"]).max()))
            else "x must be 0: choose the hinge point on the hinge line so that R1x = 0 "
            f"(got x = {v['hinge'][0]:g})"
        ),
    ),
    (
        "R2: R2x = 0",
        "body2.cm_from_hinge",
        lambda v: (
            None if _small(v["R2"][0], float(np.abs(v["R2"]).max())) else f"x must be 0 (got {v['R2'][0]:g})"
        ),
    ),
    (
        "R3: R2z = 0",
        "body2.cm_from_hinge",
        lambda v: (
            None
            if _small(v["R2"][2], float(np.abs(v["R2"]).max()))
            else f"z must be 0 so that beta = 0 is an equilibrium (got {v['R2'][2]:g})"
        ),
    ),
    (
        None,
        "body2.cm_from_hinge",
        lambda v: (
            None if v["R2"][1] != 0 else "y must be non-zero: the appendage's centre of mass is off the hinge"
        ),
    ),
    (
        "R4: I2xz = 0",
        "body2.inertia",
        lambda v: (
            None
            if abs(v["I2"][0, 2]) <= _INERTIA_REL_TOL * np.trace(v["I2"])
            else f"I2xz must be 0 (got {v['I2'][0, 2]:g})"
        ),
    ),
    (
        "D1, R1",
        "body2.inertia",
        lambda v: (
            None
            if max(abs(v["I2"][0, 1]), abs(v["I2"][1, 2])) <= _INERTIA_REL_TOL * np.trace(v["I2"])
            else "Y2 must be a principal axis (I2xy = I2yz = 0): the hinge line is perpendicular to the "
            "minimum-inertia axis"
        ),
    ),
    (
        "D1, R1",
        "body2.inertia",
        lambda v: (
            None
            if v["I2"][1, 1] <= v["I2"][0, 0] and v["I2"][1, 1] <= v["I2"][2, 2]
            else f"I2yy = {v['I2'][1, 1]:g} must be the smallest moment: Y2 is the axis along the boom"
        ),
    ),
)


def _between_fields(d: SpacecraftDocument, problems: Problems) -> None:
    """The checks that relate fields: spring order, unique phase names, one optimised phase."""
    if d.hinge.k_high < d.hinge.k_low:
        problems.append(
            problem("hinge.k_high", f"must be at least k_low ({d.hinge.k_high:g} < {d.hinge.k_low:g})")
        )
    seen: set[str] = set()
    for i, p in enumerate(d.phases):
        if p.name in seen:
            problems.append(problem(f"phases[{i}].name", f"duplicate phase name {p.name!r}"))
        seen.add(p.name)
    if sum(p.optimize_damping for p in d.phases) > 1:
        problems.append(problem("phases", "optimize_damping may be true for one phase only"))


def _requirements(r: RequirementsTable | RequirementsOverride, base: Requirements | None) -> Requirements:
    def pick(value: float | None, inherited: float | None) -> float:
        assert value is not None or inherited is not None
        return value if value is not None else inherited  # type: ignore[return-value]

    deg = r.max_residual_nutation_deg
    return Requirements(
        pick(r.max_wobble_amplification, base.max_wobble_amplification if base else None),
        pick(r.max_time_constant, base.max_time_constant if base else None),
        math.radians(deg) if deg is not None else base.max_residual_nutation,  # type: ignore[union-attr]
    )


def _as_matrix(arr: np.ndarray) -> tuple[tuple[float, float, float], ...]:
    return tuple(tuple(float(x) for x in row) for row in arr)  # type: ignore[return-value]


def _rule_problems(values: dict[str, np.ndarray], problems: Problems) -> None:
    """The paper's rules (PAPER_RULES) over the values that could be read; the first failure of a field
    is reported."""
    failed: set[str] = set()
    for rule, field, check in PAPER_RULES:
        needs = {"body1.hinge_position": "hinge", "body2.cm_from_hinge": "R2", "body2.inertia": "I2"}[field]
        if field in failed or needs not in values:
            continue
        why = check(values)
        if why:
            failed.add(field)
            problems.append(problem(field, why, rule))


def _inertia_value(key: str, inertia: Any, values: dict[str, np.ndarray], problems: Problems) -> None:
    arr, why = inertia_matrix(inertia)
    if why:
        problems.append(problem(f"{key}.inertia", why))
    else:
        values["I1" if key == "body1" else "I2"] = arr  # type: ignore[assignment]


def spacecraft_from_dict(doc: dict[str, Any], source: str = "spacecraft description") -> Spacecraft:
    """A parsed spacecraft file (TOML as a dict) validated and built into the `Spacecraft`; raises
    `SpacecraftFileError` listing every problem as `field: message [rule]`, those of the tables that
    could not be read as a whole included."""
    problems: Problems = []
    if not isinstance(doc, dict):
        raise SpacecraftFileError(["(document): must be a TOML table"], source)
    d = read_table(doc, SpacecraftDocument, "", problems, _TOP_KEYS)
    values: dict[str, np.ndarray] = {}
    for key in ("body1", "body2"):  # the inertias that were readable (a type problem is said already)
        inertia = value_or_none(doc, (key, "inertia"), Inertia)
        if inertia is not None:
            _inertia_value(key, inertia, values, problems)
    for name, where in (("hinge", ("body1", "hinge_position")), ("R2", ("body2", "cm_from_hinge"))):
        vector = value_or_none(doc, where, Vector3)
        if vector is not None:
            values[name] = np.asarray(vector)
    _rule_problems(values, problems)
    if d is not None:
        _between_fields(d, problems)
    if problems or d is None:
        raise SpacecraftFileError(problems, source)
    return _build(d, values, source)


def spacecraft_from_document(d: SpacecraftDocument, source: str = "spacecraft description") -> Spacecraft:
    """A spacecraft document already typed (from the wire: a configuration message) validated by the same
    rules as a file and built into the `Spacecraft`; raises `SpacecraftFileError` naming every problem."""
    problems: Problems = []
    values: dict[str, np.ndarray] = {}
    _inertia_value("body1", d.body1.inertia, values, problems)
    _inertia_value("body2", d.body2.inertia, values, problems)
    values["hinge"] = np.asarray(d.body1.hinge_position, dtype=float)
    values["R2"] = np.asarray(d.body2.cm_from_hinge, dtype=float)
    _rule_problems(values, problems)
    _between_fields(d, problems)
    if problems:
        raise SpacecraftFileError(problems, source)
    return _build(d, values, source)


def _build(d: SpacecraftDocument, values: dict[str, np.ndarray], source: str) -> Spacecraft:
    """The `Spacecraft` of a document whose fields and rules have passed: the composite's own checks
    (D3, a positive definite inertia) and the R7 warnings."""
    body1 = Body1(d.body1.mass, _as_matrix(values["I1"]), d.body1.hinge_position)
    body2 = Body2(d.body2.mass, _as_matrix(values["I2"]), d.body2.cm_from_hinge)
    # D3: the spin axis Z must be the composite maximum-inertia axis (beta = 0).
    inertia = composite_inertia(body1, body2)
    _, axes = np.linalg.eigh(inertia)
    tilt = math.degrees(math.acos(min(1.0, abs(float(axes[2, 2])))))
    mp = mass_properties(body1, body2)
    principal = np.linalg.eigvalsh(inertia)
    if principal[0] <= _INERTIA_REL_TOL * float(np.trace(inertia)):
        # the dynamics solve with the composite inertia (nothing inverts a body's own): it alone must be
        # invertible
        moments = principal.round(6).tolist()
        message = f"the composite inertia must be positive definite (principal moments {moments})"
        raise SpacecraftFileError([problem("body1.inertia", message)], source)
    if not (mp.C > mp.A and mp.C > mp.B) or tilt > _MAX_SPIN_AXIS_TILT_DEG:
        message = (
            f"the spin axis Z must be the composite maximum-inertia axis: A, B, C = {mp.A:.6g}, {mp.B:.6g}, "
            f"{mp.C:.6g} kg m^2, max axis {tilt:.3g} deg from Z (limit {_MAX_SPIN_AXIS_TILT_DEG} deg)"
        )
        raise SpacecraftFileError([problem("body1.inertia", message, "D3")], source)
    warnings: list[str] = []
    if abs(mp.Ixy) > _R7_RATIO * min(mp.C - mp.A, mp.C - mp.B):
        warnings.append(
            f"R7: composite I_xy = {mp.Ixy:.4g} kg m^2 is not << C - A, C - B "
            f"(ratio {abs(mp.Ixy) / min(mp.C - mp.A, mp.C - mp.B):.3g}); the closed forms lose accuracy"
        )
    if abs(mp.Ixz) > _R7_RATIO * (mp.C - mp.A) or abs(mp.Iyz) > _R7_RATIO * (mp.C - mp.B):
        warnings.append(
            f"composite I_xz = {mp.Ixz:.4g}, I_yz = {mp.Iyz:.4g} kg m^2 are not small (the paper's I has "
            "them zero; R1z != 0 makes I_yz)"
        )
    requirements = _requirements(d.requirements, None)
    phases = tuple(
        Phase(
            p.name,
            p.spin_rate_rpm * RPM,
            p.spring,
            _requirements(p.requirements, requirements) if p.requirements else requirements,
            p.loads if p.loads is not None else Loads(),
            p.optimize_damping,
        )
        for p in d.phases
    )
    t = d.spacecraft
    return Spacecraft(
        id=t.id,
        name=t.name if t.name is not None else t.id,
        description=t.description,
        body1=body1,
        body2=body2,
        hinge=d.hinge,
        j0=d.j0,
        phases=phases,
        requirements=requirements,
        warnings=tuple(warnings),
    )


def parse_spacecraft_toml(text: str, source: str = "spacecraft description") -> Spacecraft:
    """Parse TOML text into a validated `Spacecraft`."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpacecraftFileError([f"(TOML syntax): {exc}"], source) from None
    return spacecraft_from_dict(doc, source)


def preset_text(name: str) -> str:
    """The TOML text of a built-in preset."""
    if name not in PRESETS:
        raise SpacecraftFileError([f"(preset): no preset {name!r}; presets: {', '.join(PRESETS)}"], name)
    return resources.files("nutmon.sim.presets").joinpath(PRESETS[name]).read_text(encoding="utf-8")


def load_spacecraft(spec: str | Path) -> Spacecraft:
    """Load a spacecraft from a TOML file path or a preset name (see `PRESETS`)."""
    spec_str = str(spec)
    if spec_str in PRESETS:
        return parse_spacecraft_toml(preset_text(spec_str), f"preset {spec_str}")
    path = Path(spec)
    text = read_input_text(path, SpacecraftFileError, f" (and is not a preset: {', '.join(PRESETS)})")
    return parse_spacecraft_toml(text, str(path))


def spacecraft_to_document(craft: Spacecraft) -> SpacecraftDocument:
    """The spacecraft as a document of the file format (what a configuration message carries; it
    round-trips through `spacecraft_from_document`)."""

    def req(r: Requirements) -> RequirementsTable:
        return RequirementsTable(
            r.max_wobble_amplification, r.max_time_constant, math.degrees(r.max_residual_nutation)
        )

    phases = []
    for p in craft.phases:
        override = None
        if p.requirements != craft.requirements:
            r = req(p.requirements)
            override = RequirementsOverride(
                r.max_wobble_amplification, r.max_time_constant, r.max_residual_nutation_deg
            )
        phases.append(
            PhaseTable(
                p.name,
                p.spin_rate_rpm,
                p.spring,
                p.optimize_damping,
                override,
                p.loads if p.loads != Loads() else None,
            )
        )
    return SpacecraftDocument(
        j0=craft.j0,
        spacecraft=SpacecraftTable(craft.id, craft.name, craft.description),
        body1=Body1Table(
            craft.body1.mass, _as_matrix(craft.body1.inertia), tuple(craft.body1.hinge_position)
        ),
        body2=Body2Table(craft.body2.mass, _as_matrix(craft.body2.inertia), tuple(craft.body2.cm_from_hinge)),
        hinge=craft.hinge,
        requirements=req(craft.requirements),
        phases=phases,
    )
