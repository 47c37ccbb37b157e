"""The types a run produces and the columns of its trace and log, in one place (both loops use them).

- :class:`Trace`: a run's time series, column -> array;
- :class:`RunResult`: one scenario's outcome (metrics, trace, wall time, and a safety stop if any);
- ``TRACE_COLUMNS`` / ``TRACE_UNITS``: the 1-D axis loop's columns; ``ARM_COLUMNS`` / ``ARM_UNITS``: a
  robot run's (``runtime.loop``), with the wrench and each period's timing.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["Trace", "RunResult", "TRACE_COLUMNS", "TRACE_UNITS", "ARM_COLUMNS", "ARM_UNITS"]

#: Columns of a robot run's log and trace (``runtime.loop``), one row per control period.
ARM_COLUMNS = ("t", "phase", "tau", "X_e", "told_offset", "X_d", "X_t", "X_a", "F_true", "F", "F_ctrl", "dF",
               "F_d", "K_star", "q", "tcp_pos", "tcp_quat", "wrench", "period_start", "compute", "late")
#: Their units.
ARM_UNITS = {"t": "s", "phase": "index into PHASES", "tau": "s", "X_e": "m",
             "told_offset": "m (along the told surface's outward normal)",
             "X_d": "m", "X_t": "m",
             "X_a": "m", "F_true": "N", "F": "N", "F_ctrl": "N", "dF": "N", "F_d": "N", "K_star": "N/m",
             "q": "rad", "tcp_pos": "m", "tcp_quat": "w, x, y, z", "wrench": "N, N m (base frame)",
             "period_start": "s (wall clock since start; 0 on the sim clock)", "compute": "s", "late": "s"}

#: Columns of a trace / run log, one row per period k: t_k (s); X_e, X_e_told, X_d (m) and Xdot_d
#: (m/s) at t_k; X_t (m), the command the law computed at t_k, which the tool reaches at t_{k+1}
#: (plus delay and lag); X_a (m) at t_k; F_true, F, F_ctrl, dF (N) at t_k; K_star (N/m).
TRACE_COLUMNS = ("t", "X_e", "X_e_told", "X_d", "Xdot_d", "X_t", "X_a", "F_true", "F", "F_ctrl",
                 "dF", "K_star")
#: The unit of each trace column (written into an MCAP log's schema metadata).
TRACE_UNITS = {"t": "s", "X_e": "m", "X_e_told": "m", "X_d": "m", "Xdot_d": "m/s", "X_t": "m", "X_a": "m",
               "F_true": "N", "F": "N", "F_ctrl": "N", "dF": "N", "K_star": "N/m"}


@dataclass
class Trace:
    """Time series of a run: column -> array of shape (n_steps,) or (n_steps, batch)."""

    columns: dict[str, np.ndarray]

    def __getattr__(self, name: str) -> np.ndarray:
        try:
            return self.__dict__["columns"][name]
        except KeyError:
            raise AttributeError(name) from None

    def select(self, i: int) -> "Trace":
        """The trace of batch member i."""
        return Trace({k: (v if v.ndim == 1 else v[:, i]) for k, v in self.columns.items()})


@dataclass
class RunResult:
    """One scenario's outcome: metrics (JSON-ready, NaN -> None), optional trace, wall time."""

    scenario: Any
    metrics: dict[str, float | None]
    trace: Trace | None = None
    wall_time: float = 0.0
    safety: dict[str, Any] | None = None
    #: a real-time run: what the scheduler granted, one line (e.g. "SCHED_FIFO priority 80")
    realtime: str | None = None
    #: an arm run with ``workpiece.learn_surface``: the ``sensing.surface_map.SurfaceMap`` it learned
    surface: Any = None
    #: an arm run that estimates the surface (``workpiece.estimate_normal``, ``reference =
    #: 'estimated'``): ``task.polishing.PolishingTask.estimate_summary``
    estimate: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (docs/json.md): ``scenario`` (its name), ``metrics``, ``wall_time`` (s) and
        ``config`` (the whole scenario), with ``forcetrack_version``."""
        from ..documents import version

        out = {"forcetrack_version": version(), "scenario": self.scenario.name, "metrics": self.metrics,
               "wall_time": self.wall_time, "config": self.scenario.to_dict()}
        if self.safety is not None:
            out["safety"] = self.safety
        if self.realtime is not None:
            out["realtime"] = self.realtime
        if self.surface is not None:
            out["surface"] = self.surface.summary()
        if self.estimate is not None:
            out["estimate"] = self.estimate
        return out
