"""Force-tracking metrics, accumulated as the run goes (no full trace needed).

All on the true contact force F (N), not the sensor reading; F_d in N, times in s.

- ``force_error_rms``: sqrt(mean((F - F_d)^2)) over the steady-state window;
- ``force_error_max``: max |F - F_d| over that window;
- ``force_overshoot``: max(F - F_d) within 1 s after first contact, clipped at 0;
- ``settling_time``: time after first contact until |F - F_d| stays within the settling band:
  (last sample outside the band) + Ts - (first contact); null if the last sample is outside;
- ``contact_loss_fraction``: fraction of steady-state samples with F = 0;
- ``stiffness_estimate``: the law's final K_e estimate (N/m), null for laws without one.

First contact is the first sample with F > 0; without contact, overshoot and settling are null.
The steady-state window is t >= steady_state_from (default: the last half of the run).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

METRIC_KEYS = ("force_error_rms", "force_error_max", "force_overshoot", "settling_time",
               "contact_loss_fraction", "stiffness_estimate")
OVERSHOOT_WINDOW = 1.0  # s after first contact


class MetricsAccumulator:
    """Streaming metrics over a batch of shape ``shape``; call :meth:`update` once per sample."""

    def __init__(self, shape: tuple[int, ...], F_d: Any, Ts: float, steady_from: float, band: Any) -> None:
        self.F_d, self.Ts, self.steady_from, self.band = F_d, Ts, steady_from, band
        self._sumsq = np.zeros(shape)
        self._absmax = np.zeros(shape)
        self._nloss = np.zeros(shape, np.int64)
        self._nss = 0
        self._t_contact = np.full(shape, np.nan)
        self._overshoot = np.full(shape, -np.inf)
        self._t_last_out = np.full(shape, np.nan)
        self._all_contacted = False
        self._overshoot_open = True
        self._t_last = 0.0
        self._frozen: Any = None  # (members frozen, their metrics) after freeze()
        self._scalar = shape == () and np.ndim(F_d) == 0 and np.ndim(band) == 0
        if self._scalar:  # a single run: the same arithmetic on Python floats
            self._s = [0.0, 0.0, 0, math.nan, -math.inf, math.nan]  # sumsq absmax nloss t_contact overshoot t_last_out
            self._sF_d, self._sband = float(F_d), float(band)
            self.update = self._update_scalar  # type: ignore[method-assign]

    def _update_scalar(self, t: float, F: Any, steady: bool | None = None) -> None:
        """:meth:`update` for shape (): NaN handled as numpy's maximum and comparisons do."""
        s = self._s
        err = F - self._sF_d
        tc = s[3]
        if tc != tc and F > 0.0:  # first contact
            s[3] = tc = t
            self._all_contacted = t == t
        if self._overshoot_open:
            if t >= tc and t <= tc + OVERSHOOT_WINDOW:
                o = s[4]
                if err > o or (err != err and o == o):  # np.maximum: NaN wins
                    s[4] = err
            if self._all_contacted and t > tc + OVERSHOOT_WINDOW:
                self._overshoot_open = False
        a = abs(err)
        if a > self._sband and t >= tc:
            s[5] = t
        if (t >= self.steady_from - 1e-12) if steady is None else steady:
            s[0] += err * err
            m = s[1]
            if a > m or (a != a and m == m):
                s[1] = a
            s[2] += F <= 0.0
            self._nss += 1
        self._t_last = t

    def _sync(self) -> None:
        """The scalar path's state into the arrays result() reads."""
        if self._scalar:
            s = self._s
            self._sumsq, self._absmax = np.asarray(s[0], float), np.asarray(s[1], float)
            self._nloss = np.asarray(s[2], np.int64)
            self._t_contact, self._overshoot = np.asarray(s[3], float), np.asarray(s[4], float)
            self._t_last_out = np.asarray(s[5], float)

    def update(self, t: float, F: Any, steady: bool | None = None) -> None:
        """Add the sample at time t (s) of true force F (N). steady: whether it belongs to the
        steady-state window (default: t >= steady_from)."""
        err = F - self.F_d
        if not self._all_contacted:
            new = (F > 0.0) & np.isnan(self._t_contact)
            if new.any():
                self._t_contact[new] = t
                self._all_contacted = not np.isnan(self._t_contact).any()
        if self._overshoot_open:
            in_win = (t >= self._t_contact) & (t <= self._t_contact + OVERSHOOT_WINDOW)
            np.maximum(self._overshoot, np.where(in_win, err, -np.inf), out=self._overshoot)
            if self._all_contacted and t > np.max(self._t_contact) + OVERSHOOT_WINDOW:
                self._overshoot_open = False
        out = np.abs(err) > self.band
        self._t_last_out = np.where(out & (t >= self._t_contact), t, self._t_last_out)
        if (t >= self.steady_from - 1e-12) if steady is None else steady:
            self._sumsq += err * err
            np.maximum(self._absmax, np.abs(err), out=self._absmax)
            self._nloss += F <= 0.0
            self._nss += 1
        self._t_last = t

    def freeze(self, mask: Any, stiffness_estimate: Any = None) -> None:
        """Keep the members of ``mask`` (a bool array of the batch shape) at their metrics as of now
        (a member the supervisor stopped): :meth:`result` gives those from then on."""
        now = self._result(stiffness_estimate)
        frozen = self._frozen
        if frozen is None:
            self._frozen = frozen = (np.zeros(self._sumsq.shape, bool), {k: v.copy() for k, v in now.items()})
        held, values = frozen
        new = np.asarray(mask, bool) & ~held
        for k, v in now.items():
            values[k][new] = v[new]
        held |= new

    def result(self, stiffness_estimate: Any = None) -> dict[str, np.ndarray]:
        """Metric name -> array of the batch shape (NaN where a metric is undefined); members
        frozen by :meth:`freeze` at their values then."""
        out = self._result(stiffness_estimate)
        frozen = self._frozen
        if frozen is not None:
            held, values = frozen
            out = {k: np.where(held, values[k], v) for k, v in out.items()}
        return out

    def _result(self, stiffness_estimate: Any = None) -> dict[str, np.ndarray]:
        self._sync()
        n = max(self._nss, 1)
        contacted = ~np.isnan(self._t_contact)
        settle = np.where(np.isnan(self._t_last_out), 0.0, self._t_last_out + self.Ts - self._t_contact)
        never_settled = self._t_last_out >= self._t_last - 1e-12
        settle = np.where(contacted & ~never_settled, settle, np.nan)
        overshoot = np.where(contacted, np.maximum(self._overshoot, 0.0), np.nan)
        k = np.full(self._sumsq.shape, np.nan) if stiffness_estimate is None else \
            np.broadcast_to(np.asarray(stiffness_estimate, float), self._sumsq.shape)
        none = self._nss == 0  # no steady-state sample (a run stopped before its window): undefined
        rms = np.full(self._sumsq.shape, np.nan) if none else np.sqrt(self._sumsq / n)
        return {
            "force_error_rms": rms,
            "force_error_max": np.full(self._sumsq.shape, np.nan) if none else self._absmax.copy(),
            "force_overshoot": overshoot,
            "settling_time": settle,
            "contact_loss_fraction": np.full(self._sumsq.shape, np.nan) if none else self._nloss / n,
            "stiffness_estimate": k,
            "first_contact_time": self._t_contact.copy(),
        }


