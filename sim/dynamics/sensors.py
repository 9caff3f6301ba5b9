"""Sensor models: rate gyro and hinge-angle sensor, seeded so a run is reproducible bit for bit.

Each sensor draws from its own PCG64 stream (spawned from the scenario seed), so the numbers do not
depend on how a run is cut into chunks.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class SensorSpec:
    """rate_hz: telemetry sample rate (Hz). truth_rate_hz: truth message rate (Hz).
    gyro_noise_density: rad/s/sqrt(Hz); per-sample 1-sigma = density * sqrt(rate_hz).
    gyro_bias: rad/s per axis. gyro_quantization: rad/s per count (0 = none).
    hinge_noise: rad, 1-sigma per sample. hinge_quantization: rad per count (0 = none)."""

    rate_hz: float = 10.0
    truth_rate_hz: float = 1.0
    gyro_noise_density: float = 0.0
    gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gyro_quantization: float = 0.0
    hinge_noise: float = 0.0
    hinge_quantization: float = 0.0
    seed: int = 0

    @property
    def gyro_sigma(self) -> float:
        """Per-sample 1-sigma of the gyro white noise, rad/s."""
        return self.gyro_noise_density * float(np.sqrt(self.rate_hz))


def _quantize(x: np.ndarray, q: float) -> np.ndarray:
    return np.round(x / q) * q if q > 0 else x


@dataclass
class Sensors:
    """Stateful only in its random streams: measure() consumes draws in sample order."""

    spec: SensorSpec
    _gyro_rng: np.random.Generator = field(init=False, repr=False)
    _hinge_rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        gyro_seq, hinge_seq = np.random.SeedSequence(self.spec.seed).spawn(2)
        self._gyro_rng = np.random.Generator(np.random.PCG64(gyro_seq))
        self._hinge_rng = np.random.Generator(np.random.PCG64(hinge_seq))

    def measure(self, rates: np.ndarray, beta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Measured body rates (n, 3) rad/s and hinge angle (n,) rad from the true ones."""
        s = self.spec
        gyro = rates + np.asarray(s.gyro_bias) + s.gyro_sigma * self._gyro_rng.standard_normal(rates.shape)
        hinge = beta + s.hinge_noise * self._hinge_rng.standard_normal(beta.shape)
        return _quantize(gyro, s.gyro_quantization), _quantize(hinge, s.hinge_quantization)
