"""From a scenario to what the runtime joins: the backend's own config, the task, the law.

This is the one place that reads a ``Scenario`` for a robot run: backends get their small config
(:class:`~forcetrack.backends.mujoco_arm.MujocoArmConfig`, ...), the task its frame and phase
settings, the loop its :class:`~forcetrack.runtime.loop.ControlSpec`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .. import signal
from ..backends.mujoco_arm import MujocoArm, MujocoArmConfig
from ..errors import ScenarioError
from ..laws import Reference, get_law, law_params
from ..paths import plan
from ..plants.arm_model import ToolSpec
from ..plants.contact import told_penetration
from ..plants.parts import Part, freeform_terms, load_height_map
from ..plants.sensor import Sensor
from ..task.polishing import PolishingTask, TaskTimes
from ..safety.check import loop_verdict, press_capability
from ..safety.faults import FaultConfig, FaultyBackend, saturate_servos
from ..safety.supervisor import SafetyLimits
from .loop import ControlSpec

__all__ = ["make_part", "make_task", "mujoco_config", "servo_model", "control_spec", "safety_limits", "check_before_moving",
           "fault_config", "with_faults"]


def make_part(sc: Any, told: bool = False) -> Part:
    """The workpiece of a scenario (``[workpiece]``), or the surface the controller is told."""
    w = sc.workpiece
    hm = load_height_map(sc.resolve(w.height_map)) if (w.kind == "complex" and w.height_map) else None
    kind = w.kind
    if told and w.reference in ("flat", "estimated"):
        kind, hm = "flat", None
    elif told and w.reference == "map":  # the heights an earlier pass learned (sensing.surface_map)
        kind, hm = "complex", load_height_map(sc.resolve(w.reference_map), "workpiece.reference_map")
    terms = freeform_terms(w.freeform_seed) if (kind == "complex" and w.freeform_seed) else None
    return Part(kind, w.length, w.width, tuple(w.position), w.yaw, w.radius, w.amplitude, hm, terms)


def _uses_truth(sc: Any) -> bool:
    return bool(getattr(get_law(sc.controller.law), "USES_TRUTH", False))


def make_task(sc: Any, part: Part | None = None, truth: bool | None = None) -> PolishingTask:
    """The polishing task of an arm scenario: the told surface (the real part for a law told the
    truth, or where ``truth`` says so), the path, the phases' settings."""
    truth = _uses_truth(sc) if truth is None else truth
    real = part or make_part(sc)
    told = real if truth else make_part(sc, told=True)
    offset = 0.0 if truth else sc.workpiece.reference_offset
    path = plan(sc.path.kind, sc.workpiece.length, sc.workpiece.width, speed=sc.path.speed,
                accel=sc.path.accel, margin=sc.path.margin, step_over=sc.path.step_over)
    times = TaskTimes(start_gap=sc.robot.start_gap, approach_speed=sc.path.approach_speed, dwell=sc.path.dwell,
                      retreat=sc.path.retreat)
    task = PolishingTask(told, offset, path, times)
    w = sc.workpiece
    if (w.estimate_normal or w.reference == "estimated") and not truth:
        from ..sensing.surface import EstimatorSettings, NormalEstimator

        settings = EstimatorSettings(F_min=w.estimate_force_min * sc.controller.F_d,
                                     sigma_max=math.radians(w.estimate_noise_max), baseline=w.estimate_baseline,
                                     tau=w.estimate_tau, rate_max=math.radians(w.estimate_rate_max),
                                     K_e=sc.controller.K_e_nominal, Ts=sc.run.Ts)
        task.use_estimator(NormalEstimator(settings, task.frame(0.0)[1]), 0.5 * sc.tool.pad_diameter)
    if w.reference == "estimated" and not truth:  # no height told: the approach's contact point is the surface
        task.rebase_at_contact(sc.controller.K_e_nominal)
    if w.learn_surface:
        from ..sensing.surface_map import SurfaceMap

        task.learn_surface(SurfaceMap(told, w.map_cell, sc.controller.K_e_nominal, 0.5 * sc.tool.pad_diameter,
                                      w.estimate_force_min * sc.controller.F_d, w.estimate_baseline))
    return task


MATERIAL = {"curved": "aluminium", "complex": "nickel"}


