"""The live view: a run's channels served while it goes, with ``foxglove-sdk``'s WebSocket server,
from a process of its own (as the paper's GUI is fed through shared memory, Sect. 5).

:class:`LiveView` is a sink of the runtime loop (``append(row)``, as the run log is). On the loop's
thread ``append`` reads the clock and, at most ``rate`` times a second, writes the row's numbers
into a block of shared memory (a seqlock: a counter made odd, the numbers, the counter made even;
about 10 µs then, well under a µs otherwise). A publisher process reads the latest row from it
``rate`` times a second, builds the messages (``view.scene``: forward kinematics and the Foxglove
messages, ~0.3 ms of Python) and hands them to the server, which encodes and sends them from its
own threads. So the loop never waits: not for a client (a slow client loses old messages, the SDK's
``message_backlog_size``), and not for Python's GIL, which the publisher's work would otherwise
take from the loop's thread (measured: ``benchmarks/bench_realtime.py --live``).

Channels, as in the run log (``view.scene``): ``/forcetrack/state`` (JSON, the log's columns),
``/forcetrack/tf`` (``foxglove.FrameTransforms``), ``/forcetrack/scene`` (``foxglove.SceneUpdate``,
republished every :data:`SCENE_REPEAT` s so a client that joins late gets it) and
``/forcetrack/force``. Live messages carry the wall clock (their log time and the messages' stamps)
so that Foxglove's live plots and 3D panel run in real time; the state's ``t`` is the run's time.
Connect Foxglove to ``ws://127.0.0.1:PORT`` (Open connection -> Foxglove WebSocket), with the
layout ``forcetrack layout`` writes.
"""

from __future__ import annotations

import math
import os
import pickle
import select
import struct
import subprocess
import sys
import time
from multiprocessing import shared_memory
from typing import Any, Mapping, Sequence

import numpy as np

from ..errors import ForcetrackError
from .scene import TOPIC_FORCE, TOPIC_SCENE, TOPIC_STATE, TOPIC_TF, force_of

__all__ = ["LiveView", "DEFAULT_PORT", "LIVE_RATE", "SCENE_REPEAT", "ROW_CAPACITY"]

#: Foxglove's default WebSocket port
DEFAULT_PORT = 8765
#: Hz (wall clock) at which the latest row is published
LIVE_RATE = 50.0
#: s between two publications of the static scene
SCENE_REPEAT = 1.0
#: the most numbers a row may have (the arm's: 34)
ROW_CAPACITY = 256
#: s the publisher process may take to start and bind (it imports forcetrack and MuJoCo)
START_TIMEOUT = 60.0


