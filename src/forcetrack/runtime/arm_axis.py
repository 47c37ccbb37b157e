"""The simulated arm seen along the told normal: a 1-D view of the MuJoCo backend and the task
(it reads a scenario, so it lives here, above the backends and the task it joins).

``ArmPlant(sc).step(X_cmd, tau)`` commands X_cmd (m, along the told surface's normal at path time
tau, positive into the part) and observes the tool's position and force along that normal: what
the push test, the servo step test (``experiments.section5``) and the speed benchmark need. Runs go
through the runtime loop (``arm_run.simulate_arm``), which joins the same backend
(``backends.mujoco_arm.MujocoArm``: physics, IK, sensor) and task (``task.polishing``: the told
frame, the targets, the phases).
"""

from __future__ import annotations

from typing import Any

from ..backends.base import BackendError
from ..backends.mujoco_arm import JOINT_SPEED, MujocoArm
from ..errors import ScenarioError
from ..plants.base import Observation
from ..sensing import axial_force
from .build import make_part, make_task, mujoco_config

__all__ = ["ArmPlant", "make_part", "JOINT_SPEED"]


class ArmPlant:
    """The MuJoCo arm of a scenario along the told normal; ``step(X_cmd, tau)`` with tau the path
    time (s). Attributes ``backend``, ``task``, ``model``, ``data``, ``arm``, ``part``, ``path``."""

    def __init__(self, sc: Any, truth: bool = False) -> None:
        self.sc = sc
        self.task = make_task(sc, truth=truth or None)
        self.backend = MujocoArm(mujoco_config(sc, self.task))
        b = self.backend
        self.Ts, self.model, self.data, self.arm, self.part = b.Ts, b.model, b.data, b.arm, b.part
        self.path, self.told = self.task.path, self.task.told

    def reset(self) -> Observation:
        """The tool at rest ``robot.start_gap`` above the told surface at the path's start."""
        try:
            st = self.backend.start()
        except BackendError as exc:
            raise ScenarioError(f"scenario error: workpiece.position = {list(self.sc.workpiece.position)}: "
                                f"the path's start is out of the arm's reach ({exc})") from None
        return self._observe(st, *self.task.frame(0.0))

    @property
    def q_cmd(self) -> Any:
        return self.backend.q_cmd

    def step(self, X_cmd: float, tau: float = 0.0) -> Observation:
        """Command X_cmd (m) along the told normal at path time tau (s); advance one period."""
        p, n = self.task.frame(tau)
        return self._observe(self.backend.exchange(self.task.target(p, n, float(X_cmd))), p, n)

    def _observe(self, st: Any, p: Any, n: Any) -> Observation:
        return Observation(st.t, self.task.along_normal(st.tcp_pos, p, n), axial_force(st.wrench, st.tcp_quat),
                           st.F_true, self.backend.true_surface_offset(p, n))

    def frame(self, tau: float) -> tuple[Any, Any]:
        """(p, n): the told surface point and outward normal at path time tau (``task.frame``)."""
        return self.task.frame(tau)
