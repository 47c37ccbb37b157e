"""The in-process arm loop against MuJoCo's physics alone (issue 9 target: the curved part at
>= 50x real time on the sim clock, no trace, no log).

For the curved and the complex part (``paper-ur5e-curved``, ``paper-ur5e-complex``):

- the real-time factor of ``forcetrack.simulate`` (the runtime loop, the MuJoCo arm in-process,
  the sim clock, no trace), the median of ``--repeats`` runs;
- the per-period cost split: the physics alone, measured in the same process by replaying the
  run's own physics inputs (the servo targets of each period, the applied tool force of each
  physics step) through ``mj_step`` from the same start state (the replay ends in the run's exact
  final state, which is checked), and the rest (IK, sensing, the task, the law, the metrics, the
  loop itself);
- the ratio of the loop's cost to the physics alone (1.0 would be a loop that costs nothing beyond
  mj_step), taken per pair: each loop run is followed at once by its physics-alone replay, so a
  pair sees the same machine (on a shared machine the speed of both drifts by tens of percent).

Speed is reported as a ratio against the baseline run in the same process, so the figures compare
across machines: the 50x target is a loop / physics ratio of about 3.3 where the physics alone runs
at ~165x. The command path is pinned (the scenarios' defaults may change): ``--servo pd`` the joint
PD servos following the IK (B_r 130), ``--servo ur`` UR's servoJ model in front of them (lookahead
0.03 s, gain 2000, B_r 400), ``--servo both`` (the default) each in turn.
Run: python benchmarks/bench_loop.py [--repeats 3] [--servo pd|ur|both]
"""

from __future__ import annotations

import argparse
import statistics
import time

import mujoco
import numpy as np

import forcetrack as ft
from forcetrack.backends.mujoco_arm import MujocoArm
from forcetrack.runtime.build import control_spec, make_task, mujoco_config
from forcetrack.runtime.loop import run_task

PARTS = (("curved", "paper-ur5e-curved"), ("complex", "paper-ur5e-complex"))
#: the command paths, pinned (whatever the scenarios' defaults are)
SERVOS = {
    "pd": {"robot.servo_model": "pd", "controller.B_r": 130.0},
    "ur": {"robot.servo_model": "ur", "robot.lookahead_time": 0.03, "robot.servo_gain": 2000.0,
           "controller.B_r": 400.0, "safety.allow_unstable": True},
}


class _Recording(MujocoArm):
    """The simulated arm, recording the physics' inputs of every step (servo targets, tool force).

    Overriding _apply_forces makes the arm call it each substep instead of its written-out
    vibration force (the same run to the bit: tests/test_arm_speed_equal.py)."""

    def start(self):  # type: ignore[no-untyped-def]
        self.inputs: list[tuple[np.ndarray, np.ndarray]] = []
        return super().start()

    def _apply_forces(self, t: float, tb: int) -> None:
        super()._apply_forces(t, tb)
        self.inputs.append((self.data.ctrl.copy(), self.data.xfrc_applied.copy()))


def recorded_inputs(sc):  # type: ignore[no-untyped-def]
    """The physics' inputs of every step of one run of sc, and the state the run ends in."""
    task = make_task(sc)
    cfg = mujoco_config(sc, task)
    rec = _Recording(cfg)
    run_task(rec, task, control_spec(sc))
    return cfg, rec.inputs, (rec.data.qpos.copy(), rec.data.qvel.copy()), rec.n_sub


def physics_alone(arm: MujocoArm, inputs, final) -> tuple[float, bool]:  # type: ignore[no-untyped-def]
    """(s of mj_step alone for the whole run, whether the replay ends in the run's exact state)."""
    arm.start()
    m, d = arm.model, arm.data
    ctrl, xfrc, step = d.ctrl, d.xfrc_applied, mujoco.mj_step
    t0 = time.perf_counter()
    for c, f in inputs:
        ctrl[:] = c
        xfrc[:] = f
        step(m, d)
    wall = time.perf_counter() - t0
    return wall, bool(np.array_equal(d.qpos, final[0]) and np.array_equal(d.qvel, final[1]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3, help="runs of each measurement (the median is shown)")
    ap.add_argument("--servo", choices=("pd", "ur", "both"), default="both", help="the command path (pinned)")
    ap.add_argument("--parts", default="curved,complex", help="which parts, comma separated")
    args = ap.parse_args()
    print(f"forcetrack {getattr(ft, '__version__', '')}  mujoco {mujoco.__version__}  numpy {np.__version__}  "
          f"(median of {args.repeats} runs each; each loop run is followed by its physics-alone replay, "
          "and the ratio is taken per pair)")
    servos = ("pd", "ur") if args.servo == "both" else (args.servo,)
    wanted = args.parts.split(",")
    for servo, (label, name) in ((s, part) for s in servos for part in PARTS if part[0] in wanted):
        sc = ft.load_scenario(name).with_overrides(SERVOS[servo])
        Ts = sc.run.Ts
        cfg, inputs, final, n_sub = recorded_inputs(sc)
        periods = len(inputs) // n_sub
        arm = MujocoArm(cfg)
        rtf, loop, phys, ratio, exact = [], [], [], [], True
        for _ in range(args.repeats):
            r = ft.simulate(sc)  # sim clock, no trace, no log: the loop itself
            p, ok = physics_alone(arm, inputs, final)
            rtf.append(r.metrics["real_time_factor"])
            loop.append(r.wall_time / periods)
            phys.append(p / periods)
            ratio.append(loop[-1] / phys[-1])
            exact = exact and ok
        med = statistics.median
        L, P = med(loop), med(phys)
        print(f"\n{label} part ({name}, servo {servo}): {periods} periods of {Ts * 1e3:g} ms, "
              f"{n_sub} physics steps each")
        print(f"  real-time factor, in-process loop : {med(rtf):6.1f}x  (runs: {', '.join(f'{v:.1f}' for v in rtf)})")
        print(f"  real-time factor, physics alone   : {Ts / P:6.1f}x  "
              f"(mj_step on the run's recorded inputs: {'the exact same run' if exact else 'NOT THE SAME RUN'})")
        print(f"  per period: loop {L * 1e6:6.1f} us = physics {P * 1e6:5.1f} us + the rest {(L - P) * 1e6:5.1f} us")
        print(f"  loop / physics alone: {med(ratio):4.2f}  (runs: {', '.join(f'{v:.2f}' for v in ratio)}; "
              f"1.00 = a loop that costs nothing beyond mj_step)")


if __name__ == "__main__":
    main()
