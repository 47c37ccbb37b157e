"""The UDP link (backends/udp.py, backends/udp_server.py), on the loopback only: the packet format,
every way a receiver drops a packet (and counts it), a fuzz of 100,000 packets at each end, both
watchdogs, the allow-list. Every wait is bounded by a deadline; no test runs more than seconds."""

from __future__ import annotations

import math
import socket
import struct
import threading
import time
import zlib
from collections import Counter
from contextlib import contextmanager

import numpy as np
import pytest

from forcetrack.backends.base import Backend, BackendError, CommunicationLost, PoseTarget, RobotState
from forcetrack.backends.udp import (BYE, COMMAND, HEADER_SIZE, HELLO, MALFORMED, MAX_SEQ_JUMP,
                                     PACKET_SIZES, STATE, Packet, PacketError, UdpBackend, decode,
                                     encode, encode_bye, encode_command, encode_hello,
                                     encode_state, parse_udp_url)
from forcetrack.backends.udp_server import UdpServer
from forcetrack.errors import ForcetrackError

TS = 0.002
#: Watchdogs for the tests that are not about them: 0.5 s, so that a loaded machine (other test
#: runs on two cores) stalling a thread for tens of ms does not end a link by accident.
CALM = 250
QUAT = np.array([1.0, 0.0, 0.0, 0.0])


class Kinematic:
    """A trivial robot for these tests: the TCP is at each target at once; None holds it still.
    Logs every exchange as (monotonic time, target or None)."""

    kind = "kinematic"

    def __init__(self, Ts: float = TS) -> None:
        self.Ts = Ts
        self.t = 0.0
        self.pos = np.array([0.4, 0.0, 0.3])
        self.quat = QUAT.copy()
        self.log: list[tuple[float, PoseTarget | None]] = []
        self.starts = self.holds = self.closes = 0

    def _state(self) -> RobotState:
        return RobotState(self.t, self.pos.copy(), self.quat.copy(), np.linspace(0.0, 1.0, 6),
                          np.array([0.0, 0.0, 5.0, 0.0, 0.0, 0.0]), 5.0, self.t, -1)

    def start(self) -> RobotState:
        self.starts += 1
        return self._state()

    def exchange(self, target: PoseTarget | None) -> RobotState:
        self.log.append((time.monotonic(), target))
        if target is not None:
            self.pos, self.quat = np.array(target.pos, float), np.array(target.quat, float)
        self.t += self.Ts
        return self._state()

    def hold(self) -> None:
        self.holds += 1

    def close(self) -> None:
        self.closes += 1

    def stats(self) -> dict:
        return {}


def target(x: float) -> PoseTarget:
    return PoseTarget(np.array([x, 0.0, 0.3]), QUAT)


def until(cond, timeout: float = 2.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.001)
    return bool(cond())


@contextmanager
def serving(backend: Kinematic | None = None, **kw):
    srv = UdpServer(backend or Kinematic(), **kw)
    stop = threading.Event()
    th = srv.serve_in_thread(stop)
    try:
        yield srv, stop
    finally:
        srv.close()
        th.join(2.0)
        assert not th.is_alive()


def raw_socket(host: str = "127.0.0.1") -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((host, 0))
    s.settimeout(2.0)
    return s


def loopback2() -> socket.socket:
    try:
        return raw_socket("127.0.0.2")
    except OSError:
        pytest.skip("127.0.0.2 cannot be bound on this machine's loopback")


def reseal(data: bytes, edit) -> bytes:
    """``data`` with ``edit(bytearray)`` applied to everything before the CRC, and a fresh CRC."""
    b = bytearray(data[:-4])
    edit(b)
    return bytes(b) + struct.pack("<I", zlib.crc32(b))


def state(seq: int = 1, t_send: float | None = None, session: int = 77, nq: int = 6) -> bytes:
    st = RobotState(0.5, np.array([0.4, 0.0, 0.3]), QUAT, np.arange(nq) * 0.1, np.arange(6.0), 5.0)
    return encode_state(st, session=session, seq=seq, period=TS,
                        t_send=time.monotonic() if t_send is None else t_send)


def command(seq: int = 1, t_send: float | None = None, session: int = 55, x: float | None = 0.4) -> bytes:
    return encode_command(None if x is None else target(x), session=session, seq=seq, period=TS,
                          t_send=time.monotonic() if t_send is None else t_send)


