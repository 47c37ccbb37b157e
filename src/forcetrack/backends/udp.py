"""The UDP link to ``forcetrack serve``: the packet format, the receivers' checks and counters, and
:class:`UdpBackend`, the client side (a robot behind a socket, implementing
:class:`~forcetrack.backends.base.Backend`).

The paper's system: a PC computes the command and exchanges it with the UR's servo controller over
UDP every 2 ms. Here the servo controller is :class:`~forcetrack.backends.udp_server.UdpServer`
(any backend, run in real time); this module is the PC's end. The reference (byte tables,
counters, watchdogs) is docs/udp.md.

Packets (version :data:`VERSION`, all little-endian, fixed layouts, no padding)::

    header   60 B  magic b"FTRK" | version u16 | kind u16 | session u32 | seq u64 |
                   t_send f64 | period f64 | echo_seq u64 | echo_t f64 | echo_dwell f64
    payload        STATE 177 B, COMMAND 57 B, HELLO and BYE none
    crc32     4 B  zlib.crc32 of every byte before it

Times are seconds of the *sender's* monotonic clock (``t_send``, ``period``) or of the peer's
clock echoed back (``echo_t``): the receiver never compares clocks across machines except through
differences it can measure (round trips, the spread of transit delays).
"""

from __future__ import annotations

import ipaddress
import math
import re
import secrets
import select
import socket
import struct
import time
import zlib
from typing import Any, Iterable, NamedTuple

import numpy as np

from ..errors import ForcetrackError
from .base import NAN, BackendError, CommunicationLost, PoseTarget, RobotState

__all__ = [
    "MAGIC", "VERSION", "STATE", "COMMAND", "HELLO", "BYE", "KIND_NAMES", "MAX_JOINTS",
    "HEADER_SIZE", "PACKET_SIZES", "MALFORMED", "PacketError", "Packet",
    "encode", "encode_state", "encode_command", "encode_hello", "encode_bye", "decode",
    "LINK_DROPS", "MAX_SEQ_JUMP", "QUAT_TOLERANCE", "parse_udp_url", "UdpBackend",
    "DEFAULT_WATCHDOG_PERIODS",
]

MAGIC = b"FTRK"
#: The packet format's version: a receiver drops every other version (reason "version").
VERSION = 1
STATE, COMMAND, HELLO, BYE = 1, 2, 3, 4
KIND_NAMES = {STATE: "STATE", COMMAND: "COMMAND", HELLO: "HELLO", BYE: "BYE"}
#: Joint positions a STATE carries at most (the unused slots are sent as 0 and ignored).
MAX_JOINTS = 7
#: Periods without a valid packet before either end gives up on the other (10 x 2 ms = 20 ms).
DEFAULT_WATCHDOG_PERIODS = 10
#: How far (in seq) a packet may jump ahead of the last accepted one before it is refused: a
#: guard against a corrupted or forged seq that would otherwise shut out the real sender.
MAX_SEQ_JUMP = 1 << 20
#: How close to 1 a COMMAND's quaternion norm must be.
QUAT_TOLERANCE = 1e-6

_HEADER = struct.Struct("<4sHHIQddQdd")
_STATE = struct.Struct("<dB7d3d4d6dd")   # t, n_joints, q[7], tcp_pos, tcp_quat, wrench, F_true
_COMMAND = struct.Struct("<3d4dB")       # pos, quat, hold
_CRC = struct.Struct("<I")
_U16 = struct.Struct("<H")

HEADER_SIZE = _HEADER.size               # 60
#: The total size of each kind of packet, bytes (header + payload + CRC).
PACKET_SIZES = {STATE: HEADER_SIZE + _STATE.size + 4,      # 241
                COMMAND: HEADER_SIZE + _COMMAND.size + 4,  # 121
                HELLO: HEADER_SIZE + 4,                    # 64
                BYE: HEADER_SIZE + 4}                      # 64
_MIN_SIZE = HEADER_SIZE + 4
_MAX_U32 = (1 << 32) - 1
_MAX_U64 = (1 << 64) - 1

