"""The arm's servo as measured: a step of the normal command in free air, its figures and the
first-order-plus-delay fit the stability analysis takes; and the stability of an arm scenario's
loop with that measured servo (not an assumed one).

Units: s, m; the response normalised by the step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["ServoStep", "servo_step_response", "measured_servo", "arm_axis_equivalent", "arm_stability_report",
           "MAX_FIT_DELAY"]

#: the largest delay (periods) the fit tries: UR's servoJ model can act like 30 periods
MAX_FIT_DELAY = 60
#: how many times the step test lifts an arm that sags into the gap (each by the sag it measured)
SAG_TRIES = 5
#: a step response the check can model: final gain within these bounds, fit error (fraction of the
#: step) below FIT_RMS_MAX; else the check cannot vouch for the loop
GAIN_RANGE = (0.8, 1.25)
FIT_RMS_MAX = 0.15


@dataclass
class ServoStep:
    """Step response of the arm along the normal in free air: ``t`` (s) from the step, ``y`` the
    response normalised by the step; ``t63`` (s) to 63.2 %, ``rise_10_90`` (s), ``overshoot``
    (fraction), ``gain`` (final / step); the first-order-plus-delay fit X_a(k+1) = X_a(k) +
    alpha (X_cmd(k - d) - X_a(k)), alpha = 1 - exp(-Ts / tau): ``delay_steps`` d, ``tau`` (s),
    ``fit_rms`` (fraction of the step); ``sag`` (m): the static drop of the tool below the command
    under gravity before the step; ``step`` (m), ``Ts`` (s); ``touched`` (N): the largest change of
    the model's true contact force after the step from its mean before it (in free air 0: a larger
    one is the tool touching something, a part higher than told). The step runs on the simulated
    arm, so it reads the model's contact force, not the noisy reading: nothing here depends on the
    sensor or the run's seed, which is what lets :func:`measured_servo` keep one measurement for
    every member of a sweep that varies only those and the law."""

    t: np.ndarray = field(repr=False)
    y: np.ndarray = field(repr=False)
    step: float
    Ts: float
    t63: float
    rise_10_90: float
    overshoot: float
    gain: float
    delay_steps: int
    tau: float
    fit_rms: float
    sag: float
    touched: float = 0.0

    def model(self) -> np.ndarray:
        return _first_order_delay(self.y.size, self.delay_steps, self.tau, self.Ts)


def _first_order_delay(n: int, d: int, tau: float, Ts: float) -> np.ndarray:
    a = 1.0 - math.exp(-Ts / tau)
    m = np.zeros(n)
    for j in range(1, n):
        u = 1.0 if j - 1 - d >= 0 else 0.0
        m[j] = m[j - 1] + a * (u - m[j - 1])
    return m


def servo_step_response(sc: Any = None, step: float = 1e-3, hold: float = 0.3,
                        duration: float = 0.3, fit_window: float = 0.12) -> ServoStep:
    """Measure the arm's response to a ``step`` (m) of the normal command in free air.

    The tool holds ``robot.start_gap`` above the path's start for ``hold`` (s), then the command
    moves ``step`` towards the part (still in free air: step < start_gap) for ``duration`` (s).
    The polisher's vibration is switched off (the servo alone). ``fit_window`` (s): the part of the
    response the first-order-plus-delay model is fitted to (d = 0-5 periods, tau on a 0.1 ms grid).
    """
    from ..runtime.arm_axis import ArmPlant

    sc = sc if sc is not None else _default_arm()
    sc = sc.with_overrides({"tool.vibration_1x": 0.0, "tool.vibration_2x": 0.0})
    gap, Ts = sc.robot.start_gap, sc.run.Ts
    if step >= gap:
        raise ValueError(f"step {step} m would reach the part ({gap} m gap)")
    plant = ArmPlant(sc)
    n0, n1 = int(round(hold / Ts)), int(round(duration / Ts))
    X = np.empty(n0 + n1)
    F = np.empty(n0 + n1)  # the true contact force (N)
    lift = 0.0  # an arm that sags more than half the gap is held higher by its sag, as the run's settle does
    for _ in range(SAG_TRIES):
        plant.reset()
        for k in range(n0):
            ob = plant.step(-gap - lift, 0.0)
            X[k], F[k] = ob.X_a, ob.F_true
        if X[n0 - 1] <= -0.5 * gap:
            break
        lift += X[n0 - 1] + gap
    for k in range(n0, n0 + n1):
        ob = plant.step(-gap - lift + step, 0.0)
        X[k], F[k] = ob.X_a, ob.F_true
    base = X[n0 - 1]
    F_before = F[n0 // 2:n0]  # (the second half of the hold: the arm settled)
    touched = float(np.max(np.abs(F[n0:] - np.mean(F_before)))) if np.all(np.isfinite(F)) else math.inf
    y = np.concatenate([[0.0], (X[n0:] - base) / step])  # y[j]: j periods after the step
    t = np.arange(y.size) * Ts
    final = float(np.mean(y[-max(y.size // 10, 1):]))

    def cross(level: float) -> float:
        j = int(np.argmax(y >= level * final))
        return float(t[j - 1] + (level * final - y[j - 1]) / (y[j] - y[j - 1]) * Ts) if j > 0 else 0.0

    nf = min(int(round(fit_window / Ts)) + 1, y.size)
    best = (math.inf, 0, Ts)
    for d in range(6):
        for tau in np.arange(0.5e-3, 60e-3, 0.1e-3):
            e = float(np.mean((_first_order_delay(nf, d, float(tau), Ts) - y[:nf]) ** 2))
            if e < best[0]:
                best = (e, d, float(tau))
    return ServoStep(t, y, step, Ts, cross(0.632), cross(0.9) - cross(0.1), float(y.max() / final - 1.0),
                     final, best[1], best[2], math.sqrt(best[0]), float(X[n0 - 1] + gap + lift), touched)




#: the step test counts a change of the model's contact force above TOUCH_MIN (N) as the tool
#: touching something (in free air it is 0; a graze below this is not a part in the way)
TOUCH_MIN = 0.5


def _default_arm() -> Any:
    from ..scenario import load_builtin_scenario

    return load_builtin_scenario("paper-ur5e-curved")


#: the sections and keys a servo step test does not read (the law, the supervisor, the sensor: the
#: test reads the model's true force, and nothing it does draws from the run's seed);
#: tests/test_servo_measured.py holds the step test equal to the bit when they change
_NOT_THE_SERVO = ("controller", "safety", "sensor")
_SERVO_CACHE: dict[str, tuple[ServoStep, int, float, float]] = {}
_SERVO_CACHE_SIZE = 16


def _servo_key(sc: Any) -> str:
    import json

    data = {k: v for k, v in sc.to_dict().items() if k not in _NOT_THE_SERVO}
    data["run"] = {k: v for k, v in data.get("run", {}).items() if k != "seed"}
    return json.dumps([str(sc.base_dir), data], sort_keys=True, default=str)


def measured_servo(sc: Any) -> tuple[ServoStep, int, float, float]:
    """The arm's servo step (:func:`servo_step_response`, 0.6 s) and its first-order-plus-delay
    fit (``ur_servo.fit_first_order_delay``: delay_steps, tau (s), rms): measured once per
    process for each arm, servo and part (the scenario less its law, supervisor, sensor and seed,
    none of which the step reads), so a sweep over gains or seeds measures it once per worker, not
    once per member. The same numbers as measuring it anew (a simulation that repeats exactly)."""
    from ..backends.ur_servo import fit_first_order_delay

    key = _servo_key(sc)
    hit = _SERVO_CACHE.get(key)
    if hit is None:
        st = servo_step_response(sc, duration=0.6)
        hit = (st, *fit_first_order_delay(st.y, st.Ts, MAX_FIT_DELAY)[:3])
        if len(_SERVO_CACHE) >= _SERVO_CACHE_SIZE:
            _SERVO_CACHE.pop(next(iter(_SERVO_CACHE)))
        _SERVO_CACHE[key] = hit
    return hit


def arm_axis_equivalent(sc: Any) -> tuple[Any, dict[str, Any]]:
    """(the 1-D axis scenario whose loop is this arm scenario's, or None, the servo's figures): the
    scenario's law, gains, contact and sensor on the axis, with the arm's servo as measured by the
    step test (:func:`measured_servo`: ``robot.delay_steps`` and ``robot.servo_lag`` from its fit)
    and a flat surface. None where the step cannot be modelled: then the figures carry
    ``servo_unmodelled`` (and ``touched`` where the step touched something) and a ``note`` saying
    why. The figures: t63 (s), overshoot, gain, delay_steps, servo_lag (s), fit_rms (fraction of
    the step), sag (m)."""
    st, d, tau, rms = measured_servo(sc)
    free_air = TOUCH_MIN
    if not st.touched <= free_air:  # (NaN too)
        return None, {"servo_unmodelled": True, "touched": True,
                      "servo_measured": {"t63": st.t63, "gain": st.gain, "delay_steps": d, "servo_lag": tau,
                                         "fit_rms": rms, "sag": st.sag, "touched": st.touched},
                      "note": (f"the 1 mm step of the check, in what should be free air "
                               f"{1e3 * sc.robot.start_gap:.3g} mm above the told surface, changed the contact "
                               f"force by {st.touched:.3g} N (free air: under {free_air:.3g} N): the tool touched "
                               f"something (a part higher than told?); no tare in contact")}
    servo = {"t63": st.t63, "overshoot": st.overshoot, "gain": st.gain, "delay_steps": d,
             "servo_lag": tau, "fit_rms": rms, "sag": st.sag}
    if not (GAIN_RANGE[0] <= st.gain <= GAIN_RANGE[1]) or rms > FIT_RMS_MAX or tau > 10.0:
        return None, {"servo_unmodelled": True, "servo_measured": servo,
                      "note": (f"the arm's response to a 1 mm step of the command in free air is not a lag after "
                               f"a delay (final gain {st.gain:.3g}, fit error {100 * rms:.3g} % of the step; the "
                               f"arm sags {1e3 * st.sag:.3g} mm): the loop cannot be analysed")}
    data = sc.to_dict()
    data["robot"] = {**{k: v for k, v in data["robot"].items() if k in ("start_gap",)},
                     "plant": "axis", "servo_lag": tau, "delay_steps": d}
    data["surface"] = {**data.get("surface", {}), "profile": "flat", "reference_profile": "flat"}
    for sec in ("workpiece", "tool", "path"):
        data.pop(sec, None)
    data["sensor"] = {k: v for k, v in data.get("sensor", {}).items() if k != "zero_before_contact"}
    data["environment"] = {k: v for k, v in data.get("environment", {}).items() if k != "friction"}
    data["run"] = {k: v for k, v in data.get("run", {}).items() if k != "physics_dt"}
    from ..scenario import scenario_from_dict

    note = (f"the arm's servo measured by a 1 mm step in free air: {d} period(s) of delay + a "
            f"{tau * 1e3:.3g} ms lag (fit rms {100 * rms:.2g} % of the step); ")
    return scenario_from_dict(data, base_dir=sc.base_dir), {"servo_measured": servo, "note": note}


def arm_stability_report(sc: Any) -> dict[str, Any]:
    """The stability of an arm scenario's loop with its servo as measured, not assumed: a 1 mm step
    of the normal command in free air on the scenario's own arm (its servo model, its actuators,
    its delay), fitted by a first-order lag after whole periods of delay (up to
    :data:`MAX_FIT_DELAY`), then the 1-D loop of the scenario's law, gains and contact with that
    servo (``stability_report`` on :func:`arm_axis_equivalent`). Adds ``servo_measured``: t63 (s),
    overshoot, the fit's delay_steps, servo_lag (s) and rms (fraction of the step)."""
    from .stability import stability_report

    axis, info = arm_axis_equivalent(sc)
    if axis is None:
        return {"stable": False, "spectral_radius": math.nan, "B_r_min": None, "B_r_max": None, **info}
    rep = stability_report(axis)
    rep["servo_measured"] = info["servo_measured"]
    rep["note"] = info["note"] + rep.get("note", "")
    return rep
