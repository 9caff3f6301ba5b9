"""The dispersion file of a Monte-Carlo campaign, and each run's draw from it.

A dispersion names an uncertain quantity of the spacecraft or of the scenario's initial state and
sensors (`QUANTITIES`), its distribution and how the draw x applies to the nominal value:
value = nominal * (1 + x) (`relative = true`) or nominal + x (in the quantity's units). Normal draws
have a 1-sigma `sigma` and may be truncated at `truncate` sigmas (drawn by the inverse CDF, never by
rejection: one uniform number per quantity and run); uniform draws lie in [low, high].

Run i of a campaign of seed s draws from numpy's PCG64 seeded by SeedSequence([s, i]), the quantities
in file order: the same seed and index give the same run on any machine, whatever ran before it or
where (`draw`). Pure: no I/O beyond `load_dispersions` reading its file.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.special import ndtr, ndtri

from nutmon.schemas.errors import InputFileError

__all__ = ["QUANTITIES", "Campaign", "Dispersion", "draw", "load_dispersions", "run_seed"]

# quantity -> (unit, what it is): the spacecraft's in SI, the initial state's in the scenario file's units
QUANTITIES: dict[str, tuple[str, str]] = {
    "body1.mass": ("kg", "body 1's mass"),
    "body1.inertia.xx": ("kg m^2", "body 1's inertia about X (the hinge line)"),
    "body1.inertia.yy": ("kg m^2", "body 1's inertia about Y"),
    "body1.inertia.zz": ("kg m^2", "body 1's inertia about Z (the spin axis)"),
    "body2.mass": ("kg", "the boom's mass"),
    "body2.inertia.xx": ("kg m^2", "the boom's inertia about its X"),
    "body2.inertia.yy": ("kg m^2", "the boom's inertia about its Y (along it)"),
    "body2.inertia.zz": ("kg m^2", "the boom's inertia about its Z"),
    "body2.length": (
        "-",
        "the boom's length, as a factor: R2 scales by it, its transverse inertia by its square",
    ),
    "hinge.position.x": ("m", "the hinge point from body 1's centre of mass, X"),
    "hinge.position.y": ("m", "the hinge point from body 1's centre of mass, Y"),
    "hinge.position.z": ("m", "the hinge point from body 1's centre of mass, Z"),
    "hinge.k_low": ("N m/rad", "the low spring setting"),
    "hinge.k_high": ("N m/rad", "the high spring setting"),
    "hinge.damping": ("N m s/rad", "the dashpot b"),
    "hinge.stiction_torque": ("N m", "the stiction torque T_ST"),
    "initial.spin_rate": ("rad/s", "the spin rate"),
    "initial.nutation_angle": ("deg", "the initial nutation angle"),
    "initial.nutation_phase": ("deg", "the initial nutation's phase"),
    "initial.beta": ("deg", "the initial hinge angle"),
    "initial.beta_rate": ("deg/s", "the initial hinge rate"),
    "sensors.gyro_noise_density": ("rad/s/sqrt(Hz)", "the gyros' white noise"),
    "sensors.hinge_noise": ("rad", "the hinge sensor's noise, 1-sigma per sample"),
}
DISTRIBUTIONS = ("normal", "uniform")


@dataclass(frozen=True)
class Dispersion:
    """One uncertain quantity: its distribution's parameters (sigma, or low and high), applied to the
    nominal value relatively (x a fraction) or absolutely (x in the quantity's units)."""

    quantity: str
    distribution: str
    sigma: float = 0.0
    low: float = 0.0
    high: float = 0.0
    truncate: float | None = None  # sigmas
    relative: bool = True

    def value(self, nominal: float, u: float) -> float:
        """The dispersed value for a uniform number u in [0, 1)."""
        if self.distribution == "uniform":
            x = self.low + (self.high - self.low) * u
        else:
            t = self.truncate
            lo, hi = (float(ndtr(-t)), float(ndtr(t))) if t is not None else (0.0, 1.0)
            p = min(max(lo + (hi - lo) * u, 1e-300), 1.0 - 1e-16)
            x = self.sigma * float(ndtri(p))
        return nominal * (1.0 + x) if self.relative else nominal + x


@dataclass(frozen=True)
class Campaign:
    """A dispersion file: its seed, its dispersions in file order, requirement overrides (the
    spacecraft phase's by default: max_time_constant s, max_wobble_amplification,
    max_residual_nutation_deg, min_stability_margin) and quantities set for every run ([set])."""

    seed: int
    dispersions: tuple[Dispersion, ...]
    requirements: dict[str, float]
    source: str = "dispersions"
    fixed: dict[str, float] = field(default_factory=dict)  # [set]: quantities set for every run


def run_seed(seed: int, index: int) -> np.random.SeedSequence:
    """The seed sequence of run `index` of a campaign of `seed`."""
    return np.random.SeedSequence([seed, index])


def draw(campaign: Campaign, index: int, nominal: dict[str, float]) -> tuple[dict[str, float], int]:
    """Run `index`'s values of every dispersed quantity (from `nominal`, the same keys) and the seed of
    its sensor noise."""
    seq = run_seed(campaign.seed, index)
    rng = np.random.Generator(np.random.PCG64(seq))
    u = rng.random(len(campaign.dispersions))
    values = {
        d.quantity: d.value(nominal[d.quantity], float(x))
        for d, x in zip(campaign.dispersions, u, strict=True)
    }
    return values, int(seq.generate_state(1)[0])


_REQUIREMENTS = (
    "max_time_constant",
    "max_wobble_amplification",
    "max_residual_nutation_deg",
    "min_stability_margin",
)


def load_dispersions(path: str | Path) -> Campaign:
    """Read and check a dispersion file; InputFileError naming every problem."""
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise InputFileError([f"cannot read it: {exc}"], str(path)) from exc
    return campaign_from_dict(doc, str(path))


def campaign_from_dict(doc: dict[str, Any], source: str = "dispersions") -> Campaign:
    problems: list[str] = []
    for key in doc:
        if key not in ("campaign", "dispersion", "requirements", "set"):
            problems.append(f"{key}: unknown table (known: campaign, dispersion, requirements, set)")
    meta = doc.get("campaign", {})
    seed = meta.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        problems.append(f"campaign.seed: {seed!r} is not a non-negative integer")
        seed = 0
    problems += [f"campaign.{k}: unknown key (known: seed)" for k in meta if k != "seed"]
    out: list[Dispersion] = []
    seen: set[str] = set()
    for i, d in enumerate(doc.get("dispersion", [])):
        where = f"dispersion[{i}]"
        parsed = _dispersion(d, where, problems)
        if parsed is None:
            continue
        if parsed.quantity in seen:
            problems.append(f"{where}.quantity: {parsed.quantity} is dispersed twice")
        seen.add(parsed.quantity)
        out.append(parsed)
    if not out and not problems:
        problems.append("no [[dispersion]]: nothing is uncertain")
    requirements = _numbers(doc, "requirements", _REQUIREMENTS, problems)
    fixed = _numbers(doc, "set", tuple(QUANTITIES), problems)
    problems += [f"set.{k}: also dispersed" for k in fixed if k in seen]
    if problems:
        raise InputFileError(problems, source)
    reqs = {k: float(v) for k, v in requirements.items()}
    return Campaign(seed, tuple(out), reqs, source, {k: float(v) for k, v in fixed.items()})


def _numbers(doc: dict[str, Any], table: str, known: tuple[str, ...], problems: list[str]) -> dict[str, Any]:
    """A table of numbers keyed by known names ([requirements], [set]); its problems appended."""
    values = doc.get(table, {})
    for k, v in values.items():
        if k not in known:
            problems.append(f"{table}.{k}: unknown (known: {', '.join(known)})")
        elif not _number(v):
            problems.append(f"{table}.{k}: {v!r} is not a number")
    return values


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _dispersion(d: Any, where: str, problems: list[str]) -> Dispersion | None:
    if not isinstance(d, dict):
        problems.append(f"{where}: a table ([[dispersion]])")
        return None
    known = {"quantity", "distribution", "sigma", "low", "high", "truncate", "relative"}
    problems += [f"{where}.{k}: unknown key (known: {', '.join(sorted(known))})" for k in d if k not in known]
    q, dist = d.get("quantity"), d.get("distribution", "normal")
    if q not in QUANTITIES:
        problems.append(f"{where}.quantity: {q!r} is not one of {', '.join(QUANTITIES)}")
        return None
    if dist not in DISTRIBUTIONS:
        problems.append(f"{where}.distribution: {dist!r} is not one of {', '.join(DISTRIBUTIONS)}")
        return None
    relative = d.get("relative", True)
    if not isinstance(relative, bool):
        problems.append(f"{where}.relative: {relative!r} is not true or false")
        return None
    numbers = {k: d[k] for k in ("sigma", "low", "high", "truncate") if k in d}
    bad = [k for k, v in numbers.items() if not _number(v)]
    if bad:
        problems += [f"{where}.{k}: {numbers[k]!r} is not a number" for k in bad]
        return None
    if dist == "normal":
        if "sigma" not in d or d["sigma"] <= 0 or "low" in d or "high" in d:
            problems.append(f"{where}: a normal dispersion takes sigma > 0 (and truncate), not low or high")
            return None
        t = d.get("truncate")
        if t is not None and t <= 0:
            problems.append(f"{where}.truncate: {t!r} sigmas is not positive")
            return None
        return Dispersion(
            q, dist, sigma=float(d["sigma"]), truncate=None if t is None else float(t), relative=relative
        )
    if "low" not in d or "high" not in d or d["high"] <= d["low"] or "sigma" in d or "truncate" in d:
        problems.append(f"{where}: a uniform dispersion takes low < high, not sigma or truncate")
        return None
    return Dispersion(q, dist, low=float(d["low"]), high=float(d["high"]), relative=relative)