#: Why :func:`decode` refuses bytes, in the order it checks.
MALFORMED = ("short", "magic", "version", "kind", "length", "crc", "nan", "range")
#: Why a receiver drops a well-formed packet (besides :data:`MALFORMED`): "peer" (a host not in
#: the allow-list), "unexpected" (a kind this end does not take), "session" (client: a state from
#: another server session), "busy" (server: another client while one is served), "closed"
#: (server: a packet of a session it closed, by its watchdog or a BYE: never taken again), "duplicate"
#: (the seq of the last accepted packet), "out_of_order" (an older seq), "jump" (a seq more than
#: MAX_SEQ_JUMP ahead), "stale" (older than the receiver's max_age).
LINK_DROPS = ("peer", "unexpected", "session", "busy", "closed", "duplicate", "out_of_order", "jump", "stale")


class PacketError(BackendError):
    """Bytes that are not a valid packet, or values that cannot be sent as one. ``reason`` is one
    of :data:`MALFORMED`; the message is one line."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(f"udp packet refused ({reason}): {message}")
        self.reason = reason


class Packet(NamedTuple):
    """One decoded packet.

    kind: STATE, COMMAND, HELLO or BYE. session: the sender's session id (u32, random per start).
    seq: the sender's sequence number (u64, from 1, one more each packet; a client keeps counting
    across its sessions). t_send: the sender's
    monotonic clock when sent, s. period: the sender's control period, s. echo_seq: the seq of the
    last packet the sender accepted from its peer (0: none); echo_t: that packet's t_send (the
    peer's clock, s; NaN: none); echo_dwell: how long the sender held it before sending this one,
    s (NaN: none). body: a :class:`RobotState` (STATE; its ``t_sent`` and ``seq`` are t_send and
    seq), a :class:`PoseTarget` (COMMAND) or None (a hold COMMAND, HELLO, BYE).
    """

    kind: int
    session: int
    seq: int
    t_send: float
    period: float
    echo_seq: int = 0
    echo_t: float = NAN
    echo_dwell: float = NAN
    body: RobotState | PoseTarget | None = None


# --- encode ---------------------------------------------------------------------------------------


def _floats(name: str, v: Any, n: int, *, finite: bool = True) -> tuple[float, ...]:
    try:
        a = np.asarray(v, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise PacketError("length", f"{name} = {v!r}: expected {n} numbers") from None
    if a.size != n:
        raise PacketError("length", f"{name} has {a.size} values; expected {n}")
    if finite and not np.isfinite(a).all():
        raise PacketError("nan", f"{name} = {a.tolist()}: every value must be finite")
    return tuple(a.tolist())


def _header(kind: int, session: int, seq: int, t_send: float, period: float, echo_seq: int,
            echo_t: float, echo_dwell: float) -> bytes:
    if not (0 <= session <= _MAX_U32 and 0 <= seq <= _MAX_U64 and 0 <= echo_seq <= _MAX_U64):
        raise PacketError("range", f"session {session}, seq {seq}, echo_seq {echo_seq}: "
                                   "must fit u32, u64, u64")
    if not (math.isfinite(t_send) and math.isfinite(period)):
        raise PacketError("nan", f"t_send = {t_send!r} s, period = {period!r} s: must be finite")
    if math.isinf(echo_t) or math.isinf(echo_dwell):
        raise PacketError("nan", f"echo_t = {echo_t!r}, echo_dwell = {echo_dwell!r}: finite or NaN")
    if period <= 0.0:
        raise PacketError("range", f"period = {period!r} s: must be > 0")
    return _HEADER.pack(MAGIC, VERSION, kind, session, seq, float(t_send), float(period), echo_seq,
                        float(echo_t), float(echo_dwell))


def _seal(body: bytes) -> bytes:
    return body + _CRC.pack(zlib.crc32(body))


def encode_state(state: RobotState, *, session: int, seq: int, t_send: float, period: float,
                 echo_seq: int = 0, echo_t: float = NAN, echo_dwell: float = NAN) -> bytes:
    """A STATE packet: ``state`` (t in s, tcp_pos m, tcp_quat w x y z, q rad (at most
    MAX_JOINTS), wrench N and N m, F_true N or NaN) and the header fields of :class:`Packet`.
    ``state.t_sent`` and ``state.seq`` are ignored (``t_send`` and ``seq`` are sent)."""
    q = np.asarray(state.q, dtype=float).reshape(-1)
    if q.size > MAX_JOINTS:
        raise PacketError("range", f"state has {q.size} joints; a packet carries at most {MAX_JOINTS}")
    qv = _floats("q", q, q.size) + (0.0,) * (MAX_JOINTS - q.size)
    t = float(state.t)
    F_true = float(state.F_true)
    if not math.isfinite(t) or math.isinf(F_true):
        raise PacketError("nan", f"t = {t!r} s must be finite, F_true = {F_true!r} N finite or NaN")
    head = _header(STATE, session, seq, t_send, period, echo_seq, echo_t, echo_dwell)
    return _seal(head + _STATE.pack(t, q.size, *qv, *_floats("tcp_pos", state.tcp_pos, 3),
                                    *_floats("tcp_quat", state.tcp_quat, 4),
                                    *_floats("wrench", state.wrench, 6), F_true))


def encode_command(target: PoseTarget | None, *, session: int, seq: int, t_send: float,
                   period: float, echo_seq: int = 0, echo_t: float = NAN,
                   echo_dwell: float = NAN) -> bytes:
    """A COMMAND packet: ``target`` (pos m, unit quat w x y z, base frame) or None (hold: keep the
    robot still where it is; the pose is sent as NaN and ignored)."""
    if target is None:
        pose: tuple[float, ...] = (NAN,) * 7
        hold = 1
    else:
        pos = _floats("target pos", target.pos, 3)
        quat = _floats("target quat", target.quat, 4)
        norm = math.sqrt(sum(v * v for v in quat))
        if abs(norm - 1.0) > QUAT_TOLERANCE:
            raise PacketError("range", f"target quat = {list(quat)} has norm {norm:.9g}; a unit "
                                       "quaternion (w, x, y, z) is required")
        pose, hold = pos + quat, 0
    head = _header(COMMAND, session, seq, t_send, period, echo_seq, echo_t, echo_dwell)
    return _seal(head + _COMMAND.pack(*pose, hold))


def encode_hello(*, session: int, seq: int, t_send: float, period: float, echo_seq: int = 0,
                 echo_t: float = NAN, echo_dwell: float = NAN) -> bytes:
    """A HELLO packet (no payload): a client asking to be served; the server answers with STATEs."""
    return _seal(_header(HELLO, session, seq, t_send, period, echo_seq, echo_t, echo_dwell))


def encode_bye(*, session: int, seq: int, t_send: float, period: float, echo_seq: int = 0,
               echo_t: float = NAN, echo_dwell: float = NAN) -> bytes:
    """A BYE packet (no payload): the sender is leaving (the server holds the robot)."""
    return _seal(_header(BYE, session, seq, t_send, period, echo_seq, echo_t, echo_dwell))


def encode(p: Packet) -> bytes:
    """The bytes of packet ``p`` (the inverse of :func:`decode`)."""
    kw = dict(session=p.session, seq=p.seq, t_send=p.t_send, period=p.period, echo_seq=p.echo_seq,
              echo_t=p.echo_t, echo_dwell=p.echo_dwell)
    if p.kind == STATE:
        if not isinstance(p.body, RobotState):
            raise PacketError("kind", f"a STATE packet carries a RobotState, not {type(p.body).__name__}")
        return encode_state(p.body, **kw)
    if p.kind == COMMAND:
        return encode_command(p.body, **kw)  # type: ignore[arg-type]
    if p.kind == HELLO:
        return encode_hello(**kw)
    if p.kind == BYE:
        return encode_bye(**kw)
    raise PacketError("kind", f"kind {p.kind!r}: expected one of {sorted(KIND_NAMES)}")


# --- decode ---------------------------------------------------------------------------------------


def _finite_all(vals: Iterable[float]) -> bool:
    return all(math.isfinite(v) for v in vals)


def decode(data: bytes | bytearray | memoryview) -> Packet:
    """The packet in ``data``; raises :class:`PacketError` (and nothing else, for any bytes) with
    the first of :data:`MALFORMED` that applies: short (fewer than 64 bytes), magic, version,
    kind, length (not the kind's size), crc, nan (a non-finite value where a number is
    required), range (a joint count above MAX_JOINTS, period <= 0, a hold flag not 0 or 1, a
    COMMAND quaternion that is not unit)."""
    n = len(data)
    if n < _MIN_SIZE:
        raise PacketError("short", f"{n} bytes; a packet has at least {_MIN_SIZE}")
    if data[:4] != MAGIC:
        raise PacketError("magic", f"starts {bytes(data[:4])!r}, not {MAGIC!r}")
    (version,) = _U16.unpack_from(data, 4)
    if version != VERSION:
        raise PacketError("version", f"version {version}; this end speaks {VERSION}")
    (kind,) = _U16.unpack_from(data, 6)
    size = PACKET_SIZES.get(kind)
    if size is None:
        raise PacketError("kind", f"kind {kind}; known: {sorted(KIND_NAMES)}")
    if n != size:
        raise PacketError("length", f"{KIND_NAMES[kind]} of {n} bytes; it has {size}")
    (crc,) = _CRC.unpack_from(data, n - 4)
    if zlib.crc32(memoryview(data)[: n - 4]) != crc:
        raise PacketError("crc", f"{KIND_NAMES[kind]}: CRC32 mismatch")
    _, _, _, session, seq, t_send, period, echo_seq, echo_t, echo_dwell = _HEADER.unpack_from(data, 0)
    if not (math.isfinite(t_send) and math.isfinite(period)) or math.isinf(echo_t) or math.isinf(echo_dwell):
        raise PacketError("nan", f"{KIND_NAMES[kind]} header: a non-finite time")
    if period <= 0.0:
        raise PacketError("range", f"period = {period!r} s; must be > 0")
    body: RobotState | PoseTarget | None = None
    if kind == STATE:
        v = _STATE.unpack_from(data, HEADER_SIZE)
        nq = v[1]
        if nq > MAX_JOINTS:
            raise PacketError("range", f"STATE with {nq} joints; at most {MAX_JOINTS}")
        q = v[2:2 + nq]
        rest = v[9:22]  # tcp_pos, tcp_quat, wrench
        F_true = v[22]
        if not (math.isfinite(v[0]) and _finite_all(q) and _finite_all(rest)) or math.isinf(F_true):
            raise PacketError("nan", "STATE: a non-finite value")
        body = RobotState(v[0], np.array(rest[0:3]), np.array(rest[3:7]), np.array(q, dtype=float),
                          np.array(rest[7:13]), F_true, t_send, seq)
    elif kind == COMMAND:
        v = _COMMAND.unpack_from(data, HEADER_SIZE)
        hold = v[7]
        if hold not in (0, 1):
            raise PacketError("range", f"COMMAND hold flag {hold}; must be 0 or 1")
        if hold == 0:
            if not _finite_all(v[:7]):
                raise PacketError("nan", "COMMAND: a non-finite pose")
            norm = math.sqrt(v[3] * v[3] + v[4] * v[4] + v[5] * v[5] + v[6] * v[6])
            if abs(norm - 1.0) > QUAT_TOLERANCE:
                raise PacketError("range", f"COMMAND quaternion norm {norm:.9g}; must be 1")
            body = PoseTarget(np.array(v[0:3]), np.array(v[3:7]))
    return Packet(kind, session, seq, t_send, period, echo_seq, echo_t, echo_dwell, body)


# --- URLs and addresses ---------------------------------------------------------------------------

_URL = re.compile(r"udp://(?P<host>[A-Za-z0-9.\-]+):(?P<port>[0-9]{1,5})")


def parse_udp_url(url: str) -> tuple[str, int]:
    """``"udp://HOST:PORT"`` -> (HOST, PORT); HOST an IPv4 address or a host name, PORT 1-65535.
    Raises ForcetrackError (one line naming the value) for anything else."""
    m = _URL.fullmatch(url.strip()) if isinstance(url, str) else None
    if m is None or not 1 <= int(m["port"]) <= 65535:
        raise ForcetrackError(f"robot URL {url!r}: expected udp://HOST:PORT with HOST an IPv4 "
                              "address or host name and PORT 1-65535 (e.g. udp://127.0.0.1:30010)")
    return m["host"], int(m["port"])


def _resolve(host: str) -> str:
    try:
        return socket.gethostbyname(host)
    except (OSError, UnicodeError):
        raise BackendError(f"udp host {host!r}: cannot be resolved to an IPv4 address") from None


class _Allow:
    """An allow-list of hosts: IPv4 addresses or networks ("127.0.0.1", "10.0.0.0/24"); None: any."""

    def __init__(self, allow: Iterable[str] | None) -> None:
        if isinstance(allow, str):
            allow = (allow,)
        self.spec = None if allow is None else tuple(allow)
        nets = []
        for a in self.spec or ():
            try:
                nets.append(ipaddress.ip_network(_resolve(a) if not _looks_ip(a) else a, strict=False))
            except ValueError:
                raise ForcetrackError(f"allow entry {a!r}: expected an IPv4 address, network "
                                      "(e.g. 127.0.0.0/8) or host name") from None
        self._nets = nets
        self._cache: dict[str, bool] = {}

    def __call__(self, host: str) -> bool:
        ok = self._cache.get(host)
        if ok is None:
            if self.spec is None:
                ok = True
            else:
                try:
                    ip = ipaddress.ip_address(host)
                    ok = any(ip in net for net in self._nets)
                except ValueError:
                    ok = False
            if len(self._cache) > 4096:
                self._cache.clear()
            self._cache[host] = ok
        return ok


def _looks_ip(a: str) -> bool:
    return bool(re.fullmatch(r"[0-9./]+", a))


# --- the receiving side: sequence, staleness, counters --------------------------------------------


class _Transit:
    """How late a packet is: its transit delay (receiver's clock minus the sender's t_send, which
    includes the unknown clock offset) minus the smallest one seen in the last 1-2 windows. Only
    differences of the sender's clock are used, so the offset cancels; the window follows drift."""

    __slots__ = ("window", "_cur", "_prev", "_start")

    def __init__(self, window: float = 1.0) -> None:
        self.window = window
        self.reset()

    def reset(self) -> None:
        self._cur = math.inf
        self._prev = math.inf
        self._start = -math.inf

    def age(self, offset: float, now: float) -> float:
        if now - self._start >= self.window:
            self._prev, self._cur, self._start = self._cur, math.inf, now
        base = min(self._prev, self._cur)
        return offset - base if offset > base else 0.0

    def accept(self, offset: float) -> None:
        if offset < self._cur:
            self._cur = offset

    def base(self) -> float:
        """The smallest transit delay of the last 1-2 windows (s; inf: none yet): a packet sent at
        t_send is seen at t_send + base at the earliest, on the receiver's clock."""
        return min(self._prev, self._cur)


