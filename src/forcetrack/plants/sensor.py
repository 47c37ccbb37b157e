"""The force sensor: what the controller reads instead of the true contact force.

reading = round((g F + bias + noise + A_v sin(2 pi f_v t)) / resolution) * resolution

noise ~ N(0, noise_std^2) drawn from the run's generator (seeded: runs repeat exactly). All in N,
t in s, f_v in Hz. g = 1 + e is the gain error, e drawn once per run uniformly within +-accuracy
(:meth:`Sensor.with_gain_error`). We read the paper's "2.5 % FS accuracy" as 2.5 % of the reading:
2.5 % of an FT300's 300 N full scale (7.5 N) would exceed the paper's whole +-1.25 N band.
Parameters may be floats or arrays of the batch shape.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Sensor:
    noise_std: Any = 0.0  # N
    bias: Any = 0.0  # N
    resolution: Any = 0.0  # N, 0 = no quantisation
    vibration_amplitude: Any = 0.0  # N
    vibration_frequency: Any = 0.0  # Hz
    accuracy: Any = 0.0  # -, bound of the gain error
    gain: Any = 1.0  # -, 1 + the gain error drawn for this run

    def with_gain_error(self, rng: np.random.Generator, shape: tuple[int, ...]) -> "Sensor":
        """This sensor with its gain error drawn (uniform within +-accuracy), if it has one."""
        if not np.any(self.accuracy):
            return self
        e = rng.uniform(-1.0, 1.0, shape) * self.accuracy
        return replace(self, gain=1.0 + e)

    def read(self, F: Any, t: float, rng: np.random.Generator | None,
             noise_shape: tuple[int, ...] | None = None) -> Any:
        """The reading in N of true force F (N) at time t (s); the noise is drawn with
        ``noise_shape`` (default: F's shape; () = one draw shared by a whole batch)."""
        y = (F if isinstance(self.gain, float) and self.gain == 1.0 else self.gain * F) + self.bias
        if np.any(self.noise_std) and rng is not None:
            y = y + self.noise_std * rng.standard_normal(np.shape(F) if noise_shape is None else noise_shape)
        if np.any(self.vibration_amplitude):
            y = y + self.vibration_amplitude * np.sin(2.0 * math.pi * self.vibration_frequency * t)
        res = self.resolution
        if np.all(np.asarray(res) > 0):
            y = np.round(y / res) * res
        elif np.any(res):
            r = np.where(np.asarray(res) > 0, res, 1.0)
            y = np.where(np.asarray(res) > 0, np.round(y / r) * r, y)
        return y
