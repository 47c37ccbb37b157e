"""What the 3D view costs in a run log (issue 11, item 1), on this machine: the default run
(`forcetrack run`: the curved part, 16 s simulated, on the sim clock) with its MCAP log, without
and with the Foxglove channels of the 3D view (`/forcetrack/tf`, `/forcetrack/scene`,
`/forcetrack/force`), alternated in one process; prints the wall time of each (median of
--repeats), their ratio, and the files' sizes. And what one publication of the live view costs on
its publisher thread (the transforms, the force arrow and the state).

    python benchmarks/bench_view.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path
from unittest import mock

import numpy as np

import forcetrack as ft
import forcetrack.arm_run as arm_run
from forcetrack.view.scene import ArmScene


def timed(sc, log: Path, with_3d: bool) -> float:
    real = arm_run.arm_scene
    patch = mock.patch.object(arm_run, "arm_scene", real if with_3d else (lambda *a, **k: (None, "off")))
    with patch:
        t0 = time.perf_counter()
        arm_run.simulate_arm(sc, log=log)
        return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    sc = ft.load_scenario("paper-ur5e-curved")
    runs: dict[bool, list[float]] = {False: [], True: []}
    with tempfile.TemporaryDirectory() as d:
        for _ in range(a.repeats):
            for with_3d in (False, True):
                runs[with_3d].append(timed(sc, Path(d) / f"{with_3d}.mcap", with_3d))
        sizes = {w: (Path(d) / f"{w}.mcap").stat().st_size for w in (False, True)}
    off, on = statistics.median(runs[False]), statistics.median(runs[True])
    print(f"default run, MCAP log without the 3D view: {off:.3f} s wall ({sizes[False] / 1e6:.2f} MB)")
    print(f"default run, MCAP log with the 3D view:    {on:.3f} s wall ({sizes[True] / 1e6:.2f} MB)")
    print(f"ratio with / without: {on / off:.3f}")
    scene = ArmScene.for_scenario(sc)
    q = np.array([0.1, -1.2, 1.5, -1.9, -1.57, 0.3])
    for name, f in (("transforms", lambda: scene.transforms(1.0, q).encode()),
                    ("force arrow", lambda: scene.force_arrow(1.0, 9.5, 10.0).encode())):
        f()
        n = 500
        t0 = time.perf_counter()
        for _ in range(n):
            f()
        print(f"one {name} message, built and encoded: {(time.perf_counter() - t0) / n * 1e6:.0f} us")


if __name__ == "__main__":
    main()
