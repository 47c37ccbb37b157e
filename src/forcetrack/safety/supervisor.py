"""The supervisor: the rules between the law and the robot, checked every control period.

The runtime loop hands it, in order, the reading (:meth:`Supervisor.reading`), the force after the
tare (:meth:`Supervisor.force`), the law's command along the normal (:meth:`Supervisor.command`)
and the TCP target it becomes (:meth:`Supervisor.target`). Each rule is data (:data:`RULES`: its
name, what it watches, its unit, its action); the limits are numbers (:class:`SafetyLimits`, SI
units, built from a scenario's ``[safety]`` by ``runtime.build``). The supervisor never talks to the
robot: it returns what may be sent, and when a rule trips it records a :class:`Trip` and the loop
acts on it:

- ``clamp``: the command is limited (to the speed and acceleration bounds along the normal; not
  further into the part near the force limit), the run goes on, the clamps are counted;
- ``reject``: a reading is not given to the law (it keeps the last good one), counted;
- ``retreat``: the tool moves back along the normal at ``retreat_speed`` for ``retreat_distance``,
  then the robot is held and the run ends with a safety stop (exit code 3);
- ``stop``: the robot is held where it is and the run ends with a safety stop (exit code 3).

It sees only what a robot gives (the measured force, the pose, the time): the true contact force
of a simulation is for the metrics, never for the rules. Pure Python floats, no I/O, no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

__all__ = ["RULES", "Rule", "SafetyLimits", "Supervisor", "Trip", "STUDY_LIMITS"]


class Rule(NamedTuple):
    """One rule: ``name`` (as in the JSON's ``safety.rule``), ``key`` (its [safety] key), ``what``
    it watches, ``unit`` of its value and limit, ``action``."""

    name: str
    key: str
    what: str
    unit: str
    action: str


#: Every rule, in the order the loop checks them in a period.
RULES: tuple[Rule, ...] = (
    Rule("tare_clearance", "robot.start_gap", "before the tare, the tool's clearance to the told surface", "m",
         "stop"),
    Rule("sensor_nan", "-", "the force reading is not finite", "N", "stop"),
    Rule("sensor_stale", "safety.stale_periods", "the robot's state has not advanced (periods)", "periods", "stop"),
    Rule("sensor_saturated", "sensor.range", "the reading at or beyond the sensor's range", "N", "retreat"),
    Rule("sensor_frozen", "safety.frozen_periods", "in contact, the wrench repeated to the bit (periods)",
         "periods", "retreat"),
    Rule("sensor_spike", "safety.spike_max", "a jump of the reading within one period", "N", "reject"),
    Rule("sensor_spikes", "safety.spike_periods", "rejected readings in a row", "periods", "retreat"),
    Rule("force_max", "safety.force_max", "the measured force (less the tare)", "N", "retreat"),
    Rule("force_clamp", "safety.clamp_fraction", "near force_max, a command further into the part", "N", "clamp"),
    Rule("contact_lost", "safety.contact_lost_max", "on the path, the force below contact_level F_d", "s", "retreat"),
    Rule("command_finite", "-", "the law's command is not finite", "m", "stop"),
    Rule("speed_max", "safety.speed_max", "the command's speed along the normal", "m/s", "clamp"),
    Rule("accel_max", "safety.accel_max", "the command's acceleration along the normal", "m/s^2", "clamp"),
    Rule("reapproach", "safety.reapproach_speed", "out of contact, the command's speed into the part", "m/s",
         "clamp"),
    Rule("tcp_speed_max", "safety.tcp_speed_max", "the TCP target's speed", "m/s", "stop"),
    Rule("workspace", "safety.workspace_margin", "the TCP target outside the workspace box (distance)", "m", "stop"),
    Rule("overruns", "safety.overruns_max", "real-time periods late in a row", "periods", "stop"),
    Rule("link", "robot.watchdog_periods", "no valid state from a remote robot within its watchdog", "s", "stop"),
)
_BY_NAME = {r.name: r for r in RULES}

#: [safety] overrides for model studies that run a model as published (the paper's Sects. 4-5, the
#: axis benchmark): an unstable loop allowed (the study shows what it does), the command's speed and
#: acceleration limits, the TCP's speed and the contact watch opened to their bounds, the force
#: limit at 20 F_d. The checks for a non-finite reading or
#: command stay. The paper's 1-D model closes its start gap at up to 1.2 m/s and 100 m/s^2
#: (measured on ``paper-curved-case2``, every law), which the default limits clamp.
STUDY_LIMITS: dict[str, Any] = {"safety.allow_unstable": True, "safety.force_factor": 20.0, "safety.contact_lost_max": 60.0,
                                "safety.reapproach_speed": 5.0,
                                "safety.speed_max": 5.0, "safety.accel_max": 1e4, "safety.tcp_speed_max": 5.0}


@dataclass(frozen=True)
class SafetyLimits:
    """The supervisor's numbers (SI units; see docs/safety.md). ``box``: the workspace as
    ((x_min, y_min, z_min), (x_max, y_max, z_max)) in m, base frame, or None (not checked);
    ``sensor_range`` 0 and ``frozen_periods`` 0: not checked. On an axis batch a number may be an
    array over the batch (``safety.batch``)."""

    Ts: float
    F_d: float
    force_max: float
    clamp_fraction: float = 0.8
    speed_max: float = 0.25
    accel_max: float = 25.0
    tcp_speed_max: float = 0.5
    box: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    contact_lost_max: float = 0.5
    contact_level: float = 0.05
    stale_periods: int = 10
    frozen_periods: int = 50
    spike_max: float = 0.0
    spike_periods: int = 3
    overruns_max: int = 5
    sensor_range: float = 0.0
    retreat_speed: float = 0.02
    reapproach_speed: float = math.inf
    retreat_distance: float = 0.01

    def describe(self) -> dict[str, Any]:
        """The limits as plain data (for the JSON and the docs)."""
        out = {k: getattr(self, k) for k in self.__dataclass_fields__ if k not in ("Ts", "box")}
        for k, v in out.items():  # JSON has no infinity: a limit that is not applied is null
            if isinstance(v, float) and not math.isfinite(v):
                out[k] = None
        out["spike_max"] = self.spike()
        out["box"] = None if self.box is None else [list(self.box[0]), list(self.box[1])]
        return out

    def spike(self) -> Any:
        """The spike limit (N): spike_max, or force_max / 2 when it is 0 (arrays over an axis batch)."""
        if np.ndim(self.spike_max) or np.ndim(self.force_max):
            return np.where(np.asarray(self.spike_max) > 0.0, self.spike_max, 0.5 * np.asarray(self.force_max))
        return self.spike_max if self.spike_max > 0.0 else 0.5 * self.force_max


class Trip(NamedTuple):
    """A rule that tripped: its ``rule`` name, the time ``t`` (s), the ``value`` and the ``limit``
    (in the rule's ``unit``), the ``action`` taken, and a one-line ``message``."""

    rule: str
    t: float
    value: float
    limit: float
    unit: str
    action: str
    message: str

    def as_dict(self) -> dict[str, Any]:
        """The JSON's ``safety`` object: stopped, rule, t, value, limit, unit, action, reason."""
        return {"stopped": True, "rule": self.rule, "t": self.t, "value": _json(self.value),
                "limit": _json(self.limit), "unit": self.unit, "action": self.action, "reason": self.message}


_INF = math.inf
#: numpy's names the per-period code uses, bound once (numpy's module has a __getattr__, so
#: Python does not specialise ``np.<name>`` lookups: each costs a module lookup)
_ndarray = np.ndarray


def _json(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _fmt(x: float) -> str:
    return f"{x:.4g}" if math.isfinite(x) else repr(x)


class Supervisor:
    """The rules over one run (see the module docstring); a trip is in :attr:`trip` (None until
    one happens), the counts in :attr:`counts`."""

    def __init__(self, limits: SafetyLimits) -> None:
        self.limits = lim = limits
        self.trip: Trip | None = None
        self.counts = {"clamps": 0, "spikes_rejected": 0}
        Ts = lim.Ts
        self._dmax = lim.speed_max * Ts  # m per period
        self._dre = lim.reapproach_speed * Ts  # m per period into the part, out of contact
        self._free = False  # the last force was below contact_level F_d (out of contact)
        self._ddmax = lim.accel_max * Ts * Ts  # m per period, per period
        self._tcp_step = lim.tcp_speed_max * Ts
        self._clamp_F = lim.clamp_fraction * lim.force_max
        self._contact_F = lim.contact_level * lim.F_d
        self._spike = lim.spike()
        self._t_last = -math.inf
        self._stale = 0
        self._w_last: Any = None
        self._frozen = 0
        self._F_good = math.nan
        self._spikes = 0
        self._X1 = self._X2 = math.nan  # the last two commands sent along the normal
        self._pos_last: Any = None
        self._near_limit = False
        self._lost_since = math.nan
        self._late = 0
        # the limits the per-period rules read, as attributes of their own (a frozen dataclass's
        # field costs a lookup more)
        self._force_max, self._box = lim.force_max, lim.box
        self._stale_periods, self._sensor_range = lim.stale_periods, lim.sensor_range
        self._frozen_periods, self._spike_periods = lim.frozen_periods, lim.spike_periods

    # -- the rules --------------------------------------------------------------------------
    def _trip(self, rule: str, t: float, value: float, limit: float, text: str) -> None:
        if self.trip is not None:
            return
        r = _BY_NAME[rule]
        msg = f"{rule}: {text} ({r.action})"
        self.trip = Trip(rule, float(t), float(value), float(limit), r.unit, r.action, msg)

    def reading(self, t: float, F: float, wrench: Any, in_contact: bool) -> float:
        """The raw force reading F (N) along the tool axis at robot time t (s), from ``wrench`` (a
        sequence, compared to the bit for a frozen sensor): NaN, stale, saturated, frozen, spikes.
        Returns the reading the law may use (the last good one after a rejected spike)."""
        if not -_INF < F < _INF:  # F != F or F in (inf, -inf)
            self._trip("sensor_nan", t, F, math.nan, f"the force reading is {F!r} at t = {t:.4f} s")
            return F
        if t <= self._t_last:
            self._stale += 1
            if self._stale >= self._stale_periods:
                self._trip("sensor_stale", t, self._stale, self._stale_periods,
                           f"the robot's state has not advanced for {self._stale} periods (limit "
                           f"{self._stale_periods}) at t = {t:.4f} s")
        else:
            self._stale = 0
            self._t_last = t
        z = self._sensor_range
        if z > 0.0 and abs(F) >= z:
            self._trip("sensor_saturated", t, abs(F), z,
                       f"the reading {_fmt(F)} N is at the sensor's range {z:g} N at t = {t:.4f} s")
        frozen_periods = self._frozen_periods
        if frozen_periods:
            w = wrench.tolist() if type(wrench) is _ndarray or hasattr(wrench, "tolist") else list(wrench)
            if in_contact and w == self._w_last and self._stale == 0:
                self._frozen += 1
                if self._frozen >= frozen_periods:
                    self._trip("sensor_frozen", t, self._frozen, frozen_periods,
                               f"in contact the wrench has not changed for {self._frozen} periods (limit "
                               f"{frozen_periods}) at t = {t:.4f} s")
            else:
                self._frozen = 0
            self._w_last = w
        good = self._F_good
        if good == good and abs(F - good) > self._spike:
            self.counts["spikes_rejected"] += 1
            self._spikes += 1
            if self._spikes >= self._spike_periods:
                self._trip("sensor_spikes", t, self._spikes, self._spike_periods,
                           f"{self._spikes} readings in a row jumped by more than {self._spike:.4g} N "
                           f"(the last {_fmt(F - good)} N) at t = {t:.4f} s")
            return good
        self._spikes = 0
        self._F_good = F
        return F

    def force(self, t: float, F: float, on_path: bool) -> None:
        """The measured force less the tare (N) at time t: the force limit, the clamp zone, and,
        ``on_path``, contact lost for too long."""
        lim = self.limits
        if F > lim.force_max:
            self._trip("force_max", t, F, lim.force_max,
                       f"the measured force {_fmt(F)} N is above safety.force_max = {lim.force_max:.4g} N "
                       f"at t = {t:.4f} s")
        self._near_limit = F > self._clamp_F
        self._free = F < self._contact_F
        if on_path:
            if F < self._contact_F:
                if self._lost_since != self._lost_since:
                    self._lost_since = t
                elif t - self._lost_since > lim.contact_lost_max:
                    self._trip("contact_lost", t, t - self._lost_since, lim.contact_lost_max,
                               f"contact lost (force below {self._contact_F:.3g} N) for "
                               f"{t - self._lost_since:.3f} s, more than safety.contact_lost_max = "
                               f"{lim.contact_lost_max:g} s, at t = {t:.4f} s")
            else:
                self._lost_since = math.nan
        else:
            self._lost_since = math.nan

    def command(self, t: float, X: float) -> float:
        """The law's command along the normal (m, positive into the part): finite, then its speed
        and acceleration clamped, and near the force limit not further into the part. Returns the
        command to send."""
        if X != X or X in (math.inf, -math.inf):
            self._trip("command_finite", t, X, math.nan,
                       f"the law's command X_t = {X!r} m at t = {t:.4f} s is not finite")
            return X
        X1 = self._X1
        if X1 != X1:  # the first command
            self._X1 = self._X2 = X
            return X
        return self._bounded(X, X1)

    def _bounded(self, X: float, X1: float) -> float:
        """A finite command X after the last one X1: its speed and acceleration clamped, and near
        the force limit not further into the part; the history kept, a clamp counted."""
        X2 = self._X2
        out = X
        d, dmax = X - X1, self._dmax
        if d > dmax or d < -dmax:
            out = X1 + math.copysign(dmax, d)
        dd, ddmax = (out - X1) - (X1 - X2), self._ddmax
        if dd > ddmax or dd < -ddmax:
            out = X1 + (X1 - X2) + math.copysign(ddmax, dd)
        if self._near_limit and out > X1:
            out = X1
        elif self._free and out - X1 > self._dre:  # out of contact: into the part no faster than reapproach_speed
            out = X1 + self._dre
        if out != X:
            self.counts["clamps"] += 1
        self._X2, self._X1 = X1, out
        return out

    def force_command(self, t: float, F: float, on_path: bool, X: float) -> float:
        """:meth:`force` (t, F, on_path), then :meth:`command` (t, X), in one call (the loop's, every
        period): the same rules in the same order, the same trips and counts. Returns the command
        to send."""
        # force(): its common case here (below the limit, in contact or off the path), else itself
        if F > self._force_max or (on_path and F < self._contact_F):
            self.force(t, F, on_path)
        else:
            self._near_limit = F > self._clamp_F
            self._free = F < self._contact_F
            self._lost_since = math.nan
        # command(): a finite command after the first, here; else command() itself
        X1 = self._X1
        if not -_INF < X < _INF or X1 != X1:  # X not finite, or the first command
            return self.command(t, X)
        return self._bounded(X, X1)

    @property
    def rate(self) -> float:
        """The speed of the last commands sent along the normal (m/s)."""
        return (self._X1 - self._X2) / self.limits.Ts

    def sent(self, X: float) -> None:
        """A command the task made itself (the approach, a retreat): the history for the bounds."""
        self._X2, self._X1 = (self._X1 if self._X1 == self._X1 else X), X

    def rebase(self, X_s: float) -> None:
        """The told surface moved X_s (m) into the part (``task.polishing.PolishingTask.rebase``):
        the commands sent so far, counted from the new surface (the same TCP targets, so no jump
        in the bounds on the command's speed and acceleration)."""
        if self._X1 == self._X1:
            self._X1 -= X_s
        if self._X2 == self._X2:
            self._X2 -= X_s

    def target(self, t: float, pos: Any) -> None:
        """The TCP target position (m, base frame): its speed and the workspace box."""
        p = pos.tolist() if type(pos) is _ndarray or hasattr(pos, "tolist") else [float(v) for v in pos]
        p0, p1, p2 = p[0], p[1], p[2]
        s = p0 + p1 + p2
        if not -_INF < s < _INF:  # not finite: a NaN passes every comparison below
            self._trip("command_finite", t, math.nan, math.nan,
                       f"the TCP target {p} m at t = {t:.4f} s is not finite")
            return
        last = self._pos_last
        self._pos_last = p
        if last is not None:
            step = math.sqrt((p0 - last[0]) ** 2 + (p1 - last[1]) ** 2 + (p2 - last[2]) ** 2)
            if step > self._tcp_step:
                lim = self.limits
                self._trip("tcp_speed_max", t, step / lim.Ts, lim.tcp_speed_max,
                           f"the TCP target moves at {step / lim.Ts:.4g} m/s, above safety.tcp_speed_max = "
                           f"{lim.tcp_speed_max:g} m/s, at t = {t:.4f} s")
        box = self._box
        if box is not None:
            lo, hi = box
            out = max(lo[0] - p0, p0 - hi[0], lo[1] - p1, p1 - hi[1], lo[2] - p2, p2 - hi[2])
            if out > 0.0:
                self._trip("workspace", t, out, 0.0,
                           f"the TCP target ({p[0]:.4f}, {p[1]:.4f}, {p[2]:.4f}) m is {out * 1e3:.3g} mm outside "
                           f"the workspace box at t = {t:.4f} s")

    def late(self, t: float, lateness: float) -> None:
        """A real-time period's lateness (s): too many late periods in a row is a stop."""
        if lateness > self.limits.Ts:
            self._late += 1
            if self._late >= self.limits.overruns_max:
                self._trip("overruns", t, self._late, self.limits.overruns_max,
                           f"{self._late} periods in a row started more than a period late at t = {t:.4f} s")
        else:
            self._late = 0

    def clearance(self, t: float, clearance: float, needed: float) -> None:
        """The settle could not give the tool the clearance a tare needs (m): a tare in contact is
        refused."""
        self._trip("tare_clearance", t, clearance, needed,
                   f"the tool hangs {1e3 * clearance:.3g} mm from the told surface, less than the "
                   f"{1e3 * needed:.3g} mm a tare in free space needs, after lifting the command by the arm's "
                   f"sag; no tare in contact (t = {t:.4f} s)")

    def link(self, t: float, message: str) -> None:
        """The communication watchdog of a remote robot fired (``CommunicationLost``)."""
        self._trip("link", t, math.nan, math.nan, message)
