"""A logged run played back as the robot: regression tests of laws on recorded data, and a real
robot's log re-run offline.

:class:`ReplayBackend` reads a run log (MCAP, or CSV as :func:`forcetrack.log.mcap_to_csv` exports
one) written by ``forcetrack run`` or ``simulate_arm(sc, log=...)``, and plays its rows as the
robot's states: :meth:`~ReplayBackend.start` gives row 0; each :meth:`~ReplayBackend.exchange`
records the target it is given and returns the next row. It is **open loop**: the recorded robot
does not react to the new commands; a law run on a replay sees exactly the forces and poses that
were logged, whatever it commands. Run with the recorded scenario, the loop therefore computes
exactly the recorded commands (``X_t``), bit for bit; run with another law or gain, it computes
what that law would have commanded on the same measurements (:func:`compare` tells the
difference), and the force metrics are those of the recorded forces.

The end of the log: the state after the last logged row was never written (a run logs a row, then
exchanges), so the exchange that follows the last row raises :class:`ReplayFinished`
(``base.StreamEnded``): the loop holds the robot, closes the backend and ends the run normally with
every row and metric measured up to there. A cut log (a killed run's MCAP) plays its complete part
the same way. ``runtime.replay`` runs a scenario on a log and compares the commands.

While the replay is played, :meth:`ReplayBackend.true_surface_offset` gives the loop the logged
``X_e`` of the current row, so a replayed trace has the recorded truth column too (NaN where the
log has none: a real robot's).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..errors import ForcetrackError
from .base import BackendError, PoseTarget, RobotState, StreamEnded

__all__ = ["ReplayBackend", "ReplayFinished", "REQUIRED"]

#: What a replay needs of a log: the array columns and their widths (None: any, as q's joints).
REQUIRED: dict[str, int | None] = {"tcp_pos": 3, "tcp_quat": 4, "q": None, "wrench": 6}

class ReplayFinished(StreamEnded):
    """The replayed log has no state left: the replay is over (not a fault of the robot); the
    loop ends the run normally (``base.StreamEnded``)."""


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _read(path: Path) -> dict[str, np.ndarray]:
    from ..log import read_log

    return read_log(path)


def _array_column(data: Mapping[str, np.ndarray], name: str,
                  width: int | None) -> tuple[np.ndarray | None, str | None]:
    """The (n, k) array of ``name``: an MCAP log's array column, or a CSV export's ``name_0``
    ... ``name_{k-1}``. Returns (array, None) or (None, what is missing)."""
    a = data.get(name)
    if a is not None and a.ndim == 2:
        if width is not None and a.shape[1] != width:
            return None, f"{name} ({a.shape[1]} values, not {width})"
        return a, None
    parts = []
    while f"{name}_{len(parts)}" in data:
        parts.append(data[f"{name}_{len(parts)}"])
    if parts and (width is None or len(parts) == width):
        return np.column_stack(parts), None
    if parts:
        return None, f"{name} ({len(parts)} values, not {width})"
    if a is not None:  # one number where an array was logged: a CSV written during the run
        return None, f"{name} (one value{'' if width is None else f', not {width}'})"
    if width is not None and _is_csv(data):
        return None, f"{name} ({name}_0 ... {name}_{width - 1})"
    return None, name


def _is_csv(data: Mapping[str, np.ndarray]) -> bool:
    return all(v.ndim == 1 for v in data.values())


def _period(t: np.ndarray, path: Path) -> float:
    """The median of diff(t), rounded to 1 ns (a log's t is k * Ts give or take an ulp, and the
    loop's phase and path timing add Ts up: the rounding makes it the scenario's Ts exactly)."""
    if len(t) < 2:
        raise ForcetrackError(f"replay error: {path} has one row only: pass Ts to replay it")
    med = float(np.median(np.diff(t)))
    if not (med > 0.0 and math.isfinite(med)):
        raise ForcetrackError(f"replay error: {path}: its times do not increase (median step {med!r} s)")
    return round(med, 9) if med >= 1e-6 else med


def _mcap_complete(path: Path) -> bool | None:
    """Whether an MCAP file ends in its closing magic (False: cut, a killed run); None for CSV."""
    from ..log import MCAP_MAGIC

    with path.open("rb") as fh:
        if fh.read(8) != MCAP_MAGIC:
            return None
        size = fh.seek(0, 2)
        fh.seek(max(size - 8, 0))
        return size >= 16 and fh.read(8) == MCAP_MAGIC


class ReplayBackend:
    """A run log played back as the robot (see the module docstring). ``kind`` = "replay".

    path: an MCAP log, or a CSV with its array columns expanded (``q_0`` ..., as
      :func:`forcetrack.log.mcap_to_csv` and ``forcetrack run`` write it). Needs ``t``, ``tcp_pos``
      (3), ``tcp_quat`` (4), ``q`` and ``wrench`` (6); ``F_true`` and ``X_e`` are NaN if absent.
      A log without them raises a one-line ForcetrackError naming the file and what is missing.
    Ts: the control period, s; default: the median step of the logged t, rounded to 1 ns.

    The whole log is read here (a run of minutes is a few MB), so writing a new log over the same
    path afterwards does not change what is played.
    """

    kind = "replay"

    def __init__(self, path: str | Path, Ts: float | None = None) -> None:
        p = Path(path)
        data = _read(p)
        arrays: dict[str, np.ndarray] = {}
        missing = [] if "t" in data else ["t"]
        for name, width in REQUIRED.items():
            a, why = _array_column(data, name, width)
            if why is not None:
                missing.append(why)
            else:
                arrays[name] = a
        if missing:
            hint = ""
            if any("(one value" in m for m in missing):
                hint = ("; a CSV written during a run keeps one value per array column: replay the "
                        "run's .mcap or its mcap_to_csv export")
            raise ForcetrackError(f"replay error: {p} lacks {', '.join(missing)} (a replay needs the "
                                  f"columns t, tcp_pos, tcp_quat, q and wrench){hint}")
        t = np.asarray(data["t"], dtype=float)
        n = len(t)
        if n == 0:
            raise ForcetrackError(f"replay error: {p} has no complete row to replay")
        nan = np.full(n, math.nan)
        self.path = p
        self.columns: dict[str, np.ndarray] = {k: v for k, v in data.items()}
        self._t = t
        self._pos = np.ascontiguousarray(arrays["tcp_pos"], dtype=float)
        self._quat = np.ascontiguousarray(arrays["tcp_quat"], dtype=float)
        self._q = np.ascontiguousarray(arrays["q"], dtype=float)
        self._wrench = np.ascontiguousarray(arrays["wrench"], dtype=float)
        self._F_true = np.asarray(data.get("F_true", nan), dtype=float)
        self._X_e = np.asarray(data.get("X_e", nan), dtype=float)
        for a in (self._t, self._pos, self._quat, self._q, self._wrench, self._F_true, self._X_e):
            a.flags.writeable = False
        if Ts is None:
            self.Ts = _period(t, p)
        else:
            if not (isinstance(Ts, (int, float)) and math.isfinite(Ts) and Ts > 0):
                raise ForcetrackError(f"replay error: Ts = {Ts!r}: must be a period > 0 s")
            self.Ts = float(Ts)
        self.n_rows = n
        self.log_complete = _mcap_complete(p)
        self._i = -1
        self._targets: list[tuple[float, float, float, float, float, float, float]] = []
        self._holds = 0
        self._closed = False
        self.finished = False

    # -- Backend --------------------------------------------------------------------------------
    def start(self) -> RobotState:
        """Row 0 of the log (and a fresh replay: the recorded targets are cleared)."""
        self._i = 0
        self._targets.clear()
        self._holds = 0
        self._closed = False
        self.finished = False
        return self._state(0)

    def exchange(self, target: PoseTarget | None) -> RobotState:
        """Record ``target`` (None: a hold, recorded as NaN) and return the next logged row; past
        the last row, raise :class:`ReplayFinished` (every time)."""
        if self._i < 0:
            raise BackendError(f"replay error: {self.path}: exchange before start")
        if self._closed:
            raise BackendError(f"replay error: {self.path}: exchange after close")
        if self.finished:
            raise ReplayFinished(self._end_message())
        if target is None:
            self._targets.append((math.nan,) * 7)
        else:
            p, q = target.pos, target.quat
            self._targets.append((float(p[0]), float(p[1]), float(p[2]),
                                  float(q[0]), float(q[1]), float(q[2]), float(q[3])))
        if self._i + 1 >= self.n_rows:
            self.finished = True
            raise ReplayFinished(self._end_message())
        self._i += 1
        return self._state(self._i)

    def hold(self) -> None:
        """Nothing moves in a replay: counted only (``stats()["holds"]``)."""
        self._holds += 1

    def close(self) -> None:
        self._closed = True

    def stats(self) -> dict[str, Any]:
        """``rows`` (in the log), ``rows_played`` (states handed out, start included),
        ``commands`` (targets recorded), ``finished`` (the log's end was reached), ``holds``,
        ``log_complete`` (an MCAP's closing magic: False for a cut file; None for CSV)."""
        return {"rows": self.n_rows, "rows_played": self._i + 1, "commands": len(self._targets),
                "finished": self.finished, "holds": self._holds, "log_complete": self.log_complete}

    # -- for the loop, the CLI and tests -------------------------------------------------------------
    def check_period(self, Ts: float) -> None:
        """Refuse in one line a scenario period ``Ts`` (s) that is not the log's: the law's
        parameters are made for ``run.Ts``, the loop steps by the backend's ``Ts``."""
        if abs(self.Ts - Ts) > 1e-9 * max(Ts, 1e-3):
            raise ForcetrackError(f"replay error: run.Ts = {Ts!r} s but {self.path} was logged every "
                                  f"{self.Ts!r} s: the law would run at the wrong period")

    def true_surface_offset(self, pt: Any = None, n: Any = None) -> float:
        """The logged X_e of the current row (m; NaN if the log has none): the loop's truth column."""
        return float(self._X_e[self._i]) if self._i >= 0 else math.nan

    def commands(self) -> dict[str, np.ndarray]:
        """The targets recorded so far: ``t`` (s, the logged t of the state each answered, so
        target k was computed from row k), ``pos`` (m, 3), ``quat`` (w, x, y, z), NaN for a hold."""
        a = np.array(self._targets, dtype=float).reshape(-1, 7)
        return {"t": self._t[: len(a)].copy(), "pos": a[:, :3], "quat": a[:, 3:]}

    def _state(self, i: int) -> RobotState:
        t = float(self._t[i])
        return RobotState(t, self._pos[i], self._quat[i], self._q[i], self._wrench[i],
                          float(self._F_true[i]), t, i)

    def _end_message(self) -> str:
        cut = "; the file was cut (no MCAP footer)" if self.log_complete is False else ""
        return (f"replay finished: {self.path} has no state after t = {self._t[-1]:.4f} s "
                f"({self.n_rows} rows played{cut})")
