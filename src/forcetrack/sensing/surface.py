"""The surface under the tool, estimated from the contact as the tool moves: its outward normal.

A pad sliding on a part feels, from the part, the normal force F_n along the outward normal n and
friction along the path's tangent t, against the motion: f = F_n n - mu F_n t (mu unknown). Along
the feed, friction and a tilt of the normal cannot be told apart in f, so the estimator takes the
two directions from two sources:

- **along the feed**, from the path so far: the contact points c = tcp + (F / K_e_nominal) n (the
  pad's face, moved out by the penetration the nominal stiffness gives), and the chord
  t = (c_now - c_then) / |...| over the last ``baseline`` m the tool travelled, which lies in the
  real surface's tangent plane (the surface's slope along the path, not the told one);
- **across the feed**, from the force: f projected onto the plane normal to t holds no friction
  (friction acts along t), so its direction is the normal's within that plane.

The measured normal n_m = (f - (f.t) t) / |...| is smoothed with time constant ``tau`` (s) and
turned towards at most ``rate_max`` (rad/s). Until the tool has travelled ``baseline`` in contact,
t is the feed direction made tangent to the current estimate (the along-feed tilt stays as it is).

Assumptions, stated: the pad touches the part at one point near the TCP (the model's pad is a
sphere of the pad's radius whose lowest point is the TCP); friction acts only along the motion (a
spinning pad's friction averages out across it); the surface's curvature over ``baseline`` is
small (the chord's direction lags the tangent by about baseline / (2 R) rad on a radius R); the
surface's normal turns slowly against ``rate_max``.

The defaults (tau 0.3 s, rate_max 5 deg/s, sigma_max 15 deg) are what measured best on the arm
benchmark's held-out freeform parts (docs/surface.md): the arm's servo lags, so a faster turn
moves the pad's centre while the joints catch up, and the force with it; tilted off the normal the
lateral force scatters by about 12 deg from one period to the next, on the normal by 0.6 deg.

Uncertainty: the scatter of the n_m about their running mean, as an exponentially weighted RMS
over ``tau`` (rad, ``sigma``). **Refusal:** where the contact is too light (F < ``F_min``) or too noisy
(sigma > ``sigma_max``), or the force is not finite, the estimate is not valid: the caller falls
back to the told normal, and the estimator turns back to it at the same rate limit (never onto
noise). Units SI, directions unit vectors in the robot's base frame. Pure: no I/O, no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

__all__ = ["NormalEstimator", "EstimatorSettings"]

Vec = tuple[float, float, float]


def _dot(a: Vec, b: Vec) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _unit(a: Vec) -> Vec | None:
    k = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    if not k > 1e-12 or not math.isfinite(k):
        return None
    return (a[0] / k, a[1] / k, a[2] / k)


def _angle(a: Vec, b: Vec) -> float:
    c = _dot(a, b)
    return math.acos(1.0 if c > 1.0 else (-1.0 if c < -1.0 else c))


def _toward(a: Vec, b: Vec, max_angle: float) -> Vec:
    """a turned towards b (both unit) by at most max_angle (rad), along the great circle."""
    ang = _angle(a, b)
    if ang <= max_angle or ang < 1e-12:
        return b
    # slerp by the fraction max_angle / ang
    s = math.sin(ang)
    u = max_angle / ang
    wa, wb = math.sin((1.0 - u) * ang) / s, math.sin(u * ang) / s
    out = _unit((wa * a[0] + wb * b[0], wa * a[1] + wb * b[1], wa * a[2] + wb * b[2]))
    return out if out is not None else a


@dataclass(frozen=True)
class EstimatorSettings:
    """F_min: N, the least normal force to estimate from; sigma_max: rad, the most scatter of the
    measured normals; baseline: m of travel the feed's chord spans; tau: s, the smoothing; rate_max:
    rad/s, the fastest turn of the estimate; K_e: N/m, the nominal stiffness (the penetration
    F / K_e moves the pad's face out to the surface); Ts: s."""

    F_min: float
    sigma_max: float = math.radians(15.0)
    baseline: float = 0.004
    tau: float = 0.3
    rate_max: float = math.radians(5.0)
    K_e: float = 5000.0
    Ts: float = 0.002


class NormalEstimator:
    """The outward surface normal under the tool (see the module doc). ``update`` once a period in
    contact; ``n`` the estimate, ``valid`` whether it may be used, ``why`` when not."""

    def __init__(self, settings: EstimatorSettings, n0: Vec) -> None:
        self.s = settings
        self.n: Vec = tuple(float(v) for v in n0)  # type: ignore[assignment]
        self.sigma = 0.0  # rad
        self.valid = False
        self.why = "no contact yet"
        self.updates = 0  # periods the estimate was updated from the contact
        self.refusals = 0  # periods in contact it refused (too light, too noisy)
        self.last_refusal: str | None = None  # why it last refused, if it did
        self._points: list[tuple[float, Vec]] = []  # (travel, contact point), every >= baseline / 8
        self._travel = 0.0
        self._acc = self._w = 0.0  # sigma's average of squared deviations, and its weight so far
        self._mean: Vec | None = None  # the measured normals' running mean

    def reset_path(self) -> None:
        """Forget the contact points (a new pass, a lift)."""
        self._points, self._travel = [], 0.0
        self._acc = self._w = 0.0
        self._mean = None

    def update(self, tcp: Any, force: Any, F_axial: float, feed: Vec, n_told: Vec, s_path: float) -> Vec:
        """One period: the TCP position (m), the force the part exerts on the tool (N, base frame:
        the wrench's first three entries, tared), its component along the tool axis F_axial (N),
        the path's direction of travel ``feed`` (unit, base frame), the told normal ``n_told``, and
        the distance travelled along the path so far ``s_path`` (m, the plan's: the tool's own
        jitter is no travel).
        Returns the normal to use: the estimate where valid; where not, the estimate turning
        back towards the told normal at the rate limit (``valid`` False, ``why`` says why)."""
        s = self.s
        n = self.n
        f = (float(force[0]), float(force[1]), float(force[2]))
        step = s.rate_max * s.Ts
        if not (F_axial >= s.F_min and all(math.isfinite(v) for v in f)):
            self._refuse(f"contact too light to estimate from (F = {F_axial:.3g} N < F_min = {s.F_min:.3g} N)"
                         if math.isfinite(F_axial) else "the force is not finite", n_told, step)
            return self.n
        # the contact point, and the chord of the path so far along the feed
        pen = F_axial / s.K_e
        c = (float(tcp[0]) + pen * n[0], float(tcp[1]) + pen * n[1], float(tcp[2]) + pen * n[2])
        self._travel = s_path
        pts = self._points
        if not pts or self._travel - pts[-1][0] >= s.baseline / 8.0:
            pts.append((self._travel, c))
            while len(pts) > 2 and self._travel - pts[1][0] >= s.baseline:
                pts.pop(0)
        t: Vec | None = None
        if pts and self._travel - pts[0][0] >= s.baseline:
            c0 = pts[0][1]
            t = _unit((c[0] - c0[0], c[1] - c0[1], c[2] - c0[2]))
        if t is None:  # not enough travel yet: the feed made tangent to the estimate
            k = _dot(feed, n)
            t = _unit((feed[0] - k * n[0], feed[1] - k * n[1], feed[2] - k * n[2]))
        if t is None:  # no feed (the dwell): the force's own direction, friction-free at rest
            m = _unit(f)
        else:
            k = _dot(f, t)
            m = _unit((f[0] - k * t[0], f[1] - k * t[1], f[2] - k * t[2]))
        if m is None or _dot(m, n) <= 0.0:
            self._refuse("the force's direction is not out of the part", n_told, step)
            return self.n
        # scatter of the measured normals about the estimate (EW RMS over tau)
        a = min(s.Ts / s.tau, 1.0)
        # the scatter of the measured normals about their own mean (not about the estimate: a
        # surface the estimate has not turned onto yet is a bias, not noise)
        mu = self._mean
        if mu is None:
            self._mean = mu = m
        d = (m[0] - mu[0], m[1] - mu[1], m[2] - mu[2])
        self._acc = (1.0 - a) * self._acc + a * _dot(d, d)
        self._w = (1.0 - a) * self._w + a  # (a young average's weight: no bias towards 0 at the start)
        self.sigma = math.sqrt(self._acc / self._w)
        self._mean = (mu[0] + a * d[0], mu[1] + a * d[1], mu[2] + a * d[2])
        if self.sigma > s.sigma_max:
            self._refuse(f"the contact force's direction is too noisy to estimate from (scatter "
                         f"{math.degrees(self.sigma):.3g} deg > {math.degrees(s.sigma_max):.3g} deg)", n_told, step)
            return self.n
        smoothed = _unit((n[0] + a * (m[0] - n[0]), n[1] + a * (m[1] - n[1]), n[2] + a * (m[2] - n[2])))
        self.n = _toward(n, smoothed if smoothed is not None else n, step)
        self.valid, self.why = True, ""
        self.updates += 1
        return self.n

    def summary(self) -> dict[str, Any]:
        """What the estimate did over the run: ``updates`` (periods it was updated from the
        contact), ``refusals`` (periods in contact it refused, the told normal held there) and
        ``last_refusal`` (why, or None)."""
        return {"updates": self.updates, "refusals": self.refusals, "last_refusal": self.last_refusal}

    def _refuse(self, why: str, n_told: Vec, step: float) -> None:
        self.valid, self.why, self.last_refusal = False, why, why
        self.refusals += 1
        self.n = _toward(self.n, n_told, step)  # back to the told normal, at the rate limit
