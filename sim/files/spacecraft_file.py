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
from typing import Annotated, Any

import msgspec
import numpy as np
from msgspec import Meta

from nutmon.schemas.errors import InputFileError
from nutmon.schemas.messages import CRAFT_ID_PATTERN, Spring
from nutmon.sim.files.tables import Problems, problem, read_input_text, read_table, value_or_none
from nutmon.sim.model.spacecraft import (
    RPM,
    Body1,
    Body2,
    Hinge,
    Loads,
    Phase,
    Requirements,
    Spacecraft,
    composite_inertia,
    mass_properties,
)

PRESETS = {"galileo-like": "galileo_like.toml", "thin-boom": "thin_boom.toml"}
_TOP_KEYS = frozenset({"spacecraft", "body1", "body2", "hinge", "j0", "requirements", "phases"})
_INERTIA_REL_TOL = 1e-9  # products of inertia below this fraction of the trace count as zero
_MAX_SPIN_AXIS_TILT_DEG = 1.0  # D3: composite max-inertia axis must lie within this of body Z
_R7_RATIO = 0.05  # R7: |I_xy| << C - A, C - B; warn above this ratio


class SpacecraftFileError(InputFileError):
    """A spacecraft description that cannot be used."""


# --- the tables: shape, types and ranges --------------------------------------------------------------

Mass = Annotated[float, Meta(gt=0.0)]  # kg
NonNegative = Annotated[float, Meta(ge=0.0)]
Positive = Annotated[float, Meta(gt=0.0)]
Vector3 = tuple[float, float, float]
CRAFT_ID = "a non-empty string of letters, digits, '-' or '_'"


class SpacecraftTable(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    id: Annotated[
        str,
        Meta(
            pattern=CRAFT_ID_PATTERN, extra={"expect": CRAFT_ID, "missing": f"must be {CRAFT_ID}, got None"}
        ),
    ]
    name: str | None = None
    description: str = ""


class Body1Table(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    mass: Mass
    inertia: Any  # kg m^2: 3 principal moments or a 3x3 table (checked by `inertia_matrix`)
    hinge_position: Vector3  # m, from body 1's c.m.


class Body2Table(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    mass: Mass
    inertia: Any
    cm_from_hinge: Vector3  # m, R2


class HingeTable(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    k_low: NonNegative  # N m/rad
    k_high: NonNegative
    damping: NonNegative  # N m s/rad
    stiction_torque: NonNegative  # N m


class RequirementsTable(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    max_wobble_amplification: Annotated[float, Meta(gt=1.0)]
    max_time_constant: Positive  # s
    max_residual_nutation_deg: Positive  # deg


class RequirementsOverride(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """A phase's [phases.requirements]: missing fields inherit the spacecraft's."""

    max_wobble_amplification: Annotated[float, Meta(gt=1.0)] | None = None
    max_time_constant: Positive | None = None
    max_residual_nutation_deg: Positive | None = None


class LoadsTable(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    transverse_torque: tuple[float, float] = (0.0, 0.0)  # N m, [T_x, T_y]
    axial_acceleration: float = 0.0  # m/s^2


class PhaseTable(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    name: Annotated[str, Meta(min_length=1)]
    spin_rate_rpm: Positive
    spring: Spring
    optimize_damping: bool = False
    requirements: RequirementsOverride | None = None
    loads: LoadsTable | None = None


class SpacecraftDocument(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """A spacecraft file: the tables above; j0 (kg m^2, Eq. 38) before the first [table]."""

    spacecraft: SpacecraftTable
    body1: Body1Table
    body2: Body2Table
    hinge: HingeTable
    requirements: RequirementsTable
    phases: Annotated[
        list[PhaseTable],
        Meta(
            extra={
                "missing": "required: at least one [[phases]] entry",
                "non_empty": "must be a non-empty array of tables ([[phases]])",
            }
        ),
    ]
    j0: NonNegative = 0.0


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


def spacecraft_from_dict(doc: dict[str, Any], source: str = "spacecraft description") -> Spacecraft:
    """Validate a parsed spacecraft document and build the `Spacecraft`; raises `SpacecraftFileError`
    listing every problem as `field: message [rule]`."""
    problems: Problems = []
    if not isinstance(doc, dict):
        raise SpacecraftFileError(["(document): must be a TOML table"], source)
    d = read_table(doc, SpacecraftDocument, "", problems, _TOP_KEYS)
    values: dict[str, np.ndarray] = {}
    for key in ("body1", "body2"):  # inertias of the tables that were readable
        table = doc.get(key)
        if isinstance(table, dict) and "inertia" in table:
            arr, why = inertia_matrix(table["inertia"])
            if why:
                problems.append(problem(f"{key}.inertia", why))
            else:
                values["I1" if key == "body1" else "I2"] = arr  # type: ignore[assignment]
    for name, where in (("hinge", ("body1", "hinge_position")), ("R2", ("body2", "cm_from_hinge"))):
        vector = value_or_none(doc, where, Vector3)
        if vector is not None:
            values[name] = np.asarray(vector)
    failed: set[str] = set()
    for rule, field, check in PAPER_RULES:
        needs = {"body1.hinge_position": "hinge", "body2.cm_from_hinge": "R2", "body2.inertia": "I2"}[field]
        if field in failed or needs not in values:
            continue
        why = check(values)
        if why:
            failed.add(field)
            problems.append(problem(field, why, rule))
    if d is not None:
        _between_fields(d, problems)
    if problems or d is None:
        raise SpacecraftFileError(problems, source)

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
            p.spring.value,  # type: ignore[arg-type]
            _requirements(p.requirements, requirements) if p.requirements else requirements,
            Loads(p.loads.transverse_torque, p.loads.axial_acceleration) if p.loads else Loads(),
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
        hinge=Hinge(d.hinge.k_low, d.hinge.k_high, d.hinge.damping, d.hinge.stiction_torque),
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


def spacecraft_to_dict(craft: Spacecraft) -> dict[str, Any]:
    """The spacecraft as a document of the TOML format (round-trips through `spacecraft_from_dict`)."""

    def req(r: Requirements) -> dict[str, float]:
        return {
            "max_wobble_amplification": r.max_wobble_amplification,
            "max_time_constant": r.max_time_constant,
            "max_residual_nutation_deg": math.degrees(r.max_residual_nutation),
        }

    phases = []
    for p in craft.phases:
        entry: dict[str, Any] = {"name": p.name, "spin_rate_rpm": p.spin_rate_rpm, "spring": p.spring}
        if p.optimize_damping:
            entry["optimize_damping"] = True
        if p.requirements != craft.requirements:
            entry["requirements"] = req(p.requirements)
        if p.loads != Loads():
            entry["loads"] = {
                "transverse_torque": list(p.loads.transverse_torque),
                "axial_acceleration": p.loads.axial_acceleration,
            }
        phases.append(entry)
    return {
        "j0": craft.j0,
        "spacecraft": {"id": craft.id, "name": craft.name, "description": craft.description},
        "body1": {
            "mass": craft.body1.mass,
            "inertia": [list(row) for row in craft.body1.inertia],
            "hinge_position": list(craft.body1.hinge_position),
        },
        "body2": {
            "mass": craft.body2.mass,
            "inertia": [list(row) for row in craft.body2.inertia],
            "cm_from_hinge": list(craft.body2.cm_from_hinge),
        },
        "hinge": {
            "k_low": craft.hinge.k_low,
            "k_high": craft.hinge.k_high,
            "damping": craft.hinge.damping,
            "stiction_torque": craft.hinge.stiction_torque,
        },
        "requirements": req(craft.requirements),
        "phases": phases,
    }
