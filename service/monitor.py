"""The monitor core: per-spacecraft estimation, predictions, checks and events, on message time.

`Monitor` takes decoded messages (telemetry and configuration, from the bus or a recording) and
returns what to publish: estimates (every `estimate_period` of message time), events and
housekeeping. It is pure in the sense that matters: no I/O, no wall clock, deterministic; live,
accelerated and replayed runs give the same outputs for the same messages.

Nutation angle, precisely: the half-cone angle of body 1's Z axis about H due to the nutation alone,
theta = atan(|H_t,n|_max / (C Omega)), with H_t,n = (A w_xn + J' beta_dot_n, B w_yn - J beta_n Omega)
(Eq. 19) and |.|_max the semi-major axis of the ellipse it traces over a cycle. The wobble (the constant
parts, Eq. 6) is reported separately.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Literal

import msgspec
import numpy as np

from nutmon.schemas.codec import json_safe
from nutmon.service.estimators import (
    BLOCKS_PER_PERIOD,
    CONVERGED_REL_SIGMA,
    MIN_CYCLES,
    Z95,
    BlockAverager,
    FitResult,
    fit_damped_mode,
)
from nutmon.service.events import Condition, Event, report
from nutmon.sim import theory
from nutmon.sim.exact import REGIME_TEXT, Regime, exact_modes
from nutmon.sim.predict import Prediction, predict
from nutmon.sim.spacecraft import Spacecraft
from nutmon.sim.spacecraft_file import spacecraft_from_dict
from nutmon.sim.tomlcheck import InputFileError

ABSURD_RATE = 10.0  # rad/s: no spinning spacecraft of this class turns this fast
ABSURD_BETA = math.pi  # rad


@dataclass(frozen=True)
class MonitorSettings:
    """estimate_period, housekeeping_period: s of message time. margin_warning: Eq. 39 margin below which
    STABILITY_MARGIN_LOW is raised. spin_restart: relative spin change that re-predicts and restarts.
    prediction_tolerance: the prediction's own relative uncertainty; TAU_INCONSISTENT compares
    |tau_hat - tau_pred| with 1.96 sqrt(sigma_tau^2 + (tolerance tau_pred)^2)."""

    estimate_period: float = 1.0
    housekeeping_period: float = 10.0
    margin_warning: float = 0.1
    spin_restart: float = 0.01
    prediction_tolerance: float = 0.02  # relative 1-sigma of the predicted tau (mass-property knowledge)
    stale_after: float = 5.0  # wall s, used by the node only


@dataclass(frozen=True)
class HingeState:
    spring: str
    locked: bool


class Telemetry(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """A telemetry message (schemas/telemetry.schema.json), typed: decoding validates it."""

    craft: str
    t: float
    seq: int
    rates: tuple[float, float, float]
    beta: float
    spring: Literal["low", "high"]
    locked: bool


_TELEMETRY_DECODER = msgspec.json.Decoder(Telemetry)


def _sane(m: Telemetry) -> str | None:
    """The checks a schema cannot express well: finiteness, ranges, absurd magnitudes."""
    if not m.craft:
        return "craft must be a non-empty string"
    if not (math.isfinite(m.t) and m.t >= 0):
        return f"t must be a finite number >= 0, got {m.t!r}"
    if m.seq < 0:
        return f"seq must be an integer >= 0, got {m.seq!r}"
    w0, w1, w2 = m.rates
    if not (math.isfinite(w0) and math.isfinite(w1) and math.isfinite(w2) and math.isfinite(m.beta)):
        return f"rates and beta must be finite numbers, got {m.rates!r}, {m.beta!r}"
    if max(abs(w0), abs(w1), abs(w2)) > ABSURD_RATE or abs(m.beta) > ABSURD_BETA:
        return f"absurd magnitude: rates {list(m.rates)}, beta {m.beta}"
    return None


def decode_telemetry(payload: bytes) -> tuple[Telemetry | None, str | None]:
    """Decode and validate a telemetry payload: (message, None) or (None, why it is unusable)."""
    try:
        m = _TELEMETRY_DECODER.decode(payload)
    except (msgspec.ValidationError, msgspec.DecodeError) as exc:
        return None, f"not a telemetry message: {exc}"
    problem = _sane(m)
    return (None, problem) if problem else (m, None)


def parse_telemetry(doc: Any) -> tuple[Telemetry | None, str | None]:
    """The same for an already decoded document (a recording, a test)."""
    try:
        m = msgspec.convert(doc, Telemetry, strict=True)
    except msgspec.ValidationError as exc:
        return None, f"not a telemetry message: {exc}"
    problem = _sane(m)
    return (None, problem) if problem else (m, None)


def check_telemetry(doc: Any) -> str | None:
    """Why a decoded telemetry document is unusable (schema and sanity), or None if it is fine."""
    return parse_telemetry(doc)[1]


def _json_float(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


class _Window:
    """Block means (length samples each, 4 channels) of the last `span` seconds: the recent cycles."""

    def __init__(self, span: float, length: int) -> None:
        self.span = span
        self.blocks = BlockAverager(length, channels=4)

    def add(self, t: float, y: tuple[float, ...]) -> None:
        self.blocks.add(t, y)
        while len(self.blocks.t) > 2 and self.blocks.t[0] < self.blocks.t[-1] - self.span:
            self.blocks.t.popleft()
            self.blocks.y.popleft()

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return self.blocks.arrays()


def _harmonic(
    t: np.ndarray, Y: np.ndarray, lam: float, alpha: float = 0.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least squares of Y onto [1, e^(-alpha t) cos, e^(-alpha t) sin](lam t): (dc, complex amplitude at
    t[-1], residual rms). alpha (1/s): the decay rate, so the amplitude refers to the newest sample."""
    tt = t - t[-1]
    env = np.exp(-alpha * tt)
    B = np.column_stack([np.ones(len(t)), env * np.cos(lam * tt), -env * np.sin(lam * tt)])
    coef, *_ = np.linalg.lstsq(B, Y, rcond=None)
    resid = Y - B @ coef
    return coef[0], coef[1] + 1j * coef[2], np.sqrt(np.mean(resid**2, axis=0))