def to_json_value(x: Any) -> float | None:
    """A metric value as JSON: NaN becomes null."""
    v = float(x)
    return None if math.isnan(v) else v


def metrics_from_trace(t: np.ndarray, F: np.ndarray, F_d: float, Ts: float, steady_from: float,
                       band: float) -> dict[str, float | None]:
    """The same metrics computed from a whole trace at once: a cross-check of the accumulator."""
    err = F - F_d
    ss = t >= steady_from - 1e-12
    out: dict[str, float | None] = {
        "force_error_rms": float(np.sqrt(np.mean(err[ss] ** 2))),
        "force_error_max": float(np.max(np.abs(err[ss]))),
        "contact_loss_fraction": float(np.mean(F[ss] <= 0.0)),
    }
    idx = np.flatnonzero(F > 0.0)
    if idx.size == 0:
        out["force_overshoot"] = out["settling_time"] = None
        return out
    tc = t[idx[0]]
    win = (t >= tc) & (t <= tc + OVERSHOOT_WINDOW)
    out["force_overshoot"] = float(max(np.max(err[win]), 0.0))
    outside = np.flatnonzero((np.abs(err) > band) & (t >= tc))
    if outside.size and outside[-1] == len(t) - 1:
        out["settling_time"] = None
    else:
        out["settling_time"] = float(t[outside[-1]] + Ts - tc) if outside.size else 0.0
    return out
