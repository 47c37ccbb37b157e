"""The 1-D task of the paper's Sects. 2-4: the law acts from t = 0 along the approach axis.

No settle, approach or retreat: the tool starts ``start_gap`` above the surface and the law itself
closes the gap (as in Figs. 5-14). The frame is the axis itself (positions are absolute, m,
positive into the part); the reference at time t is Fig. 2's, from the surface the controller is
told: X_e = the told surface along the feed, X_d = X_e + the penetration at F_d (F_d / K_e_nominal,
or the true one for a law told the truth), Xdot_d and Xddot_d its rates. The force the law is given
is the axis's reading (the backend's one-component "wrench"). No I/O, no clock, no law.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..laws import Reference
from ..plants.surfaces import Profile
from .polishing import PHASES, TaskTimes

__all__ = ["AxisTask"]


def _scalar(x: Any) -> Any:
    return float(x) if np.ndim(x) == 0 else x


class _NoPath:
    """The axis task's "path": the run itself (the loop ends at ``run.duration``)."""

    duration = math.inf


class AxisTask:
    """Track from t = 0 on the axis, against the told surface (see the module docstring).

    told: the told surface; feed: m/s (a float or an array over the batch); penetration: m, the
    X_d - X_e at F_d (a float or an array).
    """

    first_phase = PHASES.index("track")
    times = TaskTimes()  # the robot task's phases: not used, the axis task has only "track"
    path = _NoPath()
    frame_constant = True

    def __init__(self, told: Profile, feed: Any, penetration: Any) -> None:
        self.told, self.feed, self.penetration = told, feed, penetration
        self._frame = (0.0, 1.0)

    def reference(self, t: float) -> Reference:
        """Fig. 2's reference at time t (s)."""
        X_e, Xdot, Xddot = self.told.along_path(t, self.feed)
        X_e, Xdot, Xddot = _scalar(X_e), _scalar(Xdot), _scalar(Xddot)
        return Reference(X_e, X_e + self.penetration, Xdot, Xddot)

    def frame(self, tau: float) -> tuple[float, float]:
        return self._frame

    @staticmethod
    def sense(st: Any) -> Any:
        """The force reading along the axis (N)."""
        return st.wrench

    @staticmethod
    def along_normal(tcp: Any, p: Any, n: Any) -> Any:
        return tcp

    @staticmethod
    def target(p: Any, n: Any, X: Any) -> Any:
        return X

    def start_command(self, st: Any) -> Any:
        """The law starts from the tool's position at t = 0."""
        return st.tcp_pos

    def planned_duration(self, duration_cap: float) -> float:
        return duration_cap
