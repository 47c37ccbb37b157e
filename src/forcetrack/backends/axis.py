"""The 1-D normal axis of the paper's Sects. 2-4 as a backend (``plants.axis.AxisPlant``), batched.

The robot interface (``base.Backend``) for an axis: the "TCP position" is the tool's position along
the approach axis X_a (m, positive into the part), the "wrench" is the force reading along it (N),
and a command is the position X_t (m) to reach. Every field is an array over the batch (the plant's
shape): one call steps every member. ``true_surface_offset`` gives the true surface X_e (m) for the
trace. In-process and unpaced (the sim clock drives it); :meth:`hold` and :meth:`close` do nothing,
as a simulated axis has nothing to leave still between periods.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..plants.axis import AxisPlant
from ..plants.base import Observation
from .base import RobotState

__all__ = ["AxisBackend"]

_NONE = np.empty(0)


class AxisBackend:
    """An :class:`AxisPlant` behind the robot interface (see the module docstring)."""

    kind = "axis"
    paced = False

    def __init__(self, plant: AxisPlant) -> None:
        self.plant = plant
        self.Ts = plant.Ts
        self._obs: Observation | None = None

    def _state(self, obs: Observation) -> RobotState:
        self._obs = obs
        return RobotState(obs.t, obs.X_a, _NONE, _NONE, obs.F, obs.F_true, obs.t)

    def start(self) -> RobotState:
        return self._state(self.plant.reset())

    def exchange(self, target: Any) -> RobotState:
        """Step the plant one period towards the command X_t (m, an array over the batch)."""
        if target is None:  # hold: the position it has
            target = self.plant.X_a
        return self._state(self.plant.step(target))

    def true_surface_offset(self, p: Any, n: Any) -> Any:
        """The true surface X_e (m) at the current sample (the frame arguments are the loop's)."""
        return self._obs.X_e if self._obs is not None else np.nan

    def hold(self) -> None:
        pass

    def close(self) -> None:
        pass

    def stats(self) -> dict[str, Any]:
        return {}
