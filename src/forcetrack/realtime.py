"""Operating-system aids for real-time loops (the wall clock, the stream-paced client, the UDP
server): SCHED_FIFO where the process may have it, a CPU of its own, idle CPUs kept from halting,
memory locked, and Python's garbage collector kept out of the periods. :class:`RealTime` takes the
first four for the length of a loop and puts each back on every exit path.

A full cyclic collection over a long run's objects takes milliseconds: several 2 ms periods. A
real-time loop therefore holds automatic collection off (:class:`GcPause`) and collects the young
generations itself in the slack of a period (a fraction of a millisecond, only when at least
``GC_SLACK`` is left before the deadline), so a run of any length keeps its memory bounded; the
full collection waits for the end.
"""

from __future__ import annotations

import ctypes
import gc
import os
import struct

__all__ = ["set_fifo", "Fifo", "GcPause", "GC_SLACK", "Affinity", "IdleLatency", "MemLock", "RealTime"]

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


class Affinity:
    """The calling thread on one CPU for the length of a real-time loop: the lowest of the CPUs it
    may use (``which="first"``: the UDP server, the servo controller) or the highest
    (``which="last"``: the loop, the link's client), so that the two ends of a link on one machine
    never queue behind each other's spin. Only where at least two CPUs are allowed; :meth:`stop`
    gives the thread back the set it had. Safe to stop more than once."""

    def __init__(self, which: str = "last") -> None:
        if which not in ("first", "last"):
            raise ValueError(f"Affinity which = {which!r}: 'first' or 'last'")
        self.which = which
        #: the CPU pinned to (None: not pinned)
        self.cpu: int | None = None
        self._prev: set[int] | None = None

    def start(self) -> str:
        if self._prev is not None:
            return f"pinned to CPU {self.cpu}"
        if not (hasattr(os, "sched_getaffinity") and hasattr(os, "sched_setaffinity")):
            return "CPU affinity not available: not pinned"
        try:
            allowed = set(os.sched_getaffinity(0))
        except OSError as exc:
            return f"CPU affinity unknown ({exc.strerror or exc}): not pinned"
        if len(allowed) < 2:
            return "one CPU: not pinned"
        cpu = min(allowed) if self.which == "first" else max(allowed)
        try:
            os.sched_setaffinity(0, {cpu})
        except OSError as exc:
            return f"pinning refused ({exc.strerror or exc}): not pinned"
        self._prev, self.cpu = allowed, cpu
        return f"pinned to CPU {cpu}"

    def stop(self) -> None:
        prev, self._prev, self.cpu = self._prev, None, None
        if prev is None:
            return
        try:
            os.sched_setaffinity(0, prev)
        except OSError:
            pass


class IdleLatency:
    """Idle CPUs kept from halting for the length of a real-time loop: a 0 us request on Linux's
    ``/dev/cpu_dma_latency`` (PM QoS), held while the file is open. A halted CPU of a virtual
    machine (this project's VM idles with ``cpuidle-haltpoll`` and no guest polling) is woken by
    the host, which takes up to hundreds of microseconds: a state that arrives, or a deadline that
    comes, waits for that; a polling idle CPU runs the woken thread at once. The request applies
    to the whole machine and ends when :meth:`stop` closes the file, or when the process ends,
    however it ends (the kernel drops it). Safe to stop more than once."""

    PATH = "/dev/cpu_dma_latency"

    def __init__(self) -> None:
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def start(self) -> str:
        if self._fd is not None:
            return "idle CPUs polling (cpu_dma_latency 0)"
        try:
            fd = os.open(self.PATH, os.O_WRONLY | getattr(os, "O_CLOEXEC", 0))
        except OSError as exc:
            return f"cpu_dma_latency not held ({exc.strerror or exc})"
        try:
            os.write(fd, struct.pack("i", 0))
        except OSError as exc:
            os.close(fd)
            return f"cpu_dma_latency not held ({exc.strerror or exc})"
        self._fd = fd
        return "idle CPUs polling (cpu_dma_latency 0)"

    def stop(self) -> None:
        fd, self._fd = self._fd, None
        if fd is not None:
            try:
                os.close(fd)
            except OSError:
                pass


_MCL_CURRENT, _MCL_FUTURE = 1, 2  # Linux


class MemLock:
    """The process's memory locked in RAM (``mlockall(MCL_CURRENT | MCL_FUTURE)`` through ctypes)
    for the length of a real-time loop, best effort: no page of the loop is paged out and faulted
    back in a period. :meth:`stop` unlocks it (``munlockall``) if this locked it. Safe to stop more
    than once."""

    def __init__(self) -> None:
        self._locked = False

    @property
    def locked(self) -> bool:
        return self._locked

    def start(self) -> str:
        if self._locked:
            return "memory locked"
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            mlockall = libc.mlockall
        except (OSError, AttributeError):
            return "mlockall not available: memory not locked"
        if mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
            return f"mlockall refused ({os.strerror(ctypes.get_errno())}): memory not locked"
        self._locked = True
        return "memory locked"

    def stop(self) -> None:
        if not self._locked:
            return
        self._locked = False
        try:
            ctypes.CDLL(None, use_errno=True).munlockall()
        except (OSError, AttributeError):  # pragma: no cover - it was there to lock
            pass


class RealTime:
    """The aids of a real-time loop, for its length: SCHED_FIFO (:class:`Fifo`), a CPU of its own
    (:class:`Affinity`, ``cpu`` "first" or "last"; None: not pinned), idle CPUs kept from halting
    (:class:`IdleLatency`) and memory locked (:class:`MemLock`), each as asked. :meth:`start`
    returns one line saying what was granted (SCHED_FIFO first); :meth:`stop` undoes each, in the
    reverse order, whatever happened (a refusal, a failure half way). Safe to stop more than once.
    Scheduling and affinity are the calling thread's (Linux): start and stop it on the loop's."""

    def __init__(self, *, fifo: bool = True, cpu: str | None = "last", idle_latency: bool = True,
                 lock_memory: bool = False) -> None:
        self._aids: list = []
        if fifo:
            self._aids.append(Fifo())
        if cpu is not None:
            self._aids.append(Affinity(cpu))
        if idle_latency:
            self._aids.append(IdleLatency())
        if lock_memory:
            self._aids.append(MemLock())
        self._started: list = []

    @property
    def cpu(self) -> int | None:
        """The CPU the thread is pinned to (None: not pinned)."""
        return next((a.cpu for a in self._started if isinstance(a, Affinity)), None)

    @property
    def idle_polling(self) -> bool:
        """Whether idle CPUs are kept from halting (the latency request is held)."""
        return any(isinstance(a, IdleLatency) and a.held for a in self._started)

    @property
    def memory_locked(self) -> bool:
        return any(isinstance(a, MemLock) and a.locked for a in self._started)

    def start(self) -> str:
        notes = []
        try:
            for aid in self._aids:
                if aid in self._started:
                    continue
                self._started.append(aid)
                notes.append(aid.start())
        except BaseException:
            self.stop()
            raise
        return "; ".join(notes) if notes else "no real-time aids asked for"

    def stop(self) -> None:
        while self._started:
            aid = self._started.pop()
            try:
                aid.stop()
            except Exception:  # noqa: BLE001 - the others must still be put back
                pass
