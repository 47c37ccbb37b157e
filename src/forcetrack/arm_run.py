"""An arm scenario run: the scenario turned into a backend, a task and a law (``runtime.build``),
joined by the one runtime loop (``runtime.loop``).

The task sequences the run as a robot program would (``task.polishing``): settle (0.2 s, the sensor
tared over its last 0.1 s with ``sensor.zero_before_contact``), a guarded approach along the normal
at ``path.approach_speed`` until the force the law is given reaches 0.3 F_d (the law then starts
from that position and speed), a dwell of ``path.dwell`` s, the path, a retreat of ``path.retreat``.

The law's reference along the normal is the told surface: X_e = 0, X_d = F_d / K_e_nominal, with
zero velocity and acceleration (the path already follows the told surface's shape). Metrics use the
true contact force over the ``track`` phase (the steady-state window; from ``run.steady_state_from``
on if set); ``run.duration`` caps the simulated time. The robot is the MuJoCo arm in-process
(``backend=None``), or any :class:`~forcetrack.backends.base.Backend` given (the UDP link to
``forcetrack serve``, a UR through ur_rtde), on the sim clock or the wall clock.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .backends.mujoco_arm import MujocoArm
from .errors import SafetyStop, ScenarioError
from .io.results import ARM_COLUMNS, ARM_UNITS, RunResult, Trace
from .log import META_RESULT
from .backends.base import BackendError
from .runtime.build import (check_before_moving, control_spec, make_task, mujoco_config, safety_limits,
                            with_faults)
from .runtime.clocks import SimClock, StreamClock, WallClock
from .runtime.loop import run_task
from .task.polishing import PHASES

__all__ = ["simulate_arm", "make_backend", "arm_scene", "ARM_COLUMNS", "ARM_UNITS", "PHASES"]


def make_backend(sc: Any, task: Any = None) -> MujocoArm:
    """The simulated arm of an arm scenario (``robot.plant`` = "ur5e" or "mjcf")."""
    task = task or make_task(sc)
    return MujocoArm(mujoco_config(sc, task))


def simulate_arm(sc: Any, *, trace: bool = False, log: str | Path | None = None,
                 progress: Callable[[float], None] | None = None, backend: Any = None,
                 render: str | Path | None = None, view: bool = False, clock: str = "sim",
                 live: Any = None) -> RunResult:
    """Run one arm scenario; returns a ``RunResult`` whose metrics add ``real_time_factor``
    (simulated / wall time; the wall time itself, s, is ``RunResult.wall_time``) and, on the wall
    clock or a remote backend, ``period_jitter_p99`` (s), ``overruns`` (and ``packets_lost``,
    ``latency_p99`` in s on remote backends). ``backend``: the robot (default: the MuJoCo arm
    in-process); ``clock``: "sim" (as fast as possible) or "wall" (real time). ``render``: a PNG of
    the scene half way along the path; ``view``: MuJoCo's viewer, where a display exists; ``live``:
    a started :class:`~forcetrack.view.live.LiveView` that serves the run while it goes (given the
    scenario here for its 3D view if it has none). A safety
    stop raises :class:`SafetyStop` whose ``partial`` is the RunResult up to the stop (its log
    complete)."""
    task = make_task(sc)
    ctl = control_spec(sc)
    if backend is None:
        try:
            backend = MujocoArm(mujoco_config(sc, task))
        except BackendError as exc:
            raise ScenarioError(f"scenario error: workpiece.position = {list(sc.workpiece.position)}: "
                                f"the path's start is out of the arm's reach ({exc})") from None
    check = check_before_moving(sc, task, backend)  # refuses in one line (exit 2) before anything moves
    ctl = replace(ctl, safety=safety_limits(sc, task, check.get("press_capability")))
    robot = backend  # before the wrappers: the 3D view takes an in-process arm's own model
    backend = with_faults(sc, backend)  # [faults], for tests of the supervisor (off by default)
    if getattr(backend, "paced", False):
        clk: Any = StreamClock(backend.Ts)
        backend = clk.timed(backend)
    elif clock == "wall":
        clk = WallClock(backend.Ts)
    else:
        clk = SimClock(backend.Ts)
    hooks = _Hooks(backend, task, render, view)
    writer = None
    if log is not None:
        from .log import open_log

        meta: dict[str, Any] = {"scenario": sc.to_dict()}
        options: dict[str, Any] = {}
        if Path(log).suffix.lower() == ".mcap":  # the 3D view (Foxglove's well-known messages)
            scene, why = arm_scene(sc, task, robot)
            if scene is not None:
                scene.static_scene(0.0)  # the part's mesh (~10 ms) built here, not on the writer's thread
                options["extra"] = scene
            else:
                meta["view"] = why
        writer = open_log(log, ARM_COLUMNS, units=ARM_UNITS, metadata=meta, **options)
    sinks = [s for s in (writer, live) if s is not None]
    if live is not None and not live.scene_note:  # the publisher builds the arm from the scenario
        live.set_scenario(sc)
    try:
        try:
            out = run_task(backend, task, ctl, clock=clk, sinks=sinks, keep_rows=trace,
                           progress=progress, on_period=hooks if hooks.active else None)
            stop = None
        except SafetyStop as exc:
            out, stop = exc.partial, exc
        if writer is not None and hasattr(writer, "add_metadata"):  # what the report shows
            writer.add_metadata(META_RESULT, {"metrics": out.metrics, "safety": {**out.safety, "check": check},
                                              "wall_time": out.wall_time})
    finally:
        if writer is not None:
            writer.close()
        hooks.close()
    res = RunResult(sc, out.metrics, _trace(out.rows), out.wall_time,
                    realtime=clk.realtime_note if not isinstance(clk, SimClock) else None)
    res.safety = {**out.safety, "check": check}
    res.surface = task.surface_map
    res.estimate = task.estimate_summary()
    if stop is not None:
        res.safety.setdefault("t", out.t_end)
        raise SafetyStop(str(stop), partial=res)
    return res


def arm_scene(sc: Any, task: Any, backend: Any = None) -> tuple[Any, str | None]:
    """(the run's :class:`~forcetrack.view.scene.ArmScene`, None), or (None, why not): from the
    in-process arm's own model, else from the arm and part the scenario names (a robot's run)."""
    from .view.scene import ArmScene

    try:
        if isinstance(backend, MujocoArm):
            return ArmScene.for_backend(backend, task), None
        return ArmScene.for_scenario(sc, task), None
    except (BackendError, ScenarioError, OSError, ValueError) as exc:
        return None, f"no 3D view: {exc}"


def _trace(rows: list[dict[str, Any]] | None) -> Trace | None:
    if rows is None:
        return None
    return Trace({col: np.array([r[col] for r in rows], dtype=float) for col in ARM_COLUMNS})


class _Hooks:
    """The viewer and the half-way picture, called after each exchange (in-process MuJoCo only)."""

    def __init__(self, backend: Any, task: Any, render: str | Path | None, view: bool) -> None:
        self.viewer = self.renderer = None
        self.render, self.half = render, 0.5 * task.path.duration
        if view and hasattr(backend, "model"):
            from .render import open_viewer

            self.viewer = open_viewer(backend.model, backend.data)
        if render is not None:
            if not hasattr(backend, "model"):
                raise ScenarioError("--render draws the simulated arm: it needs the in-process MuJoCo backend")
            from .render import OffscreenRenderer

            self.renderer = OffscreenRenderer(backend.model)

    @property
    def active(self) -> bool:
        return self.viewer is not None or self.renderer is not None

    def __call__(self, backend: Any, tau: float) -> None:
        if self.viewer is not None:
            self.viewer.sync()
        if self.renderer is not None and tau >= self.half:
            pos = backend.data.site_xpos[backend.arm.tcp_site]
            self.renderer.save(backend.data, self.render, lookat=[pos[0] / 2, pos[1] / 2, pos[2] / 2 + 0.1])
            self.renderer.close()
            self.renderer = None

    def close(self) -> None:
        if self.viewer is not None:
            self.viewer.close()
        if self.renderer is not None:
            self.renderer.close()