def malformed(valid: bytes) -> list[tuple[bytes, str]]:
    """One packet of each malformation kind, made from a valid one, with its reason."""
    v = valid
    return [
        (b"", "short"), (v[:40], "short"),
        (b"FTRX" + v[4:], "magic"),
        (v[:4] + struct.pack("<H", 2) + v[6:], "version"),
        (v[:6] + struct.pack("<H", 9) + v[8:], "kind"),
        (v[:-1], "short" if len(v) - 1 < 64 else "length"), (v + b"\x00", "length"),
        (v[:-1] + bytes([v[-1] ^ 0x01]), "crc"),
        (reseal(v, lambda b: struct.pack_into("<d", b, 20, math.nan)), "nan"),       # t_send
        (reseal(v, lambda b: struct.pack_into("<d", b, 28, -TS)), "range"),          # period
    ]


# --- the packet format ----------------------------------------------------------------------------


def test_sizes_are_fixed():
    assert HEADER_SIZE == 60
    assert PACKET_SIZES == {STATE: 241, COMMAND: 121, HELLO: 64, BYE: 64}
    assert len(state()) == 241 and len(command()) == 121
    assert len(encode_hello(session=1, seq=1, t_send=0.0, period=TS)) == 64


@pytest.mark.parametrize("nq", [0, 6, 7])
def test_state_round_trip(nq):
    st = RobotState(1.25, np.array([0.1, -0.2, 0.3]), np.array([0.5, 0.5, 0.5, 0.5]),
                    np.arange(nq) * 0.25, np.array([1.0, 2.0, 3.0, 0.1, 0.2, 0.3]), math.nan)
    data = encode_state(st, session=7, seq=42, t_send=100.5, period=TS, echo_seq=9, echo_t=3.25,
                        echo_dwell=1e-4)
    p = decode(data)
    assert (p.kind, p.session, p.seq, p.t_send, p.period) == (STATE, 7, 42, 100.5, TS)
    assert (p.echo_seq, p.echo_t, p.echo_dwell) == (9, 3.25, 1e-4)
    b = p.body
    assert b.t == 1.25 and math.isnan(b.F_true) and b.t_sent == 100.5 and b.seq == 42
    for name in ("tcp_pos", "tcp_quat", "q", "wrench"):
        np.testing.assert_array_equal(getattr(b, name), getattr(st, name))
    assert encode(p) == data


def test_command_hello_bye_round_trip():
    p = decode(encode_command(target(0.25), session=3, seq=5, t_send=1.0, period=TS))
    assert p.kind == COMMAND and p.seq == 5 and math.isnan(p.echo_t) and p.echo_seq == 0
    np.testing.assert_array_equal(p.body.pos, [0.25, 0.0, 0.3])
    np.testing.assert_array_equal(p.body.quat, QUAT)
    hold = decode(encode_command(None, session=3, seq=6, t_send=1.0, period=TS))
    assert hold.kind == COMMAND and hold.body is None
    for enc, kind in ((encode_hello, HELLO), (encode_bye, BYE)):
        p = decode(enc(session=3, seq=7, t_send=2.0, period=TS))
        assert p.kind == kind and p.body is None and encode(p) == enc(session=3, seq=7, t_send=2.0, period=TS)
    assert isinstance(p, Packet)


@pytest.mark.parametrize("valid", [state(), command(), command(x=None),
                                   encode_hello(session=1, seq=1, t_send=0.0, period=TS)],
                         ids=["state", "command", "hold", "hello"])
def test_each_malformation_has_its_reason(valid):
    decode(valid)
    for data, reason in malformed(valid):
        with pytest.raises(PacketError) as exc:
            decode(data)
        assert exc.value.reason == reason, (reason, str(exc.value))
        assert "\n" not in str(exc.value)


def test_payload_values_are_checked():
    def nan_pos(b):
        struct.pack_into("<d", b, HEADER_SIZE, math.nan)
    cases = [
        (reseal(command(), nan_pos), "nan"),
        (reseal(command(), lambda b: b.__setitem__(HEADER_SIZE + 56, 2)), "range"),          # hold flag
        (reseal(command(), lambda b: struct.pack_into("<d", b, HEADER_SIZE + 24, 2.0)), "range"),  # |quat|
        (reseal(state(), lambda b: b.__setitem__(HEADER_SIZE + 8, 8)), "range"),             # 8 joints
        (reseal(state(), lambda b: struct.pack_into("<d", b, HEADER_SIZE + 9 + 56, math.inf)), "nan"),
        (reseal(state(), lambda b: struct.pack_into("<d", b, HEADER_SIZE, math.nan)), "nan"),  # t
    ]
    for data, reason in cases:
        with pytest.raises(PacketError) as exc:
            decode(data)
        assert exc.value.reason == reason
    # a hold's pose is ignored; F_true may be NaN (a real robot); unused joint slots are ignored
    assert decode(reseal(command(x=None), nan_pos)).body is None
    decode(reseal(state(nq=2), lambda b: struct.pack_into("<d", b, HEADER_SIZE + 9 + 40, math.nan)))


