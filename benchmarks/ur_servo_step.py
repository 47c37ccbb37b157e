"""Step responses of the servoj / servol model (backends/ur_servo.py), measured by simulation.

Prints the Markdown table of docs/ur-servo.md: lookahead_time 0.03 / 0.1 / 0.2 s x gain
100 / 300 / 1000 / 2000, a 1 mrad step of one joint from rest, sampled at the 2 ms control period
(UR's 500 Hz controller, internal_dt 2 ms), 4 s long, with the first-order-plus-delay fit
(servo_lag, delay_steps) the stability analysis takes.
Run: python benchmarks/ur_servo_step.py [--internal-dt 0.001] [--duration 4] [--step 0.001]
``--timing``: instead, the cost of one internal tick for six joints, ``step`` (the reference, on
arrays) against ``ticker`` (the simulated arm's, on floats; the same values to the bit).
"""

from __future__ import annotations

import argparse
import math
import timeit

import numpy as np

from forcetrack.backends.ur_servo import ServoConfig, init, step, step_response, ticker

LOOKAHEADS = (0.03, 0.1, 0.2)
GAINS = (100.0, 300.0, 1000.0, 2000.0)


def ms(x: float) -> str:
    return "> duration" if math.isnan(x) else f"{1e3 * x:.1f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--internal-dt", type=float, default=0.002, help="controller period, s")
    ap.add_argument("--duration", type=float, default=4.0, help="s")
    ap.add_argument("--step", type=float, default=0.001, help="rad (or m)")
    ap.add_argument("--timing", action="store_true", help="time step against ticker instead")
    a = ap.parse_args()
    if a.timing:
        timing()
        return
    print(f"step {a.step:g}, sampled every 2 ms, internal_dt {a.internal_dt:g} s, {a.duration:g} s; "
          f"settling: last time outside +-2 % of the step; fit: X += (1 - exp(-Ts/tau)) (u(k - d) - X)")
    print()
    print("| lookahead_time (s) | gain | w_n (rad/s) | zeta | t10 (ms) | t63 (ms) | rise 10-90 % (ms) "
          "| overshoot (%) | settling 2 % (ms) | fit: delay_steps | fit: servo_lag (ms) | fit RMS (% of step) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for T in LOOKAHEADS:
        for g in GAINS:
            r = step_response(ServoConfig(lookahead_time=T, gain=g, internal_dt=a.internal_dt),
                              step=a.step, duration=a.duration, dt=0.002)
            print(f"| {T:g} | {g:g} | {r['wn']:.1f} | {r['zeta']:.2f} | {ms(r['t10'])} | {ms(r['t63'])} | "
                  f"{ms(r['rise_10_90'])} | {100 * r['overshoot']:.1f} | {ms(r['settling_time'])} | "
                  f"{r['delay_steps']} | {ms(r['servo_lag'])} | {100 * r['fit_rms']:.1f} |")


def timing(number: int = 20000, repeat: int = 7) -> None:
    cfg = ServoConfig(lookahead_time=0.03, gain=2000.0)
    q0 = np.array([0.1, -1.2, 1.5, -1.8, -1.57, 0.2])
    q_t = q0 + 1e-3
    state = [init(cfg, q0)]
    q, qd, tick, q_tl = q0.tolist(), [0.0] * 6, ticker(cfg, 6), q_t.tolist()

    def ref() -> None:
        state[0] = step(cfg, state[0], q_t, cfg.internal_dt)[1]

    def fast() -> None:
        tick(q, qd, q_tl)

    t_ref, t_fast = (min(timeit.repeat(f, number=number, repeat=repeat)) / number for f in (ref, fast))
    print(f"one tick, 6 joints: step {1e6 * t_ref:.2f} us, ticker {1e6 * t_fast:.2f} us "
          f"({t_ref / t_fast:.1f}x); the same values: {np.array(q).tobytes() == state[0].q.tobytes()}")


if __name__ == "__main__":
    main()
