"""Real-time figures of the runtime loop (issue 9, item 5), on this machine:

1. the in-process MuJoCo arm on the wall clock (`forcetrack run --realtime`);
2. the paper's architecture: `forcetrack serve` in another process, and the loop driving it over
   UDP on loopback (`forcetrack run --robot udp://...`), paced by the server's 500 Hz stream.

Each runs the curved part's path for --seconds of wall time (default 60) and prints the period
jitter p99 (us), overruns (periods whose work ended after the deadline), packets lost and the
round-trip latency p99, and the server's own tick lateness, and what each end's real-time aids
got (SCHED_FIFO, the CPU it was pinned to, idle CPUs polling). Targets: jitter p99 <= 200 us,
overruns <= 0.1 %. A run stopped by the supervisor (a stall of several periods) is shown with its
metrics up to the stop, and said.

With --live each run is made twice: without, then with the live view (issue 11: ``forcetrack run
--live``) served to a client in another process subscribed to every channel
(tests/live_client.py), and what the client received.

    python benchmarks/bench_realtime.py [--seconds 60] [--only wall|udp] [--live]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import forcetrack as ft
from forcetrack.arm_run import simulate_arm
from forcetrack.backends.udp import UdpBackend
from forcetrack.errors import SafetyStop
from forcetrack.io.results import ARM_COLUMNS, ARM_UNITS
from forcetrack.view.live import LiveView

CLIENT = Path(__file__).resolve().parent.parent / "tests" / "live_client.py"


def scenario(seconds: float):
    # a raster long enough to keep the tool on the part for the whole run
    return ft.load_scenario("paper-ur5e-curved", {"path.kind": "raster", "path.step_over": 0.002,
                                                  "run.duration": seconds})


def _f(v, scale: float, fmt: str) -> str:
    return "n/a" if v is None or v != v else format(scale * v, fmt)


def show(name: str, m: dict) -> None:
    n = m.get("overruns", 0)
    frac = m.get("overrun_fraction") or 0.0
    parts = [f"jitter p99 {_f(m.get('period_jitter_p99'), 1e6, '.0f')} us", f"overruns {n} ({100 * frac:.3f} %)",
             f"compute p99 {_f(m.get('compute_p99'), 1e6, '.0f')} us",
             f"force rms {_f(m.get('force_error_rms'), 1.0, '.3f')} N"]
    if "packets_lost" in m:
        parts += [f"packets lost {m['packets_lost']}", f"latency p99 {_f(m.get('latency_p99'), 1e3, '.2f')} ms"]
    print(f"{name:<34} " + ", ".join(parts))


def run(name: str, sc, **kw) -> None:
    try:
        res = simulate_arm(sc, **kw)
    except SafetyStop as exc:  # the figures up to the stop, and why it stopped
        res = exc.partial
        print(f"{name:<34} STOPPED: {exc}")
    show(name, res.metrics)
    print(f"{'':<34} real time: {res.realtime}")


def run_live(name: str, sc, seconds: float, **kw) -> None:
    """``run`` with the live view served to a subscribed client in another process."""
    live = LiveView(ARM_COLUMNS, ARM_UNITS, port=0).start()
    client = subprocess.Popen([sys.executable, str(CLIENT), live.url, str(seconds + 60)], stdout=subprocess.PIPE,
                              text=True)
    try:
        run(name + ", live view", sc, live=live, **kw)
    finally:
        live.close()
        counts = json.loads(client.communicate(timeout=60)[0] or "{}")
    print(f"{'':<34} live: {live.published} rows published; the client received "
          + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--only", choices=("wall", "udp"), default=None)
    ap.add_argument("--live", action="store_true", help="each run also with the live view and a client")
    a = ap.parse_args()
    sc = scenario(a.seconds)
    if a.only != "udp":
        run("in-process, wall clock", sc, clock="wall")
        if a.live:
            run_live("in-process, wall clock", sc, a.seconds, clock="wall")
    if a.only == "wall":
        return
    srv = subprocess.Popen([sys.executable, "-m", "forcetrack", "serve", "paper-ur5e-curved", "--set",
                            "path.kind=raster", "--set", "path.step_over=0.002", "--duration", str((2 if a.live else 1) * a.seconds + 30)],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        url = srv.stdout.readline().split()[-1]
        run("over UDP, forcetrack serve", sc,
            backend=UdpBackend(url, Ts=sc.run.Ts, watchdog_periods=sc.robot.watchdog_periods))
        if a.live:
            run_live("over UDP, forcetrack serve", sc, a.seconds,
                     backend=UdpBackend(url, Ts=sc.run.Ts, watchdog_periods=sc.robot.watchdog_periods))
    finally:
        srv.terminate()
        _, err = srv.communicate(timeout=30)
    st = dict(kv.rsplit(" ", 1) for kv in err.strip().splitlines()[-1].removeprefix("served: ").split(", "))
    print(f"{'server':<34} tick lateness p99 {1e6 * float(st['tick_late_p99']):.0f} us, "
          f"overruns {st['overruns']} of {st['periods']} periods, skipped {st['periods_skipped']}; "
          f"pinned to CPU {st.get('pinned_cpu')}, idle CPUs polling {st.get('idle_polling')}")


if __name__ == "__main__":
    main()