def test_encode_refuses_what_cannot_be_sent():
    bad = [
        (lambda: encode_command(PoseTarget(np.array([0.0, math.nan, 0.0]), QUAT), session=1, seq=1,
                                t_send=0.0, period=TS), "nan"),
        (lambda: encode_command(PoseTarget(np.zeros(3), np.array([1.0, 1.0, 0.0, 0.0])), session=1,
                                seq=1, t_send=0.0, period=TS), "range"),
        (lambda: encode_command(PoseTarget(np.zeros(2), QUAT), session=1, seq=1, t_send=0.0, period=TS),
         "length"),
        (lambda: encode_state(RobotState(0.0, np.zeros(3), QUAT, np.zeros(8), np.zeros(6)), session=1,
                              seq=1, t_send=0.0, period=TS), "range"),
        (lambda: encode_hello(session=1, seq=-1, t_send=0.0, period=TS), "range"),
        (lambda: encode_hello(session=1, seq=1, t_send=math.inf, period=TS), "nan"),
    ]
    for make, reason in bad:
        with pytest.raises(PacketError) as exc:
            make()
        assert exc.value.reason == reason and isinstance(exc.value, ForcetrackError)


def test_decode_raises_only_packet_error_on_any_bytes():
    rng = np.random.default_rng(1)
    valids = [state(), command(), command(x=None), encode_bye(session=1, seq=1, t_send=0.0, period=TS)]
    seen = Counter()
    for i in range(20_000):
        v = valids[i % len(valids)]
        if i % 3 == 0:
            data = rng.bytes(int(rng.integers(0, 300)))
        elif i % 3 == 1:
            a = bytearray(v)
            for k in rng.choice(len(a) * 8, int(rng.integers(1, 4)), replace=False).tolist():
                a[k // 8] ^= 1 << (k % 8)
            data = bytes(a)
        else:
            data = v[: int(rng.integers(0, len(v)))]
        try:
            decode(data)
            seen["ok"] += 1
        except PacketError as exc:
            assert exc.reason in MALFORMED
            seen[exc.reason] += 1
    assert seen["ok"] == 0 and {"short", "magic", "crc", "length"} <= set(seen)


def test_parse_udp_url():
    assert parse_udp_url("udp://127.0.0.1:30010") == ("127.0.0.1", 30010)
    assert parse_udp_url("udp://localhost:1") == ("localhost", 1)
    for bad in ["127.0.0.1:30010", "udp://127.0.0.1", "udp://127.0.0.1:0", "udp://127.0.0.1:70000",
                "tcp://127.0.0.1:5", "udp://:5", "udp://a b:5", ""]:
        with pytest.raises(ForcetrackError) as exc:
            parse_udp_url(bad)
        msg = str(exc.value)
        assert repr(bad) in msg and "udp://HOST:PORT" in msg and "\n" not in msg
    with pytest.raises(ForcetrackError):
        UdpBackend("udp://127.0.0.1")
    with pytest.raises(ForcetrackError):
        UdpBackend("127.0.0.1", 0)


# --- the link -------------------------------------------------------------------------------------


def test_client_drives_the_server_in_real_time():
    arm = Kinematic()
    with serving(arm, watchdog_periods=CALM) as (srv, _):
        cl = UdpBackend(srv.url, watchdog_periods=CALM)
        st = cl.start()
        assert isinstance(cl, Backend) and isinstance(arm, Backend)
        assert st.t == 0.0 and st.seq >= 1 and cl.kind == "udp" and cl.Ts == TS
        t0 = time.monotonic()
        for k in range(200):
            st = cl.exchange(target(0.4 + 1e-4 * k))
        wall = time.monotonic() - t0
        for _ in range(3):
            st = cl.exchange(target(0.5))
        assert st.tcp_pos[0] == 0.5 and st.F_true == 5.0 and len(st.q) == 6
        assert 0.9 * 200 * TS < wall < 5.0 * 200 * TS  # paced by the server (not faster)
        s = cl.stats()
        assert s["packets_lost"] == 0 and sum(s["packets_dropped"].values()) == 0
        assert 0.0 < s["latency_p50"] <= s["latency_p99"] < 0.05 and s["commands_sent"] == 203
        cl.close()
        cl.close()  # twice is fine
        assert until(lambda: srv.stats()["byes"] == 1)
        ss = srv.stats()
        assert ss["clients"] == 1 and ss["commands_applied"] >= 190 and ss["client"] is None
        assert ss["packets_received"] == ss["packets_accepted"] + sum(ss["packets_dropped"].values())
    assert arm.starts == 1 and arm.holds == 1 and arm.closes == 1
    # the server's period on its own clock: the exchanges are Ts apart
    times = np.array([t for t, _ in arm.log])
    assert abs(np.median(np.diff(times)) - TS) < 0.1 * TS


def test_server_counts_every_drop():
    with serving(watchdog_periods=1000, max_age=0.05) as (srv, _):
        raw = raw_socket()
        sent = 0

        def send(data: bytes, sock: socket.socket = raw) -> None:
            nonlocal sent
            sock.sendto(data, srv.address)
            sent += 1

        expect = Counter()
        for data, reason in malformed(command()):
            send(data)
            expect[reason] += 1
        send(command(1))                                   # opens the session (accepted)
        send(command(1)); expect["duplicate"] += 1
        send(command(3))                                   # accepted, seq 2 lost
        send(command(2)); expect["out_of_order"] += 1
        send(command(3 + MAX_SEQ_JUMP + 1)); expect["jump"] += 1
        send(command(4, t_send=time.monotonic() - 1.0)); expect["stale"] += 1
        send(state(5)); expect["unexpected"] += 1          # a STATE to the server
        send(encode_hello(session=56, seq=1, t_send=time.monotonic(), period=TS)); expect["busy"] += 1
        try:
            other = raw_socket("127.0.0.2")
        except OSError:
            other = None
        if other is not None:
            send(command(6), other); expect["peer"] += 1
        assert until(lambda: srv.stats()["packets_received"] == sent)
        s = srv.stats()
        assert s["packets_accepted"] == 2 and s["packets_lost"] == 1
        assert {k: v for k, v in s["packets_dropped"].items() if v} == dict(expect)
        assert s["packets_received"] == s["packets_accepted"] + sum(s["packets_dropped"].values())
        # it answered the raw client (the address of the last valid command) with states
        assert decode(raw.recvfrom(2048)[0]).kind == STATE


def _fake_server(sock: socket.socket, session: int, first_seq: int = 1):
    """Answer the first HELLO on ``sock`` with a STATE: enough for UdpBackend.start()."""
    def answer():
        data, addr = sock.recvfrom(2048)
        assert decode(data).kind == HELLO
        sock.sendto(state(first_seq, session=session), addr)
    th = threading.Thread(target=answer, daemon=True)
    th.start()
    return th


def test_client_counts_every_drop():
    rs = raw_socket()
    th = _fake_server(rs, session=77)
    cl = UdpBackend("127.0.0.1", rs.getsockname()[1], watchdog_periods=CALM)
    cl.start()
    th.join(2.0)
    dest = cl.local_address
    sent = 1
    expect = Counter()

    def send(data: bytes, sock: socket.socket = rs) -> None:
        nonlocal sent
        sock.sendto(data, dest)
        sent += 1

    for data, reason in malformed(state()):
        send(data)
        expect[reason] += 1
    send(state(1)); expect["duplicate"] += 1
    send(state(3))                                            # accepted (seq 2 lost)
    send(state(2)); expect["out_of_order"] += 1
    send(state(3 + MAX_SEQ_JUMP + 1)); expect["jump"] += 1
    send(state(4, t_send=time.monotonic() - 1.0)); expect["stale"] += 1
    send(state(4, session=78)); expect["session"] += 1        # another server
    send(command(4)); expect["unexpected"] += 1               # a COMMAND to the client
    other = None
    try:
        other = raw_socket("127.0.0.2")
    except OSError:
        pass
    if other is not None:
        send(state(4), other); expect["peer"] += 1
    send(state(5))                                            # accepted; supersedes seq 3
    st = cl.exchange(target(0.4))
    assert st.seq == 5
    s = cl.stats()
    assert s["packets_received"] == sent and s["packets_accepted"] == 3
    assert s["packets_superseded"] == 1 and s["packets_lost"] == 2   # 2 and 4 never accepted
    assert {k: v for k, v in s["packets_dropped"].items() if v} == dict(expect)
    # a BYE of the server ends the link at once
    send(encode_bye(session=77, seq=6, t_send=time.monotonic(), period=TS))
    t0 = time.monotonic()
    with pytest.raises(CommunicationLost, match="BYE"):
        cl.exchange(target(0.4))
    assert time.monotonic() - t0 < 0.05
    cl.close()
    rs.close()


def test_start_refuses_another_period_and_a_silent_server():
    with serving() as (srv, _):
        with pytest.raises(BackendError, match="Ts = 0.002 s"):
            UdpBackend(srv.url, Ts=0.004).start()
    rs = raw_socket()  # nobody answers
    cl = UdpBackend("127.0.0.1", rs.getsockname()[1], connect_timeout=0.1)
    with pytest.raises(BackendError, match="no state from the server within 0.1 s"):
        cl.start()
    with pytest.raises(BackendError, match="before start"):
        cl.exchange(target(0.4))
    cl.hold()
    cl.close()  # safe when never connected
    rs.close()


def test_server_watchdog_holds_and_waits_for_a_new_client():
    N = 10
    arm = Kinematic()
    with serving(arm, watchdog_periods=N) as (srv, _):
        cl = UdpBackend(srv.url, watchdog_periods=CALM)
        cl.start()
        for k in range(50):
            cl.exchange(target(0.4 + 1e-4 * k))
        trips = srv.stats()["watchdog_trips"]  # 0, unless a loaded machine stalled the client
        t_last = time.monotonic()  # the client goes silent (no close, no BYE)
        assert until(lambda: srv.stats()["watchdog_trips"] == trips + 1, 1.0)
        time.sleep(5 * N * TS)
        log = list(arm.log)
        after = [(t, tg) for t, tg in log if t > t_last]
        moving = [t for t, tg in after if tg is not None]
        first_hold = next(t for t, tg in after if tg is None)
        assert len(moving) <= N                        # the last target for at most N periods
        # in time too, give or take the server's own lateness (a loaded machine may stall its thread)
        assert first_hold - t_last <= (N + 1) * TS + srv.stats()["tick_late_max"] + 0.01
        assert all(tg is None for t, tg in after if t >= first_hold)  # and held from then on
        assert srv.stats()["client"] is None
        # the released client comes back mid-run: not taken again (that would restart the robot
        # under it); its packets are dropped as "closed", and its own watchdog stops it
        starts = arm.starts
        with pytest.raises(CommunicationLost):
            for _ in range(3):  # (the states sent before the trip may still wait in its socket)
                cl.exchange(target(0.5))
        assert srv.stats()["packets_dropped"]["closed"] >= 1 and arm.starts == starts
        assert srv.stats()["client"] is None
        # still serving: a new client takes over
        cl2 = UdpBackend(srv.url, watchdog_periods=CALM)
        cl2.start()
        for _ in range(3):
            st = cl2.exchange(target(0.45))
        assert st.tcp_pos[0] == 0.45 and srv.stats()["clients"] == trips + 2
        cl2.close()
        cl.close()


def test_second_client_waits_while_the_first_is_alive():
    with serving(watchdog_periods=10) as (srv, _):
        a = UdpBackend(srv.url)
        a.start()
        a.exchange(target(0.4))
        b = UdpBackend(srv.url, connect_timeout=1.0)
        b.start()  # 'busy' until a's watchdog frees the server (20 ms), then served
        assert srv.stats()["packets_dropped"]["busy"] >= 1
        b.exchange(target(0.41))
        with pytest.raises(CommunicationLost):  # a's commands are now refused as 'busy'
            a.exchange(target(0.4))
        b.close()
        a.close()


def test_client_watchdog_when_the_server_stops():
    """The server stops dead (no BYE, no more states): the client raises CommunicationLost within
    50 ms. An attempt where the loaded machine stalled the link before the stop is tried again."""
    N = 10
    for attempt in range(3):
        with serving(watchdog_periods=CALM) as (srv, stop):
            cl = UdpBackend(srv.url, watchdog_periods=N)
            cl.start()
            killer = threading.Timer(0.05, stop.set)
            t_go = time.monotonic()
            killer.start()
            last_ok = t_go
            with pytest.raises(CommunicationLost) as exc:
                while time.monotonic() - t_go < 2.0:
                    cl.exchange(target(0.4))
                    last_ok = time.monotonic()
            t_raise = time.monotonic()
            killer.join()
            cl.close()
        if t_raise >= t_go + 0.05:
            break
    assert t_raise - last_ok < 0.05              # within 50 ms of the last state
    assert t_raise - (t_go + 0.05) < 0.05 + TS   # and of the stop
    msg = str(exc.value)
    assert "\n" not in msg and "no valid state for 20 ms" in msg and srv.url in msg


def test_client_sees_the_server_close_at_once():
    srv = UdpServer(Kinematic(), watchdog_periods=CALM)
    th = srv.serve_in_thread()
    cl = UdpBackend(srv.url, watchdog_periods=CALM)
    cl.start()
    cl.exchange(target(0.4))
    srv.close()
    th.join(2.0)
    t0 = time.monotonic()
    with pytest.raises(CommunicationLost, match="BYE"):
        for _ in range(100):
            cl.exchange(target(0.4))
    assert time.monotonic() - t0 < 0.05
    cl.close()
    srv.close()
    with pytest.raises(BackendError, match="closed"):
        srv.serve_forever()


def test_allow_list_drops_other_peers():
    probe = loopback2()
    probe.close()
    with serving(allow=("127.0.0.1",)) as (srv, _):
        cl = UdpBackend(srv.url, bind=("127.0.0.2", 0), connect_timeout=0.2)
        with pytest.raises(BackendError, match="no state"):
            cl.start()
        # every HELLO the client sent is dropped as "peer" (how many it sent in 0.2 s depends on how
        # the machine schedules it; the server's thread may read them after start() gave up)
        sent = cl.stats()["packets_sent"]
        deadline = time.monotonic() + 2.0
        while srv.stats()["packets_dropped"]["peer"] < sent and time.monotonic() < deadline:
            time.sleep(0.01)
        cl.close()
        assert sent >= 1 and srv.stats()["packets_dropped"]["peer"] == sent and srv.stats()["clients"] == 0
    with serving(allow=("127.0.0.0/8",), watchdog_periods=CALM) as (srv, _):
        cl = UdpBackend(srv.url, bind=("127.0.0.2", 0), watchdog_periods=CALM)
        cl.start()
        assert cl.exchange(target(0.42)) is not None
        cl.close()


def test_run_for_a_duration_and_close_holds_the_backend():
    arm = Kinematic()
    srv = UdpServer(arm, port=0)
    assert srv.address[0] == "127.0.0.1" and srv.address[1] > 0 and srv.url.startswith("udp://127.0.0.1:")
    t0 = time.monotonic()
    srv.run(duration=0.2)
    assert 0.2 <= time.monotonic() - t0 < 1.0  # it returns after its duration (not a speed test: a VM stalls)
    s = srv.stats()
    assert 97 <= s["periods"] + s["periods_skipped"] <= 101 and s["holds"] == s["periods"]  # no client: held
    assert all(tg is None for _, tg in arm.log)
    srv.close()
    srv.close()
    assert arm.holds == 1 and arm.closes == 1


# --- the fuzz -------------------------------------------------------------------------------------


def _mutants(rng: np.random.Generator, bases: list[bytes], n: int) -> list[tuple[bytes, str]]:
    """n malformed packets (random bytes, truncations, bit flips, wrong magic, version or CRC,
    non-finite values, extensions), each with the reason decode() gives."""
    out: list[tuple[bytes, str]] = []
    while len(out) < n:
        b = bases[int(rng.integers(len(bases)))]
        k = int(rng.integers(8))
        if k == 0:
            data = rng.bytes(int(rng.integers(0, 300)))
        elif k == 1:
            data = b[: int(rng.integers(0, len(b)))]
        elif k == 2:
            a = bytearray(b)
            for j in rng.choice(len(a) * 8, int(rng.integers(1, 5)), replace=False).tolist():
                a[j // 8] ^= 1 << (j % 8)
            data = bytes(a)
        elif k == 3:
            data = rng.bytes(4) + b[4:]
        elif k == 4:
            data = b[:4] + struct.pack("<H", int(rng.integers(2, 65536))) + b[6:]
        elif k == 5:
            data = b[:-4] + rng.bytes(4)
        elif k == 6:
            offs = [20, 28] + ([HEADER_SIZE, HEADER_SIZE + 8 * int(rng.integers(1, 6))] if len(b) > 64 else [])
            off = int(rng.choice(offs))
            data = reseal(b, lambda a: struct.pack_into("<d", a, off, (math.nan, math.inf)[int(rng.integers(2))]))
        else:
            data = b + rng.bytes(int(rng.integers(1, 64)))
        try:
            decode(data)
        except PacketError as exc:
            out.append((data, exc.reason))
    return out


def test_fuzz_100k_at_each_end_then_both_still_work():
    """100,000 packets at the server and 100,000 at the client, in bursts of 100 between the
    client's exchanges: ~85 % malformed, the rest well-formed but to be dropped (replays and
    duplicates of old seqs, other sessions, the wrong kind). Every packet is read and counted."""
    n_each, burst = 100_000, 100
    rng = np.random.default_rng(9)
    t_start = time.monotonic()
    now = time.monotonic()
    to_server = _mutants(rng, [command(), command(x=None), encode_hello(session=5, seq=9, t_send=now, period=TS),
                               encode_bye(session=5, seq=9, t_send=now, period=TS)], int(n_each * 0.85))
    to_client = _mutants(rng, [state(), state(nq=7), encode_bye(session=5, seq=9, t_send=now, period=TS)],
                         int(n_each * 0.85))
    arm = Kinematic()
    with serving(arm, watchdog_periods=CALM) as (srv, stop):
        cl = UdpBackend(srv.url, watchdog_periods=CALM)
        st = cl.start()
        fz = raw_socket()
        fz.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
        dst_s, dst_c = srv.address, cl.local_address
        exp_s, exp_c = Counter(), Counter()
        sent_s = sent_c = 0
        i_s = i_c = 0
        k = 0
        while sent_s < n_each or sent_c < n_each:
            # -> the server: mutants, then replays of the client's old seqs (twice each), another
            #    session, a STATE
            m = min(85, len(to_server) - i_s, n_each - sent_s)
            for data, reason in to_server[i_s:i_s + m]:
                fz.sendto(data, dst_s)
                exp_s[reason] += 1
            i_s += m
            sent_s += m
            t = time.monotonic()
            while sent_s < n_each and sent_s % burst:
                r = int(rng.integers(4))
                if r == 0:
                    old = int(rng.integers(1, max(cl.seq - 3, 1) + 1))
                    data = command(old, session=cl.session)
                    n = min(2, n_each - sent_s)
                    for _ in range(n):
                        fz.sendto(data, dst_s)
                    exp_s["replay"] += n
                    sent_s += n
                    continue
                data = (command(1, session=cl.session ^ 0x5A5A) if r == 1 else
                        encode_hello(session=cl.session ^ 0x0F0F, seq=1, t_send=t, period=TS) if r == 2 else
                        state(1, session=cl.session))
                fz.sendto(data, dst_s)
                exp_s["busy" if r < 3 else "unexpected"] += 1
                sent_s += 1
            # -> the client: mutants, then replays of the server's old seqs, another session, a COMMAND
            m = min(85, len(to_client) - i_c, n_each - sent_c)
            for data, reason in to_client[i_c:i_c + m]:
                fz.sendto(data, dst_c)
                exp_c[reason] += 1
            i_c += m
            sent_c += m
            while sent_c < n_each and sent_c % burst:
                r = int(rng.integers(4))
                if r == 0:
                    data = state(int(rng.integers(1, st.seq + 1)), session=srv.session)
                    n = min(2, n_each - sent_c)
                    for _ in range(n):
                        fz.sendto(data, dst_c)
                    exp_c["replay"] += n
                    sent_c += n
                    continue
                data = (state(st.seq + 1, session=srv.session ^ 0x5A5A) if r == 1 else
                        encode_bye(session=srv.session ^ 0x0F0F, seq=st.seq + 1, t_send=t, period=TS) if r == 2
                        else command(st.seq + 1))
                fz.sendto(data, dst_c)
                exp_c["session" if r < 3 else "unexpected"] += 1
                sent_c += 1
            x = 0.4 + 1e-5 * (k % 1000)
            st = cl.exchange(target(x))
            k += 1
        for _ in range(5):
            st = cl.exchange(target(0.47))
        assert st.tcp_pos[0] == 0.47                          # the link still works
        sent_by_client = cl.stats()["packets_sent"]
        assert until(lambda: srv.stats()["packets_received"] == sent_s + sent_by_client, 5.0)
        s = srv.stats()
        stop.set()                                            # the server stops dead
        assert until(lambda: not srv.serving, 2.0)
        with pytest.raises(CommunicationLost):                # reads all that waits, then times out
            for _ in range(1000):
                cl.exchange(target(0.47))
        c = cl.stats()
        elapsed = time.monotonic() - t_start
        cl.close()
    for stats, exp, sent, legit in ((s, exp_s, sent_s, sent_by_client), (c, exp_c, sent_c, s["states_sent"])):
        d = stats["packets_dropped"]
        assert stats["packets_received"] == stats["packets_accepted"] + sum(d.values())
        for reason in MALFORMED:
            assert d[reason] == exp[reason], (reason, d[reason], exp[reason])
        assert d["duplicate"] + d["out_of_order"] == exp["replay"]
        assert d["stale"] == d["jump"] == d["peer"] == 0
        assert d["unexpected"] == exp["unexpected"]
    assert s["packets_dropped"]["busy"] == exp_s["busy"]
    assert c["packets_dropped"]["session"] == exp_c["session"]
    assert s["packets_received"] == sent_s + sent_by_client and s["packets_accepted"] == sent_by_client
    assert c["packets_received"] == sent_c + srv.stats()["states_sent"]
    assert c["packets_accepted"] == srv.stats()["states_sent"]
    assert s["watchdog_trips"] == 0 and s["clients"] == 1
    assert elapsed < 90.0, f"the fuzz took {elapsed:.1f} s"  # a guard on a stuck link (about 12 s on a quiet machine)


def test_restart_per_client_starts_each_client_fresh_and_still():
    """A simulated robot served with restart_per_client: each new client gets backend.start(), and
    the robot's clock does not run until that client's first command."""
    arm = Kinematic()
    with serving(arm, restart_per_client=True, watchdog_periods=10) as (srv, _):
        for n in (1, 2):
            cl = UdpBackend(srv.url, watchdog_periods=CALM)
            first = cl.start()
            exchanges = len(arm.log)
            time.sleep(20 * TS)  # the client is slow to send its first command
            assert len(arm.log) == exchanges  # the restarted robot waited, its clock still
            st = cl.exchange(target(0.4))
            assert first.t == 0.0 and st.tcp_pos[0] == 0.4
            assert arm.starts == 1 + n  # the server's own start, then one per client
            cl.close()
            assert until(lambda: srv.stats()["client"] is None, 1.0)


def test_states_leave_at_the_publish_time_not_before():
    """Each state is sent publish_delay after its deadline, whatever the period's work took."""
    srv = UdpServer(Kinematic(), publish_delay=1e-3)
    rx = raw_socket()
    try:
        assert srv.publish_delay == 1e-3 and UdpServer(Kinematic(), publish_delay=1.0).publish_delay == TS / 2
        st = Kinematic().start()
        for wait in (0.003, -0.001):  # ahead: held until then; past: sent at once
            at = time.monotonic() + wait
            srv._publish_at = at
            srv._publish(st, rx.getsockname())
            sent = time.monotonic()
            p = decode(rx.recv(2048))
            assert p.kind == STATE and p.t_send >= min(at, sent - 1e-3)
            if wait > 0:
                assert p.t_send >= at
    finally:
        rx.close()
        srv.close()


def test_the_client_polls_shortly_before_a_state_is_due():
    b = UdpBackend("udp://127.0.0.1:9", Ts=TS, spin=1.0)
    assert b.spin == TS / 4 and UdpBackend("udp://127.0.0.1:9", Ts=TS).spin == 4e-4


def test_the_next_state_is_due_on_the_servers_schedule():
    """The client polls for the next state from spin before it is due: one period after the last
    state's t_sent plus the smallest recent transit delay (not one period after the arrival, which
    a late state would put late)."""
    with serving(watchdog_periods=CALM) as (srv, _):
        cl = UdpBackend(srv.url, watchdog_periods=CALM)
        assert cl._due == 0.0
        try:
            st = cl.start()
            for _ in range(5):
                st = cl.exchange(target(0.4))
            base = cl._link.transit.base()
            assert 0.0 <= base < math.inf
            assert cl._due == st.t_sent + TS + base
        finally:
            cl.close()
        cl.start()  # a new session: due unknown until its first state, then known again
        try:
            assert cl._due > 0.0
        finally:
            cl.close()