def mujoco_config(sc: Any, task: PolishingTask, part: Part | None = None) -> MujocoArmConfig:
    """The simulated robot of an arm scenario, starting still at the task's start pose."""
    t, e, z, r = sc.tool, sc.environment, sc.sensor, sc.robot
    kind = "ur5e" if r.plant == "ur5e" else "mjcf"
    return MujocoArmConfig(
        Ts=sc.run.Ts, physics_dt=sc.run.physics_dt, arm=kind,
        model_path=sc.resolve(r.model) if kind == "mjcf" else None,
        flange_site=r.flange_site if kind == "mjcf" else "flange",
        tool=ToolSpec(mass=t.mass, pad_radius=0.5 * t.pad_diameter, length=t.length), rpm=t.rpm,
        vibration=(t.vibration_1x, t.vibration_2x), part=part or make_part(sc), contact=e.contact, K_e=e.K_e,
        B_e=e.B_e, exponent=e.exponent, friction=e.friction,
        sensor=Sensor(z.noise_std, z.bias, z.resolution, z.vibration_amplitude, z.vibration_frequency, z.accuracy),
        seed=sc.run.seed, delay_steps=r.delay_steps, ik_damping=r.ik_damping, start=task.start_target(),
        servo=_ur_servo(sc) if servo_model(sc) == "ur" else None)


def servo_model(sc: Any) -> str:
    """The arm's command path: ``robot.servo_model``, with 'auto' as UR's servoJ ('ur') on the
    built-in UR5e and the joint PD ('pd') on an MJCF arm (whose controller is not known)."""
    m = sc.robot.servo_model
    return m if m != "auto" else ("ur" if sc.robot.plant == "ur5e" else "pd")


def _ur_servo(sc: Any) -> Any:
    """UR's servoJ model at the scenario's lookahead_time and servo_gain, ticking each physics step
    (or every 2 ms, UR's rate, where that divides the control period)."""
    from ..backends.ur_servo import ServoConfig
    from ..errors import ForcetrackError

    Ts, dt = sc.run.Ts, sc.run.physics_dt
    h = 0.002 if abs(Ts / 0.002 - round(Ts / 0.002)) < 1e-9 and Ts >= 0.002 else dt
    try:
        return ServoConfig(lookahead_time=sc.robot.lookahead_time, gain=sc.robot.servo_gain, Ts=Ts, internal_dt=h)
    except ForcetrackError as exc:
        raise ScenarioError(f"scenario error: robot: {exc}") from None