class _Ring:
    """The last n samples (latencies, s)."""

    def __init__(self, n: int = 1 << 16) -> None:
        self._a = np.empty(n)
        self._n = 0

    def add(self, v: float) -> None:
        self._a[self._n % self._a.size] = v
        self._n += 1

    def percentile(self, p: float) -> float:
        k = min(self._n, self._a.size)
        return float(np.percentile(self._a[:k], p)) if k else NAN

    def max(self) -> float:
        k = min(self._n, self._a.size)
        return float(self._a[:k].max()) if k else NAN


class _Link:
    """One end's bookkeeping of the packets it receives from its peer: the peer's session and last
    seq, the transit-delay estimate, the counters and the latency samples. Used by both ends."""

    def __init__(self, drops: Iterable[str], max_age: float) -> None:
        self.max_age = max_age
        self.received = 0
        self.accepted = 0
        self.superseded = 0
        self.lost = 0
        self.socket_errors = 0
        self.send_errors = 0
        self.sent = 0
        self.dropped = dict.fromkeys((*MALFORMED, *drops), 0)
        self.rtt = _Ring()
        self.one_way = _Ring()
        self.transit = _Transit()
        self.session: int | None = None
        self.last_seq = 0
        self.last_t_send = NAN
        self.last_recv = NAN
        self.last_rtt_seq = 0

    def new_session(self, session: int) -> None:
        self.session = session
        self.last_seq = 0
        self.last_t_send = NAN
        self.last_recv = NAN
        self.transit.reset()

    def drop(self, reason: str) -> None:
        self.dropped[reason] += 1

    def parse(self, data: bytes) -> Packet | None:
        """Decode ``data`` or count why not (None)."""
        try:
            return decode(data)
        except PacketError as exc:
            self.dropped[exc.reason] += 1
            return None

    def order(self, p: Packet, now: float) -> bool:
        """Whether ``p`` (of the current session) is new and fresh; counts the drop if not, and on
        accepting, the packets lost in between and the round-trip sample of its echo."""
        if p.seq <= self.last_seq:
            self.dropped["duplicate" if p.seq == self.last_seq else "out_of_order"] += 1
            return False
        if self.last_seq and p.seq - self.last_seq > MAX_SEQ_JUMP:
            self.dropped["jump"] += 1
            return False
        offset = now - p.t_send
        if self.transit.age(offset, now) > self.max_age:
            self.dropped["stale"] += 1
            return False
        self.transit.accept(offset)
        if self.last_seq:
            self.lost += p.seq - self.last_seq - 1
        self.last_seq = p.seq
        self.last_t_send = p.t_send
        self.last_recv = now
        self.accepted += 1
        if p.echo_seq > self.last_rtt_seq and math.isfinite(p.echo_t):
            self.last_rtt_seq = p.echo_seq
            rtt = now - p.echo_t
            if rtt >= 0.0:
                self.rtt.add(rtt)
                if math.isfinite(p.echo_dwell) and 0.0 <= p.echo_dwell <= rtt:
                    self.one_way.add(0.5 * (rtt - p.echo_dwell))
        return True

    def echo(self, now: float) -> dict[str, Any]:
        """The echo fields for the next packet sent to the peer."""
        if not self.last_seq:
            return {"echo_seq": 0, "echo_t": NAN, "echo_dwell": NAN}
        return {"echo_seq": self.last_seq, "echo_t": self.last_t_send,
                "echo_dwell": max(now - self.last_recv, 0.0)}

    def stats(self) -> dict[str, Any]:
        return {
            "packets_received": self.received,
            "packets_accepted": self.accepted,
            "packets_superseded": self.superseded,
            "packets_dropped": dict(self.dropped),
            "packets_lost": self.lost,
            "packets_sent": self.sent,
            "latency_p50": self.rtt.percentile(50.0),
            "latency_p99": self.rtt.percentile(99.0),
            "latency_max": self.rtt.max(),
            "link_latency_p99": self.one_way.percentile(99.0),
            "socket_errors": self.socket_errors,
            "send_errors": self.send_errors,
        }


