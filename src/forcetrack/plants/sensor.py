"""The force sensor: what the controller reads instead of the true contact force.

reading = round((g F + bias + noise + A_v sin(2 pi f_v t)) / resolution) * resolution

noise ~ N(0, noise_std^2) drawn from the run's generator (seeded: runs repeat exactly). All in N,
t in s, f_v in Hz. g = 1 + e is the gain error, e drawn once per run uniformly within +-accuracy
(:meth:`Sensor.with_gain_error`). We read the paper's "2.5 % FS accuracy" as 2.5 % of the reading:
2.5 % of an FT300's 300 N full scale (7.5 N) would exceed the paper's whole +-1.25 N band.
Parameters may be floats or arrays of the batch shape.

A single run (every parameter a scalar, F a float) takes a fast path on Python floats that gives the
same numbers as the array code; :meth:`Sensor.scalar_reader` also draws its noise in blocks from the
same generator (the same stream of draws as one draw per call).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Callable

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

    def __post_init__(self) -> None:
        # what read() checks every call, decided once (the fields are frozen)
        res = np.asarray(self.resolution)
        flags = {
            "_noise_on": bool(np.any(self.noise_std)),
            "_vib_on": bool(np.any(self.vibration_amplitude)),
            "_res_all": bool(np.all(res > 0)),
            "_res_any": bool(np.any(res)),
            "_unit_gain": isinstance(self.gain, float) and self.gain == 1.0,
            "_scalar": all(np.ndim(v) == 0 for v in (self.noise_std, self.bias, self.resolution,
                                                       self.vibration_amplitude,
                                                       self.vibration_frequency, self.gain)),
        }
        for k, v in flags.items():
            object.__setattr__(self, k, v)
        if flags["_scalar"]:
            object.__setattr__(self, "_floats", (float(self.gain), float(self.bias), float(self.noise_std),
                                                 float(self.vibration_amplitude),
                                                 float(self.vibration_frequency), float(self.resolution)))

    @property
    def is_scalar(self) -> bool:
        """Every parameter a scalar (a single run): :meth:`scalar_reader` applies."""
        return self._scalar  # type: ignore[attr-defined]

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
        if self._scalar and isinstance(F, float) and not noise_shape:  # type: ignore[attr-defined]
            z = rng.standard_normal() if self._noise_on and rng is not None else 0.0  # type: ignore[attr-defined]
            return self._read_float(F, t, z, self._noise_on and rng is not None)  # type: ignore[attr-defined]
        y = (F if self._unit_gain else self.gain * F) + self.bias  # type: ignore[attr-defined]
        if self._noise_on and rng is not None:  # type: ignore[attr-defined]
            y = y + self.noise_std * rng.standard_normal(np.shape(F) if noise_shape is None else noise_shape)
        if self._vib_on:  # type: ignore[attr-defined]
            y = y + self.vibration_amplitude * np.sin(2.0 * math.pi * self.vibration_frequency * t)
        res = self.resolution
        if self._res_all:  # type: ignore[attr-defined]
            y = np.round(y / res) * res
        elif self._res_any:  # type: ignore[attr-defined]
            r = np.where(np.asarray(res) > 0, res, 1.0)
            y = np.where(np.asarray(res) > 0, np.round(y / r) * r, y)
        return y

    def _read_float(self, F: float, t: float, z: float, noisy: bool) -> float:
        """read() of one float with the standard normal draw z (used where noisy): the same
        operations in the same order as the array code, on Python floats."""
        g, bias, std, amp, freq, res = self._floats  # type: ignore[attr-defined]
        y = (F if self._unit_gain else g * F) + bias  # type: ignore[attr-defined]
        if noisy:
            y = y + std * z
        if self._vib_on:  # type: ignore[attr-defined]
            y = y + amp * float(np.sin(2.0 * math.pi * freq * t))  # numpy's sin, as the array code
        if self._res_all:  # type: ignore[attr-defined]
            y = _round_to(y, res)
        return y

    def scalar_reader(self, rng: np.random.Generator | None, block: int = 1024) -> Callable[[float, float], float]:
        """``read(F, t)`` of one float force per call for a single run (every parameter a scalar),
        as :meth:`read` gives it: its noise is drawn from ``rng`` in blocks of ``block`` draws,
        which is the same stream of numbers as one draw per call. The reader owns ``rng`` from
        here on (a draw made elsewhere would shift the stream)."""
        if not self._scalar:  # type: ignore[attr-defined]
            raise ValueError("Sensor.scalar_reader needs scalar parameters (a single run)")
        g, bias, std, amp, freq, res = self._floats  # type: ignore[attr-defined]
        unit, vib, quant = self._unit_gain, self._vib_on, self._res_all  # type: ignore[attr-defined]
        if not (self._noise_on and rng is not None):  # type: ignore[attr-defined]
            if not vib:  # the common case without noise: gain, bias, quantisation
                def read_plain(F: float, t: float) -> float:
                    y = (F if unit else g * F) + bias
                    return _round_to(y, res) if quant else y
                return read_plain
            return lambda F, t: self._read_float(float(F), t, 0.0, False)
        draws: list[float] = []
        i = n = 0

        def read(F: float, t: float) -> float:
            nonlocal draws, i, n
            if i == n:
                draws, i, n = rng.standard_normal(block).tolist(), 0, block
            z = draws[i]
            i += 1
            if vib:
                return self._read_float(float(F), t, z, True)
            y = (F if unit else g * F) + bias + std * z
            if quant:
                v = y / res  # _round_to(y, res), written out
                if -_TWO51 < v < _TWO51:  # rint(v) in two additions, as _round_to gives it
                    r = (v + _RINT) - _RINT
                    return r * res if r else math.copysign(0.0, v) * res
                return _round_to(y, res)
            return y

        return read


#: |v| < 2^51: v + 1.5 * 2^52 lies in [2^52, 2^53), where the floats are the integers, so the sum
#: rounds v to an integer, half to even (the sum's parity is v's), and taking 1.5 * 2^52 away again
#: is exact: rint(v), the same float as round(v) (without its int)
_TWO51, _RINT = 2.0 ** 51, 1.5 * 2.0 ** 52


def _round_to(y: float, res: float) -> float:
    """np.round(y / res) * res on floats, bit for bit: round half to even (as np.rint), the sign of
    a zero kept, inf and NaN passed through."""
    v = y / res
    try:
        q = round(v)
    except (OverflowError, ValueError):  # v is inf or NaN: numpy keeps it
        return v * res
    return q * res if q else math.copysign(0.0, v) * res  # numpy keeps the sign of a zero