class LiveView:
    """Serve a run live (see the module docstring). ``columns``/``units``: the state's fields;
    ``port`` 0 picks a free one (:attr:`port` tells which). Bind errors (the port taken, a bad host)
    are one-line :class:`ForcetrackError` from :meth:`start`. ``start()`` before the run,
    :meth:`set_scenario` for the 3D view, ``close()`` after (or use it as a context manager)."""

    def __init__(self, columns: Sequence[str], units: Mapping[str, str] | None = None, *,
                 host: str = "127.0.0.1", port: int = DEFAULT_PORT, rate: float = LIVE_RATE,
                 name: str = "forcetrack") -> None:
        if not rate > 0:
            raise ForcetrackError(f"live rate = {rate}: must be > 0 Hz")
        self.columns, self.units = list(columns), dict(units or {})
        self.host, self.requested_port = host, int(port)
        self.period = 1.0 / float(rate)
        self.rate = float(rate)
        self.name = name
        self.port: int | None = None
        #: rows the publisher published (known after close)
        self.published = 0
        #: the 3D view's state: "" (none asked), "pending" (asked; known after close), "on", or why
        #: not (one line)
        self.scene_note = ""
        #: called with the view at the run's first row (the CLI says where it serves then, so that
        #: a run refused before it starts says nothing of a server)
        self.on_first_row: Any = None
        self._due = 0.0
        self._layout: list[tuple[str, int, int]] | None = None  # column, offset, width
        self._shm: shared_memory.SharedMemory | None = None
        self._buf: np.ndarray | None = None
        self._conn: Any = None
        self._proc: Any = None

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def start(self) -> "LiveView":
        """Start the publisher process and its server; returns when it listens."""
        self._shm = shared_memory.SharedMemory(create=True, size=8 * (ROW_CAPACITY + 1))
        self._buf = np.ndarray((ROW_CAPACITY + 1,), dtype=np.float64, buffer=self._shm.buf)
        self._buf[:] = 0.0
        # a process started as a command (not multiprocessing's spawn, which would run the user's
        # main script again in it), talking over its stdin and stdout
        args = (self._shm.name, self.columns, self.units, self.host, self.requested_port, self.rate, self.name)
        self._proc = subprocess.Popen([sys.executable, "-m", "forcetrack.view.live"], stdin=subprocess.PIPE,
                                      stdout=subprocess.PIPE, close_fds=True)
        self._conn = Conn(self._proc.stdout.fileno(), self._proc.stdin.fileno())
        self._conn.send(("start", args))
        reply = self._reply(START_TIMEOUT)
        if reply[0] != "listening":
            self.close()
            raise ForcetrackError(f"--live {self.requested_port}: cannot serve on {self.host}:"
                                  f"{self.requested_port} ({reply[1]}); give another port (0: any free one)")
        self.port = int(reply[1])
        return self

    def set_scenario(self, sc: Any) -> None:
        """Add the 3D view of an arm scenario: the publisher builds the arm's model and the part the
        scenario names (a fraction of a second, while the run starts: this does not wait) and poses
        it from each row's joints. After :meth:`close`, :attr:`scene_note` says whether it could."""
        if self._conn is None:
            raise ForcetrackError("live view: start() it first")
        self._conn.send(("scene", sc))
        self.scene_note = "pending"

    # -- the loop's thread --------------------------------------------------------------------
    def append(self, row: Mapping[str, Any]) -> None:
        """Offer one row: written to the shared block if a publication is due, else dropped."""
        now = time.monotonic()
        if now < self._due:
            return
        self._due = now + self.period
        buf = self._buf
        if buf is None:
            return
        if self._layout is None:
            self._layout = self._make_layout(row)
            self._conn.send(("layout", self._layout))
            if self.on_first_row is not None:  # (once, in the settle phase)
                self.on_first_row(self)
        buf[0] += 1.0  # odd: being written
        for c, i, n in self._layout:
            if n == 1:
                buf[i] = row[c]
            else:
                buf[i:i + n] = row[c]
        buf[0] += 1.0  # even: a complete row

    def _make_layout(self, row: Mapping[str, Any]) -> list[tuple[str, int, int]]:
        layout, i = [], 1
        for c in self.columns:
            if c not in row:
                continue
            n = int(np.size(row[c]))
            layout.append((c, i, n))
            i += n
        if i > ROW_CAPACITY + 1:
            raise ForcetrackError(f"live view: a row of {i - 1} numbers; at most {ROW_CAPACITY}")
        return layout

    def close(self) -> None:
        """Stop the publisher and its server (idempotent); :attr:`published` is then known."""
        conn, self._conn = self._conn, None
        if conn is not None:
            try:
                conn.send(("close", None))
                while conn.poll(10.0):
                    msg = conn.recv()
                    if msg[0] == "scene":
                        self.scene_note = "on"
                    elif msg[0] == "no scene":
                        self.scene_note = str(msg[1])
                    elif msg[0] == "closed":
                        self.published = int(msg[1])
                        break
            except (OSError, EOFError):
                pass
        if self._proc is not None:
            try:
                self._proc.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait(timeout=5.0)
            for f in (self._proc.stdin, self._proc.stdout):
                f.close()
            self._proc = None
        self._buf = None
        if self._shm is not None:
            self._shm.close()
            self._shm.unlink()
            self._shm = None

    def __enter__(self) -> "LiveView":
        return self.start() if self._conn is None else self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def _reply(self, timeout: float) -> tuple[str, Any]:
        if not self._conn.poll(timeout):
            return ("error", f"the publisher process did not answer in {timeout:g} s")
        try:
            return self._conn.recv()
        except EOFError:
            return ("error", "the publisher process ended")


# -- the publisher process ------------------------------------------------------------------------

class Conn:
    """Pickled messages over a pair of pipe descriptors (a 4-byte length, then the pickle), with
    ``poll`` by select: the two ends of the live view (the run's process and the publisher)."""

    def __init__(self, rfd: int, wfd: int) -> None:
        self.rfd, self.wfd = rfd, wfd

    def send(self, obj: Any) -> None:
        data = pickle.dumps(obj)
        view = memoryview(struct.pack("<I", len(data)) + data)
        while view:
            view = view[os.write(self.wfd, view):]

    def poll(self, timeout: float) -> bool:
        return bool(select.select([self.rfd], [], [], max(timeout, 0.0))[0])

    def _read(self, n: int) -> bytes:
        out = b""
        while len(out) < n:
            chunk = os.read(self.rfd, n - len(out))
            if not chunk:
                raise EOFError("the other end closed")
            out += chunk
        return out

    def recv(self) -> Any:
        (n,) = struct.unpack("<I", self._read(4))
        return pickle.loads(self._read(n))


def _main() -> None:
    """The publisher process (``python -m forcetrack.view.live``): its orders on stdin, its
    replies on stdout."""
    conn = Conn(sys.stdin.fileno(), os.dup(sys.stdout.fileno()))
    sys.stdout = sys.stderr  # nothing else may write into the replies
    try:  # off the CPU a real-time loop pins itself to (the highest: realtime.Affinity "last")
        allowed = os.sched_getaffinity(0)
        if len(allowed) > 1:
            os.sched_setaffinity(0, allowed - {max(allowed)})
    except (AttributeError, OSError):
        pass
    kind, args = conn.recv()
    if kind == "start":
        _publisher(conn, *args)


