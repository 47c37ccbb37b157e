"""The check before moving: what the arm can press, and whether the loop that will run is stable.

- :func:`press_capability`: the largest force (N) a simulated arm can press along the tool axis at
  its start pose, from its actuators' torque limits less the torque gravity already takes
  (tau = J^T F n, joint by joint), and a one-line account of it; None for a robot whose model is
  not here (a remote one: then only the sensor's range bounds F_d).
- :func:`loop_verdict`: the stability analysis of the loop with the arm's servo as measured by a
  step test in free air (``analysis.servo.arm_stability_report``), as a refusal message naming the
  limit, or None where the loop is stable.

Both raise nothing themselves; ``runtime.build`` turns a refusal into a one-line error (exit 2).
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

__all__ = ["press_capability", "loop_verdict", "measured_stability"]


def press_capability(backend: Any, tool_axis: tuple[float, float, float]) -> tuple[float, str] | None:
    """(F_max N, how) for a simulated arm (a backend with ``model``, ``data``, ``arm`` at its start
    pose), None where unknown. Unlimited actuators count as infinite."""
    model, data, arm = (getattr(backend, k, None) for k in ("model", "data", "arm"))
    if model is None or data is None or arm is None:
        return None
    import mujoco

    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    mujoco.mj_forward(model, data)
    mujoco.mj_jacSite(model, data, jacp, jacr, arm.tcp_site)
    dofs = np.asarray(arm.dof_adr)
    lever = np.abs(jacp[:, dofs].T @ np.asarray(tool_axis, float))  # N m per N along the axis
    grav = np.abs(data.qfrc_bias[dofs])
    best, which = math.inf, ""
    for i, a in enumerate(arm.actuator_ids):
        if not model.actuator_forcelimited[a]:
            continue
        tau = float(min(abs(model.actuator_forcerange[a, 0]), abs(model.actuator_forcerange[a, 1])))
        tau *= float(abs(arm.actuator_gear[i])) if np.ndim(arm.actuator_gear) else float(abs(arm.actuator_gear))
        avail = tau - float(grav[i])
        if lever[i] < 1e-9:
            continue
        f = max(avail, 0.0) / float(lever[i])
        if f < best:
            best, which = f, f"joint {i + 1}: {tau:.4g} N m limit, {grav[i]:.3g} N m taken by gravity, " \
                              f"{lever[i]:.3g} m lever along the tool axis"
    if not math.isfinite(best):
        return math.inf, "no actuator torque limits in the model"
    return best, which


_SERVO_CACHE: dict[str, dict[str, Any]] = {}


def measured_stability(sc: Any) -> dict[str, Any]:
    """``arm_stability_report`` of an arm scenario (its servo measured by a step test on a copy of
    the arm in free air), kept per arm and law settings for the process (the step test only
    depends on the arm, the tool, the part's place and the period)."""
    key = json.dumps({k: v for k, v in sc.to_dict().items() if k not in ("name", "safety", "faults")},
                     sort_keys=True, default=str)
    rep = _SERVO_CACHE.get(key)
    if rep is None:
        from ..analysis.servo import arm_stability_report

        rep = arm_stability_report(sc)
        if len(_SERVO_CACHE) > 64:
            _SERVO_CACHE.clear()
        _SERVO_CACHE[key] = rep
    return rep


def loop_verdict(sc: Any) -> tuple[str | None, dict[str, Any]]:
    """(refusal or None, the report): the refusal names the limit the gains break."""
    rep = measured_stability(sc)
    if rep.get("stable"):
        return None, rep
    if rep.get("servo_unmodelled"):
        return rep["note"], rep
    servo = rep.get("servo_measured", {})
    return _refusal(sc, rep, f"for this arm (servo measured: {servo.get('delay_steps', '?')} period(s) of delay "
                             f"+ a {1e3 * servo.get('servo_lag', math.nan):.3g} ms lag)"), rep


def axis_loop_verdict(sc: Any) -> tuple[str | None, dict[str, Any] | None]:
    """(refusal or None, the report or None) of a 1-D axis scenario: the loop's analysis
    (``analysis.stability``) with the axis's own servo model (``robot.servo_lag``,
    ``robot.delay_steps``: the axis is that model, nothing to measure). The report (with the B_r
    limits the refusal names) is computed only for an unstable loop; a stable one costs one
    analysis (about 30 ms)."""
    from ..analysis.stability import loop_analysis, stability_report

    if loop_analysis(sc, search=False).stable:
        return None, None
    rep = stability_report(sc)
    if rep.get("stable"):  # (the search's verdict is the same analysis: kept for safety)
        return None, rep
    r = sc.robot
    return _refusal(sc, rep, f"for this axis (servo: {r.delay_steps} period(s) of delay + a "
                             f"{1e3 * r.servo_lag:.3g} ms lag)"), rep


def _refusal(sc: Any, rep: dict[str, Any], where: str) -> str:
    """The one line of an unstable loop's refusal: the B_r limit broken, else the spectral radius."""
    c, e = sc.controller, sc.environment
    lo, hi = rep.get("B_r_min"), rep.get("B_r_max")
    where = f"{where} and K_e = {e.K_e:g} N/m"
    if lo is not None and math.isfinite(lo) and c.B_r < lo:
        why = f"controller.B_r = {c.B_r:g} N s/m is below the smallest stable {lo:.3g} N s/m {where}"
    elif hi is not None and math.isfinite(hi) and c.B_r > hi:
        why = f"controller.B_r = {c.B_r:g} N s/m is above the largest stable {hi:.3g} N s/m {where}"
    else:
        why = (f"the loop of controller.law = {c.law!r} is unstable {where} (spectral radius "
               f"{rep.get('spectral_radius', math.nan):.4f})")
    return why
