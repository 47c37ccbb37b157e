"""The compiled kernel of axis batches (``simulate_batch(kernel="numba")``, issue 12 item 4) against
the numpy path (the reference), on the full 1-D model: the paper's default axis scenario
(paper-curved-case2: oiac, the curved part, 2 mN resolution, the supervisor on) with sensor noise,
the polisher's vibration and a servo lag, each member with its own K_r and K_e.

Prints the scenario-steps per second of both, their ratio (measured in this process), the
kernel's compile time (numba, first call; no cache files), the largest difference between the two
(relative, over every metric), and the peak memory of each (numpy's traced allocations during one
batch, and the process's peak RSS). One core: the process is pinned to CPU 0 and the kernel is
numba's ``njit`` without ``parallel`` (one thread).

Run: python benchmarks/bench_kernel.py [--n 20000] [--n-numba 100000] [--duration 10]
"""

from __future__ import annotations

import argparse
import os
import resource
import time
import tracemalloc

import numpy as np

import forcetrack as ft
from forcetrack.kernels import axis_jit

FULL = {"sensor.noise_std": 0.2, "sensor.vibration_amplitude": 0.5, "sensor.vibration_frequency": 40.0,
        "robot.servo_lag": 0.005}


def rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def overrides(n: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    return {"controller.K_r": rng.uniform(0.1, 2.0, n), "environment.K_e": rng.uniform(3000.0, 8000.0, n)}


def timed(sc, n: int, kernel: str) -> tuple[float, dict[str, np.ndarray], dict]:
    t0 = time.perf_counter()
    res = ft.simulate_batch(sc, overrides(n), kernel=kernel)
    return time.perf_counter() - t0, res.metrics, res.safety


def traced_peak_mb(sc, n: int, kernel: str) -> float:
    """numpy's allocations (arrays included) at their peak during one short batch (memory does not
    grow with the duration: metrics accumulate, the time blocks are bounded)."""
    short = sc.with_overrides({"run.duration": 0.2})
    tracemalloc.start()
    ft.simulate_batch(short, overrides(n), kernel=kernel)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak / 2**20


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=20000, help="members of the batch run on both paths")
    ap.add_argument("--n-numba", type=int, default=100000, help="members of a larger batch, kernel only (0: none)")
    ap.add_argument("--duration", type=float, default=10.0, help="s simulated")
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    sc = ft.default_scenario().with_overrides({**FULL, "run.duration": args.duration})
    steps = sc.n_steps
    print(f"scenario {sc.name} + {FULL}: {steps} steps of {sc.run.Ts * 1e3:g} ms, law {sc.controller.law}, "
          f"one core (CPU {sorted(os.sched_getaffinity(0))}, numba njit without parallel)")

    t0 = time.perf_counter()
    axis_jit.compile_kernel()
    print(f"numba compile: {axis_jit.compile_seconds:.1f} s (first call; {time.perf_counter() - t0:.1f} s with the import)")

    t_nb, m_nb, s_nb = timed(sc, args.n, "numba")
    t_np, m_np, s_np = timed(sc, args.n, "numpy")
    rate_nb, rate_np = args.n * steps / t_nb, args.n * steps / t_np
    diff = 0.0
    for key, a in m_np.items():
        b = m_nb[key]
        same_nan = np.array_equal(np.isnan(a), np.isnan(b))
        ok = ~np.isnan(a)
        rel = np.abs(a[ok] - b[ok]) / np.maximum(np.abs(a[ok]), np.finfo(float).tiny) if ok.any() else np.zeros(1)
        diff = max(diff, float(rel.max()) if same_nan else np.inf)
    verdicts_same = all(np.array_equal(np.asarray(s_np[k]), np.asarray(s_nb[k]), equal_nan=s_np[k].dtype.kind == "f")
                        for k in ("stopped", "rule", "t", "value", "limit", "clamps", "spikes_rejected"))
    print(f"{args.n} members x {steps} steps:")
    print(f"  numpy  {t_np:8.2f} s  {rate_np / 1e6:8.2f} M scenario-steps/s")
    print(f"  numba  {t_nb:8.2f} s  {rate_nb / 1e6:8.2f} M scenario-steps/s   ratio numba/numpy {rate_nb / rate_np:.1f}x")
    print(f"  largest relative difference over every metric: {diff:.3g}; supervisor verdicts equal: {verdicts_same}")
    print(f"  trips: {int(np.sum(s_np['stopped']))}, clamps: {int(np.sum(s_np['clamps']))}, "
          f"median rms error {np.median(m_np['force_error_rms']):.4g} N")
    if args.n_numba:
        t_big, m_big, _ = timed(sc, args.n_numba, "numba")
        print(f"{args.n_numba} members x {steps} steps, numba: {t_big:.2f} s, "
              f"{args.n_numba * steps / t_big / 1e6:.2f} M scenario-steps/s")
        sc_quiet = sc.with_overrides({"sensor.noise_std": 0.0})
        t_q, _, _ = timed(sc_quiet, args.n_numba, "numba")
        print(f"  the same without sensor noise (no normal draws by numpy): {t_q:.2f} s, "
              f"{args.n_numba * steps / t_q / 1e6:.2f} M scenario-steps/s")
    draws = np.empty((256, 20000))
    g = np.random.default_rng(0)
    t0 = time.perf_counter()
    for _ in range(4):
        g.standard_normal(out=draws)
    per_draw = (time.perf_counter() - t0) / (4 * draws.size)
    print(f"numpy's standard normal draws on this machine: {per_draw * 1e9:.1f} ns each "
          f"(a ceiling of {1.0 / per_draw / 1e6:.0f} M scenario-steps/s for any path drawing numpy's noise)")
    for kernel in ("numba", "numpy"):
        print(f"peak traced allocations, {kernel}, {args.n} members: {traced_peak_mb(sc, args.n, kernel):.0f} MB")
    print(f"peak RSS of the process: {rss_mb():.0f} MB")


if __name__ == "__main__":
    main()
