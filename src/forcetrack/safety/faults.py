"""Faults injected between the loop and a robot, for tests of the supervisor (``[faults]``).

:class:`FaultyBackend` wraps any backend (the axis, the MuJoCo arm, the UDP link's client, a UR, a
replay) and, by the robot's time of the last state:

- ``packet_loss``: each command is lost with this probability (the robot keeps the last one it
  got: the wrapper sends a hold) and, independently, each state (the loop gets the last one
  again, stale);
- ``dropout_at`` / ``dropout_for``: every command and state lost in that window;
- ``sensor_nan_at``: from then on the wrench reads NaN;
- ``sensor_spike_at`` / ``spike_factor``: one reading multiplied by the factor;
- ``sensor_freeze_at``: from then on the wrench stays what it was.

``servo_saturation`` is the simulated arm's: :func:`saturate_servos` scales its actuators' torque
limits. The draws come from ``seed``: a faulty run is as repeatable as any other. A time of 0
means never.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["FaultConfig", "FaultyBackend", "saturate_servos"]


@dataclass(frozen=True)
class FaultConfig:
    """The faults (SI units; see the module docstring). 0 = off, servo_saturation 1 = off."""

    packet_loss: float = 0.0
    dropout_at: float = 0.0
    dropout_for: float = 0.0
    sensor_nan_at: float = 0.0
    sensor_spike_at: float = 0.0
    spike_factor: float = 10.0
    sensor_freeze_at: float = 0.0
    servo_saturation: float = 1.0
    seed: int = 0

    @property
    def on_link(self) -> bool:
        """Whether any fault acts between the loop and the robot (all but servo_saturation)."""
        return bool(self.packet_loss or self.dropout_for or self.sensor_nan_at or self.sensor_spike_at
                    or self.sensor_freeze_at)


class FaultyBackend:
    """``inner`` with the faults of ``cfg`` (see the module docstring); every other attribute is
    the inner backend's. ``counts``: commands_lost, states_lost, spikes, by kind."""

    def __init__(self, inner: Any, cfg: FaultConfig) -> None:
        self._inner, self.cfg = inner, cfg
        self._rng = np.random.default_rng(cfg.seed)
        self._last: Any = None
        self._frozen: Any = None
        self._spiked = False
        self.counts = {"commands_lost": 0, "states_lost": 0, "spikes": 0}

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)

    def _dropped(self, t: float) -> bool:
        c = self.cfg
        return c.dropout_for > 0.0 and c.dropout_at <= t < c.dropout_at + c.dropout_for

    def _sensor(self, st: Any) -> Any:
        c, t = self.cfg, st.t
        w = st.wrench
        if c.sensor_freeze_at and t >= c.sensor_freeze_at:
            if self._frozen is None:
                self._frozen = np.array(w, dtype=float, copy=True)
            w = self._frozen.copy()
        if c.sensor_spike_at and t >= c.sensor_spike_at and not self._spiked:
            self._spiked = True
            self.counts["spikes"] += 1
            w = np.asarray(w, dtype=float) * c.spike_factor
        if c.sensor_nan_at and t >= c.sensor_nan_at:
            w = np.full(np.shape(w), math.nan)
        return st if w is st.wrench else st._replace(wrench=w)

    def start(self) -> Any:
        """Start (or restart) the robot, the faults from the beginning."""
        self._rng = np.random.default_rng(self.cfg.seed)
        self._frozen, self._spiked = None, False
        self._last = self._sensor(self._inner.start())
        return self._last

    def exchange(self, target: Any) -> Any:
        t = self._last.t if self._last is not None else 0.0
        drop = self._dropped(t)
        p = self.cfg.packet_loss
        if drop or (p and self._rng.random() < p):
            target = None  # the command is lost: the robot keeps the last one it got
            self.counts["commands_lost"] += 1
        st = self._inner.exchange(target)
        if drop or (p and self._rng.random() < p):
            self.counts["states_lost"] += 1
            return self._last  # the state is lost: the loop has the last one again
        self._last = self._sensor(st)
        return self._last

    def stats(self) -> dict[str, Any]:
        out = dict(self._inner.stats())
        out["faults"] = dict(self.counts)
        return out


def saturate_servos(backend: Any, fraction: float) -> None:
    """Scale the torque limits of a simulated arm's actuators by ``fraction`` (0-1]: they then
    saturate that much earlier (actuators without limits are given +-1000 N m first). A backend
    without a model here (a remote robot) is left as it is."""
    model, arm = getattr(backend, "model", None), getattr(backend, "arm", None)
    if model is None or arm is None or fraction >= 1.0:
        return
    for a in arm.actuator_ids:
        if not model.actuator_forcelimited[a]:
            model.actuator_forcelimited[a] = 1
            model.actuator_forcerange[a] = [-1e3, 1e3]
        model.actuator_forcerange[a] = model.actuator_forcerange[a] * float(fraction)
