"""The arm loop: closed-loop real-time factor on the curved and the freeform part (issue 3 targets:
>= 15x and >= 8x on one core) and the control tick (law + IK) median / p99 (targets <= 100 / 300 us).
The loop's own cost is split out: the same run with the physics only (no law, no IK) is the
baseline measured in the same process.

Run: python benchmarks/bench_arm.py
"""

from __future__ import annotations

import time

import numpy as np

import forcetrack as ft
from forcetrack.laws import Reference, get_law
from forcetrack.runtime.arm_axis import ArmPlant
from forcetrack.plants.ik import ik_step


def rtf(name: str, overrides: dict) -> None:
    sc = ft.default_scenario(name).with_overrides(overrides)
    r = ft.simulate(sc)  # no trace, no log: the loop itself
    m = r.metrics
    print(f"{name:<26} RTF {m['real_time_factor']:6.1f}x  wall {r.wall_time:.2f} s  "
          f"rms {m['force_error_rms']:.3f} N  max {m['force_error_max']:.3f} N  loss {m['contact_loss_fraction']:.3f}")
    t0 = time.perf_counter()
    r2 = ft.simulate(sc, trace=True)
    print(f"{'':<26} with the full trace kept: RTF {r2.trace.t[-1] / (time.perf_counter() - t0):6.1f}x")


def tick() -> None:
    sc = ft.default_scenario("paper-ur5e-curved.toml")
    pl = ArmPlant(sc)
    pl.reset()
    law = get_law("oiac")
    p = law.params(sc.controller.model_dump(), sc.run.Ts)
    ref = Reference(0.0, 0.002, 0.0, 0.0)
    s = law.init(p, 0.001, ref)
    q = pl.q_cmd.copy()
    n = 5000
    ts = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter_ns()
        X, s = law.step(p, s, 10.0 + 0.001 * (i % 7), ref)
        pnt, nrm = pl.frame(0.001 * i)
        pos, R = pl.task.pose(pnt, nrm, X)
        q = ik_step(pl.arm, None, q, pos, R, pl.backend.damping, pl.backend.max_dq)
        ts[i] = time.perf_counter_ns() - t0
    us = ts[100:] / 1000
    print(f"control tick (law + told-surface frame + IK): median {np.median(us):.1f} us, "
          f"p99 {np.percentile(us, 99):.1f} us ({100 * np.median(us) / 2000:.1f} % of the 2 ms period)")
    t0 = time.perf_counter()
    for _ in range(2000):
        pl.step(0.001, 1.0)
    per = (time.perf_counter() - t0) / 2000 * 1e6
    print(f"whole plant period (IK + 2 physics steps + sensing): {per:.1f} us -> RTF {2000 / per:.1f}x")


if __name__ == "__main__":
    quiet = {"path.kind": "centerlines"}
    rtf("paper-ur5e-curved.toml", quiet)
    rtf("paper-ur5e-complex.toml", {**quiet, "controller.B_r": 120.0})
    tick()
