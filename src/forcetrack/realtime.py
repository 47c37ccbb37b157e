"""Operating-system aids for real-time loops (the wall clock, the stream-paced client, the UDP
server): SCHED_FIFO where the process may have it, and Python's garbage collector kept out of the
periods.

A full cyclic collection over a long run's objects takes milliseconds: several 2 ms periods. A
real-time loop therefore holds automatic collection off (:class:`GcPause`) and collects the young
generations itself in the slack of a period (a fraction of a millisecond, only when at least
``GC_SLACK`` is left before the deadline), so a run of any length keeps its memory bounded; the
full collection waits for the end.
"""

from __future__ import annotations

import gc
import os

__all__ = ["set_fifo", "Fifo", "GcPause", "GC_SLACK"]

#: a young collection needs this much slack before the deadline (s)
GC_SLACK = 1e-3


class GcPause:
    """The cyclic garbage collector held off for a real-time loop: :meth:`start` collects once,
    freezes what exists (never scanned again) and disables automatic collections; :meth:`slack`
    collects the youngest generation every ``young_every`` calls and the middle one every
    ``middle_every`` (call it only when a period has time to spare); :meth:`stop` puts things back
    as they were. Safe to stop more than once."""

    def __init__(self, young_every: int = 50, middle_every: int = 500) -> None:
        self.young_every, self.middle_every = young_every, middle_every
        self._was_enabled: bool | None = None
        self._n = 0

    def start(self) -> None:
        if self._was_enabled is not None:
            return
        self._was_enabled = gc.isenabled()
        gc.collect()
        gc.freeze()
        gc.disable()
        self._n = 0

    def slack(self) -> None:
        self._n += 1
        if self._n % self.middle_every == 0:
            gc.collect(1)
        elif self._n % self.young_every == 0:
            gc.collect(0)

    def stop(self) -> None:
        if self._was_enabled is None:
            return
        gc.unfreeze()
        if self._was_enabled:
            gc.enable()
        self._was_enabled = None


def set_fifo() -> str:
    """Ask for SCHED_FIFO (priority 80); say what was granted."""
    if not hasattr(os, "sched_setscheduler"):
        return "SCHED_FIFO not available on this platform: ordinary scheduling"
    try:  # children (a server, a viewer) do not inherit it
        os.sched_setscheduler(0, os.SCHED_FIFO | getattr(os, "SCHED_RESET_ON_FORK", 0), os.sched_param(80))
        return "SCHED_FIFO priority 80"
    except (PermissionError, OSError) as exc:
        return f"SCHED_FIFO refused ({exc.strerror or exc}): ordinary scheduling"


class Fifo:
    """SCHED_FIFO for the length of a real-time loop: :meth:`start` asks for it and returns what was
    granted (one line); :meth:`stop` puts the process's scheduling back as it was. Safe to stop
    more than once."""

    def __init__(self) -> None:
        self._prev: tuple[int, int] | None = None

    def start(self) -> str:
        if hasattr(os, "sched_getscheduler") and self._prev is None:
            try:
                self._prev = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
            except OSError:
                self._prev = None
        return set_fifo()

    def stop(self) -> None:
        prev, self._prev = self._prev, None
        if prev is None:
            return
        try:
            os.sched_setscheduler(0, prev[0], os.sched_param(prev[1]))
        except (PermissionError, OSError):
            pass
