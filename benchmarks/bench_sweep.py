"""forcetrack sweep: speed and memory (issue 12, item 4). Prints its figures; not a timed test.

1. The arm: the same arm sweep (for each of ``--arm-members``, that many runs of
   ``paper-ur5e-curved``, its whole path by default, or ``--arm-duration`` s) with ``--jobs 1`` and
   with ``--jobs 2``, each a ``forcetrack sweep`` in a fresh process, one after the other: the
   speed-up (target >= 1.8x on 2 cores). Every process pays its start once: importing forcetrack and
   MuJoCo, and on its first run the stability check's python-control and scipy and the servo's step
   test (about 4 s a process here): ``--jobs 1`` once, ``--jobs 2`` in each of its two spawned
   workers (at the same time), so few members, or short runs, cap the speed-up at
   (S + N r) / (S + N r / 2) for a start S and N runs of r seconds each.
2. The axis: a sweep of ``--axis-members`` members (default 1,000,000) with a short
   ``run.duration`` (``--axis-duration``, default 0.1 s = 50 steps), run by ``forcetrack sweep`` in
   a child process; its peak resident memory is that child's ``ru_maxrss`` (``os.wait4``; target
   <= 2 GB).

Run: python benchmarks/bench_sweep.py [--skip-arm] [--skip-axis] [--axis-members N] [--axis-jobs J]
Outputs go to a temporary folder, removed at the end.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def arm(members: int, duration: float | None, out: Path) -> None:
    walls = {}
    what = "the whole path" if duration is None else f"{duration:g} s"
    sets = [] if duration is None else ["--set", f"run.duration={duration}"]
    for jobs in (1, 2):  # each in a fresh process: both pay the start of their processes
        cmd = [sys.executable, "-m", "forcetrack", "sweep", "paper-ur5e-curved", *sets,
               "--grid", f"controller.B_r=400:600:{members}", "--jobs", str(jobs),
               "--out", str(out / f"arm-{members}-{what.replace(' ', '')}-j{jobs}")]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True)
        walls[jobs] = time.perf_counter() - t0
        if proc.returncode != 0:
            print(proc.stderr[-2000:])
            raise SystemExit(f"arm sweep failed: exit {proc.returncode}")
        print(f"arm: {members} members of {what} (UR5e, curved part), --jobs {jobs}: "
              f"{walls[jobs]:.2f} s wall, the command's whole process", flush=True)
    print(f"arm: {members} members, --jobs 2 vs --jobs 1: {walls[1] / walls[2]:.2f}x (target >= 1.8x; "
          f"{os.cpu_count()} CPUs)", flush=True)


def axis(members: int, duration: float, jobs: int, out: Path) -> None:
    n_b = 1000
    n_k = members // n_b
    cmd = [sys.executable, "-m", "forcetrack", "sweep", "paper-curved-case2", "--set", f"run.duration={duration}",
           "--set", "sensor.noise_std=0.05", "--grid", f"controller.B_r=20:400:{n_b}",
           "--grid", f"controller.K_r=0.1:2.0:{n_k}", "--jobs", str(jobs), "--yes", "--out", str(out / "axis")]
    print(f"axis: {n_b * n_k} members x {round(duration / 0.002)} steps (run.duration = {duration:g} s), "
          f"--jobs {jobs}, chunks of 10,000: {' '.join(cmd[3:])}", flush=True)
    t0 = time.perf_counter()
    log = out / "axis.log"
    with log.open("w") as fh:
        proc = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, text=True)
        _, status, usage = os.wait4(proc.pid, 0)  # this child's own rusage
        proc.returncode = os.waitstatus_to_exitcode(status)
    wall = time.perf_counter() - t0
    peak = usage.ru_maxrss  # KiB on Linux
    text = log.read_text()
    if proc.returncode != 0:
        print(text[-2000:])
        raise SystemExit(f"axis sweep failed: exit {proc.returncode}")
    print("\n".join(line for line in text.splitlines() if not line.startswith("sweep paper-curved-case2: ")
                    or "members:" in line))
    size = sum(p.stat().st_size for p in (out / "axis").rglob("*") if p.is_file())
    print(f"axis: {wall:.1f} s wall, {n_b * n_k / wall:,.0f} members/s; peak RSS of the sweep's process "
          f"{peak / 1024:.0f} MB (target <= 2048 MB); files {size / 1e6:.0f} MB")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--arm-members", type=int, nargs="+", default=[8, 32])
    ap.add_argument("--arm-duration", type=float, default=None,
                    help="run.duration of each arm run (s) [default: the scenario's own, its whole path]")
    ap.add_argument("--axis-members", type=int, default=1_000_000)
    ap.add_argument("--axis-duration", type=float, default=0.1)
    ap.add_argument("--axis-jobs", type=int, default=1)
    ap.add_argument("--skip-arm", action="store_true")
    ap.add_argument("--skip-axis", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        if not args.skip_arm:
            for m in args.arm_members:
                arm(m, args.arm_duration, Path(tmp))
        if not args.skip_axis:
            axis(args.axis_members, args.axis_duration, args.axis_jobs, Path(tmp))


if __name__ == "__main__":
    main()
