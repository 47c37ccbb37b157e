"""The real-time aids (forcetrack/realtime.py: Affinity, IdleLatency, MemLock, RealTime) and the
clocks and UDP server that take them: each says what it got, and every way out puts the thread's
scheduling and CPU affinity back as they were. No timing is asserted (the figures are in
benchmarks/bench_realtime.py); the one network test is on the loopback and bounded."""

from __future__ import annotations

import os
import subprocess
import sys
import threading

import pytest

from forcetrack import realtime
from forcetrack.backends.udp_server import UdpServer
from forcetrack.realtime import Affinity, IdleLatency, MemLock, RealTime
from forcetrack.runtime.clocks import StreamClock, WallClock

linux = pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="Linux scheduling calls")


def _in_thread(fn):
    """Run fn() in a new thread (scheduling and affinity are per thread on Linux) and return its
    result, or raise what it raised."""
    out: dict = {}

    def body():
        try:
            out["v"] = fn()
        except BaseException as exc:  # noqa: BLE001 - re-raised below
            out["e"] = exc

    t = threading.Thread(target=body)
    t.start()
    t.join(30)
    assert not t.is_alive()
    if "e" in out:
        raise out["e"]
    return out["v"]


@linux
def test_affinity_pins_first_or_last_cpu_and_gives_the_set_back():
    def body():
        before = os.sched_getaffinity(0)
        seen = []
        for which in ("first", "last"):
            a = Affinity(which)
            note = a.start()
            if len(before) >= 2:
                want = min(before) if which == "first" else max(before)
                assert note == f"pinned to CPU {want}" and a.cpu == want and os.sched_getaffinity(0) == {want}
            else:
                assert note == "one CPU: not pinned" and a.cpu is None
            seen.append(a.cpu)
            a.stop()
            a.stop()  # twice is fine
            assert os.sched_getaffinity(0) == before and a.cpu is None
        return seen

    first, last = _in_thread(body)
    if len(os.sched_getaffinity(0)) >= 2:
        assert first != last  # the server's CPU and the client's differ
    with pytest.raises(ValueError):
        Affinity("middle")


def test_idle_latency_is_held_while_open_and_let_go():
    il = IdleLatency()
    note = il.start()
    if il.held:
        assert note == "idle CPUs polling (cpu_dma_latency 0)"
        assert il.start() == note  # once only
    else:
        assert note.startswith("cpu_dma_latency not held")
    il.stop()
    il.stop()
    assert not il.held
    bad = IdleLatency()
    bad.PATH = "/nonexistent/cpu_dma_latency"
    assert bad.start().startswith("cpu_dma_latency not held") and not bad.held
    bad.stop()


def test_mem_lock_locks_and_unlocks_in_a_small_process():
    # in a child (locking the whole test process's memory is not this test's business)
    code = ("from forcetrack.realtime import MemLock\n"
            "m = MemLock(); n = m.start(); print(n); assert m.locked == (n == 'memory locked')\n"
            "m.stop(); m.stop(); assert not m.locked\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    line = out.stdout.strip()
    assert line == "memory locked" or "memory not locked" in line
    MemLock().stop()  # never started: nothing to undo


@linux
def test_real_time_says_what_it_got_and_puts_everything_back():
    def body():
        sched, prio = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
        cpus = os.sched_getaffinity(0)
        rt = RealTime(cpu="last")
        note = rt.start()
        parts = note.split("; ")
        assert parts[0].startswith("SCHED_FIFO") and len(parts) == 3
        assert parts[1] == (f"pinned to CPU {max(cpus)}" if len(cpus) >= 2 else "one CPU: not pinned")
        assert rt.cpu == (max(cpus) if len(cpus) >= 2 else None)
        assert rt.idle_polling == (parts[2] == "idle CPUs polling (cpu_dma_latency 0)")
        rt.stop()
        rt.stop()
        assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == (sched, prio)
        assert os.sched_getaffinity(0) == cpus and rt.cpu is None and not rt.idle_polling
        assert RealTime(fifo=False, cpu=None, idle_latency=False).start() == "no real-time aids asked for"

    _in_thread(body)


@linux
def test_real_time_undoes_what_it_had_started_when_an_aid_fails():
    class Boom:
        def start(self):
            raise RuntimeError("boom")

        def stop(self):
            pass

    def body():
        cpus = os.sched_getaffinity(0)
        sched = os.sched_getscheduler(0)
        rt = RealTime(cpu="first", idle_latency=True)
        rt._aids.append(Boom())
        with pytest.raises(RuntimeError):
            rt.start()
        assert os.sched_getaffinity(0) == cpus and os.sched_getscheduler(0) == sched
        assert not rt.idle_polling and rt.cpu is None

    _in_thread(body)


@linux
@pytest.mark.parametrize("cls", [WallClock, StreamClock])
def test_the_clocks_pin_for_the_run_only(cls):
    def body():
        cpus = os.sched_getaffinity(0)
        c = cls(0.002)
        try:
            c.start()
            assert ("pinned to CPU" in c.realtime_note) == (len(cpus) >= 2)
            c.wait()
        finally:
            c.close()
        assert os.sched_getaffinity(0) == cpus
        off = cls(0.002, realtime=False)
        off.start()
        assert os.sched_getaffinity(0) == cpus and "pinned" not in off.realtime_note
        off.close()

    _in_thread(body)


@linux
def test_the_server_pins_its_serving_thread_while_serving_only():
    from test_udp import Kinematic

    srv = UdpServer(Kinematic())
    seen: dict = {}
    tick = srv._tick

    def spy():  # what the serving thread has, from inside the loop
        seen.setdefault("cpus", os.sched_getaffinity(0))
        seen.setdefault("sched", os.sched_getscheduler(0))
        tick()

    srv._tick = spy

    def body():
        cpus, sched = os.sched_getaffinity(0), os.sched_getscheduler(0)
        srv.run(duration=0.05)
        return cpus, sched, os.sched_getaffinity(0), os.sched_getscheduler(0)

    try:
        cpus, sched, cpus_after, sched_after = _in_thread(body)
    finally:
        srv.close()
    assert cpus_after == cpus and sched_after == sched  # put back when serving ended
    st = srv.stats()
    if len(cpus) >= 2:
        assert seen["cpus"] == {min(cpus)} and st["pinned_cpu"] == min(cpus)
        assert srv.realtime_note.split("; ")[1] == f"pinned to CPU {min(cpus)}"
    assert isinstance(st["idle_polling"], bool)
    plain = UdpServer(Kinematic(), realtime=False)
    try:
        _in_thread(lambda: plain.run(duration=0.02))
        assert plain.stats()["pinned_cpu"] is None and plain.realtime_note == "not asked for"
    finally:
        plain.close()


def test_set_fifo_is_still_exported():
    assert callable(realtime.set_fifo) and "RealTime" in realtime.__all__