def _publisher(conn: Conn, shm_name: str, columns: list[str], units: dict[str, str], host: str, port: int,
               rate: float, name: str) -> None:
    """The publisher process: the server, the channels, and every 1/rate s the latest row."""
    import foxglove
    from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel

    from ..log import state_schema

    shm = shared_memory.SharedMemory(name=shm_name)
    try:  # the run's process owns the block: this one must not unlink it when it exits (Python < 3.13)
        from multiprocessing import resource_tracker

        resource_tracker.unregister(shm._name, "shared_memory")  # type: ignore[attr-defined]
    except (ImportError, AttributeError, KeyError):
        pass
    try:
        buf = np.ndarray((ROW_CAPACITY + 1,), dtype=np.float64, buffer=shm.buf)
        ctx = foxglove.Context()
        # every channel before the server: one created while a client connects can be advertised
        # to it before the server knows its subscription (seen: "subscribe to unknown channel")
        state = foxglove.Channel(TOPIC_STATE, schema=state_schema(columns, None, units), message_encoding="json",
                                 context=ctx)
        tf = FrameTransformsChannel(TOPIC_TF, context=ctx)
        scene_ch = SceneUpdateChannel(TOPIC_SCENE, context=ctx)
        force = SceneUpdateChannel(TOPIC_FORCE, context=ctx)
        try:
            server = foxglove.start_server(name=name, host=host, port=port, context=ctx)
        except Exception as exc:  # noqa: BLE001 - the SDK's bind error, as one line
            conn.send(("error", str(exc).splitlines()[0] if str(exc) else type(exc).__name__))
            return
        conn.send(("listening", int(server.port)))
        scene = None
        layout: list[tuple[str, int, int]] | None = None
        published, seen, next_scene = 0, -1.0, 0.0
        period = 1.0 / rate
        due = time.monotonic()
        try:
            while True:
                due = max(due + period, time.monotonic() - period)  # on a fixed beat, never a burst
                if conn.poll(max(due - time.monotonic(), 0.0)):
                    kind, value = conn.recv()
                    if kind == "close":
                        break
                    if kind == "layout":
                        layout = value
                    elif kind == "scene":
                        try:
                            from .scene import ArmScene

                            scene = ArmScene.for_scenario(value)
                            scene.static_scene(time.time())
                            conn.send(("scene", None))
                        except Exception as exc:  # noqa: BLE001 - the 3D view is optional
                            conn.send(("no scene", f"no 3D view: {str(exc).splitlines()[0] if str(exc) else exc!r}"))
                    continue  # (a message came: the next row at the next period)
                now = time.time()
                if scene is not None and time.monotonic() >= next_scene:
                    scene_ch.log(scene.static_scene(now), log_time=time.time_ns())
                    next_scene = time.monotonic() + SCENE_REPEAT
                if layout is None:
                    continue
                row = _read_row(buf, layout)
                if row is None or row[0] == seen:
                    continue
                seen, values = row
                ns = time.time_ns()
                state.log({c: _json_value(v) for c, v in values.items()}, log_time=ns)
                if scene is not None and "q" in values:
                    moved = scene.move_told(values.get("told_offset", math.nan), now)
                    if moved is not None:  # the told surface moved (the contact's rebase)
                        scene_ch.log(moved, log_time=ns)
                    tf.log(scene.transforms(now, values["q"]), log_time=ns)
                    F_d = float(values.get("F_d", math.nan))
                    force.log(scene.force_arrow(now, force_of(values), F_d), log_time=ns)
                published += 1
        except (EOFError, OSError):  # the run's process is gone
            pass
        finally:
            server.stop()
        try:
            conn.send(("closed", published))
        except OSError:
            pass
    finally:
        shm.close()


def _read_row(buf: np.ndarray, layout: list[tuple[str, int, int]]) -> tuple[float, dict[str, Any]] | None:
    """The latest complete row of the seqlock (its counter, column -> value), None while the loop
    writes it (tried a few times)."""
    for _ in range(5):
        s1 = float(buf[0])
        if s1 == 0.0:  # nothing written yet
            return None
        if s1 % 2.0:  # odd: being written
            time.sleep(20e-6)
            continue
        vals = buf.copy()
        if float(buf[0]) != s1:
            continue
        return s1, {c: (float(vals[i]) if n == 1 else vals[i:i + n].copy()) for c, i, n in layout}
    return None


def _json_value(v: Any) -> Any:
    """A JSON value: NaN and +-inf as null (JSON has neither)."""
    if isinstance(v, np.ndarray):
        return [x if math.isfinite(x) else None for x in v.tolist()]
    x = float(v)
    return x if math.isfinite(x) else None


if __name__ == "__main__":
    _main()
