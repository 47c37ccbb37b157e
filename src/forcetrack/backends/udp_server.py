"""The servo-controller end of the UDP link: :class:`UdpServer` runs any
:class:`~forcetrack.backends.base.Backend` (the simulated arm, a stand-in) in real time and serves
it to one :class:`~forcetrack.backends.udp.UdpBackend` client at a time (``forcetrack serve``).

Each period (``backend.Ts`` on the monotonic clock: a sleep in ``select`` that receives packets as
they come, then a short spin to the deadline) the server takes the freshest valid COMMAND received
since the last period, calls ``backend.exchange(target)`` and sends the resulting STATE to the
client. With no client (before the first one, after a BYE, or ``watchdog_periods`` periods without
a valid packet from it) it calls ``backend.exchange(None)``: the robot holds still, and the server
keeps running, waiting for the next client. The packet format and counters: docs/udp.md.
"""

from __future__ import annotations

import math
import select
import threading
import time
from typing import Any, Iterable

from ..errors import ForcetrackError
from ..realtime import GC_SLACK, GcPause, RealTime
from .base import Backend, BackendError, PoseTarget, RobotState
from .udp import (BYE, COMMAND, DEFAULT_WATCHDOG_PERIODS, HELLO, _Allow, _Link, _new_session,
                  _Ring, _udp_socket, encode_bye, encode_state)

__all__ = ["UdpServer"]

_DRAIN = 64  # packets read at most between two looks at the clock


