"""One control step for one scenario (the real-time path): median and p99 in microseconds.

Target (issue 2): one `oiac` step median <= 20 us; the real-time budget is 2000 us at 500 Hz.
Every law of the benchmark is timed on floats too (issue 4: the slowest within 5x the fastest).
Run: python benchmarks/bench_step.py
"""

from __future__ import annotations

import functools
import time

import numpy as np

from forcetrack.laws import LAWS, Reference, admittance, get_law, oiac

N = 20000


def _time(step, p, s, F, ref) -> np.ndarray:
    out = np.empty(N)
    for i in range(N):
        t0 = time.perf_counter_ns()
        _, s = step(p, s, F, ref)
        out[i] = time.perf_counter_ns() - t0
    return out / 1000.0


def main() -> None:
    vals = dict(M_r=1.0, B_r=40.0, K_r=0.6, F_d=50.0, K_e_nominal=5000.0, compensation=True)
    ref = Reference(0.001, 0.011, 0.003, -0.01)
    rows = []
    for name, law, extra in [("admittance", admittance, {}),
                             ("oiac consistent/measured", oiac, {}),
                             ("oiac as-printed/measured", oiac, {"variant": "as-printed"}),
                             ("oiac consistent/model", oiac, {"force_source": "model"})]:
        p = law.params({**vals, **extra}, 0.002)
        s = law.init(p, 0.0, ref)
        _time(law.step, p, s, 40.0, ref)  # warm up
        us = _time(law.step, p, s, 40.0, ref)
        rows.append((name, np.median(us), np.percentile(us, 99)))
        # the same law on a batch of one (numpy arrays of shape (1,))
        pa = law.params({**vals, **extra, "K_r": np.array([0.6])}, 0.002)
        sa = law.init(pa, np.zeros(1), ref)
        usa = _time(law.step, pa, sa, np.array([40.0]), ref)
        rows.append((name + " [array(1)]", np.median(usa), np.percentile(usa, 99)))
    # every other law of the benchmark, floats, in contact (F = 40 N, X_a = 10 mm into the part)
    for name in LAWS:
        if name in ("admittance", "oiac"):
            continue
        law = get_law(name)
        p = law.params(vals, 0.002)
        s = law.init(p, 0.0, ref)
        step = functools.partial(law.step, X_a=0.011)
        _time(step, p, s, 40.0, ref)
        us = _time(step, p, s, 40.0, ref)
        rows.append((name, np.median(us), np.percentile(us, 99)))
    base = rows[0][1]
    print(f"{'law':<38} {'median us':>10} {'p99 us':>8} {'x admittance':>13} {'% of 2 ms':>10}")
    for name, med, p99 in rows:
        print(f"{name:<38} {med:10.2f} {p99:8.2f} {med / base:13.2f} {100 * med / 2000:9.2f}%")


if __name__ == "__main__":
    main()
