"""What UR's controller does with ``servoj`` / ``servol`` targets streamed every period: a model.

Pure numpy (no MuJoCo): per coordinate (a joint for ``servoj``, a TCP coordinate for ``servol``),
inputs the latest target, output the setpoint the joint drives follow, each physics step.

What Universal Robots documents (URScript manual, ``servoj(q, a, v, t=0.002, lookahead_time=0.1,
gain=300)``; docs/ur-servo.md lists the sources):

- ``t``: the time the command controls the robot; the call blocks for ``t``. Call it with a new
  target every controller period (0.002 s on e-Series, the controller runs at 500 Hz);
- ``lookahead_time`` in [0.03, 0.2] s "smoothens the trajectory"; it "is used to project the current
  position forward in time with the current velocity. A low value gives fast reaction, a high value
  prevents overshoot";
- ``gain`` in [100, 2000] is the "proportional gain for following target position", it "works the
  same way as the P-term of a PID controller"; "a high gain or a short lookahead time may cause
  instability and vibrations";
- ``a`` and ``v`` are "not used in current version";
- the UR5e's joint speed limit, 180 deg/s for every joint (UR5e user manual, as UR's ROS 2
  description carries it). UR publishes no joint acceleration limit.

ur_rtde's defaults for streamed setpoints: lookahead_time 0.1 s, gain 300 (its servoJ example).

What this module reconstructs (UR does not publish the internals): the law. Per coordinate, every
internal period h (UR: 0.002 s), with q, qd the controller's setpoint and its velocity:

    e    = q_target - (q + T qd)              T = lookahead_time (s): the position projected ahead
    a    = clip(K e, +-a_max)                 K = gain_scale * gain (1/s^2): the P-term
    qd' = clip(qd + a h, +-v_max)             v_max, a_max: speed and acceleration limits
    q'  = q + qd' h                           (semi-implicit Euler, as the project's laws)

Linear (limits inactive): q'' + K T q' + K q = K q_target, natural frequency w_n = sqrt(K) rad/s,
damping ratio zeta = T sqrt(K) / 2, no steady error to a constant target, and to a ramp of speed v a
steady lag of exactly T v (a pure delay of T seconds in the following, with the project's timing:
the target sent at t_k acts over the period to t_(k+1)). The unit of ``gain``
(``gain_scale``: K in 1/s^2 per unit of gain, default 1) and the acceleration limit (default 40
rad/s^2, the largest joint acceleration ur_rtde accepts) are this project's choices, to calibrate
against a real robot's ``target_q`` (RTDE) when one is available. Not modelled: UR's speed scaling
(the controller slows time when torque or safety limits would be exceeded), its protective stops,
the RTDE transport delay (2-3 periods measured round trip; ``robot.delay_steps`` models it).

Setpoint between internal ticks: held (the controller updates it at 1/h); stepping with physics
dt = 1 ms and h = 2 ms ticks every other step. Everything is a float or an array broadcastable to
the batch shape (..., n); ``step`` is pure: it returns a new :class:`State`.

``step`` is the reference; :func:`ticker` is its tick for one arm on Python floats, in place, the
same arithmetic to the bit at a fraction of the cost (the simulated arm's per-step path;
tests/test_ur_servo_fast.py holds the two equal).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, NamedTuple, Sequence

import numpy as np

from ..errors import ForcetrackError

__all__ = ["ServoConfig", "State", "init", "step", "ticker", "discrete_model", "step_response", "fit_first_order_delay",
           "UR5E_JOINT_SPEED", "UR5E_JOINT_ACCELERATION", "LOOKAHEAD_RANGE", "GAIN_RANGE",
           "DEFAULT_LOOKAHEAD_TIME", "DEFAULT_GAIN"]

#: UR5e joint speed limit, rad/s: 180 deg/s for all six joints (UR5e user manual).
UR5E_JOINT_SPEED = math.pi
#: joint acceleration limit, rad/s^2: not published by UR; ur_rtde's UR_JOINT_ACCELERATION_MAX.
UR5E_JOINT_ACCELERATION = 40.0
#: servoj's documented ranges (URScript manual; ur_rtde checks the same).
LOOKAHEAD_RANGE = (0.03, 0.2)  # s
GAIN_RANGE = (100.0, 2000.0)
#: ur_rtde's defaults for servoJ / servoL.
DEFAULT_LOOKAHEAD_TIME = 0.1  # s
DEFAULT_GAIN = 300.0

_EPS = 1e-9


def _bad(field: str, value: Any, allowed: str) -> ForcetrackError:
    return ForcetrackError(f"ur_servo.{field} = {value!r}: {allowed}")


def _limit(field: str, value: Any, unit: str) -> Any:
    arr = np.asarray(value, dtype=float)
    if arr.ndim > 1 or arr.size == 0 or np.any(np.isnan(arr)) or np.any(arr <= 0.0):
        raise _bad(field, value, f"must be a number > 0 {unit} (inf: no limit), or one per joint")
    return float(arr) if arr.ndim == 0 else tuple(float(x) for x in arr)


@dataclass(frozen=True)
class ServoConfig:
    """servoj / servol as the controller runs it (SI units), validated on construction.

    lookahead_time: T, s, in [0.03, 0.2] (UR's range); default 0.1 (ur_rtde).
    gain: servoj's gain, in [100, 2000] (UR's range); default 300 (ur_rtde).
    Ts: the period targets arrive at (servoj's ``t``), s; a whole multiple of ``internal_dt``.
    internal_dt: the controller's own period h, s (UR e-Series: 0.002, 500 Hz; 0.001 to update the
        setpoint at MuJoCo's physics rate instead).
    speed_limit: v_max, rad/s (m/s for servol's positions), one value or one per coordinate;
        default the UR5e's 180 deg/s.
    accel_limit: a_max, rad/s^2 (m/s^2), one value or one per coordinate; default 40 (reconstructed).
    gain_scale: K = gain_scale * gain, 1/s^2 per unit of gain (reconstructed; default 1).
    """

    lookahead_time: float = DEFAULT_LOOKAHEAD_TIME
    gain: float = DEFAULT_GAIN
    Ts: float = 0.002
    internal_dt: float = 0.002
    speed_limit: Any = UR5E_JOINT_SPEED
    accel_limit: Any = UR5E_JOINT_ACCELERATION
    gain_scale: float = 1.0

    def __post_init__(self) -> None:
        lo, hi = LOOKAHEAD_RANGE
        T = self.lookahead_time
        if not (isinstance(T, (int, float)) and lo <= T <= hi):
            raise _bad("lookahead_time", T, f"must be in [{lo}, {hi}] s (UR's documented range)")
        lo, hi = GAIN_RANGE
        if not (isinstance(self.gain, (int, float)) and lo <= self.gain <= hi):
            raise _bad("gain", self.gain, f"must be in [{lo:g}, {hi:g}] (UR's documented range)")
        if not (isinstance(self.Ts, (int, float)) and 0.0 < self.Ts <= 1.0):
            raise _bad("Ts", self.Ts, "must be > 0 and <= 1 s")
        h = self.internal_dt
        if not (isinstance(h, (int, float)) and 0.0 < h <= self.Ts):
            raise _bad("internal_dt", h, f"must be > 0 and <= Ts = {self.Ts} s")
        n = self.Ts / h
        if abs(n - round(n)) > 1e-6:
            raise _bad("internal_dt", h, f"must divide Ts = {self.Ts} s into whole periods")
        if not (isinstance(self.gain_scale, (int, float)) and 0.0 < self.gain_scale < math.inf):
            raise _bad("gain_scale", self.gain_scale, "must be a finite number > 0 (1/s^2 per unit of gain)")
        object.__setattr__(self, "speed_limit", _limit("speed_limit", self.speed_limit, "rad/s"))
        object.__setattr__(self, "accel_limit", _limit("accel_limit", self.accel_limit, "rad/s^2"))
        # semi-implicit Euler of q'' + B q' + K q: stable iff 0 < B h < 2 and K h^2 + 2 B h < 4
        K, B = self.K, self.K * T
        if not (B * h < 2.0 and K * h * h + 2.0 * B * h < 4.0):
            raise _bad("internal_dt", h, f"too long for gain {self.gain:g} x gain_scale {self.gain_scale:g} "
                                         f"and lookahead_time {T} s: the update is unstable "
                                         f"(needs K h^2 + 2 K T h < 4, is {K * h * h + 2.0 * B * h:.3g})")

    @property
    def K(self) -> float:
        """The proportional gain on the projected error, 1/s^2."""
        return float(self.gain_scale * self.gain)

    @property
    def wn(self) -> float:
        """Natural frequency of the linear model, rad/s."""
        return math.sqrt(self.K)

    @property
    def zeta(self) -> float:
        """Damping ratio of the linear model, T sqrt(K) / 2."""
        return self.lookahead_time * math.sqrt(self.K) / 2.0

    @property
    def substeps(self) -> int:
        """Internal periods per control period, Ts / internal_dt."""
        return int(round(self.Ts / self.internal_dt))


class State(NamedTuple):
    """The controller's setpoint q (rad or m), its velocity qd (per s), both (..., n), and phase:
    the time since the last internal tick, s (shared by the batch)."""

    q: np.ndarray
    qd: np.ndarray
    phase: float = 0.0


def init(config: ServoConfig, q0: Any, qd0: Any = 0.0) -> State:
    """At q0 (rad or m, shape (..., n) or a float), moving at qd0 (default at rest), just ticked."""
    q = np.array(q0, dtype=float)
    qd = np.broadcast_to(np.asarray(qd0, dtype=float), q.shape).copy()
    for name in ("speed_limit", "accel_limit"):
        lim = np.asarray(getattr(config, name))
        if lim.ndim == 1 and (q.ndim == 0 or q.shape[-1] != lim.size):
            raise _bad(name, getattr(config, name), f"must be one value or one per coordinate "
                                                    f"({q.shape[-1] if q.ndim else 1} here)")
    if not np.all(np.isfinite(q)):
        raise ForcetrackError(f"ur_servo.q0 = {q0!r}: must be finite")
    return State(q, qd, 0.0)


def _tick(q: np.ndarray, qd: np.ndarray, q_t: np.ndarray, K: float, T: float, h: float,
          v_max: Any, a_max: Any) -> tuple[np.ndarray, np.ndarray]:
    a = np.clip(K * (q_t - q - T * qd), -a_max, a_max)
    qd = np.clip(qd + a * h, -v_max, v_max)
    return q + qd * h, qd


def step(config: ServoConfig, state: State, q_target: Any, dt: float) -> tuple[np.ndarray, State]:
    """Advance by dt (s, a physics step) with the latest target q_target (broadcast to the state's
    shape): run every internal tick that falls in it; return the setpoint q_cmd (held between ticks)
    and the new state. ``state.qd`` is the setpoint's velocity (a feedforward for a velocity servo)."""
    if not dt > 0.0:
        raise ForcetrackError(f"ur_servo.step dt = {dt!r}: must be > 0 s")
    h = config.internal_dt
    phase = state.phase + dt
    n = int(math.floor(phase / h + _EPS))
    q, qd = state.q, state.qd
    if n:
        q_t = np.asarray(q_target, dtype=float)
        K, T = config.K, config.lookahead_time
        v_max, a_max = np.asarray(config.speed_limit), np.asarray(config.accel_limit)
        for _ in range(n):
            q, qd = _tick(q, qd, q_t, K, T, h, v_max, a_max)
        phase -= n * h
        if abs(phase) < _EPS * h:
            phase = 0.0
    return q, State(q, qd, phase)


def ticker(config: ServoConfig, n: int) -> Callable[[list[float], list[float], Sequence[float]], None]:
    """One internal tick of :func:`step` for n coordinates on Python floats, in place: the returned
    ``tick(q, qd, q_t)`` advances the lists q and qd (n floats each: a state's ``q`` and ``qd``)
    toward q_t (n floats). The same arithmetic as ``step``'s, operation for operation (the same
    differences, products and clips, in the same order, on the same float64 values), so the same
    values to the bit; without step's arrays, it costs a fraction (the simulated arm ticks it
    every period: ``MujocoArm.exchange``). ``step`` stays the reference (pure, batchable); the phase
    (when the ticks fall) is step's to compute."""
    if not (isinstance(n, int) and n > 0):
        raise ForcetrackError(f"ur_servo.ticker n = {n!r}: must be a whole number of coordinates > 0")
    lims = []
    for name in ("speed_limit", "accel_limit"):
        lim = getattr(config, name)
        if isinstance(lim, tuple):
            if len(lim) != n:
                raise _bad(name, lim, f"must be one value or one per coordinate ({n} here)")
            lims.append([float(x) for x in lim])
        else:
            lims.append([float(lim)] * n)
    K, T, h = config.K, config.lookahead_time, config.internal_dt
    # per coordinate: its index and its limits, with their negatives as step's clip takes them
    # (np.clip(x, lo, hi) is x > lo ? x : lo, then < hi ? : hi, NaN passed through: the same here)
    rows = tuple((j, -v, v, -a, a) for j, (v, a) in enumerate(zip(*lims)))

    def tick(q: list[float], qd: list[float], q_t: Sequence[float]) -> None:
        for j, v_lo, v_hi, a_lo, a_hi in rows:
            qj, vj = q[j], qd[j]
            a = K * (q_t[j] - qj - T * vj)  # _tick: K * (q_t - q - T * qd)
            if a > a_hi:
                a = a_hi
            elif a < a_lo:
                a = a_lo
            v = vj + a * h  # qd + a * h
            if v > v_hi:
                v = v_hi
            elif v < v_lo:
                v = v_lo
            q[j] = qj + v * h  # q + qd * h
            qd[j] = v

    return tick


_step = step  # step_response's argument ``step`` shadows the function


def discrete_model(config: ServoConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The model at the control period Ts with the limits inactive, one coordinate: (A, B, C, D) of
    x(k+1) = A x(k) + B u(k), y(k) = C x(k) + D u(k); x = (q, qd) (rad, rad/s) after period k - 1,
    u the target given at period k, y the setpoint observed at period k (D = 0: the target acts from
    the next sample, like ``plants.axis``'s servo). Exact for ``step`` with dt = Ts. For a TCP
    direction through a constant Jacobian the same model holds (the filter is linear, per joint)."""
    h, K, T = config.internal_dt, config.K, config.lookahead_time
    A1 = np.array([[1.0 - h * h * K, h * (1.0 - h * K * T)], [-h * K, 1.0 - h * K * T]])
    B1 = np.array([[h * h * K], [h * K]])
    A, B = np.eye(2), np.zeros((2, 1))
    for _ in range(config.substeps):
        A, B = A1 @ A, A1 @ B + B1
    return A, B, np.array([[1.0, 0.0]]), np.zeros((1, 1))


def _fopdt(n: int, d: int, a: float) -> np.ndarray:
    """Unit-step response of X(k+1) = X(k) + a (u(k - d) - X(k)) (the ``plants.axis`` servo after
    ``delay_steps`` d), samples 0..n-1: 1 - (1 - a)^(k - d) for k > d, else 0."""
    k = np.arange(n) - d
    return np.where(k > 0, 1.0 - (1.0 - a) ** np.maximum(k, 0), 0.0)


def fit_first_order_delay(y: Any, dt: float, max_delay: int) -> tuple[int, float, float, float]:
    """Least-squares fit of a unit-step response y (samples every dt s from the step, y[0] = 0) by
    ``plants.axis``'s servo after d periods of delay: (d in 0..max_delay, tau s, RMS and max abs
    error, fractions of the step). Any measured response (the simulated arm's, a robot's) fits alike."""
    y = np.asarray(y, dtype=float)
    from scipy.optimize import minimize_scalar

    best = (math.inf, 0, dt)
    n = y.size
    for d in range(min(max_delay, n - 2) + 1):
        def cost(log_tau: float) -> float:
            a = -math.expm1(-dt / math.exp(log_tau))
            return float(np.mean((_fopdt(n, d, a) - y) ** 2))

        r = minimize_scalar(cost, bounds=(math.log(dt / 20.0), math.log(20.0)), method="bounded",
                            options={"xatol": 1e-6})
        if r.fun < best[0]:
            best = (float(r.fun), d, math.exp(float(r.x)))
    _, d, tau = best
    err = _fopdt(n, d, -math.expm1(-dt / tau)) - y
    return d, tau, float(np.sqrt(np.mean(err ** 2))), float(np.max(np.abs(err)))


def step_response(config: ServoConfig | None = None, step: float = 0.001, duration: float = 0.5,
                  dt: float = 0.002, settle_band: float = 0.02) -> dict[str, Any]:
    """The model's response of one coordinate to a target step of ``step`` (rad, or m for servol)
    from rest, sampled every dt (s) for ``duration`` (s); the target is given from sample 0 on.

    Returns: t (s) and y (the response / step) arrays; t10, t63, t90 (s, first crossings of 10,
    63.2 and 90 % of the step, interpolated), rise_10_90 (s), overshoot (fraction of the step),
    settling_time (s, last time outside +-settle_band of the step; NaN if still outside at the end),
    final (y at the end); the first-order-plus-dead-time fit of ``plants.axis``'s servo
    X(k+1) = X(k) + (1 - exp(-dt/tau)) (u(k - d) - X(k)) over the first min(duration, 5 t63):
    servo_lag (tau, s), delay_steps (d, periods of dt), delay (d dt, s), fit_rms and fit_max
    (fractions of the step), fit_window (s); and the linear model's wn (rad/s), zeta, ramp_lag (s,
    the steady lag behind a ramp, = lookahead_time). Small steps keep the limits inactive: y is
    then the same for any step size and unit."""
    config = config if config is not None else ServoConfig()
    if not (step != 0.0 and math.isfinite(step)):
        raise ForcetrackError(f"ur_servo.step_response step = {step!r}: must be a finite number != 0")
    if not (dt > 0.0 and duration >= 10 * dt):
        raise ForcetrackError(f"ur_servo.step_response duration = {duration!r} s, dt = {dt!r} s: "
                              f"need dt > 0 and duration >= 10 dt")
    n = int(round(duration / dt)) + 1
    s = init(config, np.zeros(1))
    y = np.zeros(n)
    for k in range(1, n):
        q, s = _step(config, s, np.array([step]), dt)
        y[k] = q[0] / step
    t = np.arange(n) * dt

    def cross(level: float) -> float:
        above = np.nonzero(y >= level)[0]
        if above.size == 0:
            return math.nan
        j = int(above[0])
        return float(t[j - 1] + (level - y[j - 1]) / (y[j] - y[j - 1]) * dt) if j > 0 else 0.0

    t10, t63, t90 = cross(0.1), cross(1.0 - math.exp(-1.0)), cross(0.9)
    outside = np.nonzero(np.abs(y - 1.0) > settle_band)[0]
    settling = math.nan if outside.size and outside[-1] == n - 1 else (
        float(t[outside[-1] + 1]) if outside.size else 0.0)
    window = duration if math.isnan(t63) else min(duration, 5.0 * t63)
    nf = max(int(round(window / dt)) + 1, 3)
    d, tau, rms, emax = fit_first_order_delay(y[:nf], dt, max_delay=nf // 2)
    return {
        "t": t, "y": y, "step": step, "dt": dt, "lookahead_time": config.lookahead_time, "gain": config.gain,
        "t10": t10, "t63": t63, "t90": t90, "rise_10_90": t90 - t10,
        "overshoot": max(float(y.max()) - 1.0, 0.0), "settling_time": settling, "settle_band": settle_band,
        "final": float(y[-1]),
        "servo_lag": tau, "delay_steps": d, "delay": d * dt, "fit_rms": rms, "fit_max": emax,
        "fit_window": (nf - 1) * dt,
        "wn": config.wn, "zeta": config.zeta, "ramp_lag": config.lookahead_time,
    }