class UdpServer:
    """Serve ``backend`` over UDP, in real time, as a robot's servo controller.

    backend: any object of the Backend protocol (its ``Ts``, s, is the server's period).
    host, port: where to bind (port 0: any free port; see :attr:`address`). Loopback by default.
    allow: hosts (IPv4 addresses, networks such as "127.0.0.0/8", or names) whose packets are
    read; others are dropped as "peer" (None: any host). watchdog_periods: after this many periods
    without a valid packet from the client the server holds the robot and frees itself for a new
    client. max_age: s, commands that took longer than this beyond the fastest recent one are
    dropped as "stale" (default: the watchdog time). spin: s, how long before each deadline the
    sleep ends and a spin on the clock begins (at most Ts / 4). publish_delay: s after each deadline
    at which its state is sent (at most Ts / 2): the period's work (the command applied, the physics
    stepped) is done by then, so the states leave on a fixed schedule whatever that work took (the
    client's periods start on them). restart_per_client: restart the
    backend (``start()``) when a new client opens a session (a simulated robot: every run over the
    link then starts as an in-process run does). realtime: while serving, the serving thread has
    SCHED_FIFO (where the process may), the first CPU to itself where there are two or more (a
    client's loop on the same machine takes the last) and idle CPUs kept from halting
    (``realtime.RealTime``), all put back when serving ends, however it ends; :attr:`realtime_note`
    says what was granted.

    The server prints nothing. ``with UdpServer(arm) as srv: srv.run()`` serves until
    interrupted; :meth:`close` (also on leaving the ``with``) holds and closes the backend.
    """

    def __init__(self, backend: Backend, host: str = "127.0.0.1", port: int = 0,
                 allow: Iterable[str] | None = ("127.0.0.1",),
                 watchdog_periods: int = DEFAULT_WATCHDOG_PERIODS, *, max_age: float | None = None,
                 spin: float = 4e-4, publish_delay: float = 5e-4, restart_per_client: bool = False,
                 realtime: bool = True) -> None:
        Ts = float(backend.Ts)
        if not (math.isfinite(Ts) and Ts > 0):
            raise ForcetrackError(f"udp server: backend.Ts = {backend.Ts!r} s: expected a period > 0")
        if isinstance(watchdog_periods, bool) or not isinstance(watchdog_periods, int) or watchdog_periods < 1:
            raise ForcetrackError(f"udp server watchdog_periods = {watchdog_periods!r}: expected an integer >= 1")
        if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
            raise ForcetrackError(f"udp server port {port!r}: expected an integer 0-65535 (0: any free port)")
        self.backend = backend
        #: a simulated robot restarted (backend.start(): still at its start, its clock at 0) for each
        #: new client, so that every run over the link starts as an in-process run does
        self.restart_per_client = bool(restart_per_client)
        self._await_first = False
        self.Ts = Ts
        self.watchdog_periods = watchdog_periods
        self.spin = min(max(float(spin), 0.0), Ts / 4)
        self.publish_delay = min(max(float(publish_delay), 0.0), Ts / 2)
        self._publish_at = 0.0
        self._allow = _Allow(allow)
        self._sock = _udp_socket(host, port)
        h, p = self._sock.getsockname()[:2]
        #: (host, port) the server is bound to.
        self.address: tuple[str, int] = (h, p)
        self.url = f"udp://{h}:{p}"
        #: This server's session id (u32, random): a client takes states of one session only.
        self.session = _new_session()
        self._link = _Link(("peer", "unexpected", "busy", "closed", "duplicate", "out_of_order", "jump", "stale"),
                           max_age if max_age is not None else watchdog_periods * Ts)
        self._client: tuple[str, int] | None = None
        self._closed_sessions: dict[int, int] = {}
        self._seq = 0
        self._period = 0           # the index of the next period
        self._alive = 0            # the period of the client's last valid packet
        self._pending: PoseTarget | None = None
        self._has_pending = False
        self._target: PoseTarget | None = None
        self._state: RobotState | None = None
        self._late = _Ring()
        self._counts = dict.fromkeys(("periods", "overruns", "periods_skipped", "holds", "commands_applied",
                                      "clients", "watchdog_trips", "byes", "states_sent"), 0)
        self._stop = threading.Event()
        self._idle = threading.Event()
        self._idle.set()
        self._serving = False
        self._closed = False
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self.realtime = bool(realtime)
        self._rt = RealTime(cpu="first") if self.realtime else None
        #: what the real-time aids granted while serving (one line)
        self.realtime_note = "not asked for" if not self.realtime else "not started"
        self._pinned: int | None = None
        self._polling = False

    # -- serving --

    def serve_forever(self, stop_event: threading.Event | None = None) -> None:
        """Serve until ``stop_event`` is set or :meth:`close` is called (from another thread).
        Starts the backend on the first call. Exceptions of the backend propagate (call close())."""
        self._serve(stop_event, None)

    def run(self, duration: float | None = None) -> None:
        """Serve for ``duration`` s of wall time (None: until close() or an interrupt)."""
        self._serve(None, duration)

    def serve_in_thread(self, stop_event: threading.Event | None = None) -> threading.Thread:
        """Start :meth:`serve_forever` in a daemon thread and return it (close() stops it)."""
        t = threading.Thread(target=self.serve_forever, args=(stop_event,), name="forcetrack-udp-server",
                             daemon=True)
        t.start()
        return t

    @property
    def serving(self) -> bool:
        """Whether the serving loop is running (in some thread)."""
        return self._serving

    def _serve(self, stop_event: threading.Event | None, duration: float | None) -> None:
        with self._lock:
            if self._closed:
                raise BackendError(f"{self.url}: the server is closed")
            if self._serving:
                raise BackendError(f"{self.url}: the server is already serving")
            self._serving = True
            self._idle.clear()
            self._thread = threading.current_thread()
        pause = GcPause()
        rt = self._rt
        try:
            if self._state is None:
                self._state = self.backend.start()
            if rt is not None:
                self.realtime_note = rt.start()
                self._pinned, self._polling = rt.cpu, rt.idle_polling
            pause.start()
            Ts, spin, sock = self.Ts, self.spin, self._sock
            stop = self._stop
            now = time.monotonic()
            t_end = math.inf if duration is None else now + duration
            deadline = now + Ts
            while not stop.is_set() and not (stop_event is not None and stop_event.is_set()):
                # collect young garbage if the period has time to spare; then sleep in select
                # until the spin begins, taking packets as they come
                if deadline - spin - time.monotonic() > GC_SLACK:
                    pause.slack()
                while True:
                    remaining = deadline - spin - time.monotonic()
                    if remaining <= 0.0:
                        break
                    try:
                        ready, _, _ = select.select((sock,), (), (), remaining)
                    except (OSError, ValueError):  # the socket closed under us
                        return
                    if ready:
                        self._drain()
                # spin to the deadline, still reading (and read once more: after a stall the
                # deadline may have passed before the spin began)
                while time.monotonic() < deadline:
                    self._drain()
                self._drain()
                late = time.monotonic() - deadline
                self._publish_at = deadline + self.publish_delay
                self._tick()
                self._late.add(late)
                deadline += Ts
                now = time.monotonic()
                if now > deadline:  # overran the next period: skip to the grid ahead
                    missed = int((now - deadline) // Ts) + 1
                    self._counts["overruns"] += 1
                    self._counts["periods_skipped"] += missed
                    self._period += missed
                    deadline += missed * Ts
                if now >= t_end:
                    break
        finally:
            try:
                pause.stop()
            finally:
                if rt is not None:
                    rt.stop()
                with self._lock:
                    self._serving = False
                    self._thread = None
                    self._idle.set()

    def _drain(self) -> None:
        sock, link = self._sock, self._link
        for _ in range(_DRAIN):
            try:
                data, addr = sock.recvfrom(2048)
            except BlockingIOError:
                return
            except OSError:
                link.socket_errors += 1
                return
            self._handle(data, addr)

    def _handle(self, data: bytes, addr: tuple[str, int]) -> None:
        link = self._link
        link.received += 1
        if not self._allow(addr[0]):
            link.drop("peer")
            return
        p = link.parse(data)
        if p is None:
            return
        if p.kind not in (COMMAND, HELLO, BYE):
            link.drop("unexpected")
            return
        opened = link.session is None
        if opened:
            if p.kind == BYE:
                link.drop("unexpected")
                return
            if p.session in self._closed_sessions:
                # a session this server closed (its watchdog, a BYE) does not come back: its client
                # is mid-run, and taking it again would restart the robot under it; the client's
                # own watchdog stops it, and a new session starts afresh
                link.drop("closed")
                return
            link.new_session(p.session)
            link.last_seq = 0
        elif p.session != link.session:
            link.drop("busy")
            return
        if not link.order(p, time.monotonic()):
            if opened:
                link.session = None
            return
        if opened:
            self._counts["clients"] += 1
            if self.restart_per_client:
                self._state = self.backend.start()
                self._await_first = True
            self._target = None
            self._has_pending = False
        self._client = addr
        self._alive = self._period
        if p.kind == COMMAND:
            if self._has_pending:
                link.superseded += 1
            self._pending = p.body  # type: ignore[assignment]
            self._has_pending = True
        elif p.kind == BYE:
            self._counts["byes"] += 1
            self._release()

    def _release(self) -> None:
        """Forget the client: hold from now on, and take a new one."""
        link = self._link
        if link.session is not None:
            self._closed_sessions[link.session] = link.last_seq
            while len(self._closed_sessions) > 64:
                self._closed_sessions.pop(next(iter(self._closed_sessions)))
        link.session = None
        self._client = None
        self._target = None
        self._pending = None
        self._has_pending = False

    def _tick(self) -> None:
        link, c = self._link, self._counts
        if self._await_first:
            if self._has_pending or link.session is None:
                self._await_first = False
            else:  # restarted: the robot waits, still, for its first command; its clock does not run
                c["periods"] += 1
                if self._client is not None:
                    self._publish(self._state, self._client)
                return
        if link.session is not None and self._period - self._alive >= self.watchdog_periods:
            c["watchdog_trips"] += 1
            self._release()
        if self._has_pending:
            self._target = self._pending
            self._has_pending = False
            c["commands_applied"] += 1
        target = self._target if link.session is not None else None
        if target is None:
            c["holds"] += 1
        self._state = self.backend.exchange(target)
        self._period += 1
        c["periods"] += 1
        if self._client is not None:
            self._publish(self._state, self._client)

    def _publish(self, state: RobotState, addr: tuple[str, int]) -> None:
        """Send the state at the period's publish time (at once if that has passed)."""
        at = self._publish_at
        while time.monotonic() < at:
            pass
        self._send_state(state, addr)

    def _send_state(self, state: RobotState, addr: tuple[str, int]) -> None:
        now = time.monotonic()
        self._seq += 1
        data = encode_state(state, session=self.session, seq=self._seq, t_send=now, period=self.Ts,
                            **self._link.echo(now))
        try:
            self._sock.sendto(data, addr)
            self._link.sent += 1
            self._counts["states_sent"] += 1
        except OSError:
            self._link.send_errors += 1

    # -- the end --

    def close(self) -> None:
        """Stop serving (waiting up to 1 s for the serving thread), say BYE to the client, then
        ``backend.hold()`` and ``backend.close()``; safe to call more than once."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            thread = self._thread
        self._stop.set()
        if thread is not None and thread is not threading.current_thread():
            self._idle.wait(1.0)
        try:
            if self._client is not None and self._link.session is not None:
                now = time.monotonic()
                self._seq += 1
                try:
                    self._sock.sendto(encode_bye(session=self.session, seq=self._seq, t_send=now,
                                                 period=self.Ts, **self._link.echo(now)), self._client)
                    self._link.sent += 1
                except OSError:
                    self._link.send_errors += 1
            self._release()
            try:
                self.backend.hold()
            finally:
                self.backend.close()
        finally:
            self._sock.close()

    def stats(self) -> dict[str, Any]:
        """The counters (docs/udp.md): those of the link as for UdpBackend.stats (packets_received
        = accepted + the sum of packets_dropped; latency_p99: s, from sending a state to the first
        command that echoes it), and periods, overruns (periods that ran past the next deadline),
        periods_skipped (to get back on the grid), tick_late_p99 / tick_late_max (s past each
        deadline), holds (periods run with exchange(None)), commands_applied, clients (sessions
        served), watchdog_trips, byes, states_sent, client (the client's (host, port) or None),
        pinned_cpu (the CPU the serving thread had to itself, or None) and idle_polling (whether
        idle CPUs were kept from halting), of the last serving."""
        out = self._link.stats()
        out.update(self._counts)
        out["tick_late_p99"] = self._late.percentile(99.0)
        out["tick_late_max"] = self._late.max()
        out["client"] = self._client
        out["pinned_cpu"] = self._pinned
        out["idle_polling"] = self._polling
        return out

    def __enter__(self) -> "UdpServer":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"UdpServer({self.url!r}, Ts={self.Ts!r}, watchdog_periods={self.watchdog_periods})"