class CraftMonitor:
    """Estimation and checks for one spacecraft."""

    def __init__(
        self,
        craft: Spacecraft,
        hinge: HingeState,
        settings: MonitorSettings,
        sample_rate: float | None = None,
    ) -> None:
        self.craft = craft
        self._sample_rate = sample_rate  # Hz, from the configuration until measured from the telemetry
        self.mp = craft.mass_properties
        self.settings = settings
        self.hinge = hinge
        self.last_seq: int | None = None
        self.last_t: float | None = None
        self.counters = {
            "received": 0,
            "rejected": 0,
            "gaps": 0,
            "missing_samples": 0,
            "repeated": 0,
            "backwards": 0,
            "events": 0,
            "estimates": 0,
            "restarts": 0,
        }
        self.conditions = {
            name: Condition(name, *persist)
            for name, persist in (
                ("TAU_INCONSISTENT", (5, 5)),
                ("NUTATION_GROWING", (3, 5)),
                ("WOBBLE_DIVERGING", (2, 10)),
                ("STABILITY_MARGIN_LOW", (1, 1)),
                ("STABILITY_MARGIN_GONE", (1, 1)),
                ("DAMPER_STALLED", (3, 3)),
                ("RESIDUAL_NUTATION_HIGH", (5, 5)),
            )
        }
        self.spin: float | None = None
        self.prediction: Prediction | None = None
        self._next_estimate: float | None = None
        self._next_housekeeping: float | None = None
        self._fit: FitResult | None = None
        self._drift_blocks: deque = deque(maxlen=16)
        self._drift_acc: list[float] = [0.0, 0, 0.0, 0.0, 0.0]
        self._drift_len = 10.0
        self._spin_sum, self._spin_count = 0.0, 0
        self._stalled = False
        self.seq_out = {"estimate": 0, "event": 0, "housekeeping": 0}

    # --- predictions and restarts ----------------------------------------------------------------

    @property
    def K(self) -> float:
        return self.craft.hinge.spring(self.hinge.spring)  # type: ignore[arg-type]

    def _repredict(self, spin: float) -> None:
        h = self.craft.hinge
        self.spin = spin
        self.prediction = predict(
            self.mp, self.K, 0.0 if self.hinge.locked else h.damping, spin, self.craft.j0, h.stiction_torque
        )
        modes = exact_modes(self.mp, self.K, h.damping, spin)
        others = [
            -1.0 / z.real
            for z in modes.eigenvalues
            if z.real < 0
            and abs(z - modes.nutation_eigenvalue) > 1e-12
            and abs(z - np.conj(modes.nutation_eigenvalue)) > 1e-12
        ]
        self.settle = min(3.0 * max(others, default=0.0), 120.0)  # let the fast appendage mode die out
        lam = (
            self.prediction.lambda_exact
            if math.isfinite(self.prediction.lambda_exact)
            else float(theory.lambda_rigid(self.mp, spin))
        )
        self.lam_pred = max(lam, 1e-4)

    def _restart(self, t: float, reason: str) -> list[Event]:
        self.counters["restarts"] += 1
        period = 2 * math.pi / self.lam_pred
        rate = self._rate_estimate()
        length = max(1, int(period / BLOCKS_PER_PERIOD * rate))
        self.blocks = BlockAverager(length)
        self.window = _Window(2.0 * period, length)
        self._fit = None
        self._snr = 0.0
        self._next_rescan = t
        self._fit_lam = self.lam_pred
        self._fit_alpha: float | None = None
        self._start = t
        self._stalled = False
        self._drift_len = min(max(period / 8.0, 2.0), 30.0)
        self._dc_hist: deque = deque(maxlen=4 * int(2 * period / self.settings.estimate_period) + 8)
        # growth must persist for a nutation period: a nutation that a torque step starts from rest
        # looks like growth until the wobble-step check catches the step
        self.conditions["NUTATION_GROWING"].raise_after = max(
            3, math.ceil(period / self.settings.estimate_period)
        )
        for c in self.conditions.values():
            if c.name not in ("STABILITY_MARGIN_LOW", "STABILITY_MARGIN_GONE", "WOBBLE_DIVERGING"):
                c.reset()
        return [report(t, "ESTIMATOR_RESTARTED", f"estimators restarted: {reason}", {"reason": reason})]

    def _rate_estimate(self) -> float:
        """Telemetry rate, Hz: measured, else configured, else 10 (it only sizes the averaging blocks)."""
        return self._sample_rate or 10.0

    # --- input -----------------------------------------------------------------------------------

    def ingest(self, msg: Telemetry) -> tuple[list[dict[str, Any]], list[Event]]:
        """One validated telemetry message; returns (estimates, events)."""
        events: list[Event] = []
        t, seq = msg.t, msg.seq
        self.counters["received"] += 1
        if self.last_seq is not None:
            if seq <= self.last_seq:
                self.counters["repeated"] += 1
                self.counters["rejected"] += 1
                return [], [
                    report(
                        t,
                        "SEQUENCE_REPEATED",
                        f"sample {seq} after {self.last_seq}: dropped",
                        {"seq": seq, "last_seq": self.last_seq},
                    )
                ]
            if self.last_t is not None and t <= self.last_t:
                self.counters["backwards"] += 1
                self.counters["rejected"] += 1
                self.last_seq = seq  # the sequence moved on; only its time stamp is bad
                return [], [
                    report(
                        t,
                        "TIME_BACKWARDS",
                        f"t = {t} after {self.last_t}: dropped",
                        {"t": t, "last_t": self.last_t},
                    )
                ]
            if seq > self.last_seq + 1:
                missing = seq - self.last_seq - 1
                self.counters["gaps"] += 1
                self.counters["missing_samples"] += missing
                events.append(
                    report(
                        t,
                        "SEQUENCE_GAP",
                        f"{missing} sample(s) missing before {seq}",
                        {"missing": missing, "from_seq": self.last_seq + 1, "to_seq": seq - 1},
                    )
                )
        if self.last_t is not None and seq == (self.last_seq or 0) + 1 and t > self.last_t:
            self._sample_rate = 1.0 / (t - self.last_t)
        self.last_seq, self.last_t = seq, t
        rates = msg.rates
        hinge = HingeState(msg.spring, msg.locked)
        if self.prediction is None:
            self._repredict(abs(rates[2]))
            events += self._restart(t, "first telemetry")
            self._schedule(t)
        if hinge != self.hinge:
            old = self.hinge
            self.hinge = hinge
            self._repredict(self.spin or abs(rates[2]))
            events.append(
                report(
                    t,
                    "CONFIGURATION_CHANGED",
                    f"hinge {old.spring}{' locked' if old.locked else ''} -> "
                    f"{hinge.spring}{' locked' if hinge.locked else ''}: predictions re-baselined",
                    {"spring": hinge.spring, "locked": hinge.locked, "K": self.K},
                )
            )
            events += self._restart(t, "spring or lockout change")
        self._spin_sum += rates[2]
        self._spin_count += 1
        beta = msg.beta
        self._drift_add(t, beta, rates[1])
        self.window.add(t, (rates[0], rates[1], beta, rates[2]))
        if t - self._start >= self.settle:
            self.blocks.add(t, (rates[0], rates[1], beta))
        estimates = []
        if t >= self._next_estimate:
            est, more = self._estimate(t)
            events += more
            estimates.append(est)
            self._next_estimate += self.settings.estimate_period * max(
                1, math.floor((t - self._next_estimate) / self.settings.estimate_period) + 1
            )
        self.counters["events"] += len(events)
        return estimates, events

    def _schedule(self, t: float) -> None:
        p = self.settings.estimate_period
        self._next_estimate = (math.floor(t / p) + 1) * p
        self._next_housekeeping = t + self.settings.housekeeping_period

    def housekeeping_due(self, t: float) -> bool:
        if self._next_housekeeping is not None and t >= self._next_housekeeping:
            self._next_housekeeping += self.settings.housekeeping_period
            return True
        return False

    # --- estimation ------------------------------------------------------------------------------

    def _estimate(self, t: float) -> tuple[dict[str, Any], list[Event]]:
        events: list[Event] = []
        spin_now = self._spin_sum / self._spin_count if self._spin_count else (self.spin or 0.0)
        self._spin_sum, self._spin_count = 0.0, 0
        if self.spin and abs(spin_now / self.spin - 1) > self.settings.spin_restart:
            self._repredict(spin_now)
            events.append(
                report(
                    t,
                    "CONFIGURATION_CHANGED",
                    f"spin rate now {spin_now:.5g} rad/s: re-baselined",
                    {"spin_rate": spin_now},
                )
            )
            events += self._restart(t, "spin rate change")
        pred = self.prediction
        assert pred is not None
        period = 2 * math.pi / self.lam_pred
        tw, Yw = self.window.arrays()
        amp_angle = None
        residual_eq42 = None
        dc = np.full(3, np.nan)
        dc_sigma = np.full(3, np.inf)
        beta_ratio = None
        a_y = 0.0
        if len(tw) >= 8 and tw[-1] - tw[0] >= 0.85 * self.window.span:
            lam_h = self._fit.lam if self._fit is not None else self.lam_pred
            alpha_h = (
                self._fit.alpha
                if self._fit is not None
                else (1.0 / pred.tau_exact if math.isfinite(pred.tau_exact) and pred.tau_exact > 0 else 0.0)
            )
            dc4, amp4, resid4 = _harmonic(tw, Yw, lam_h, alpha_h)
            dc = dc4[:3]
            dc_sigma = resid4[:3] * math.sqrt(2.0 / len(tw))  # ~ rms / sqrt(N/2) for a mean beside a sinusoid
            a_x, a_y_c, a_b = amp4[0], amp4[1], amp4[2]
            a_y = abs(a_y_c)
            # H_t,n phasor (Eq. 19); beta_dot_n = i lam beta_n
            hx = self.mp.A * a_x + self.mp.Jp * 1j * lam_h * a_b
            hy = self.mp.B * a_y_c - self.mp.J * a_b * spin_now
            semi_major = math.sqrt(max((abs(hx) ** 2 + abs(hy) ** 2 + abs(hx * hx + hy * hy)) / 2.0, 0.0))
            amp_angle = math.atan2(semi_major, self.mp.C * spin_now)
            residual_eq42 = math.atan2(
                self.mp.B * a_y, self.mp.C * spin_now
            )  # Eq. 42: theta = B w_yn/(C Omega)
            expected = (
                abs(pred.g) / math.hypot(pred.u_improved, pred.v_improved) if not self.hinge.locked else 0
            )
            noise_y = resid4[1] / math.sqrt(len(tw))
            self._snr = a_y / max(noise_y, 1e-15)
            if a_y > 5 * noise_y and expected > 0:
                beta_ratio = (abs(a_b) / a_y) / expected
            events += self._stall_checks(t, beta_ratio, residual_eq42, a_y, noise_y)
        if not self._stalled and np.all(np.isfinite(dc)):
            # a new constant torque (thruster, burn) shifts the wobble: compare the recent cycles' mean with
            # that of the window before them; a shift far beyond both uncertainties restarts the fit
            self._dc_hist.append((t, dc[:2].copy(), dc_sigma[:2].copy()))
            earlier = [h for h in self._dc_hist if h[0] <= t - self.window.span]
            if earlier:
                _, dc0, sig0 = earlier[-1]
                shift = np.abs(dc[:2] - dc0)
                scale = np.sqrt(dc_sigma[:2] ** 2 + sig0**2) + 1e-15
                size = 0.05 * (np.abs(dc[:2]) + a_y) + 1e-12
                if np.any((shift / scale > 10) & (shift > size)):
                    events += self._restart(t, "wobble step (a new constant torque)")
        fit_state, fit = self._fit_step(t, period)
        tau = tau_lo = tau_hi = sigma_tau = growth = None
        alpha = sigma_alpha = None
        if fit is not None:
            alpha, sigma_alpha = fit.alpha, math.sqrt(max(fit.cov[0, 0], 0.0))
            lo_a, hi_a = alpha - Z95 * sigma_alpha, alpha + Z95 * sigma_alpha
            if alpha > 0:
                tau = 1.0 / alpha
                sigma_tau = sigma_alpha / alpha**2
            else:
                growth = -1.0 / alpha if alpha < 0 else None
            tau_lo = 1.0 / hi_a if hi_a > 0 else None
            tau_hi = 1.0 / lo_a if lo_a > 0 else math.inf
            events += self._fit_checks(t, fit, alpha, sigma_alpha, tau_lo, tau_hi, fit_state)
        events += self._divergence_check(t)
        events += self._margin_checks(t)
        zeta_w = None
        significant = (
            np.all(np.isfinite(dc)) and abs(dc[1]) > 10 * dc_sigma[1] and abs(dc[2]) > 10 * dc_sigma[2]
        )
        if significant:
            # Eq. 46: beta_w / w_yw = -J Omega/(K + J Omega^2), so zeta = -J Omega (beta_w/w_yw)/(C - B)
            zeta_w = -self.mp.J * spin_now * (dc[2] / dc[1]) / (self.mp.C - self.mp.B)
        wobble_angle = float(theory.wobble_angle(self.mp, spin_now, *dc)) if np.all(np.isfinite(dc)) else None
        est = {
            "t": t,
            "state": fit_state,
            "spin_rate": spin_now,
            "spring": self.hinge.spring,
            "locked": self.hinge.locked,
            "nutation_angle": _json_float(amp_angle),
            "nutation_frequency": _json_float(fit.lam if fit is not None else None),
            "tau": _json_float(tau),
            "tau_sigma": _json_float(sigma_tau),
            "tau_95": [
                _json_float(tau_lo),
                _json_float(tau_hi) if tau_hi is not None and math.isfinite(tau_hi) else None,
            ],
            "decay_rate": _json_float(alpha),
            "decay_rate_sigma": _json_float(sigma_alpha),
            "growth_time": _json_float(growth),
            "wobble": {
                "w_x": _json_float(dc[0]),
                "w_y": _json_float(dc[1]),
                "beta": _json_float(dc[2]),
                "angle": _json_float(wobble_angle),
            },
            "zeta_from_wobble": _json_float(zeta_w),
            "damper_stalled": self._stalled,
            "residual_nutation": _json_float(residual_eq42) if self._stalled else None,
            "window": {
                "start": self._start,
                "blocks": len(self.blocks),
                "span": _json_float(fit.t_span if fit is not None else None),
            },
            "predicted": self._predicted_doc(),
        }
        self.counters["estimates"] += 1
        return est, events

    def _predicted_doc(self) -> dict[str, Any]:
        p = self.prediction
        assert p is not None
        return {
            "tau_exact": _json_float(p.tau_exact),
            "tau_eq30_lambda0": _json_float(p.tau_eq30_lambda0),
            "tau_eq30_improved": _json_float(p.tau_eq30_improved),
            "nutation_frequency": _json_float(p.lambda_exact),
            "zeta": _json_float(p.zeta),
            "stability_margin": _json_float(p.stability_margin),
            "wobble_amplification": _json_float(p.wobble_amplification_eq38),
            "residual_nutation": _json_float(p.residual_nutation),
            "regime": Regime(p.regime).name,
            "K": self.K,
            "b": 0.0 if self.hinge.locked else self.craft.hinge.damping,
        }

    def _fit_step(self, t: float, period: float) -> tuple[str, FitResult | None]:
        if self._stalled:
            return "stalled", self._fit
        if self._fit is None and self._snr < 5.0:
            return "not_enough_data", None  # no nutation above the noise: nothing to fit yet
        tb, Yb = self.blocks.arrays()
        if len(tb) < 8 or tb[-1] - tb[0] < MIN_CYCLES * period:
            return "not_enough_data", None
        gyro = Yb[:, :2]
        alpha0 = (
            self._fit_alpha
            if self._fit_alpha is not None
            else (
                1.0 / self.prediction.tau_exact
                if self.prediction
                and math.isfinite(self.prediction.tau_exact)
                and self.prediction.tau_exact > 0
                else 0.0
            )
        )
        fit = fit_damped_mode(tb, gyro, np.ones(2), alpha0, self._fit_lam)
        if (fit is None or abs(fit.lam / self._fit_lam - 1) > 0.2) and t >= self._next_rescan:
            self._next_rescan = t + period  # a profile scan costs: at most once a period
            fit = self._rescan(tb, gyro, alpha0)
        if fit is None:
            return "not_enough_data", None
        self._fit, self._fit_lam, self._fit_alpha = fit, fit.lam, fit.alpha
        sigma_alpha = math.sqrt(max(fit.cov[0, 0], 0.0))
        quality = float(np.mean(fit.sigma / np.maximum(np.abs(fit.amp[:2]), 1e-15)))
        if quality > 0.3:  # the model does not explain the data (yet): no verdict on tau
            return "converging", fit
        if fit.alpha < 0 and fit.alpha + Z95 * sigma_alpha < 0 and sigma_alpha < 0.5 * abs(fit.alpha):
            return "growing", fit
        if fit.alpha > 0 and sigma_alpha / fit.alpha < CONVERGED_REL_SIGMA:
            return "converged", fit
        return "converging", fit

    def _rescan(self, tb: np.ndarray, gyro: np.ndarray, alpha0: float) -> FitResult | None:
        """Re-initialise the frequency by a profile scan around the prediction (phase error < pi/4)."""
        span = max(tb[-1] - tb[0], 1e-3)
        step = math.pi / (4.0 * span)
        lams = np.arange(0.7 * self.lam_pred, 1.3 * self.lam_pred, step)[:2000]
        tt = tb - tb[-1]
        best, best_lam = math.inf, self.lam_pred
        for lam in lams:
            B = (
                np.column_stack([np.ones(len(tt)), np.cos(lam * tt), np.sin(lam * tt)])
                * np.exp(-alpha0 * tt)[:, None]
            )
            B[:, 0] = 1.0
            coef, *_ = np.linalg.lstsq(B, gyro, rcond=None)
            rss = float(np.sum((gyro - B @ coef) ** 2))
            if rss < best:
                best, best_lam = rss, lam
        return fit_damped_mode(tb, gyro, np.ones(2), alpha0, best_lam)

    # --- checks ----------------------------------------------------------------------------------

    def _fit_checks(self, t, fit, alpha, sigma_alpha, tau_lo, tau_hi, state) -> list[Event]:
        out = []
        pred = self.prediction
        exact = pred.tau_exact if pred is not None else math.nan
        inconsistent = False
        if state == "converged" and math.isfinite(exact) and exact > 0 and alpha > 0:
            sigma_tau = sigma_alpha / alpha**2
            allowed = Z95 * math.hypot(sigma_tau, self.settings.prediction_tolerance * exact)
            inconsistent = abs(1.0 / alpha - exact) > allowed
        e = self.conditions["TAU_INCONSISTENT"].update(
            t,
            inconsistent,
            f"measured tau {1 / alpha if alpha > 0 else math.inf:.4g} s, 95 % [{tau_lo or 0:.4g}, "
            f"{tau_hi if tau_hi is not None else math.inf:.4g}] s vs predicted {exact:.4g} s",
            {
                "tau": _json_float(1 / alpha if alpha > 0 else None),
                "tau_lo": _json_float(tau_lo),
                "tau_hi": _json_float(tau_hi),
                "tau_predicted": _json_float(exact),
            },
        )
        if e:
            out.append(e)
        growing = state == "growing"
        e = self.conditions["NUTATION_GROWING"].update(
            t,
            growing,
            f"nutation grows, e-folding time {(-1 / alpha) if alpha < 0 else math.inf:.4g} s",
            {"growth_time": _json_float(-1 / alpha if alpha < 0 else None), "decay_rate": alpha},
        )
        if e:
            out.append(e)
        return out

    def _stall_checks(self, t, beta_ratio, amp_angle, a_y, noise_y) -> list[Event]:
        """Damper stall (hinge not moving while nutation remains) and the residual it leaves (Eq. 42
        definition, to compare with Eq. 44)."""
        out = []
        nutating = a_y > 5 * noise_y and a_y > 1e-7
        # beta_ratio: the hinge's motion at the nutation frequency relative to Eq. 11's forced response
        stalled = nutating and (self.hinge.locked or (beta_ratio is not None and beta_ratio < 0.15))
        moving = (not self.hinge.locked) and beta_ratio is not None and beta_ratio > 0.4
        cond = self.conditions["DAMPER_STALLED"]
        why = "lockout" if self.hinge.locked else "stiction"
        e = cond.update(
            t,
            stalled if not cond.active else not moving,
            f"damper stalled ({why}) with {math.degrees(amp_angle or 0):.3g} deg of nutation",
            {"reason": why, "nutation_angle": _json_float(amp_angle), "beta_ratio": _json_float(beta_ratio)},
        )
        if e:
            out.append(e)
            if e.state == "raised":
                self._stalled = True
            else:
                self._stalled = False
                out += self._restart(t, "damper moving again")
        req = self.craft.requirements.max_residual_nutation
        e = self.conditions["RESIDUAL_NUTATION_HIGH"].update(
            t,
            self._stalled and amp_angle is not None and amp_angle > req,
            f"residual nutation {math.degrees(amp_angle or 0):.3g} deg > requirement "
            f"{math.degrees(req):.3g} deg",
            {"residual_nutation": _json_float(amp_angle), "requirement": req},
        )
        if e:
            out.append(e)
        return out

    def _drift_add(self, t: float, beta: float, w_y: float) -> None:
        """Block means of beta and w_y over `_drift_len` s, kept across restarts (divergence is slow)."""
        acc = self._drift_acc  # [t0, n, sum t, sum beta, sum w_y]
        if acc[1] == 0:
            acc[0] = t
        acc[1] += 1
        acc[2] += t
        acc[3] += beta
        acc[4] += w_y
        if t - acc[0] >= self._drift_len:
            n = acc[1]
            self._drift_blocks.append((acc[2] / n, acc[3] / n, acc[4] / n))
            acc[1:] = [0, 0.0, 0.0, 0.0]

    def _divergence_check(self, t: float) -> list[Event]:
        """Static divergence: the means of beta and w_y drift away one way, each step larger than the last
        (an exponential, not an oscillation), over the last 5 blocks."""
        diverging = False
        values: dict[str, Any] = {}
        blocks = list(self._drift_blocks)[-5:]
        if len(blocks) == 5:
            arr = np.array(blocks)
            d_beta, d_wy = np.diff(arr[:, 1]), np.diff(arr[:, 2])
            one_way = np.all(np.sign(d_beta) == np.sign(d_beta[0])) and np.all(
                np.sign(d_wy) == np.sign(d_wy[0])
            )
            growing = np.all(np.abs(d_beta[1:]) > 1.05 * np.abs(d_beta[:-1]))
            big = abs(arr[-1, 1] - arr[0, 1]) > 1e-3  # rad, far above sensor noise on a block mean
            diverging = bool(one_way and growing and big)
            if diverging:
                ratio = float(np.mean(np.abs(d_beta[1:] / d_beta[:-1])))
                dt = float(np.mean(np.diff(arr[:, 0])))
                values = {
                    "beta_mean": float(arr[-1, 1]),
                    "w_y_mean": float(arr[-1, 2]),
                    "growth_time": _json_float(dt / math.log(ratio)),
                }
        e = self.conditions["WOBBLE_DIVERGING"].update(
            t,
            diverging,
            f"wobble diverging: beta mean {math.degrees(values.get('beta_mean', 0.0)):.3g} deg, e-folding "
            f"{values.get('growth_time') or 0:.3g} s (static divergence)"
            if diverging
            else "wobble no longer diverging",
            values,
        )
        return [e] if e else []

    def _margin_checks(self, t: float) -> list[Event]:
        p = self.prediction
        assert p is not None
        out = []
        m = p.stability_margin
        vals = {
            "stability_margin": _json_float(m),
            "zeta": _json_float(p.zeta),
            "spin_rate": self.spin,
            "K": self.K,
            "regime": REGIME_TEXT[Regime(p.regime)],
        }
        for name, cond in (
            ("STABILITY_MARGIN_GONE", m <= 0),
            ("STABILITY_MARGIN_LOW", 0 < m < self.settings.margin_warning),
        ):
            e = self.conditions[name].update(
                t, bool(cond), f"predicted stability margin {m:.3g} (Eq. 39)", vals
            )
            if e:
                out.append(e)
        return out

    def housekeeping(self, t: float) -> dict[str, Any]:
        return {
            "t": t,
            "counters": dict(self.counters),
            "estimator": {
                "window_start": self._start,
                "blocks": len(self.blocks),
                "stalled": self._stalled,
                "active_events": sorted(n for n, c in self.conditions.items() if c.active),
            },
        }