def _udp_socket(host: str, port: int) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    except OSError:  # pragma: no cover - a kernel that refuses; the default buffer works too
        pass
    try:
        s.bind((host, port))
    except OSError as exc:
        s.close()
        raise BackendError(f"udp: cannot bind {host}:{port}: {exc.strerror or exc}") from None
    s.setblocking(False)
    return s


def _new_session() -> int:
    return secrets.randbelow(_MAX_U32) + 1


# --- the client -----------------------------------------------------------------------------------


class UdpBackend:
    """A robot served by ``forcetrack serve`` (:class:`~forcetrack.backends.udp_server.UdpServer`)
    over UDP: the :class:`~forcetrack.backends.base.Backend` of the PC's side.

    ``UdpBackend("udp://127.0.0.1:30010")`` or ``UdpBackend("127.0.0.1", 30010)``.
    Ts: the control period, s (it must be the server's: :meth:`start` checks).
    watchdog_periods: :meth:`exchange` raises CommunicationLost when no valid state arrives within
    watchdog_periods * Ts of sending its command. allow: hosts (IPv4 addresses, networks or names)
    whose states are taken (default: the server's host; the port is not checked); anything else
    is dropped as "peer". bind: the local (host, port) (default: an ephemeral port on the
    loopback for a loopback server, else on every interface). connect_timeout: s, how long
    :meth:`start` waits for the first state. max_age: s, states that took longer than this beyond
    the fastest recent one are dropped as "stale" (default: the watchdog time). spin: s before a
    state is due at which the wait stops sleeping in ``select`` and polls the socket (at most
    Ts / 4): a thread woken from a sleep can take hundreds of microseconds to run on a virtual
    machine, a polling one takes the state as it comes. A state is due on the server's schedule,
    not one period after the last arrival: one period after the last state's ``t_sent`` plus the
    smallest recent transit delay (the clocks' offset cancels), so one late arrival does not put
    the next poll late too. A state later than Ts / 4 past due is waited for in ``select`` (the
    kernel wakes the client when it comes): a silent server is not polled for the watchdog's time.

    The robot's server paces the loop: :meth:`exchange` returns with the first state newer than
    the last one (the freshest, if several are waiting). State times are rebased so that the
    state :meth:`start` returns has t = 0 (``t_sent`` keeps the server's clock).
    """

    kind = "udp"
    paced = True  # the server's 500 Hz state stream is the clock

    def __init__(self, url_or_host: str, port: int | None = None, Ts: float = 0.002,
                 watchdog_periods: int = DEFAULT_WATCHDOG_PERIODS, allow: Iterable[str] | None = None,
                 *, bind: tuple[str, int] | None = None, connect_timeout: float = 1.0,
                 max_age: float | None = None, spin: float = 4e-4) -> None:
        if port is None:
            host, port = parse_udp_url(url_or_host)
        else:
            host = url_or_host
            if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535:
                raise ForcetrackError(f"udp port {port!r}: expected an integer 1-65535")
        if isinstance(Ts, bool) or not (isinstance(Ts, (int, float)) and math.isfinite(Ts) and Ts > 0):
            raise ForcetrackError(f"udp Ts = {Ts!r} s: expected a period > 0 (e.g. 0.002)")
        if isinstance(watchdog_periods, bool) or not isinstance(watchdog_periods, int) or watchdog_periods < 1:
            raise ForcetrackError(f"udp watchdog_periods = {watchdog_periods!r}: expected an integer >= 1")
        self.host, self.port = host, int(port)
        self.url = f"udp://{host}:{self.port}"
        self.Ts = float(Ts)
        self.watchdog_periods = watchdog_periods
        self.spin = min(max(float(spin), 0.0), self.Ts / 4)
        self._due = 0.0  # monotonic s: when the next state is due (0: not known yet)
        self.connect_timeout = float(connect_timeout)
        self._allow_spec = allow
        self._bind = bind
        self._max_age = max_age
        self._sock: socket.socket | None = None
        self._addr: tuple[str, int] | None = None
        self._allow: _Allow | None = None
        self.session = 0
        self._seq = 0
        self._t0 = 0.0
        self._last: RobotState | None = None
        self._bye = False
        self.commands_sent = 0
        self._link = _Link(("peer", "unexpected", "session", "duplicate", "out_of_order", "jump",
                            "stale"), NAN)

    # -- the Backend protocol --

    def start(self) -> RobotState:
        """Send HELLO (again every 50 ms) until the server's first state, and return it (t = 0).
        Raises BackendError (one line) if none comes within connect_timeout, or if the server's
        period is not Ts."""
        self.close()
        ip = _resolve(self.host)
        self._addr = (ip, self.port)
        self._allow = _Allow(self._allow_spec if self._allow_spec is not None else (ip,))
        local = self._bind or ("127.0.0.1" if ip.startswith("127.") else "0.0.0.0", 0)
        self._sock = _udp_socket(*local)
        self.session = _new_session()
        self._link.session = None
        self._link.last_seq = 0
        self._link.transit.reset()
        self._link.max_age = NAN
        self._bye = False
        self._last = None
        self._due = 0.0
        t_end = time.monotonic() + self.connect_timeout
        resend = 0.0
        while True:
            now = time.monotonic()
            if now >= t_end:
                self._close_socket()
                raise BackendError(f"{self.url}: no state from the server within {self.connect_timeout:g} s "
                                   "(is `forcetrack serve` running there, and this host in its allow-list?)")
            if now >= resend:
                self._send(encode_hello(session=self.session, seq=self._next_seq(), t_send=now,
                                        period=self.Ts))
                resend = now + 0.05
            st = self._receive(min(resend, t_end))
            if st is not None:
                break
        period = self._server_period
        if abs(period - self.Ts) > 1e-9 * max(period, self.Ts):
            self.close()
            raise BackendError(f"{self.url}: the server runs at Ts = {period:g} s, this client at "
                               f"Ts = {self.Ts:g} s (they must agree)")
        self._link.max_age = self._max_age if self._max_age is not None else self.watchdog_periods * self.Ts
        self._t0 = st.t
        self._last = st._replace(t=0.0)
        return self._last

    def exchange(self, target: PoseTarget | None) -> RobotState:
        """Send ``target`` (None: hold) as the next COMMAND and return the first state newer than
        the last one (the freshest waiting). Raises CommunicationLost when none comes within
        watchdog_periods * Ts, or after the server said BYE; PacketError for a target that cannot
        be sent (non-finite, not a unit quaternion)."""
        if self._sock is None or self._last is None:
            raise BackendError(f"{self.url}: exchange() before start() (or after close())")
        if self._bye:
            raise CommunicationLost(f"{self.url}: the server closed the link (BYE); the robot is held there")
        now = time.monotonic()
        data = encode_command(target, session=self.session, seq=self._seq + 1, t_send=now,
                              period=self.Ts, **self._link.echo(now))
        self._seq += 1
        self._send(data)
        self.commands_sent += 1
        wait = self.watchdog_periods * self.Ts
        st = self._receive(now + wait)
        if st is None:
            if self._bye:
                raise CommunicationLost(f"{self.url}: the server closed the link (BYE); the robot is held there")
            raise CommunicationLost(f"{self.url}: no valid state for {wait * 1e3:.3g} ms "
                                    f"({self.watchdog_periods} periods of {self.Ts * 1e3:.3g} ms); "
                                    "a running server holds the robot after its own watchdog")
        self._last = st._replace(t=st.t - self._t0)
        return self._last

    def hold(self) -> None:
        """Send hold COMMANDs (three, for a lossy link): the server keeps the robot still. Does not
        wait for an answer; safe to call more than once, and before start()."""
        if self._sock is None or self._addr is None:
            return
        for _ in range(3):
            now = time.monotonic()
            self._send(encode_command(None, session=self.session, seq=self._next_seq(), t_send=now,
                                      period=self.Ts, **self._link.echo(now)))

    def close(self) -> None:
        """Hold, say BYE (the server releases the robot to its own hold at once) and close the
        socket; safe to call more than once."""
        if self._sock is None:
            return
        self.hold()
        now = time.monotonic()
        self._send(encode_bye(session=self.session, seq=self._next_seq(), t_send=now,
                              period=self.Ts))
        self._close_socket()

    def stats(self) -> dict[str, Any]:
        """The link's counters (docs/udp.md): packets_received (every datagram read, = accepted +
        the sum of packets_dropped), packets_accepted, packets_superseded (accepted, but a newer
        one was waiting too), packets_dropped {reason: count}, packets_lost (gaps in the server's
        seq), packets_sent, commands_sent, latency_p50 / latency_p99 / latency_max (s, round trip
        from sending a command to the first state that applied it), link_latency_p99 (s, one way,
        the round trip less the server's dwell, halved), socket_errors, send_errors."""
        out = self._link.stats()
        out["commands_sent"] = self.commands_sent
        return out

    @property
    def local_address(self) -> tuple[str, int] | None:
        """The (host, port) this client's socket is bound to (None before start() and after close())."""
        return None if self._sock is None else tuple(self._sock.getsockname()[:2])  # type: ignore[return-value]

    @property
    def seq(self) -> int:
        """The seq of the last packet this client sent (0: none)."""
        return self._seq

    @property
    def server_session(self) -> int | None:
        """The session id of the server whose states this client takes (None before start())."""
        return self._link.session

    # -- internals --

    _server_period = NAN

    def _next_seq(self) -> int:
        self._seq += 1
        return self._seq

    def _send(self, data: bytes) -> None:
        assert self._sock is not None and self._addr is not None
        try:
            self._sock.sendto(data, self._addr)
            self._link.sent += 1
        except OSError:
            self._link.send_errors += 1

    def _close_socket(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def _receive(self, deadline: float) -> RobotState | None:
        """Read until a new valid state has come (then everything already waiting, keeping the
        freshest) or the deadline (monotonic s) passes; None if no new state came."""
        sock = self._sock
        assert sock is not None
        link = self._link
        best: RobotState | None = None
        while True:
            while True:  # drain what is waiting
                try:
                    data, addr = sock.recvfrom(2048)
                except BlockingIOError:
                    break
                except OSError:
                    link.socket_errors += 1
                    break
                st = self._handle(data, addr)
                if st is not None:
                    if best is not None:
                        link.superseded += 1
                    best = st
            if best is not None:
                base = link.transit.base()  # the next state is due on the server's schedule
                self._due = best.t_sent + self.Ts + base if base < math.inf else time.monotonic() + self.Ts
                return best
            now = time.monotonic()
            remaining = deadline - now
            if remaining <= 0.0 or self._bye:
                return None
            due = self._due
            if now < due - self.spin:  # sleep until shortly before the state is due, then poll
                sleep = min(remaining, due - self.spin - now)
            elif now > due + 0.25 * self.Ts:  # late (or not known): the kernel wakes us when it comes
                sleep = remaining
            else:
                continue
            try:
                select.select((sock,), (), (), sleep)
            except (OSError, ValueError):
                return None

    def _handle(self, data: bytes, addr: tuple[str, int]) -> RobotState | None:
        link = self._link
        link.received += 1
        assert self._allow is not None
        if not self._allow(addr[0]):
            link.drop("peer")
            return None
        p = link.parse(data)
        if p is None:
            return None
        if p.kind not in (STATE, BYE):
            link.drop("unexpected")
            return None
        if link.session is None:
            if p.kind != STATE:
                link.drop("session")
                return None
            link.new_session(p.session)
            self._server_period = p.period
        elif p.session != link.session:
            link.drop("session")
            return None
        if not link.order(p, time.monotonic()):
            return None
        if p.kind == BYE:
            self._bye = True
            return None
        return p.body  # type: ignore[return-value]

    def __enter__(self) -> "UdpBackend":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"UdpBackend({self.url!r}, Ts={self.Ts!r}, watchdog_periods={self.watchdog_periods})"
