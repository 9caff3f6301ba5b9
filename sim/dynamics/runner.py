"""A scenario run: the dynamics (nonlinear or linear), the event timeline, the sensors, and commands.

`Simulation` advances in whole telemetry samples and returns `Block`s of arrays (true and measured);
spring and lockout commands take effect between samples. It is deterministic: the same scenario and
the same commands at the same samples give the same numbers, however the run is cut into blocks.
Times are integer counts of integration steps internally (events snap to the step grid).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from nutmon.schemas.types import Spring
from nutmon.sim.analysis.exact import exact_modes
from nutmon.sim.dynamics import nonlinear as dyn
from nutmon.sim.dynamics.hinge import PhysicalHinge, fault_values
from nutmon.sim.dynamics.linear import LinearStepper, angular_momentum_eq19
from nutmon.sim.dynamics.sensors import Sensors
from nutmon.sim.files.scenario import Scenario

__all__ = ["STIFFNESS_STEP_FACTOR", "Block", "CommandResult", "Simulation"]

STIFFNESS_STEP_FACTOR = 0.3  # integration step <= this / |fastest eigenvalue| of Eqs. 7-9


@dataclass(frozen=True)
class Block:
    """Consecutive samples. t: s. seq: sample numbers. rates/beta: true; rates_meas/beta_meas: sensed.
    spring_high, locked: per sample. truth: whether a truth message is due at that sample.
    quaternion (n, 4; nan in the linear model), h_body (n, 3) kg m^2/s, h_inertial (n, 3; nan in the
    linear model), energy (J), nutation_angle (rad, body Z to H), hinge_mode (dynamics.SLIP/STUCK/LOCKED)."""

    t: np.ndarray
    seq: np.ndarray
    rates: np.ndarray
    beta: np.ndarray
    beta_rate: np.ndarray
    rates_meas: np.ndarray
    beta_meas: np.ndarray
    spring_high: np.ndarray
    locked: np.ndarray
    truth: np.ndarray
    quaternion: np.ndarray
    h_body: np.ndarray
    h_inertial: np.ndarray
    energy: np.ndarray
    nutation_angle: np.ndarray
    hinge_mode: np.ndarray

    def __len__(self) -> int:
        return len(self.t)


class CommandResult(NamedTuple):
    """The outcome of a command: accepted or not, why, and whether it changed the configuration."""

    accepted: bool
    reason: str
    changed: bool = False


class Simulation:
    """Run a `Scenario` sample by sample. Not thread-safe; one caller drives it."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        craft = scenario.spacecraft
        self.mp = craft.mass_properties
        self.sample_period = 1.0 / scenario.sensors.rate_hz
        self.substeps = max(1, math.ceil(self.sample_period / self._max_step()))
        self.dt = self.sample_period / self.substeps
        self.total_samples = math.floor(scenario.duration * scenario.sensors.rate_hz + 1e-9)
        self.truth_every = max(1, round(scenario.sensors.rate_hz / scenario.sensors.truth_rate_hz))
        self.sensors = Sensors(scenario.sensors, scenario.seed)
        self.params = dyn.body_parameters(craft.body1, craft.body2)
        self._thrust_point = dyn.system_cm_point(craft.body1, craft.body2)  # burns: c.m.-aligned thrust
        init = scenario.initial
        self.spring: Spring = init.spring  # the setting commanded (reported and acked)
        self.locked = init.locked
        self.hinge = PhysicalHinge.of(craft.hinge, init.spring)  # the physics' (hinge.py)
        self.samples_done = 0
        self.spin_rate = init.spin_rate  # linear model only: Omega, changed by spin torques
        rates = (init.transverse_rates[0], init.transverse_rates[1], init.spin_rate)
        self.x = dyn.initial_state(rates, init.beta, 0.0 if init.locked else init.beta_rate)
        self.mode = dyn.LOCKED if init.locked else dyn.SLIP
        self.xl = np.array([rates[0], rates[1], init.beta, 0.0 if init.locked else init.beta_rate])
        self._events = [
            (round(e.t / self.dt), None if e.duration is None else round(e.end / self.dt), e)
            for e in scenario.events
        ]
        self._switches_done: set[int] = set()

    # --- configuration -------------------------------------------------------------------------

    def _max_step(self) -> float:
        """The scenario's max step, tightened to resolve the fastest mode of either spring."""
        craft, init = self.scenario.spacecraft, self.scenario.initial
        spins = [init.spin_rate] + [
            init.spin_rate + e.torque_z * (e.duration or 0.0) / self.mp.C
            for e in self.scenario.events
            if e.kind == "spin"
        ]
        fastest = 0.0
        springs, dampings = fault_values(craft.hinge, self.scenario.events)
        for K in springs:
            for b in dampings:
                for spin in spins:
                    modes = exact_modes(self.mp, K, b, max(abs(spin), 1e-6))
                    fastest = max(fastest, float(np.max(np.abs(modes.eigenvalues))))
        return min(self.scenario.max_step, STIFFNESS_STEP_FACTOR / fastest if fastest > 0 else math.inf)

    @property
    def K(self) -> float:
        """The design K of the setting commanded, N m/rad (what the configuration says)."""
        return self.scenario.spacecraft.hinge.spring(self.spring)

    @property
    def time(self) -> float:
        """Message time of the last sample produced, s (0 before the first)."""
        return self.samples_done * self.sample_period

    @property
    def done(self) -> bool:
        return self.samples_done >= self.total_samples

    # --- commands ------------------------------------------------------------------------------

    def command_spring(self, setting: str) -> CommandResult:
        """Select the low or high spring from the next sample on."""
        if setting not in tuple(Spring):
            return CommandResult(False, f'setting must be "low" or "high", got {setting!r}')
        if setting == self.spring:
            return CommandResult(True, f"spring already {setting}")
        self.spring = str(setting)  # type: ignore[assignment]
        self.hinge.commanded(self.spring)  # a stuck spring acks the command and stays where it is
        return CommandResult(True, f"spring set to {setting} (K = {self.K:g} N m/rad)", changed=True)

    def command_lockout(self, locked: bool) -> CommandResult:
        """Lock (hold the hinge rigidly) or release the damper from the next sample on."""
        if not isinstance(locked, bool):
            return CommandResult(False, f"locked must be true or false, got {locked!r}")
        if locked == self.locked:
            return CommandResult(True, f"damper already {'locked' if locked else 'free'}")
        self._set_locked(locked)
        return CommandResult(True, "damper locked" if locked else "damper released", changed=True)

    def _set_locked(self, locked: bool) -> None:
        self.locked = locked
        if locked:
            # Locking a moving hinge is an impact: keep H, stop beta_dot (w+ = M_ww^-1 H).
            h = dyn.angular_momentum_body(self.params, self.x)
            self.x[8] = 0.0
            mww = dyn.mass_matrix_ww(self.params, self.x[7])
            self.x[4:7] = np.linalg.solve(mww, h)
            self.mode = dyn.LOCKED
            self.xl[0] += self.mp.Jp * self.xl[3] / self.mp.A  # Eq. 19: H_x = A w_x + J' beta_dot kept
            self.xl[3] = 0.0
        else:
            self.mode = dyn.STUCK if self.scenario.spacecraft.hinge.stiction_torque > 0 else dyn.SLIP

    # --- the timeline --------------------------------------------------------------------------

    def _apply_switches(self, step: int) -> None:
        """Spring, lockout and hinge-fault events whose step has come."""
        for i, (start, _, e) in enumerate(self._events):
            if (
                e.kind in ("spring", "lockout", "hinge_fault")
                and start <= step
                and i not in self._switches_done
            ):
                self._switches_done.add(i)
                if e.kind == "spring":
                    self.command_spring(e.setting)  # type: ignore[arg-type]
                elif e.kind == "lockout":
                    self.command_lockout(bool(e.locked))
                else:
                    self.hinge.broken(e)

    def _inputs_at(self, step: int) -> tuple[np.ndarray, np.ndarray, float]:
        """(body torque N m, burn force N through the system c.m., axial acceleration m/s^2) at a step."""
        torque = np.zeros(3)
        accel = 0.0
        total_mass = self.mp.m1 + self.mp.m2
        for start, end, e in self._events:
            if start <= step and (end is None or step < end):
                if e.kind in ("torque", "burn"):
                    torque += e.torque
                if e.kind == "burn":
                    accel += e.acceleration
                    force = np.array([0.0, 0.0, total_mass * e.acceleration])
                    torque += np.cross(e.cm_offset, force)  # a thrust line off the system c.m.
                if e.kind == "spin":
                    torque[2] += e.torque_z
        return torque, np.array([0.0, 0.0, total_mass * accel]), accel

    def _next_breakpoint(self, step: int) -> int:
        points = [s for s, _, _ in self._events if s > step] + [
            e for _, e, _ in self._events if e is not None and e > step
        ]
        return min(points, default=1 << 62)

    # --- advancing -----------------------------------------------------------------------------

    def advance(self, n_samples: int) -> Block:
        """Produce the next n samples (fewer at the end of the run)."""
        n = max(0, min(n_samples, self.total_samples - self.samples_done))
        step = self.samples_done * self.substeps
        target = step + n * self.substeps
        pieces: list[dict[str, np.ndarray]] = []
        while step < target:
            self._apply_switches(step)
            seg_end = min(target, self._next_breakpoint(step))
            torque, force, accel = self._inputs_at(step)
            pieces.append(self._segment(step, seg_end, torque, force, accel))
            step = seg_end
        self._apply_switches(step)
        self.samples_done += n
        return self._block(pieces, n)

    def advance_to(self, t: float) -> Block:
        """Produce every sample with time <= t (s)."""
        return self.advance(math.floor(t / self.sample_period + 1e-9) - self.samples_done)

    def _segment(self, step: int, end: int, torque: np.ndarray, force: np.ndarray, accel: float) -> dict:
        """Integrate steps [step, end) with constant inputs; the states at the sample boundaries in it."""
        sub = self.substeps
        boundaries = np.arange((step // sub + 1) * sub, end + 1, sub)
        if self.scenario.model == "nonlinear":
            states, modes = self._nonlinear_segment(step, end, boundaries, torque, force)
        else:
            states, modes = self._linear_segment(end - step, step, boundaries, torque, accel)
        return {
            "step": boundaries,
            "states": states,
            "modes": modes,
            "spring_high": np.full(len(boundaries), self.spring == "high"),
            "locked": np.full(len(boundaries), self.locked),
            "K": np.full(len(boundaries), self.hinge.K),
        }

    def _nonlinear_segment(self, step, end, boundaries, torque, force):
        hinge = self.scenario.spacecraft.hinge
        inp = dyn.make_inputs(
            self.hinge.K,
            self.hinge.damping,
            hinge.stiction_torque,
            torque,
            force,
            force_point=self._thrust_point,
        )
        mode = dyn.LOCKED if self.locked else self.mode
        out_x, out_m = [], []
        cursor = step
        if len(boundaries):
            lead = int(boundaries[0]) - cursor  # up to the first sample boundary
            xs, ms, self.x, mode = dyn.propagate(self.params, self.x, mode, inp, self.dt, lead, lead)
            out_x.append(xs)
            out_m.append(ms)
            cursor = int(boundaries[0])
            middle = int(boundaries[-1]) - cursor
            if middle:
                xs, ms, self.x, mode = dyn.propagate(
                    self.params, self.x, mode, inp, self.dt, middle, self.substeps
                )
                out_x.append(xs)
                out_m.append(ms)
                cursor = int(boundaries[-1])
        tail = end - cursor
        if tail:
            _, _, self.x, mode = dyn.propagate(self.params, self.x, mode, inp, self.dt, tail, tail)
        self.mode = mode
        states = np.vstack(out_x) if out_x else np.empty((0, dyn.N_STATE))
        modes = np.concatenate(out_m) if out_m else np.empty(0, dtype=np.int64)
        return states, modes

    def _linear_segment(self, n, step, boundaries, torque, accel):
        t_beta = -self.mp.m2 * self.mp.R2y * accel  # Eq. 47 (the linear model needs it injected)
        T = np.array([torque[0], torque[1], t_beta])
        damping, K = self.hinge.damping, self.hinge.K
        offsets = (boundaries - step).astype(int)  # steps from the segment start to each sample
        if torque[2] == 0.0:
            stepper = LinearStepper.build(self.mp, K, damping, self.spin_rate, self.dt, self.locked)
            if len(offsets):
                lin = stepper.run_strided(self.xl, T, int(offsets[0]), self.substeps, len(offsets))
            else:
                lin = np.empty((0, 4))
            self.xl = stepper.run_strided(self.xl, T, n, 1, 1)[0]
            spins = np.full(len(offsets), self.spin_rate)
        else:  # spin torque (R6 relaxed): Omega' = T_z/C; rebuild the propagator every step
            lin, spins = np.empty((len(offsets), 4)), np.empty(len(offsets))
            x, k = self.xl, 0
            for i in range(1, n + 1):
                stepper = LinearStepper.build(self.mp, K, damping, self.spin_rate, self.dt, self.locked)
                x = stepper.run(x, T, 1)[0]
                self.spin_rate += torque[2] / self.mp.C * self.dt
                if k < len(offsets) and i == offsets[k]:
                    lin[k], spins[k] = x, self.spin_rate
                    k += 1
            self.xl = x
        mode = dyn.LOCKED if self.locked else dyn.SLIP
        return np.column_stack([lin, spins]), np.full(len(offsets), mode, dtype=np.int64)

    def _block(self, pieces: list[dict], n: int) -> Block:
        def cat(key: str, width: int | None = None, dtype=float) -> np.ndarray:
            parts = [p[key] for p in pieces]
            if not parts:
                return np.empty((0, width) if width else 0, dtype=dtype)
            return np.concatenate(parts)

        seq = (cat("step", dtype=np.int64) // self.substeps).astype(np.int64)
        K = cat("K")
        hinge_mode = cat("modes", dtype=np.int64)
        if self.scenario.model == "nonlinear":
            x = cat("states", dyn.N_STATE)
            x = x.reshape(-1, dyn.N_STATE)
            rates, beta, beta_rate, quat = x[:, 4:7], x[:, 7], x[:, 8], x[:, 0:4]
            h_body, energy = dyn.batch_outputs(self.params, x, K)
            h_inertial = np.einsum("nij,nj->ni", dyn.quaternion_to_matrix(quat), h_body)
        else:
            xl = cat("states", 5).reshape(-1, 5)
            spin = xl[:, 4]
            rates = np.column_stack([xl[:, 0], xl[:, 1], spin])
            beta, beta_rate = xl[:, 2], xl[:, 3]
            quat = np.full((len(seq), 4), np.nan)
            h_body = angular_momentum_eq19(self.mp, xl[:, :4], spin)
            h_inertial = np.full((len(seq), 3), np.nan)
            mp = self.mp
            energy = 0.5 * (  # Eqs. 18-19, second order in the small quantities
                mp.A * xl[:, 0] ** 2
                + mp.B * xl[:, 1] ** 2
                + (mp.C - mp.J * beta**2) * spin**2
                - 2 * mp.J * beta * spin * xl[:, 1]
                + 2 * mp.Jp * xl[:, 0] * beta_rate
                + mp.Js * beta_rate**2
                + K * beta**2
            )
        rates_meas, beta_meas = self.sensors.measure(rates, beta)
        with np.errstate(invalid="ignore"):
            nutation = np.arccos(np.clip(h_body[:, 2] / np.linalg.norm(h_body, axis=1), -1.0, 1.0))
        assert len(seq) == n
        return Block(
            t=seq * self.sample_period,
            seq=seq,
            rates=np.ascontiguousarray(rates),
            beta=np.ascontiguousarray(beta),
            beta_rate=np.ascontiguousarray(beta_rate),
            rates_meas=rates_meas,
            beta_meas=beta_meas,
            spring_high=cat("spring_high", dtype=bool),
            locked=cat("locked", dtype=bool),
            truth=(seq % self.truth_every) == 0,
            quaternion=quat,
            h_body=h_body,
            h_inertial=h_inertial,
            energy=energy,
            nutation_angle=nutation,
            hinge_mode=hinge_mode,
        )
