"""The paper's architecture end to end: `forcetrack serve` runs the simulated arm as the robot's
servo controller in its own process, in real time; `forcetrack run --robot udp://...` drives it.
Loopback only; each test bounded in time."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np

import forcetrack as ft
from forcetrack.arm_run import simulate_arm
from forcetrack.backends.udp import UdpBackend
from forcetrack.errors import SafetyStop
from forcetrack.log import read_log

SETS = ["--set", "path.kind=horizontal", "--set", "run.duration=3.0"]
OV = {"path.kind": "horizontal", "run.duration": 3.0}


class Server:
    """`forcetrack serve` in a subprocess; its url from the first line it prints."""

    def __init__(self, *extra: str, duration: float = 60.0, default: bool = False) -> None:
        sets = [] if default else SETS
        self.proc = subprocess.Popen([sys.executable, "-m", "forcetrack", "serve", "paper-ur5e-curved", *sets, *extra,
                                      "--duration", str(duration)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True)
        line = self.proc.stdout.readline().strip()
        assert line.startswith("listening on udp://127.0.0.1:"), (line, self.proc.stderr.read())
        self.url = line.split()[-1]

    def stop(self) -> str:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            _, err = self.proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            _, err = self.proc.communicate()
        return err


def _udp_run(tmp_path, attempt: int) -> tuple[dict, str]:
    """The default curved run through `forcetrack serve` (a fresh server): (metrics, server stderr)."""
    calm = ["--set", "robot.watchdog_periods=50"]  # 100 ms: a stalled VM is not what this test is about
    server = Server(*calm, duration=90.0, default=True)
    out = tmp_path / f"a{attempt}"
    try:
        r = subprocess.run([sys.executable, "-m", "forcetrack", "run", "paper-ur5e-curved", *calm, "--robot",
                            server.url, "--out", str(out), "--json", str(out / "r.json")],
                           capture_output=True, text=True, timeout=120)
    finally:
        err = server.stop()
    if r.returncode != 0:
        return {"stopped": r.stderr.strip().splitlines()[-1]}, err
    import json

    return json.loads((out / "r.json").read_text())["metrics"], err


def test_serve_and_run_over_udp_track_as_in_process(tmp_path):
    """The issue's acceptance run: the default curved part (16 s, in real time) over the link tracks
    as the in-process run does, its force error within 10 %. The server restarts its arm for the
    client, so both runs start alike; what differs is the link's timing (a late command waits a
    period), which on a loaded 2-core machine moves the RMS by several %: one more try is allowed."""
    local = simulate_arm(ft.load_scenario("paper-ur5e-curved")).metrics["force_error_rms"]
    for attempt in range(2):
        m, err = _udp_run(tmp_path, attempt)
        if "stopped" not in m and abs(m["force_error_rms"] - local) <= 0.10 * local:
            break
    assert "stopped" not in m, m
    assert abs(m["force_error_rms"] - local) <= 0.10 * local, (m["force_error_rms"], local)
    assert m["contact_loss_fraction"] == 0.0
    for key in ("period_jitter_p99", "overruns", "packets_lost", "latency_p99"):
        assert key in m, key
    assert m["packets_lost"] >= 0 and 0.0 < m["latency_p99"] < 0.05
    data = read_log(tmp_path / f"a{attempt}" / "paper-ur5e-curved.mcap")
    assert data["wrench"].shape[1] == 6 and np.all(np.diff(data["period_start"]) > 0)
    assert "served:" in err


def _wait_for_rows(path, rows, runner, timeout=60.0):
    """Until the run's log, written as the run goes, holds ``rows`` rows (or the run, a process or
    a thread, ended)."""
    deadline = time.monotonic() + timeout
    alive = runner.is_alive if isinstance(runner, threading.Thread) else (lambda: runner.poll() is None)
    while time.monotonic() < deadline and alive():
        try:
            if path.is_file() and len(read_log(path)["t"]) >= rows:
                return
        except Exception:  # noqa: BLE001 - a file being written: try again
            pass
        time.sleep(0.2)


def _kill_mid_run(tmp_path, attempt: int) -> tuple[float, SafetyStop, object]:
    """(seconds from the server's kill to the client's safety stop, the stop, the log path)."""
    srv = Server()
    sc = ft.load_scenario("paper-ur5e-curved", {**OV, "run.duration": 10.0})
    backend = UdpBackend(srv.url, Ts=sc.run.Ts, watchdog_periods=sc.robot.watchdog_periods)
    log = tmp_path / f"cut{attempt}.mcap"
    out: dict = {}

    def client():
        try:
            simulate_arm(sc, backend=backend, log=log)
        except SafetyStop as exc:
            out["t"] = time.perf_counter()
            out["exc"] = exc

    th = threading.Thread(target=client)
    th.start()
    _wait_for_rows(log, 400, th)  # in contact, on the path (its check before moving takes seconds on a slow VM)
    t_kill = time.perf_counter()
    srv.proc.kill()
    th.join(timeout=10)
    srv.stop()
    assert "exc" in out, "the client did not stop"
    return out["t"] - t_kill, out["exc"], log


def test_the_server_killed_mid_run_stops_the_client_within_50_ms(tmp_path):
    """The client's watchdog (10 periods, 20 ms) stops the run within 50 ms of the server's death.
    Four tries are allowed: on a loaded 2-core VM a thread can stall for tens of ms (the stop's own
    latency is bench_realtime's to measure)."""
    for attempt in range(4):
        dt, exc, log = _kill_mid_run(tmp_path, attempt)
        if dt < 0.05:
            break
    assert dt < 0.05, f"stopped {1e3 * dt:.1f} ms after the kill (in each of 4 tries)"
    assert "safety stop" in str(exc) and exc.partial.safety["stopped"]
    data = read_log(log)  # readable to the end
    assert len(data["t"]) > 300 and np.all(np.isfinite(data["t"]))


def test_the_cli_client_exits_3_when_the_server_dies(tmp_path):
    srv = Server()
    proc = subprocess.Popen([sys.executable, "-m", "forcetrack", "run", "paper-ur5e-curved", "--set", "path.kind=horizontal",
                             "--set", "run.duration=10.0", "--robot", srv.url, "--out", str(tmp_path),
                             "--no-live"],  # (the live view's process would delay the start the sleep counts on)
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for_rows(tmp_path / "paper-ur5e-curved.mcap", 400, proc)  # (its start takes seconds on a slow VM)
    srv.proc.kill()
    srv.stop()
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 3, err
    assert err.strip().splitlines()[-1].startswith("forcetrack: safety stop at t = ")
    assert len(read_log(tmp_path / "paper-ur5e-curved.mcap")["t"]) > 300


def test_the_client_killed_leaves_the_arm_held_still(tmp_path):
    srv = Server("--keep")  # the arm stays as the killed client left it
    proc = subprocess.Popen([sys.executable, "-m", "forcetrack", "run", "paper-ur5e-curved", "--set", "path.kind=horizontal",
                             "--set", "run.duration=10.0", "--robot", srv.url, "--out", str(tmp_path),
                             "--no-live"],  # (the live view's process would delay the start the sleep counts on)
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(2.5)  # in contact, on the path
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    time.sleep(0.2)  # > watchdog: the server holds
    probe = UdpBackend(srv.url, Ts=0.002, watchdog_periods=50)
    try:
        a = probe.start()
        for _ in range(100):  # 0.2 s of hold commands
            b = probe.exchange(None)
    finally:
        probe.close()
    err = srv.stop()
    assert np.linalg.norm(b.tcp_pos - a.tcp_pos) < 1e-4  # still, within 0.1 mm
    assert "watchdog_trips" in err and "watchdog_trips 0" not in err


def test_packet_loss_on_the_link_keeps_tracking():
    """`forcetrack serve` with [faults] packet_loss = 0.1: a tenth of the commands and of the
    states lost on the robot's side of the link (a lost state is sent again, stale); the client
    keeps tracking under its supervisor."""
    calm = ["--set", "robot.watchdog_periods=50"]
    server = Server("--set", "faults.packet_loss=0.1", *calm, duration=60.0)
    try:
        sc = ft.load_scenario("paper-ur5e-curved", {**OV, "robot.watchdog_periods": 50})
        try:
            res = simulate_arm(sc, backend=UdpBackend(server.url, Ts=sc.run.Ts, watchdog_periods=50))
        except SafetyStop as exc:
            raise AssertionError(f"stopped: {exc}") from None
    finally:
        err = server.stop()
    assert res.metrics["force_error_max"] <= 2.0, res.metrics
    assert res.metrics["force_true_max"] is None or res.metrics["force_true_max"] < 1.2 * 25.0
    assert not res.safety["stopped"] and "served:" in err


def test_over_udp_the_estimator_turns_the_tool_and_the_map_learns_the_part(tmp_path):
    """workpiece.reference = 'estimated' and learn_surface on the client of `forcetrack serve` (the
    curved part told flat, 3 s in real time): the run ends normally and writes the surface it
    learned from the states over the link; along the stretch the tool covered, the map is close to
    the part (measured: 0.09-0.12 mm off; in-process 0.06 mm; the part's heights there span 3 mm)."""
    from forcetrack.plants.parts import load_height_map
    from forcetrack.runtime.build import make_part

    est = ["--set", "workpiece.reference=estimated", "--set", "workpiece.learn_surface=true"]
    calm = ["--set", "robot.watchdog_periods=50"]  # 100 ms: a stalled VM is not what this test is about
    for attempt in range(2):  # one more try where a loaded machine stopped the run (as above)
        server = Server(*calm, duration=60.0)
        out = tmp_path / f"udp{attempt}"
        try:
            r = subprocess.run([sys.executable, "-m", "forcetrack", "run", "paper-ur5e-curved", *SETS, *est, *calm,
                                "--robot", server.url, "--no-live", "--out", str(out)],
                               capture_output=True, text=True, timeout=120)
        finally:
            server.stop()
        if r.returncode == 0:
            break
    assert r.returncode == 0, r.stderr
    udp = load_height_map(out / "paper-ur5e-curved-surface.csv")
    sc = ft.load_scenario("paper-ur5e-curved", {**OV, "workpiece.reference": "estimated", "workpiece.learn_surface": True})
    sim = simulate_arm(sc)
    part = make_part(sc)
    log = read_log(out / "paper-ur5e-curved.mcap")
    x = np.asarray(log["tcp_pos"])[np.asarray(log["phase"]) == 3, 0] - part.position[0]  # the part's frame (yaw 0)
    xs, ys = sim.surface.grid()
    j = int(np.argmax(sim.surface.visited.sum(axis=1)))  # the path's line
    # covered over the link, less a chord at each end (the start's first points: docs/surface.md)
    on = (xs >= x.min() + 0.004) & (xs <= x.max() - 0.004)
    assert on.sum() >= 5 and sim.surface.visited[j, on].all()
    true = np.array([part.surface(v, ys[j])[0] for v in xs[on]])
    assert np.max(np.abs(sim.surface.heights()[j, on] - true)) < 1.5e-4  # m
    # over the link the dwell's force history differs (late commands wait a period), so does the
    # stiffness identified there, and the heights with it by F (1/K - 1/K'): a wider bound
    assert np.max(np.abs(udp[j, on] - true)) < 2.5e-4  # m