def _rate(doc: dict[str, Any]) -> float | None:
    rate = doc.get("sample_rate")
    return float(rate) if isinstance(rate, int | float) and not isinstance(rate, bool) and rate > 0 else None


@dataclass
class Outputs:
    """What one input produced, per spacecraft: lists of (craft, doc) for each output topic."""

    estimates: list[tuple[str, dict[str, Any]]] = field(default_factory=list)
    events: list[tuple[str, dict[str, Any]]] = field(default_factory=list)
    housekeeping: list[tuple[str, dict[str, Any]]] = field(default_factory=list)


class Monitor:
    """Many spacecraft: routes messages to per-craft monitors; reports bad input; never raises on it."""

    def __init__(self, settings: MonitorSettings | None = None, only: str | None = None) -> None:
        self.settings = settings or MonitorSettings()
        self.only = only  # a spacecraft id, or None for all
        self.crafts: dict[str, CraftMonitor] = {}
        self.configs: dict[str, tuple[Spacecraft, HingeState]] = {}
        self.unknown: dict[str, int] = {}
        self.rejected = 0
        self._event_seq: dict[str, int] = {}
        self._estimate_seq: dict[str, int] = {}
        self._hk_seq: dict[str, int] = {}

    def _emit_events(self, out: Outputs, craft: str, events: list[Event]) -> None:
        for e in events:
            seq = self._event_seq.get(craft, 0)
            self._event_seq[craft] = seq + 1
            out.events.append((craft, json_safe(e.as_dict(craft, seq))))

    def bad_message(self, craft: str, t: float, reason: str) -> Outputs:
        """A message that could not even be decoded or attributed."""
        self.rejected += 1
        out = Outputs()
        self._emit_events(out, craft, [report(t, "BAD_MESSAGE", reason, {"reason": reason})])
        return out

    def configure(self, doc: dict[str, Any]) -> Outputs:
        """A config message (the simulator's, or built from a TOML file)."""
        out = Outputs()
        craft_id = doc.get("craft")
        if not isinstance(craft_id, str) or (self.only and craft_id != self.only):
            return out
        try:
            craft = spacecraft_from_dict(doc["spacecraft"], f"config of {craft_id}")
            hinge = HingeState(str(doc["spring"]), bool(doc["locked"]))
            if hinge.spring not in ("low", "high"):
                raise ValueError(f"spring {hinge.spring!r}")
        except (InputFileError, KeyError, TypeError, ValueError) as exc:
            return self.bad_message(craft_id, float(doc.get("t", 0.0) or 0.0), f"unusable config: {exc}")
        previous = self.configs.get(craft_id)
        self.configs[craft_id] = (craft, hinge)
        t = float(doc.get("t", 0.0))
        if craft_id not in self.crafts:
            self.crafts[craft_id] = CraftMonitor(craft, hinge, self.settings, _rate(doc))
            self.unknown.pop(craft_id, None)
            self._emit_events(
                out,
                craft_id,
                [
                    report(
                        t,
                        "CONFIGURATION_CHANGED",
                        "configuration received",
                        {"spring": hinge.spring, "locked": hinge.locked},
                    )
                ],
            )
        elif previous is not None and previous[0] != craft:
            self.crafts[craft_id] = CraftMonitor(craft, hinge, self.settings, _rate(doc))
            self._emit_events(
                out, craft_id, [report(t, "CONFIGURATION_CHANGED", "spacecraft description changed", {})]
            )
        return out

    def telemetry(self, doc: dict[str, Any] | Telemetry) -> Outputs:
        """A telemetry message, decoded (a dict, e.g. from a recording) or typed."""
        if isinstance(doc, Telemetry):
            return self._telemetry(doc, None, doc.craft, doc.t)
        craft_id = (
            doc.get("craft") if isinstance(doc, dict) and isinstance(doc.get("craft"), str) else "unknown"
        )
        t = doc.get("t") if isinstance(doc, dict) else None
        t = float(t) if isinstance(t, int | float) and not isinstance(t, bool) and math.isfinite(t) else 0.0
        msg, problem = parse_telemetry(doc)
        return self._telemetry(msg, problem, craft_id, t)

    def telemetry_bytes(self, payload: bytes, craft: str, t_hint: float = 0.0) -> Outputs:
        """A telemetry payload from the key nutmon/<craft>/telemetry (decoded and validated in one pass)."""
        msg, problem = decode_telemetry(payload)
        if msg is not None and msg.craft != craft:
            msg, problem = None, f"message names craft {msg.craft!r} but came on {craft!r}'s key"
        return self._telemetry(msg, problem, craft, msg.t if msg else t_hint)

    def _telemetry(self, msg: Telemetry | None, problem: str | None, craft_id: str, t: float) -> Outputs:
        out = Outputs()
        if self.only and craft_id != self.only:
            return out
        if msg is None:
            if craft_id in self.crafts:
                self.crafts[craft_id].counters["rejected"] += 1
            return self.bad_message(craft_id, t, f"telemetry rejected: {problem}")
        monitor = self.crafts.get(craft_id)
        if monitor is None:
            n = self.unknown.get(craft_id, 0)
            self.unknown[craft_id] = n + 1
            if n == 0:
                self._emit_events(
                    out,
                    craft_id,
                    [
                        report(
                            t,
                            "UNKNOWN_SPACECRAFT",
                            f"telemetry for {craft_id!r} before its configuration",
                            {"craft": craft_id},
                        )
                    ],
                )
            return out
        estimates, events = monitor.ingest(msg)
        self._emit_events(out, craft_id, events)
        for est in estimates:
            seq = self._estimate_seq.get(craft_id, 0)
            self._estimate_seq[craft_id] = seq + 1
            out.estimates.append((craft_id, json_safe({"craft": craft_id, "seq": seq, **est})))
        if monitor.housekeeping_due(t):
            seq = self._hk_seq.get(craft_id, 0)
            self._hk_seq[craft_id] = seq + 1
            out.housekeeping.append(
                (craft_id, json_safe({"craft": craft_id, "seq": seq, **monitor.housekeeping(t)}))
            )
        return out
