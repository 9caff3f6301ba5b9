"""Sensor models: rate gyro and hinge-angle sensor, seeded so a run is reproducible bit for bit.

Each sensor draws from its own PCG64 stream (spawned from the scenario seed), so the numbers do not
depend on how a run is cut into chunks. What the sensors are is the scenario's [sensors] table
(`nutmon.schemas.documents.Sensors`, here `SensorSpec`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from nutmon.schemas.documents import Sensors as SensorSpec

__all__ = ["SensorSpec", "Sensors"]


def _quantize(x: np.ndarray, q: float) -> np.ndarray:
    return np.round(x / q) * q if q > 0 else x


@dataclass
class Sensors:
    """Stateful only in its random streams: measure() consumes draws in sample order."""

    spec: SensorSpec  # the scenario's [sensors]
    seed: int = 0  # the scenario's seed: each sensor's stream is spawned from it
    _gyro_rng: np.random.Generator = field(init=False, repr=False)
    _hinge_rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        gyro_seq, hinge_seq = np.random.SeedSequence(self.seed).spawn(2)
        self._gyro_rng = np.random.Generator(np.random.PCG64(gyro_seq))
        self._hinge_rng = np.random.Generator(np.random.PCG64(hinge_seq))

    def measure(self, rates: np.ndarray, beta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Measured body rates (n, 3) rad/s and hinge angle (n,) rad from the true ones."""
        s = self.spec
        gyro = rates + np.asarray(s.gyro_bias) + s.gyro_sigma * self._gyro_rng.standard_normal(rates.shape)
        hinge = beta + s.hinge_noise * self._hinge_rng.standard_normal(beta.shape)
        return _quantize(gyro, s.gyro_quantization), _quantize(hinge, s.hinge_quantization)
