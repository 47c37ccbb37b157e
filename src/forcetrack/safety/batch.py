"""The supervisor of the 1-D axis: the same rules, on every member of a batch at once.

The axis (``backends.axis``) is a simulated robot too, so its commands go through a supervisor
like an arm's (``supervisor.Supervisor``), with the rules a 1-D axis can break, each member on its
own: on the reading before the law (:meth:`BatchSupervisor.reading`),

- ``sensor_nan`` (stop): the force reading is not finite;
- ``sensor_stale`` (stop): the state has not advanced for ``stale_periods`` (a lost state, a
  dropout: ``[faults]``);
- ``sensor_saturated`` (retreat): the reading at or beyond ``sensor.range`` (when it is set);
- ``sensor_spike`` (reject) and ``sensor_spikes`` (retreat): a jump of more than ``spike_max``
  within a period is not given to the law (it gets the last good reading), that many in a row
  retreat;

and on the force and the law's command after it (:meth:`BatchSupervisor.check`):

- ``force_max`` (retreat): the measured force above ``safety.force_max``;
- ``force_clamp`` (clamp): above ``clamp_fraction`` force_max the command may not go further in;
- ``contact_lost`` (retreat): after a member's first contact, its force below ``contact_level``
  F_d for longer than ``contact_lost_max`` (the axis law closes the start gap itself, so the time
  before the first contact is not "lost");
- ``command_finite`` (stop): the law's command is not finite;
- ``speed_max``, ``accel_max`` (clamp): the command's speed and acceleration along the axis.

Not on the axis, and why: a frozen sensor (a noise-free or quantised 1-D reading in steady contact
repeats to the bit, so the arm's check would trip on a healthy run), the link and real-time
overruns (the axis is in-process, on the sim clock), the TCP speed and the workspace box (a pose). A member that trips is held (stop) or moved back along the axis at
``retreat_speed`` for ``retreat_distance`` and then held (retreat); the other members run on. Its
trip is recorded (rule, time, value, limit, message), its law's command is no longer used, and
the loop freezes its metrics at the trip (``MetricsAccumulator.freeze``). Pure numpy, no I/O, no
clock; the limits are :class:`~forcetrack.safety.supervisor.SafetyLimits`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .supervisor import RULES, SafetyLimits

__all__ = ["BatchSupervisor", "AXIS_RULES"]

#: the rules the axis checks, in the order a period checks them (a member's first trip is the one kept)
AXIS_RULES = ("sensor_nan", "sensor_stale", "sensor_saturated", "sensor_spikes", "force_max", "contact_lost",
              "command_finite")
_RULE = {r.name: r for r in RULES}
_CODE = {name: i for i, name in enumerate(AXIS_RULES)}
_STOP, _RETREAT = 0, 1


def _g(x: float) -> str:
    return f"{x:.4g}" if math.isfinite(x) else repr(float(x))


class BatchSupervisor:
    """The axis rules (see the module docstring) over a batch of ``shape`` (every array of a call
    broadcasts to it)."""

    def __init__(self, limits: SafetyLimits, shape: tuple[int, ...]) -> None:
        self.limits = lim = limits
        self.shape = shape
        Ts = lim.Ts
        self._dmax = lim.speed_max * Ts
        self._ddmax = lim.accel_max * Ts * Ts
        self._clamp_F = lim.clamp_fraction * lim.force_max
        self._contact_F = lim.contact_level * np.asarray(lim.F_d, float)
        self._step_back = lim.retreat_speed * Ts
        rng = np.asarray(lim.sensor_range, float)
        self._range = rng if np.any(rng > 0.0) else None
        self.tripped = np.zeros(shape, bool)
        self.all_tripped = False
        self._any_tripped = self._any_new = False  # (a member has tripped; one did in this period)
        self._spiking = self._losing = False  # (a spike in a row is counting; contact is being lost)
        self.code = np.full(shape, -1)
        self.t = np.full(shape, np.nan)
        self.value = np.full(shape, np.nan)
        self.limit = np.full(shape, np.nan)
        self.clamps = np.zeros(shape, np.int64)
        self._action = np.full(shape, _STOP)
        self._X_from = np.full(shape, np.nan)  # where a tripped member's retreat started (m)
        self._X1 = self._X2 = None  # the last two commands sent, along the told normal (m)
        self._sent = self._sent_before = None  # the last two commands sent, absolute (m)
        self._touched = np.zeros(shape, bool)
        self._lost_since = np.full(shape, np.nan)
        self.new = np.zeros(shape, bool)  # the members that tripped in the last reading or check
        self._t_last = -math.inf
        self._stale = 0
        self._spike = np.asarray(lim.spike(), float)
        self._F_good = np.full(shape, np.nan)
        self._spikes = np.zeros(shape, np.int64)
        self.spikes_rejected = np.zeros(shape, np.int64)
        self.clamped = np.zeros(shape, bool)  # the members whose command the last check clamped

    @property
    def done(self) -> bool:
        """Every member has tripped and is still (held, or at the end of its retreat)."""
        return self.all_tripped and bool(self.retreated.all())

    def _record(self, mask: np.ndarray, rule: str, t: float, value: Any, limit: Any) -> None:
        new = mask & ~self.tripped
        if not new.any():
            return
        self.tripped |= new
        self.all_tripped = bool(self.tripped.all())
        self._any_tripped = self._any_new = True
        self.new |= new
        self.code[new] = _CODE[rule]
        self.t[new] = t
        self.value[new] = np.broadcast_to(value, self.shape)[new]
        self.limit[new] = np.broadcast_to(np.asarray(limit, float), self.shape)[new]
        self._action[new] = _RETREAT if _RULE[rule].action == "retreat" else _STOP

    def _array(self, x: Any) -> np.ndarray:
        a = np.asarray(x, float)
        return a if a.shape == self.shape else np.broadcast_to(a, self.shape)

    def reading(self, t: float, F: Any) -> np.ndarray:
        """The force readings F (N, less the tare) at time t (s), before the law: NaN, stale,
        saturated, spikes. Returns what the law may use (a rejected spike's member gets its last
        good reading). Starts the period: :attr:`new` is reset here."""
        lim = self.limits
        F = self._array(F)
        if self._any_new:
            self.new = np.zeros(self.shape, bool)
            self._any_new = False
        finite = np.isfinite(F)
        all_finite = bool(finite.all())
        if not all_finite:
            self._record(~finite, "sensor_nan", t, F, np.nan)
        if t <= self._t_last:
            self._stale += 1
            if self._stale >= lim.stale_periods:
                self._record(np.ones(self.shape, bool), "sensor_stale", t, self._stale, lim.stale_periods)
        else:
            self._stale, self._t_last = 0, t
        rng = self._range
        if rng is not None:
            self._record((rng > 0.0) & (np.abs(F) >= rng), "sensor_saturated", t, np.abs(F), rng)
        good = self._F_good
        jump = np.abs(F - good) > self._spike  # (False where no good reading yet, NaN, or F is NaN)
        out = F
        if jump.any():
            self.spikes_rejected += jump & ~self.tripped
            self._spikes = np.where(jump, self._spikes + 1, 0)
            self._spiking = True
            self._record(self._spikes >= lim.spike_periods, "sensor_spikes", t, self._spikes, lim.spike_periods)
            out = np.where(jump, good, F)
        elif self._spiking:
            self._spikes[:] = 0
            self._spiking = False
        self._F_good = out if all_finite else np.where(finite, out, good)
        return out

    def check(self, t: float, F: Any, X: Any, X_a: Any, X_e: Any = 0.0) -> np.ndarray:
        """The period at time t (s): the force reading less the tare F (N), the law's command X,
        the tool's position X_a and the told surface X_e (m, absolute along the axis, positive
        into the part). The command's bounds and a retreat act on X - X_e, the command along the
        told normal (as on an arm, whose commands are relative to the told surface already).
        Returns the commands to send: the law's X itself where every rule holds, clamped where a
        clamp acts, a tripped member's hold or retreat. Members that tripped in this period
        (here or in :meth:`reading`) are in :attr:`new`."""
        lim = self.limits
        F, X = self._array(F), self._array(X)
        over = F > lim.force_max
        if over.any():
            self._record(over, "force_max", t, F, lim.force_max)
        in_contact = F >= self._contact_F
        touched = self._touched = self._touched | in_contact
        lost = touched > in_contact  # touched before, not in contact now (a NaN reading has tripped)
        if lost.any() or self._losing:
            since = self._lost_since = np.where(lost, np.fmin(self._lost_since, t), np.nan)
            self._losing = bool(lost.any())
            long = lost & (t - since > lim.contact_lost_max)
            if long.any():
                self._record(long, "contact_lost", t, t - since, lim.contact_lost_max)
        finite = np.isfinite(X)
        if not finite.all():
            self._record(~finite, "command_finite", t, X, np.nan)
        Xr = X - X_e  # along the told normal
        X1, X2 = self._X1, self._X2
        if X1 is None:  # the first command: nothing to bound it by
            Xa_r = self._array(np.asarray(X_a, float) - X_e)
            X1 = np.where(self.tripped, Xa_r, Xr)  # a member tripped at once stays where the tool is
            self._X1 = self._X2 = X1
            self._X_from = np.where(self.new, X1, self._X_from)
            out = np.where(self.tripped, X1 + X_e, X)
            self._sent = self._sent_before = out
            return out.copy()
        out = Xr
        d = out - X1
        big = np.abs(d) > self._dmax
        if big.any():
            out = np.where(big, X1 + np.copysign(self._dmax, d), out)
        v1 = X1 - X2
        dd = (out - X1) - v1
        big = np.abs(dd) > self._ddmax
        if big.any():
            out = np.where(big, X1 + v1 + np.copysign(self._ddmax, dd), out)
        near = F > self._clamp_F
        if near.any():
            out = np.where(near & (out > X1), X1, out)
        tripped = self._any_tripped
        changed = self.clamped = out != Xr  # (a NaN command: "changed", and tripped above)
        if changed.any():
            if tripped:
                self.clamped = changed & ~self.tripped
            self.clamps += self.clamped
        elif not tripped:  # the law's command, as it is
            self._X2, self._X1 = X1, Xr
            self._sent_before, self._sent = self._sent, X
            return X.copy()
        if tripped:
            Xa_r = self._array(np.asarray(X_a, float) - X_e)
            here = np.where(np.isfinite(Xa_r), np.minimum(X1, Xa_r), X1)
            self._X_from = np.where(self.new, here, self._X_from)
            back = np.maximum(X1 - self._step_back, self._X_from - lim.retreat_distance)
            held = np.where(self._action == _RETREAT, np.where(self.new, here, back), X1)
            out = np.where(self.tripped, held, out)
            changed = changed | self.tripped
        self._X2, self._X1 = X1, np.where(changed, out, Xr)
        sent = np.where(changed, out + X_e, X)  # the law's own numbers where nothing acted
        self._sent_before, self._sent = self._sent, sent
        return sent.copy()

    @property
    def rate(self) -> np.ndarray:
        """The speed of the last commands sent (m/s, absolute): (X_k - X_(k-1)) / Ts."""
        return (self._sent - self._sent_before) / self.limits.Ts

    @property
    def retreated(self) -> np.ndarray:
        """Per member: tripped, and still (held, or at the end of its retreat)."""
        back = self._X_from - self._X1 >= self.limits.retreat_distance - 1e-12 if self._X1 is not None else False
        return self.tripped & ((self._action != _RETREAT) | back)

    def message(self, i: Any = ()) -> str:
        """The one-line message of member i's trip (as the arm's supervisor words it)."""
        code = int(self.code[i])
        if code < 0:
            return ""
        rule = AXIS_RULES[code]
        t, v, z = float(self.t[i]), float(self.value[i]), float(self.limit[i])
        text = {
            "sensor_nan": f"the force reading is {v!r} at t = {t:.4f} s",
            "sensor_stale": (f"the robot's state has not advanced for {v:g} periods (limit {z:g}) "
                             f"at t = {t:.4f} s"),
            "sensor_saturated": f"the reading {_g(v)} N is at the sensor's range {z:g} N at t = {t:.4f} s",
            "sensor_spikes": (f"{v:g} readings in a row jumped by more than "
                              f"{float(np.broadcast_to(self._spike, self.shape)[i]):.4g} N at t = {t:.4f} s"),
            "force_max": f"the measured force {_g(v)} N is above safety.force_max = {z:.4g} N at t = {t:.4f} s",
            "contact_lost": (f"contact lost (force below {float(np.broadcast_to(self._contact_F, self.shape)[i]):.3g} N) "
                             f"for {v:.3f} s, more than safety.contact_lost_max = {z:g} s, at t = {t:.4f} s"),
            "command_finite": f"the law's command X_t = {v!r} m at t = {t:.4f} s is not finite",
        }[rule]
        return f"{rule}: {text} ({_RULE[rule].action})"

    def verdicts(self) -> dict[str, Any]:
        """The batch's ``safety``: arrays over the batch ("stopped"; where a member tripped its
        "rule", "t", "value", "limit", "unit", "action", "reason", else '' and NaN; "clamps") and
        the "limits" (``SafetyLimits.describe``, numbers or arrays over the batch)."""
        names = [AXIS_RULES[c] if c >= 0 else "" for c in self.code.ravel()]

        def col(values: list[str]) -> np.ndarray:
            return np.array(values, dtype=object).reshape(self.shape)

        return {"stopped": self.tripped.copy(), "rule": col(names), "t": self.t.copy(),
                "value": self.value.copy(), "limit": self.limit.copy(),
                "unit": col([_RULE[n].unit if n else "" for n in names]),
                "action": col([_RULE[n].action if n else "" for n in names]),
                "reason": col([self.message(np.unravel_index(j, self.shape)) if names[j] else ""
                               for j in range(len(names))]),
                "clamps": self.clamps.copy(), "spikes_rejected": self.spikes_rejected.copy(),
                "limits": self.limits.describe()}
