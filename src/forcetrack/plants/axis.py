"""The 1-D normal-axis plant of the paper's Sects. 2-4.

x is the position along the approach axis, positive into the part (m). The surface there is
X_e(t) = h(s(t)), s = feed t. The tool position X_a follows the command through

- a transport delay of ``delay_steps`` whole periods,
- a position servo: ideal (the commanded position is reached at the next sample) or a first-order
  lag with time constant ``servo_lag`` (s), discretised exactly: X_a += (1 - exp(-Ts/tau)) (X_in - X_a),

then contact (``contact.py``) gives the true force and the sensor (``sensor.py``) the reading.
Parameters may be floats or arrays: the same plant steps one scenario or a batch.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .base import Observation
from .contact import contact_force
from .sensor import Sensor
from .surfaces import Profile


@dataclass
class AxisPlant:
    Ts: float  # s
    surface: Profile
    feed: Any  # m/s
    contact: str = "spring"
    K_e: Any = 5000.0  # N/m
    B_e: Any = 0.0  # N s/m
    exponent: Any = 1.0
    servo_lag: Any = 0.0  # s
    delay_steps: int = 0
    start_gap: Any = 0.005  # m
    sensor: Sensor = field(default_factory=Sensor)
    seed: int = 0
    shape: tuple[int, ...] = (1,)
    K_e_profile: str = "constant"  # "constant" | "sine" | "steps"
    K_e_variation: Any = 0.0  # N/m
    K_e_period: Any = 4.0  # s
    duration: float = 0.0  # s, for the "steps" profile
    #: common random numbers: every member of a batch gets the same noise draw and gain error
    #: (compares designs on one realisation); False: each member its own
    common_noise: bool = False
    #: one seed per member (an int array of ``shape``), or None: member i then draws its gain error and
    #: noise from its own generator ``default_rng(member_seeds[i])``, the numbers a run alone with
    #: ``run.seed = member_seeds[i]`` draws (:class:`MemberStreams`); None: one generator for the batch
    member_seeds: Any = None

    def stiffness(self, t: float) -> Any:
        """K_e at time t (s): constant, K_e + dK sin(2 pi t / period), or K_e + dK in the middle third."""
        if self.K_e_profile == "sine":
            return self.K_e + self.K_e_variation * np.sin(2.0 * np.pi * t / self.K_e_period)
        if self.K_e_profile == "steps":
            on = self.duration / 3.0 <= t < 2.0 * self.duration / 3.0
            return self.K_e + self.K_e_variation if on else self.K_e
        return self.K_e

    def __post_init__(self) -> None:
        self._alpha = servo_alpha(self.servo_lag, self.Ts)

    def reset(self) -> Observation:
        self._k = 0
        self._rng = (np.random.default_rng(self.seed) if self.member_seeds is None
                     else MemberStreams(self.member_seeds, self.shape, self.sensor.accuracy))
        self._sensor = self.sensor.with_gain_error(self._rng, () if self.common_noise else self.shape)
        X_e, Xdot_e, _ = self.surface.along_path(0.0, self.feed)
        self.X_a = np.broadcast_to(X_e - self.start_gap, self.shape).astype(float)
        self._buf = [self.X_a.copy() for _ in range(self.delay_steps)]
        return self._observe(0.0, self.X_a - X_e, -Xdot_e + 0.0 * self.X_a, X_e)

    def step(self, X_cmd: Any) -> Observation:
        if self.delay_steps:
            self._buf.append(X_cmd)
            X_in = self._buf.pop(0)
        else:
            X_in = X_cmd
        X_prev = self.X_a
        self.X_a = X_prev + self._alpha * (X_in - X_prev)
        self._k += 1
        t = self._k * self.Ts
        X_e, Xdot_e, _ = self.surface.along_path(t, self.feed)
        delta = self.X_a - X_e
        delta_dot = (self.X_a - X_prev) / self.Ts - Xdot_e
        return self._observe(t, delta, delta_dot, X_e)

    def _observe(self, t: float, delta: Any, delta_dot: Any, X_e: Any) -> Observation:
        F_true = contact_force(self.contact, delta, delta_dot, self.stiffness(t), self.B_e, self.exponent)
        F = self._sensor.read(F_true, t, self._rng, () if self.common_noise else None)
        return Observation(t, self.X_a, F, F_true, X_e)


class MemberStreams:
    """The draws of a batch whose member i has its own generator ``default_rng(seeds[i])``: what
    ``Sensor`` asks of a generator (``uniform`` once for the gain error, ``standard_normal`` of the
    batch's shape once per reading), element i from member i's generator, in the order a run alone
    with that seed draws them. A member without a gain error (accuracy 0) draws none, as a run alone
    does not. The normal draws are taken ``block`` at a time per member (the same stream as one at a
    time): memory block x members floats. The generators are made at the first draw (none for a
    batch without noise or gain error)."""

    def __init__(self, seeds: Any, shape: tuple[int, ...], accuracy: Any, block: int = 256) -> None:
        seeds = np.asarray(seeds)
        if seeds.shape != tuple(shape) or seeds.dtype.kind not in "iu" or np.any(seeds < 0):
            raise ValueError(f"member_seeds must be whole numbers >= 0 of the batch's shape {tuple(shape)}")
        self.shape = tuple(shape)
        self._seeds = seeds.ravel().tolist()
        self._gens: list[np.random.Generator] | None = None
        self._gain = np.broadcast_to(np.asarray(accuracy) != 0, self.shape).ravel()
        self._block = int(block)
        self._buf = np.empty((0, len(self._seeds)))
        self._j = 0

    @property
    def gens(self) -> list[np.random.Generator]:
        if self._gens is None:
            self._gens = [np.random.default_rng(s) for s in self._seeds]
        return self._gens

    def uniform(self, low: float, high: float, size: tuple[int, ...]) -> np.ndarray:
        """The gain error's draw: one uniform per member that has a gain error, 0 for the others."""
        out = np.zeros(len(self._seeds))
        gens = self.gens
        for i in np.flatnonzero(self._gain):
            out[i] = gens[i].uniform(low, high)
        return out.reshape(size)

    def standard_normal(self, size: tuple[int, ...] | None = None) -> np.ndarray:
        """One standard normal per member (size: the batch's shape)."""
        if size is None or tuple(np.atleast_1d(size)) != self.shape:
            raise ValueError(f"MemberStreams draws the batch's shape {self.shape}, not {size}")
        if self._j == self._buf.shape[0]:
            self._buf = np.stack([g.standard_normal(self._block) for g in self.gens], axis=1)
            self._j = 0
        z = self._buf[self._j]
        self._j += 1
        return z.reshape(self.shape)


def servo_alpha(servo_lag: Any, Ts: float) -> Any:
    """The servo's per-period gain 1 - exp(-Ts / tau); 1 for an ideal servo (tau = 0)."""
    tau = np.asarray(servo_lag, dtype=float)
    if np.all(tau <= 0):
        return 1.0
    alpha = np.where(tau > 0, 1.0 - np.exp(-Ts / np.where(tau > 0, tau, 1.0)), 1.0)
    return float(alpha) if alpha.ndim == 0 else alpha
