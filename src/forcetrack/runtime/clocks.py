"""Clocks of the runtime loop: when each control period starts.

``SimClock``: as fast as possible and deterministic (simulated time only; what ``simulate`` uses).
``WallClock``: each period of Ts held against a monotonic clock: sleep until shortly before the
deadline, then a short spin to it (never a pure spin); for the run, SCHED_FIFO where the process
may have it (Linux, root or CAP_SYS_NICE), the loop's thread pinned to the last CPU where there are
two or more (a ``forcetrack serve`` on the same machine pins itself to the first), and idle CPUs
kept from halting (``/dev/cpu_dma_latency``), all put back at the end (``realtime.RealTime``);
:attr:`WallClock.realtime_note` says what was granted. Both record, per period, its start, the
compute time of the work and its lateness.

On the wall and stream clocks Python's cyclic garbage collector does not run on its own
(``realtime.GcPause``): the young generations are collected in the slack of a period instead.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ..realtime import GC_SLACK, GcPause, RealTime, set_fifo

__all__ = ["SimClock", "WallClock", "StreamClock", "PeriodStats", "period_metrics", "set_fifo"]

#: the wall clock wakes this long before a deadline and spins the rest (s): on this project's
#: 2-core VM a sleep overshoots by up to ~0.3 ms, and a 0.15 ms spin gave a period jitter p99 of
#: 0.36 ms, 0.4 ms gives 0.04-0.07 ms (benchmarks/bench_realtime.py)
SPIN = 400e-6
class SimClock:
    """No waiting: period k starts at k Ts of simulated time."""

    kind = "sim"
    realtime_note = "sim clock: as fast as possible"

    def __init__(self, Ts: float) -> None:
        self.Ts = float(Ts)

    def start(self) -> None:
        pass

    def wait(self) -> tuple[float, float, float]:
        """(start of the period, compute time of the last one, lateness): zeros on the sim clock."""
        return 0.0, 0.0, 0.0

    def close(self) -> None:
        pass


class WallClock:
    """Periods of Ts on ``time.perf_counter`` (monotonic). :meth:`wait` returns when the next period
    starts; a period whose work ended after its deadline is an overrun (the next one then starts
    at once, and the schedule is kept: deadlines stay k Ts from the start)."""

    kind = "wall"

    def __init__(self, Ts: float, realtime: bool = True, spin: float = SPIN, *, cpu: str | None = "last",
                 idle_latency: bool = True, lock_memory: bool = False) -> None:
        self.Ts, self.spin = float(Ts), float(spin)
        self.realtime = bool(realtime)
        #: what the scheduler granted (one line), once started
        self.realtime_note = "SCHED_FIFO not asked for" if not realtime else "not started"
        self._t0 = 0.0
        self._k = 0
        self._last_start = 0.0
        self.gc = GcPause()
        #: the real-time aids of the run (``cpu``: "last", "first" or None, not pinned)
        self._rt = RealTime(cpu=cpu, idle_latency=idle_latency, lock_memory=lock_memory)

    def start(self) -> None:
        """Start the schedule (if ``realtime``: SCHED_FIFO, a CPU, idle CPUs polling, as asked; the
        collector held off) until :meth:`close`, which puts all back."""
        if self.realtime:
            self.realtime_note = self._rt.start()
        self.gc.start()
        self._t0 = time.perf_counter()
        self._last_start = self._t0
        self._k = 0

    def now(self) -> float:
        return time.perf_counter() - self._t0

    def wait(self) -> tuple[float, float, float]:
        """Wait for the next deadline; return (its start in s since start(), the compute time of the
        period that ended, s; lateness of this start past its deadline, s, >= 0)."""
        done = time.perf_counter()
        compute = done - self._last_start
        self._k += 1
        deadline = self._t0 + self._k * self.Ts
        gap = deadline - done - self.spin
        if gap > GC_SLACK:
            self.gc.slack()
            gap = deadline - time.perf_counter() - self.spin
        if gap > 0.0:
            time.sleep(gap)
        while time.perf_counter() < deadline:
            pass
        now = time.perf_counter()
        self._last_start = now
        return now - self._t0, compute, max(now - deadline, 0.0)

    def close(self) -> None:
        try:
            self.gc.stop()
        finally:
            self._rt.stop()


class PeriodStats:
    """Per-period timing, kept as the run goes: start (s), compute (s), lateness (s)."""

    def __init__(self) -> None:
        self.start: list[float] = []
        self.compute: list[float] = []
        self.late: list[float] = []

    def add(self, start: float, compute: float, late: float) -> None:
        self.start.append(start)
        self.compute.append(compute)
        self.late.append(late)


def period_metrics(st: PeriodStats, Ts: float) -> dict[str, Any]:
    """``period_jitter_p99`` (s): the 99th percentile of |period - Ts|; ``overruns``: periods whose
    work ended after their deadline (compute > Ts, or started late by more than a period);
    ``overrun_fraction``; None where there is no wall clock data."""
    if len(st.start) < 3 or not any(st.start):
        return {}
    starts = np.asarray(st.start)
    jitter = np.abs(np.diff(starts) - Ts)
    compute = np.asarray(st.compute[1:])
    over = int(np.count_nonzero(compute > Ts))
    return {"period_jitter_p99": float(np.percentile(jitter, 99)), "overruns": over,
            "overrun_fraction": over / max(len(compute), 1),
            "compute_p99": float(np.percentile(compute, 99))}


class StreamClock(WallClock):
    """For backends that pace themselves (a remote robot streams its state each period): never
    waits. A period starts when the robot's state arrives (:meth:`timed` wraps the backend to see
    that); its compute time runs from there to the command (:meth:`wait`); its lateness is the
    arrival's lag behind the Ts schedule of the first arrival."""

    kind = "stream"

    def __init__(self, Ts: float, realtime: bool = True, **aids: Any) -> None:
        super().__init__(Ts, realtime=realtime, **aids)
        self._arrived: float | None = None

    def start(self) -> None:
        super().start()
        self.realtime_note = "paced by the robot's state stream; " + self.realtime_note

    def timed(self, backend: Any) -> Any:
        """``backend`` with its state arrivals recorded by this clock (all else passed through)."""
        return _Timed(backend, self)

    def wait(self) -> tuple[float, float, float]:
        now = time.perf_counter()
        arrived = self._arrived if self._arrived is not None else now
        if arrived + self.Ts - now > GC_SLACK:  # the next state is that far away at least
            self.gc.slack()
        self._k += 1
        return (arrived - self._t0, now - arrived,
                max(arrived - (self._t0 + self._k * self.Ts), 0.0))


class _Timed:
    """A backend whose ``start`` / ``exchange`` returns are time-stamped for a StreamClock."""

    def __init__(self, inner: Any, clock: StreamClock) -> None:
        self._inner, self._clock = inner, clock

    def start(self) -> Any:
        st = self._inner.start()
        self._clock._arrived = time.perf_counter()
        return st

    def exchange(self, target: Any) -> Any:
        st = self._inner.exchange(target)
        self._clock._arrived = time.perf_counter()
        return st

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)