def workspace_box(sc: Any, part: Part, margin: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """The box (m, base frame) the TCP targets must stay in: the part's top over its extent, from
    its lowest point less ``margin`` to its highest plus the start gap, the retreats and ``margin``."""
    w = sc.workpiece
    xs, ys = np.linspace(-w.length / 2, w.length / 2, 21), np.linspace(-w.width / 2, w.width / 2, 21)
    pts = np.array([part.to_world(part.point(float(x), float(y))) for x in xs for y in ys])
    up = sc.robot.start_gap + sc.path.retreat + sc.safety.retreat_distance + sc.tool.length
    lo, hi = pts.min(axis=0) - margin, pts.max(axis=0) + margin
    hi[2] += up
    return (tuple(float(v) for v in lo), tuple(float(v) for v in hi))  # type: ignore[return-value]


def safety_limits(sc: Any, task: PolishingTask | None = None, capability: float | None = None,
                  values: dict[str, dict[str, Any]] | None = None) -> SafetyLimits:
    """The supervisor's limits of a scenario (``[safety]``, ``sensor.range``): force_max = the key,
    or force_factor F_d, never above the sensor's range or ``capability`` (N, what the arm can
    press: ``check_before_moving``); the workspace box around the part (arm scenarios).

    ``values``: an axis batch's sections ("controller", "safety", "sensor": key -> value or an
    array over the batch, as ``run._values`` gives them); the limits then hold arrays where a key
    varies (F_d, force_max, ...)."""
    v = values or {}
    s = v.get("safety") or sc.safety.model_dump()
    F_d = (v.get("controller") or {}).get("F_d", sc.controller.F_d)
    rng = (v.get("sensor") or {}).get("range", sc.sensor.range)
    arrays = any(np.ndim(x) for x in (F_d, rng, *s.values()))
    low = np.minimum if arrays else min
    force_max = np.where(np.asarray(s["force_max"]) > 0.0, s["force_max"], np.multiply(s["force_factor"], F_d)) \
        if arrays else (s["force_max"] if s["force_max"] > 0.0 else s["force_factor"] * F_d)
    force_max = low(force_max, np.where(np.asarray(rng) > 0.0, rng, np.inf)) if arrays else \
        (min(force_max, rng) if rng > 0.0 else force_max)
    if capability is not None and math.isfinite(capability):
        force_max = low(force_max, capability)
    box = workspace_box(sc, task.told if task is not None else make_part(sc), s["workspace_margin"]) \
        if sc.robot.plant != "axis" else None
    return SafetyLimits(
        Ts=sc.run.Ts, F_d=F_d, force_max=force_max, clamp_fraction=s["clamp_fraction"], speed_max=s["speed_max"],
        accel_max=s["accel_max"], tcp_speed_max=s["tcp_speed_max"], box=box, contact_lost_max=s["contact_lost_max"],
        contact_level=s["contact_level"], stale_periods=s["stale_periods"], frozen_periods=s["frozen_periods"],
        spike_max=s["spike_max"], spike_periods=s["spike_periods"], overruns_max=s["overruns_max"],
        sensor_range=rng, retreat_speed=s["retreat_speed"], retreat_distance=s["retreat_distance"],
        reapproach_speed=(s["reapproach_speed"] or sc.path.approach_speed) if sc.robot.plant != "axis" else math.inf)


def _tool_axis(task: PolishingTask) -> tuple[float, float, float]:
    _, n = task.frame(0.0)
    return (-n[0], -n[1], -n[2])


#: an arm may sag at most this fraction of the start gap: the settle lifts it, but it must not touch first
#: (it falls through the gap in the first tens of milliseconds, before any command can act)
SAG_FRACTION = 1.0


def check_before_moving(sc: Any, task: PolishingTask, backend: Any) -> dict[str, Any]:
    """Refuse, in one line (ScenarioError, exit 2), a run that must not start: an F_d beyond what
    the arm can press or the sensor can read, and a loop the stability analysis (with the arm's
    servo measured by a step test) calls unstable, unless ``safety.allow_unstable``. Returns the
    check's figures for the run's JSON."""
    F_d = sc.controller.F_d
    out: dict[str, Any] = {}
    cap = None
    if isinstance(backend, MujocoArm):  # measured on a copy at the start pose: the run's arm stays as it is
        copy = MujocoArm(backend.cfg)
        saturate_servos(copy, sc.faults.servo_saturation)  # the arm as it will run
        copy.start()
        cap = press_capability(copy, _tool_axis(task))
    if cap is not None:
        out["press_capability"] = cap[0] if math.isfinite(cap[0]) else None
        if F_d >= cap[0]:
            raise ScenarioError(f"scenario error: controller.F_d = {F_d:g} N: beyond what this arm can press "
                                f"along the tool at the start pose, {cap[0]:.4g} N ({cap[1]})")
    if isinstance(backend, MujocoArm):  # a simulated arm here: its servo can be measured on a copy
        why, rep = loop_verdict(sc)
        if rep.get("touched"):  # not a question of stability: safety.allow_unstable does not run it
            raise ScenarioError(f"scenario error: robot.start_gap = {sc.robot.start_gap:g} m: {rep['note']}")
        out["stable"] = bool(rep.get("stable"))
        out["B_r_min"], out["B_r_max"] = rep.get("B_r_min"), rep.get("B_r_max")
        out["servo_measured"] = rep.get("servo_measured")
        if why is not None and not sc.safety.allow_unstable:
            raise ScenarioError(f"stability check: {why}; set safety.allow_unstable = true to run it anyway "
                                "(the supervisor then stops it)")
        sag = (rep.get("servo_measured") or {}).get("sag")
        gap = sc.robot.start_gap
        if sag is not None and sag > SAG_FRACTION * gap:
            raise ScenarioError(f"scenario error: robot.start_gap = {gap:g} m: the arm sags {1e3 * sag:.3g} mm under "
                                f"the tool (measured), so it would touch the part before the settle can lift it; "
                                f"give robot.start_gap > {sag / SAG_FRACTION:.3g} m")
        out["allowed_unstable"] = why is not None
    return out


def fault_config(sc: Any) -> FaultConfig:
    """The faults of a scenario's ``[faults]`` (all off by default)."""
    return FaultConfig(**sc.faults.model_dump())


def with_faults(sc: Any, backend: Any) -> Any:
    """``backend`` with the scenario's faults: its servos saturated (a simulated arm), and wrapped
    in :class:`~forcetrack.safety.faults.FaultyBackend` where a fault acts on the link or the sensor."""
    fc = fault_config(sc)
    if fc.servo_saturation < 1.0:
        saturate_servos(backend, fc.servo_saturation)
    return FaultyBackend(backend, fc) if fc.on_link else backend


def control_spec(sc: Any) -> ControlSpec:
    """The law, its Params and reference along the normal, the filters, the run's settings."""
    Ts = sc.run.Ts
    c = sc.controller.model_dump()
    law = get_law(c["law"])
    p = law_params(law, c, Ts)
    F_d, K_nom = c["F_d"], c["K_e_nominal"]
    e = sc.environment
    pen = told_penetration(_uses_truth(sc), e.contact, F_d, e.K_e, e.exponent, K_nom)
    filt = signal.force_filters(c["filter_cutoff"], c["notch_q"], sc.tool.rpm / 60.0, Ts)
    return ControlSpec(law, p, Reference(0.0, pen, 0.0, 0.0), filt, F_d, sc.run.duration,
                       sc.run.steady_state_from, sc.run.settling_band, tare=sc.sensor.zero_before_contact)
