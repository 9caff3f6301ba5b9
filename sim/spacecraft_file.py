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
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from nutmon.schemas.errors import InputFileError
from nutmon.sim.spacecraft import (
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
from nutmon.sim.tomlcheck import Checker, read_input_text

PRESETS = {"galileo-like": "galileo_like.toml"}
_TOP_KEYS = {"spacecraft", "body1", "body2", "hinge", "j0", "requirements", "phases"}
_INERTIA_REL_TOL = 1e-9  # products of inertia below this fraction of the trace count as zero
_MAX_SPIN_AXIS_TILT_DEG = 1.0  # D3: composite max-inertia axis must lie within this of body Z
_R7_RATIO = 0.05  # R7: |I_xy| << C - A, C - B; warn above this ratio


class SpacecraftFileError(InputFileError):
    """A spacecraft description that cannot be used."""


def _requirements(
    chk: Checker, data: dict[str, Any] | None, path: str, base: Requirements | None, override: bool
) -> Requirements | None:
    """The [requirements] table, or a phase's override of it (missing fields inherit from base)."""
    if data is None:
        return base
    keys = {"max_wobble_amplification", "max_time_constant", "max_residual_nutation_deg"}
    chk.unknown(data, keys, path)
    inherited = {
        "max_wobble_amplification": base.max_wobble_amplification if base else None,
        "max_time_constant": base.max_time_constant if base else None,
        "max_residual_nutation_deg": math.degrees(base.max_residual_nutation) if base else None,
    }
    minimum = {"max_wobble_amplification": 1.0, "max_time_constant": 0.0, "max_residual_nutation_deg": 0.0}
    values = {}
    for key in ("max_wobble_amplification", "max_time_constant", "max_residual_nutation_deg"):
        if override and key not in data:
            values[key] = inherited[key]  # None if the base table was bad: already reported there
        else:
            values[key] = chk.number(data, key, path, minimum=minimum[key], exclusive=True)
    if any(v is None for v in values.values()):
        return None
    return Requirements(
        values["max_wobble_amplification"],
        values["max_time_constant"],
        math.radians(values["max_residual_nutation_deg"]),
    )


def _loads(chk: Checker, data: dict[str, Any] | None, path: str) -> Loads:
    if data is None:
        return Loads()
    chk.unknown(data, {"transverse_torque", "axial_acceleration"}, path)
    torque = chk.vector(data, "transverse_torque", path, 2) if "transverse_torque" in data else np.zeros(2)
    accel = chk.number(data, "axial_acceleration", path, default=0.0)
    if torque is None or accel is None:
        return Loads()
    return Loads((float(torque[0]), float(torque[1])), accel)


def _rigid_body(
    chk: Checker, doc: dict[str, Any], name: str, position_key: str
) -> tuple[float | None, np.ndarray | None, np.ndarray | None]:
    """A [body1] or [body2] table: mass (kg), inertia (kg m^2, 3x3), position vector (m)."""
    table = chk.table(doc.get(name), name)
    if table is None:
        return None, None, None
    chk.unknown(table, {"mass", "inertia", position_key}, name)
    return (
        chk.number(table, "mass", name, minimum=0, exclusive=True),
        chk.inertia(table, name),
        chk.vector(table, position_key, name, 3),
    )


def _as_matrix(arr: np.ndarray) -> tuple[tuple[float, float, float], ...]:
    return tuple(tuple(float(x) for x in row) for row in arr)  # type: ignore[return-value]


def spacecraft_from_dict(doc: dict[str, Any], source: str = "spacecraft description") -> Spacecraft:
    """Validate a parsed spacecraft document and build the `Spacecraft`; raises `SpacecraftFileError`."""
    chk = Checker(_TOP_KEYS)
    if not isinstance(doc, dict):
        raise SpacecraftFileError(["(document): must be a TOML table"], source)
    chk.unknown(doc, _TOP_KEYS, "")

    meta_table = chk.table(doc.get("spacecraft"), "spacecraft")
    meta = meta_table or {}
    chk.unknown(meta, {"id", "name", "description"}, "spacecraft")
    craft_id = meta.get("id")
    if meta_table is not None and not (
        isinstance(craft_id, str) and craft_id and all(c.isalnum() or c in "-_" for c in craft_id)
    ):
        chk.fail(
            "spacecraft.id", f"must be a non-empty string of letters, digits, '-' or '_', got {craft_id!r}"
        )
    name = meta.get("name", craft_id)
    description = meta.get("description", "")

    m1, I1, hinge_pos = _rigid_body(chk, doc, "body1", "hinge_position")
    if hinge_pos is not None and abs(hinge_pos[0]) > 1e-9 * max(1.0, float(np.abs(hinge_pos).max())):
        chk.fail(
            "body1.hinge_position",
            f"x must be 0: choose the hinge point on the hinge line so that R1x = 0 "
            f"(got x = {hinge_pos[0]:g})",
            "D5",
        )
        hinge_pos = None

    m2, I2, R2 = _rigid_body(chk, doc, "body2", "cm_from_hinge")
    if R2 is not None:
        scale = max(1.0, float(np.abs(R2).max()))
        if abs(R2[0]) > 1e-9 * scale:
            chk.fail("body2.cm_from_hinge", f"x must be 0 (got {R2[0]:g})", "R2: R2x = 0")
            R2 = None
        elif abs(R2[2]) > 1e-9 * scale:
            chk.fail(
                "body2.cm_from_hinge",
                f"z must be 0 so that beta = 0 is an equilibrium (got {R2[2]:g})",
                "R3: R2z = 0",
            )
            R2 = None
        elif R2[1] == 0:
            chk.fail(
                "body2.cm_from_hinge", "y must be non-zero: the appendage's centre of mass is off the hinge"
            )
            R2 = None
    if I2 is not None:
        scale = float(np.trace(I2))
        if abs(I2[0, 2]) > _INERTIA_REL_TOL * scale:
            chk.fail("body2.inertia", f"I2xz must be 0 (got {I2[0, 2]:g})", "R4: I2xz = 0")
            I2 = None
        elif abs(I2[0, 1]) > _INERTIA_REL_TOL * scale or abs(I2[1, 2]) > _INERTIA_REL_TOL * scale:
            chk.fail(
                "body2.inertia",
                "Y2 must be a principal axis (I2xy = I2yz = 0): the hinge line is perpendicular to the "
                "minimum-inertia axis",
                "D1, R1",
            )
            I2 = None
        elif not (I2[1, 1] <= I2[0, 0] and I2[1, 1] <= I2[2, 2]):
            chk.fail(
                "body2.inertia",
                f"I2yy = {I2[1, 1]:g} must be the smallest moment: Y2 is the axis along the boom",
                "D1, R1",
            )
            I2 = None

    # Hinge
    h = chk.table(doc.get("hinge"), "hinge")
    k_low = k_high = damping = stiction = None
    if h is not None:
        chk.unknown(h, {"k_low", "k_high", "damping", "stiction_torque"}, "hinge")
        k_low = chk.number(h, "k_low", "hinge", minimum=0)
        k_high = chk.number(h, "k_high", "hinge", minimum=0)
        damping = chk.number(h, "damping", "hinge", minimum=0)
        stiction = chk.number(h, "stiction_torque", "hinge", minimum=0)
    if k_low is not None and k_high is not None and k_high < k_low:
        chk.fail("hinge.k_high", f"must be at least k_low ({k_high:g} < {k_low:g})")

    j0 = chk.number(doc, "j0", "", minimum=0, default=0.0)

    requirements = _requirements(
        chk, chk.table(doc.get("requirements"), "requirements"), "requirements", None, override=False
    )

    # Phases
    phases: list[Phase] = []
    raw_phases = doc.get("phases")
    if raw_phases is None:
        chk.fail("phases", "required: at least one [[phases]] entry")
        raw_phases = []
    elif not isinstance(raw_phases, list) or not raw_phases:
        chk.fail("phases", "must be a non-empty array of tables ([[phases]])")
        raw_phases = []
    seen: set[str] = set()
    for i, raw in enumerate(raw_phases):
        path = f"phases[{i}]"
        p = chk.table(raw, path)
        if p is None:
            continue
        chk.unknown(p, {"name", "spin_rate_rpm", "spring", "optimize_damping", "requirements", "loads"}, path)
        pname = p.get("name")
        if not (isinstance(pname, str) and pname):
            chk.fail(f"{path}.name", f"must be a non-empty string, got {pname!r}")
            pname = None
        elif pname in seen:
            chk.fail(f"{path}.name", f"duplicate phase name {pname!r}")
        else:
            seen.add(pname)
        rpm = chk.number(p, "spin_rate_rpm", path, minimum=0, exclusive=True)
        spring = p.get("spring")
        if spring not in ("low", "high"):
            chk.fail(f"{path}.spring", f'must be "low" or "high", got {spring!r}')
            spring = None
        opt = p.get("optimize_damping", False)
        if not isinstance(opt, bool):
            chk.fail(f"{path}.optimize_damping", f"must be true or false, got {opt!r}")
            opt = False
        req = _requirements(
            chk,
            chk.table(p.get("requirements"), f"{path}.requirements", False),
            f"{path}.requirements",
            requirements,
            override=True,
        )
        loads = _loads(chk, chk.table(p.get("loads"), f"{path}.loads", False), f"{path}.loads")
        if pname and rpm is not None and spring and req is not None:
            phases.append(Phase(pname, rpm * RPM, spring, req, loads, opt))
    if sum(p.optimize_damping for p in phases) > 1:
        chk.fail("phases", "optimize_damping may be true for one phase only")

    warnings: list[str] = []
    if chk.problems:
        raise SpacecraftFileError(chk.problems, source)
    assert m1 is not None and I1 is not None and hinge_pos is not None
    assert m2 is not None and I2 is not None and R2 is not None
    assert k_low is not None and k_high is not None and damping is not None and stiction is not None
    assert requirements is not None and j0 is not None

    body1 = Body1(m1, _as_matrix(I1), (float(hinge_pos[0]), float(hinge_pos[1]), float(hinge_pos[2])))
    body2 = Body2(m2, _as_matrix(I2), (float(R2[0]), float(R2[1]), float(R2[2])))

    # D3: the spin axis Z must be the composite maximum-inertia axis (beta = 0).
    inertia = composite_inertia(body1, body2)
    _, axes = np.linalg.eigh(inertia)
    tilt = math.degrees(math.acos(min(1.0, abs(float(axes[2, 2])))))
    mp = mass_properties(body1, body2)
    if not (mp.C > mp.A and mp.C > mp.B) or tilt > _MAX_SPIN_AXIS_TILT_DEG:
        chk.fail(
            "body1.inertia",
            f"the spin axis Z must be the composite maximum-inertia axis: A, B, C = {mp.A:.6g}, {mp.B:.6g}, "
            f"{mp.C:.6g} kg m^2, max axis {tilt:.3g} deg from Z (limit {_MAX_SPIN_AXIS_TILT_DEG} deg)",
            "D3",
        )
        raise SpacecraftFileError(chk.problems, source)
    for label, value, ref in (("I_xy", mp.Ixy, min(mp.C - mp.A, mp.C - mp.B)),):
        if abs(value) > _R7_RATIO * ref:
            warnings.append(
                f"R7: composite {label} = {value:.4g} kg m^2 is not << C - A, C - B "
                f"(ratio {abs(value) / ref:.3g}); the closed forms lose accuracy"
            )
    if abs(mp.Ixz) > _R7_RATIO * (mp.C - mp.A) or abs(mp.Iyz) > _R7_RATIO * (mp.C - mp.B):
        warnings.append(
            f"composite I_xz = {mp.Ixz:.4g}, I_yz = {mp.Iyz:.4g} kg m^2 are not small (the paper's I has "
            "them zero; R1z != 0 makes I_yz)"
        )
    return Spacecraft(
        id=str(craft_id),
        name=str(name),
        description=str(description),
        body1=body1,
        body2=body2,
        hinge=Hinge(k_low, k_high, damping, stiction),
        j0=j0,
        phases=tuple(phases),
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
