"""The benchmark: every force-tracking law on one catalog of scenarios, in the same runs.

``run_bench(plant="axis", quick=False)`` runs ``CATALOG`` x ``LAWS`` with each law's tuned parameters
and writes BENCHMARKS.md (BENCHMARKS-ur5e.md for ``plant="ur5e"``); ``forcetrack bench`` is the
command. Each plant has its own tuning: ``data/tuned.toml`` made by ``tune()`` on ``TUNING_SET`` (the
1-D axis), ``data/tuned-ur5e.toml`` made by ``tune(plant="ur5e")`` on ``ARM_TUNING_SET`` (the UR5e);
neither set shares a scenario with the catalog.

Fair tuning (``tune``): for each law the same procedure. The grid is B_r in ``B_R_GRID`` times, for
each of the law's own numeric [controller] keys (at most ``MAX_LAW_KNOBS``, in declaration order),
its default x (0.3, 1, 3) clipped to the key's bounds (points a law refuses are left out). On the
axis every grid point runs on every tuning scenario as one batch (``simulate_batch`` with common
random numbers: every grid point sees the same sensor-noise realisation, so points are compared on
equal terms); on the arm each point is one run with the scenario's seed (again the same
realisation). The cost of a point is the mean over the tuning scenarios of force_error_rms + 0.05
force_overshoot + 50 contact_loss_fraction (N; NaN counts as infinite); the lowest cost wins. The
tuned values and the command that produced them are committed. Besides the tuned keys a law may
take what a user knows of the robot (``law_knowledge``: ``oiac-plus`` is told the axis' servo lag +
delay), the same in tuning and benchmark.

The benchmark runs a scenario whose sensor is random (noise, gain error) over ``NOISE_REPEATS``
realisations on the axis, the same ones for every law, and reports the means: one realisation moves
a noisy RMS by about 10 %, too much to rank laws on. (The arm runs one realisation per scenario.)
"""

from __future__ import annotations

import itertools
import json
import time
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ..analysis.metrics import to_json_value
from ..laws import LAWS, law_parameters
from ..run import simulate, simulate_batch
from ..scenario import Scenario, scenario_from_dict

B_R_GRID = (20.0, 40.0, 80.0, 160.0)
MAX_LAW_KNOBS = 2
KNOB_FACTORS = (0.3, 1.0, 3.0)
TUNED_FILE = "tuned.toml"
COMMAND = "forcetrack bench --tune"
#: the tuned parameters of each plant's benchmark, and the command that writes them
TUNED_FILES = {"axis": TUNED_FILE, "ur5e": "tuned-ur5e.toml"}
COMMANDS = {"axis": COMMAND, "ur5e": "forcetrack bench --plant ur5e --tune"}


@dataclass(frozen=True)
class BenchScenario:
    """A benchmark scenario: overrides on the axis base, what the literature published for it."""

    name: str
    description: str
    overrides: Mapping[str, Any]
    published: str = ""
    told_wrong: bool = False  # the controller is told the surface wrongly or not at all
    arm: Mapping[str, Any] | None = None  # overrides on the UR5e example, if it runs on the arm
    axis: bool = True  # whether it runs on the 1-D axis (friction needs the arm's tangential motion)
    arm_base: str = "paper-ur5e-curved.toml"  # the arm scenario the ``arm`` overrides apply to


def _axis_base() -> dict[str, Any]:
    return {"name": "bench", "controller": {"law": "admittance", "M_r": 1.0, "B_r": 40.0, "K_r": 0.0,
                                            "F_d": 50.0, "K_e_nominal": 5000.0},
            "environment": {"K_e": 5000.0}, "run": {"duration": 10.0}}


CATALOG: tuple[BenchScenario, ...] = (
    BenchScenario("paper-curved", "the paper's curved surface (A 10 mm, lambda 0.2 m, 20 mm/s), told correctly",
                  {}, "paper Sect. 4: force 'around 50 N'",
                  arm={"path.kind": "horizontal"}),
    BenchScenario("paper-complex", "the paper's complex surface, told correctly",
                  {"surface.profile": "complex", "surface.reference_profile": "complex"},
                  "paper Sect. 4.2: force 'around 50 N'"),
    BenchScenario("paper-curved-told-flat", "the paper's curved surface, the controller told a flat one",
                  {"surface.reference_profile": "flat"}, told_wrong=True,
                  arm={"path.kind": "horizontal", "workpiece.reference": "flat"}),
    BenchScenario("duan-sine", "Duan et al.: x_e = 0.2 sin(2 pi t/10) m, T = 10 ms, told flat",
                  {"surface.amplitude": 0.2, "surface.wavelength": 2.0, "surface.feed": 0.2,
                   "surface.reference_profile": "flat", "run.Ts": 0.01, "run.duration": 20.0},
                  "Duan et al. 2018: contact peaks 75-84 N, then flat tracking", told_wrong=True),
    BenchScenario("duan-slope", "Duan et al.: slope at 0.5 m/s along the normal, T = 10 ms, told flat",
                  {"surface.profile": "slope", "surface.slope": 0.5, "surface.feed": 1.0,
                   "surface.reference_profile": "flat", "run.Ts": 0.01},
                  "Duan et al. 2018: contact peaks 75-84 N, then flat tracking", told_wrong=True),
    BenchScenario("cao-varying-K", "Cao et al.: plane, K_e = 4000 + 200 sin(pi t/2) N/m, F_d 30 N, T = 4 ms",
                  {"surface.profile": "flat", "surface.reference_profile": "flat", "controller.F_d": 30.0,
                   "environment.K_e": 4000.0, "environment.K_e_profile": "sine",
                   "environment.K_e_variation": 200.0, "environment.K_e_period": 4.0, "run.Ts": 0.004},
                  "Cao et al. 2019 (plane): fixed admittance +-0.12 N, sigma = 0.01 +-0.02 N, DAHI +-0.01 N"),
    BenchScenario("jin-steps", "Jin et al.: K_e 8000 -> 10000 -> 8000 N/m, flat, F_d 20 N",
                  {"surface.profile": "flat", "surface.reference_profile": "flat", "controller.F_d": 20.0,
                   "environment.K_e": 8000.0, "environment.K_e_profile": "steps",
                   "environment.K_e_variation": 2000.0, "run.steady_state_from": 2.0},
                  "Jin et al. 2023: +-2 N"),
    BenchScenario("hunt-crossley", "Hunt-Crossley contact n = 1.5, K 5e4 N/m^1.5, lambda = 1.5 (0.2 s/m) K",
                  {"surface.profile": "flat", "surface.reference_profile": "flat",
                   "environment.contact": "hunt-crossley", "environment.K_e": 5e4, "environment.exponent": 1.5,
                   "environment.B_e": 1.5e4}),
    BenchScenario("told-offset-5mm", "flat part told 5 mm off along the normal",
                  {"surface.profile": "flat", "surface.reference_profile": "flat",
                   "surface.reference_offset": 0.005}, told_wrong=True,
                  arm={"path.kind": "horizontal", "workpiece.reference_offset": 0.005}),
    BenchScenario("told-offset-20mm", "flat part told 20 mm off",
                  {"surface.profile": "flat", "surface.reference_profile": "flat",
                   "surface.reference_offset": 0.02}, told_wrong=True),
    BenchScenario("told-tilt", "flat part told tilted by 0.05 m/m, feed 50 mm/s",
                  {"surface.profile": "flat", "surface.reference_profile": "flat",
                   "surface.reference_tilt": 0.05, "surface.feed": 0.05}, told_wrong=True),
    BenchScenario("stiff-10000", "the curved surface at K_e 10000 N/m, nominal 5000",
                  {"environment.K_e": 10000.0}),
    BenchScenario("soft-1000", "the curved surface at K_e 1000 N/m, nominal 5000",
                  {"environment.K_e": 1000.0}),
    BenchScenario("noise-vibration", "the curved surface, 0.5 N sensor noise and 1 N vibration at 83 Hz",
                  {"sensor.noise_std": 0.5, "sensor.vibration_amplitude": 1.0, "sensor.vibration_frequency": 83.3}),
    BenchScenario("servo-lag-delay", "the curved surface, 10 ms servo lag and one period of delay",
                  {"robot.servo_lag": 0.01, "robot.delay_steps": 1}),
    BenchScenario("friction-0.8", "the UR5e on the curved part with Coulomb friction 0.8 between pad and part",
                  {}, arm={"path.kind": "horizontal", "environment.friction": 0.8}, axis=False),
    BenchScenario("polishing-10N", "the paper's polishing setting on the axis: F_d 10 N, K_e 8500 N/m "
                  "(nominal 5000), FT300 noise 0.1 N, 0.4 N vibration at 83 Hz, 8 ms servo lag",
                  {"controller.F_d": 10.0, "environment.K_e": 8500.0, "sensor.noise_std": 0.1,
                   "sensor.vibration_amplitude": 0.4, "sensor.vibration_frequency": 83.3,
                   "robot.servo_lag": 0.008},
                  "paper Table 2 (this method): +-1.25 N at 10 N; Roveda +-4.5 N at 30 N; Li +-3.5; Zhou +-3; Shen +-2"),
)

TUNING_SET: tuple[BenchScenario, ...] = (
    BenchScenario("t-sine-told-flat", "", {"surface.amplitude": 0.005, "surface.wavelength": 0.15,
                                           "surface.feed": 0.05, "surface.reference_profile": "flat",
                                           "controller.F_d": 20.0, "environment.K_e": 3000.0}),
    BenchScenario("t-offset", "", {"surface.profile": "flat", "surface.reference_profile": "flat",
                                   "surface.reference_offset": 0.01, "environment.K_e": 8000.0,
                                   "controller.F_d": 40.0}),
    BenchScenario("t-slope", "", {"surface.profile": "slope", "surface.slope": 0.2, "surface.feed": 0.5,
                                  "surface.reference_profile": "flat", "controller.F_d": 30.0}),
    BenchScenario("t-complex-noisy-lag", "", {"surface.profile": "complex", "surface.reference_profile": "complex",
                                              "sensor.noise_std": 0.3, "robot.servo_lag": 0.005}),
    BenchScenario("t-receding", "", {"surface.profile": "slope", "surface.slope": 0.4, "surface.feed": 1.0,
                                     "surface.reference_profile": "flat", "controller.F_d": 25.0,
                                     "environment.K_e": 6000.0}),
    BenchScenario("t-hunt-crossley", "", {"surface.profile": "flat", "surface.reference_profile": "flat",
                                          "environment.contact": "hunt-crossley", "environment.K_e": 1e5,
                                          "environment.exponent": 1.5, "controller.F_d": 15.0}),
    BenchScenario("t-noisy-vibration", "", {"surface.amplitude": 0.005, "surface.wavelength": 0.3,
                                            "surface.feed": 0.03, "controller.F_d": 30.0,
                                            "environment.K_e": 7000.0, "sensor.noise_std": 0.3,
                                            "sensor.vibration_amplitude": 0.6,
                                            "sensor.vibration_frequency": 60.0}),
)


#: The arm's tuning set (``forcetrack bench --plant ur5e --tune``): the UR5e on work the arm benchmark
#: does not run, one of each kind of its scenarios (told right, told off, told flat on a moving surface):
#: the curved part's other centreline told 3 mm off at 15 N; the freeform part told right, and told flat.
ARM_TUNING_SET: tuple[BenchScenario, ...] = (
    BenchScenario("t-arm-vertical-offset", "", {}, arm={"path.kind": "vertical", "controller.F_d": 15.0,
                                                        "workpiece.reference_offset": 0.003}),
    BenchScenario("t-arm-complex", "", {}, arm={"path.kind": "horizontal"}, arm_base="paper-ur5e-complex.toml"),
    BenchScenario("t-arm-complex-told-flat", "", {}, arm={"path.kind": "horizontal", "workpiece.reference": "flat"},
                  arm_base="paper-ur5e-complex.toml"),
)


#: Settings a law keeps on every scenario (not tuned): the paper's own method runs with its Case II
#: robot stiffness; every other law with the base K_r = 0 (pure force tracking, baselines.md).
LAW_FIXED: dict[str, dict[str, Any]] = {"oiac": {"K_r": 0.6}}


def law_knowledge(law: str, sc: Scenario) -> dict[str, Any]:
    """[controller] keys a law takes from what a user of the robot knows (not tuned): ``oiac-plus``
    is told the servo lag + transport delay (``oiacp_lag`` = servo_lag + delay_steps Ts, s), as the
    stability analysis or a step test of the servo reports it. No other law has such a key."""
    if law == "oiac-plus":
        return {"oiacp_lag": float(sc.robot.servo_lag + sc.robot.delay_steps * sc.run.Ts)}
    return {}


def bench_scenario(bs: BenchScenario, law: str, params: Mapping[str, Any], duration: float | None = None) -> Scenario:
    """The axis scenario of a catalog entry for ``law`` with ``params`` ([controller] keys)."""
    data = _axis_base()
    data["name"] = bs.name
    fixed = LAW_FIXED.get(law, {})
    ov = {"controller.law": law, **{f"controller.{k}": v for k, v in {**fixed, **params}.items()},
          **bs.overrides}
    if duration is not None:
        ov["run.duration"] = min(duration, float(bs.overrides.get("run.duration", 1e9)))
        if "run.steady_state_from" in bs.overrides:
            ov["run.steady_state_from"] = min(bs.overrides["run.steady_state_from"], 0.5 * ov["run.duration"])
    sc = scenario_from_dict(data).with_overrides(ov)
    known = {f"controller.{k}": v for k, v in law_knowledge(law, sc).items() if k not in params}
    return sc.with_overrides(known) if known else sc


def arm_scenario(bs: BenchScenario, law: str, params: Mapping[str, Any], duration: float) -> Scenario:
    from .. import default_scenario

    fixed = LAW_FIXED.get(law, {})
    ov = {"controller.law": law, **{f"controller.{k}": v for k, v in {**fixed, **params}.items()},
          **(bs.arm or {}), "run.duration": duration}
    return default_scenario(bs.arm_base).with_overrides(ov).model_copy(update={"name": bs.name})


# ----------------------------------------------------------------------------------------------
# tuning
# ----------------------------------------------------------------------------------------------
def _grid(law: str) -> list[dict[str, Any]]:
    knobs: list[tuple[str, list[Any]]] = [("B_r", list(B_R_GRID))]
    decls = [(k, d) for k, d in law_parameters().items() if law in d["laws"]
             and isinstance(d["default"], float)][:MAX_LAW_KNOBS]
    for key, d in decls:
        vals = []
        for f in KNOB_FACTORS:
            v = d["default"] * f if d["default"] != 0 else f - 1.0
            lo, hi = d.get("ge", d.get("gt", -np.inf)), d.get("le", d.get("lt", np.inf))
            eps = 1e-12 * max(1.0, abs(v))
            v = float(min(max(v, lo + (eps if "gt" in d else 0.0)), hi - (eps if "lt" in d else 0.0)))
            v = float(f"{v:.12g}")  # 0.1 x 3 is 0.3, not 0.30000000000000004
            if v not in vals:
                vals.append(v)
        knobs.append((key, vals))
    return [dict(zip([k for k, _ in knobs], combo)) for combo in itertools.product(*[v for _, v in knobs])]


def _accepts(law: str, ts: BenchScenario, params: Mapping[str, Any], plant: str = "axis") -> bool:
    """Whether the law accepts these parameters on this scenario (grid points it refuses are left out)."""
    from ..errors import ScenarioError
    from ..laws import get_law

    try:
        sc = bench_scenario(ts, law, params, 1.0) if plant == "axis" else arm_scenario(ts, law, params, 1.0)
        get_law(law).params(sc.controller.model_dump(), sc.run.Ts)
        return True
    except (ScenarioError, ValueError):
        return False


def _cost(m: Mapping[str, Any]) -> Any:
    """force_error_rms + 0.05 force_overshoot + 50 contact_loss_fraction (N), NaN counting as infinite."""
    c = np.asarray(m["force_error_rms"], dtype=float) + 0.05 * np.asarray(m["force_overshoot"], dtype=float) \
        + 50.0 * np.asarray(m["contact_loss_fraction"], dtype=float)
    return np.where(np.isfinite(c), c, np.inf)


def tune(laws: Sequence[str] | None = None, duration: float | None = None,
         progress: Callable[[float, str], None] | None = None, plant: str = "axis") -> dict[str, dict[str, Any]]:
    """Tune every law on the plant's tuning set (``TUNING_SET``, 6 s runs, as one batch per scenario;
    or ``ARM_TUNING_SET``, 4 s runs of the UR5e one by one; see the module doc); returns law ->
    {key: value, "cost": N}."""
    laws = list(laws or LAWS)
    tset = TUNING_SET if plant == "axis" else ARM_TUNING_SET
    duration = duration or (6.0 if plant == "axis" else 4.0)
    out: dict[str, dict[str, Any]] = {}
    for i, law in enumerate(laws):
        grid = [g for g in _grid(law) if all(_accepts(law, ts, g, plant) for ts in tset)]
        cost = np.zeros(len(grid))
        for ts in tset:
            if plant == "axis":
                sc = bench_scenario(ts, law, {}, duration)
                ov = {f"controller.{k}": [g[k] for g in grid] for k in grid[0]}
                cost += _cost(simulate_batch(sc, ov, common_noise=True).metrics)
            else:  # the same seed for every point: the same sensor-noise realisation
                cost += np.array([_cost(simulate(arm_scenario(ts, law, g, duration)).metrics) for g in grid])
        best = int(np.argmin(cost))
        out[law] = {**grid[best], "cost": float(cost[best] / len(tset))}
        if progress:
            progress((i + 1) / len(laws), law)
    return out


def write_tuned(tuned: Mapping[str, Mapping[str, Any]], path: str | Path, plant: str = "axis") -> Path:
    lines = [f"# Tuned by `{COMMANDS[plant]}` (forcetrack.experiments.bench.tune): grid search on the "
             f"{'' if plant == 'axis' else 'arm '}tuning set,",
             "# never on the benchmark. cost: mean of rms + 0.05 overshoot + 50 contact loss over the set (N).", ""]
    for law, vals in tuned.items():
        lines.append(f'["{law}"]')
        lines += [f"{k} = {float(v)!r}" for k, v in vals.items()]
        lines.append("")
    p = Path(path)
    p.write_text("\n".join(lines), encoding="utf-8")
    return p


def load_tuned(plant: str = "axis") -> dict[str, dict[str, Any]]:
    """The committed tuned parameters of a plant's benchmark (law -> [controller] keys), without the
    cost; a law the plant's file lacks takes the axis values."""
    def read(name: str) -> dict[str, dict[str, Any]]:
        with resources.as_file(resources.files("forcetrack") / "data" / name) as p:
            if not p.is_file():
                return {}
            data = tomllib.loads(p.read_text(encoding="utf-8"))
        return {law: {k: v for k, v in vals.items() if k != "cost"} for law, vals in data.items()}

    out = read(TUNED_FILE)
    if plant != "axis":
        out.update(read(TUNED_FILES[plant]))
    return out


# ----------------------------------------------------------------------------------------------
# the benchmark
# ----------------------------------------------------------------------------------------------
@dataclass
class BenchResult:
    plant: str
    quick: bool
    results: list[dict[str, Any]] = field(default_factory=list)
    steps_per_second: dict[str, float] = field(default_factory=dict)
    wall_time: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return {"plant": self.plant, "quick": self.quick, "results": self.results,
                "steps_per_second": self.steps_per_second, "wall_time": self.wall_time}

    def __str__(self) -> str:
        return (f"bench ({self.plant}{', quick' if self.quick else ''}): {len(self.results)} runs, "
                f"{len({r['law'] for r in self.results})} laws, {self.wall_time:.1f} s")

    def metric(self, scenario: str, law: str, key: str = "force_error_rms") -> float | None:
        for r in self.results:
            if r["scenario"] == scenario and r["law"] == law:
                return r[key]
        return None


#: noise realisations a scenario with a random sensor (noise or gain error) is run over; the
#: metrics are their means. Realisation i is the same for every law (same seed, same batch shape).
NOISE_REPEATS = 8


def noise_repeats(sc: Scenario) -> int:
    """NOISE_REPEATS if the scenario's sensor draws random numbers, else 1."""
    return NOISE_REPEATS if (sc.sensor.noise_std > 0 or sc.sensor.accuracy > 0) else 1


def run_bench(plant: str = "axis", quick: bool = False, laws: Sequence[str] | None = None,
              progress: Callable[[float, str], None] | None = None) -> BenchResult:
    """Run the catalog x laws; quick: 4 s runs (axis) / 3 s (arm) instead of the full durations."""
    laws = list(laws or LAWS)
    tuned = load_tuned(plant)
    res = BenchResult(plant, quick)
    t0 = time.perf_counter()
    catalog = [bs for bs in CATALOG if (bs.axis if plant == "axis" else bs.arm is not None)]
    steps = {law: 0 for law in laws}
    wall = {law: 0.0 for law in laws}
    total = len(catalog) * len(laws)
    k = 0
    for bs in catalog:
        for law in laws:
            params = tuned.get(law, {})
            if plant == "axis":
                sc = bench_scenario(bs, law, params, 4.0 if quick else None)
                reps = noise_repeats(sc)
                t1 = time.perf_counter()
                b = simulate_batch(sc, members=reps)
                wall[law] += time.perf_counter() - t1
                steps[law] += sc.n_steps * reps
                m = {key: to_json_value(np.mean(v)) for key, v in b.metrics.items()}
                if reps > 1:
                    m["repeats"] = reps
            else:
                sc = arm_scenario(bs, law, params, 3.0 if quick else 12.0)
                r = simulate(sc)
                wall[law] += r.wall_time
                steps[law] += int(round(sc.run.duration / sc.run.Ts))
                m = dict(r.metrics)
            res.results.append({"scenario": bs.name, "law": law, **m, "F_d": sc.controller.F_d,
                                "resolution": sc.sensor.resolution,
                                "K_e_nominal": sc.controller.K_e_nominal, "K_e": sc.environment.K_e,
                                "tuned": params})
            k += 1
            if progress:
                progress(k / total, f"{bs.name} / {law}")
    res.steps_per_second = {law: steps[law] / wall[law] for law in laws if wall[law] > 0}
    res.wall_time = time.perf_counter() - t0
    return res


def _fmt(v: Any, nd: int = 3) -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "-"
    return f"{v:.{nd}g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.2e}"


def claims(res: BenchResult, ours: str = "oiac-plus", oracle: str = "oracle") -> list[str]:
    """The claims made for ``ours``, checked on this benchmark: one line each, with the numbers."""
    lines = []
    laws = sorted({r["law"] for r in res.results})
    if ours not in laws or oracle not in laws:
        return [f"(`{ours}` or `{oracle}` not in this run: claims not checked)"]
    names = [bs.name for bs in CATALOG if any(r["scenario"] == bs.name for r in res.results)]
    wrong = {bs.name for bs in CATALOG if bs.told_wrong}
    for s in names:
        rms = {law: res.metric(s, law) for law in laws}
        loss = {law: res.metric(s, law, "contact_loss_fraction") for law in laws}
        q = res.metric(s, ours, "resolution") or 0.0
        floor = q / np.sqrt(12.0)  # N, the RMS of the reading's own quantisation error
        fl = {law: (max(v, floor) if v is not None else None) for law, v in rms.items()}
        o, us = rms[oracle], rms[ours]
        others = {law: v for law, v in rms.items() if law not in (ours, oracle) and v is not None}
        best_other = min(others, key=lambda k: others[k]) if others else None
        ratio = (us / o) if (us is not None and o) else None
        ratio_fl = (fl[ours] / fl[oracle]) if (us is not None and fl[oracle]) else None
        parts = [f"`{s}`: {ours} {_fmt(us)} N, oracle {_fmt(o)} N (x{_fmt(ratio, 2)}"
                 + (f"; x{_fmt(ratio_fl, 2)} at the resolution floor" if floor > 0 else "") + ")"]
        if best_other:
            parts.append(f"best other `{best_other}` {_fmt(others[best_other])} N")
        if s in wrong and best_other is not None and us is not None:
            if us <= others[best_other]:
                verdict = "yes"
            elif fl[ours] <= fl[best_other]:
                verdict = "tied within the resolution floor"
            else:
                verdict = "NO"
            parts.append("lowest but oracle: " + verdict)
        parts.append("within 1.5x oracle: " + ("yes" if ratio_fl is not None and ratio_fl <= 1.5 else "NO"))
        lost = (loss.get(ours) or 0) > 0 and not (loss.get(oracle) or 0) > 0
        parts.append("loses contact where oracle does not: " + ("YES" if lost else "no"))
        lines.append("; ".join(parts))
    return lines


def write_benchmarks_md(res: BenchResult, path: str | Path, command: str) -> Path:
    laws = list(dict.fromkeys(r["law"] for r in res.results))
    scen = list(dict.fromkeys(r["scenario"] for r in res.results))
    cat = {bs.name: bs for bs in CATALOG}
    out = [f"# Benchmarks ({res.plant} plant{', quick' if res.quick else ''})", "",
           f"Generated by `{command}` (`forcetrack.experiments.bench`); do not edit by hand. Every law "
           "ran on every scenario in the same runs, with the parameters tuned by "
           f"`{COMMANDS.get(res.plant, COMMAND)}` on a separate tuning set "
           f"(`src/forcetrack/data/{TUNED_FILES.get(res.plant, TUNED_FILE)}`). Metrics are on the "
           "true contact force over the steady-state window (README, Metrics).", "",
           "## Scenarios", "", "| scenario | what | told wrongly | published |", "|---|---|---|---|"]
    for s in scen:
        bs = cat[s]
        out.append(f"| `{s}` | {bs.description} | {'yes' if bs.told_wrong else ''} | {bs.published} |")
    out += ["", "## Steady RMS force error (N), lower is better; `*` marks contact loss", "",
            "| scenario | " + " | ".join(f"`{l}`" for l in laws) + " |", "|---|" + "---|" * len(laws)]
    for s in scen:
        cells = []
        for law in laws:
            v = res.metric(s, law)
            lost = (res.metric(s, law, "contact_loss_fraction") or 0) > 0
            cells.append(_fmt(v) + ("*" if lost else ""))
        out.append(f"| `{s}` | " + " | ".join(cells) + " |")
    out += ["", "## Max steady force error (N)", "",
            "| scenario | " + " | ".join(f"`{l}`" for l in laws) + " |", "|---|" + "---|" * len(laws)]
    for s in scen:
        out.append(f"| `{s}` | " + " | ".join(_fmt(res.metric(s, l, "force_error_max")) for l in laws) + " |")
    q_res = max((r.get("resolution") or 0.0) for r in res.results)
    ident = [law for law in laws if any(r["law"] == law and r.get("stiffness_estimate") is not None
                                        for r in res.results)]
    if ident:
        out += ["", "## Stiffness identified at the end of the run (N/m)", "",
                "The true value is the contact's secant stiffness F_d / penetration at the end of the run "
                "(the set K_e for a spring; for Hunt-Crossley its tangent is n times the secant). The force "
                "and position of steady tracking cannot tell the stiffness from the surface's place (one "
                "equation, two unknowns): what an estimator knows comes from transients.", "",
                "| scenario | true | " + " | ".join(f"`{l}`" for l in ident) + " |", "|---|---|" + "---|" * len(ident)]
        for s_ in scen:
            true = _true_stiffness(cat[s_], res, next(x for x in res.results if x["scenario"] == s_))
            out.append(f"| `{s_}` | {_fmt(true, 5)} | " + " | ".join(
                _fmt(res.metric(s_, l, "stiffness_estimate"), 5) for l in ident) + " |")
    out += ["", "## Overshoot at first contact (N) / settling time (s)", "",
            "| scenario | " + " | ".join(f"`{l}`" for l in laws) + " |", "|---|" + "---|" * len(laws)]
    for s in scen:
        out.append(f"| `{s}` | " + " | ".join(f"{_fmt(res.metric(s, l, 'force_overshoot'))} / "
                                             f"{_fmt(res.metric(s, l, 'settling_time'))}" for l in laws) + " |")
    t2 = "polishing-10N" if "polishing-10N" in scen else scen[-1]
    out += ["", f"## In the form of the paper's Table 2 (scenario `{t2}`: same work for every law)", "",
            "| method | D. force (N) | N. E. S (N/m) | O. E. S (N/m) | force error (N) |", "|---|---|---|---|---|"]
    for law in laws:
        r = next(x for x in res.results if x["scenario"] == t2 and x["law"] == law)
        oes = _fmt(r["stiffness_estimate"], 4) if r["stiffness_estimate"] is not None else "none"
        out.append(f"| `{law}` | {_fmt(r['F_d'])} | {_fmt(r['K_e_nominal'], 4)} | {oes} | "
                   f"+-{_fmt(r['force_error_max'])} |")
    out += ["", f"(true K_e here: {_fmt(next(x for x in res.results if x['scenario'] == t2)['K_e'], 4)} N/m)", "",
            "## `oiac-plus`: the claims, checked", "",
            "RMS below the resolution floor, resolution / sqrt(12) (the RMS of the reading's own "
            f"quantisation error: {_fmt(q_res / np.sqrt(12.0), 2)} N at this benchmark's {_fmt(q_res)} N), "
            "cannot be told apart by the sensor; "
            "the ratios to the oracle are given raw and with both RMS raised to that floor, and the "
            "1.5x check uses the latter.", ""] + [f"- {c}" for c in claims(res)]
    out += ["", "## Speed", "", "| law | scenario-steps per second |", "|---|---|"]
    for law, v in res.steps_per_second.items():
        out.append(f"| `{law}` | {v:,.0f} |")
    sps = list(res.steps_per_second.values())
    if sps:
        out.append(f"\nSlowest / fastest law: {max(sps) / min(sps):.2f}x. Benchmark wall time {res.wall_time:.1f} s.")
    out += ["", "## Tuned parameters", "", "| law | parameters |", "|---|---|"]
    for law in laws:
        params = next(x for x in res.results if x["law"] == law)["tuned"]
        out.append(f"| `{law}` | " + (", ".join(f"{k} = {v:g}" for k, v in params.items()) or "defaults") + " |")
    p = Path(path)
    p.write_text("\n".join(out) + "\n", encoding="utf-8")
    return p


def _true_stiffness(bs: BenchScenario, res: BenchResult, row: Mapping[str, Any]) -> float | None:
    """The secant stiffness F_d / penetration (N/m) of a catalog scenario at the end of its run."""
    from ..plants.contact import static_penetration
    from ..run import make_plant

    if res.plant != "axis":
        return row.get("K_e")
    sc = bench_scenario(bs, "oracle", {}, 4.0 if res.quick else None)
    e = sc.environment
    K_end = float(np.ravel(make_plant(sc, {}, (1,)).stiffness(sc.run.duration - sc.run.Ts))[0])
    return float(sc.controller.F_d / static_penetration(e.contact, sc.controller.F_d, K_end, e.exponent))


def write_json(res: BenchResult, path: str | Path) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(res.to_dict(), indent=2) + "\n", encoding="utf-8")
    return p


# ----------------------------------------------------------------------------------------------
# Sect. 6 (Table 2) reproduced from the benchmark
# ----------------------------------------------------------------------------------------------
#: The paper's Table 2, as printed (Sect. 6): method, desired force (N), nominal and online
#: environment stiffness (N/m), force error (N). Each row was measured on different work.
PAPER_TABLE2 = (
    ("Roveda and Piga [18] (simple)", 30, 5000, "1000", 4.5),
    ("Li et al. [16] (curved)", 10, 5000, "unknown", 3.5),
    ("Zhou et al. [33] (curved)", 10, 1400, "unknown", 3.0),
    ("Shen et al. [34] (curved)", 15, 10000, "9000", 2.0),
    ("the paper's method (curved)", 10, 5000, "8500", 1.25),
    ("the paper's method (complex)", 10, 5000, "9000", 1.3),
)


def reproduce_section6(out_dir: str | Path, reproduction_path: str | Path | None = "REPRODUCTION.md",
                       progress: Callable[[float, str], None] | None = None, *, quick: bool = False) -> BenchResult:
    """Table 2 rebuilt from the simulated benchmark (the same work for every law), written as the
    ``section6`` block of REPRODUCTION.md beside the paper's copied numbers."""
    from . import update_marked_block

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    res = run_bench("axis", quick=quick, progress=progress)
    write_json(res, out / "bench.json")
    if reproduction_path is not None:
        update_marked_block(reproduction_path, "section6", _section6_markdown(res, quick))
    return res


def _section6_markdown(res: BenchResult, quick: bool) -> str:
    t2 = "polishing-10N"
    rows = [r for r in res.results if r["scenario"] == t2]
    K_true = rows[0]["K_e"] if rows else float("nan")
    lines = ["## Sect. 6: the comparison of Table 2, rebuilt on one benchmark", "",
             f"Generated by `forcetrack reproduce section6` ({'quick: 4 s runs' if quick else 'full runs'}; "
             "`forcetrack.experiments.bench.reproduce_section6`). Do not edit between the markers.", "",
             "The paper's Table 2 compares numbers copied from four other papers, each measured on "
             "different work (other robots, parts, forces, sensors). As printed:", "",
             "| method | D. force (N) | N. E. S (N/m) | O. E. S (N/m) | force error (N) |", "|---|---|---|---|---|"]
    lines += [f"| {m} | {f} | {n} | {o} | +-{e} |" for m, f, n, o, e in PAPER_TABLE2]
    lines += ["", f"Rebuilt here: every law of the benchmark on the same simulated work, scenario `{t2}` "
              f"(the paper's polishing setting on the 1-D axis: F_d = 10 N, true K_e = {K_true:g} N/m, "
              "K_e_nominal = 5000 N/m, the curved surface told correctly, FT300-class noise 0.1 N, 0.4 N "
              "vibration at 83 Hz, 8 ms servo lag), each law with its parameters tuned on the separate "
              "tuning set. Force error = the max abs(F - F_d) over the steady-state window (the paper's "
              "'fluctuation'), on the true contact force; O. E. S = the law's stiffness estimate at the end.", "",
              "| method | D. force (N) | N. E. S (N/m) | O. E. S (N/m) | force error (N) | rms (N) | contact lost | B_r (N s/m) |",
              "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        oes = _fmt(r["stiffness_estimate"], 4) if r["stiffness_estimate"] is not None else "none"
        lines.append(f"| `{r['law']}` | {_fmt(r['F_d'])} | {_fmt(r['K_e_nominal'], 4)} | {oes} | "
                     f"+-{_fmt(r['force_error_max'])} | {_fmt(r['force_error_rms'])} | "
                     f"{100 * (r['contact_loss_fraction'] or 0):.0f} % | {_fmt(r['tuned'].get('B_r', 40.0))} |")
    if rows:
        best = min(rows, key=lambda r: r["force_error_max"] if r["force_error_max"] is not None else np.inf)
        oiac = next((r for r in rows if r["law"] == "oiac"), None)
        lines += ["", "Reading: on the same work the laws' force bands differ by "
                  f"{_fmt(min(r['force_error_max'] for r in rows))} to {_fmt(max(r['force_error_max'] for r in rows))} N; "
                  f"the smallest is `{best['law']}`'s. The paper's ordering of Table 2 (its method best at +-1.25 N "
                  "against +-2 to +-4.5 N) compares different experiments and cannot be read as a comparison of laws. "
                  + (f"Its own method (`oiac`, K_r = 0.6 N/m) reports {_fmt(oiac['stiffness_estimate'], 4)} N/m as online "
                     f"stiffness here, against the true {K_true:g} N/m: Eq. 22 returns the nominal value (Sect. 4 block), "
                     "so the paper's 8500 and 9000 N/m cannot be its output." if oiac else "")]
    lost = [r for r in rows if (r["contact_loss_fraction"] or 0) > 0]
    if lost:
        from ..analysis.stability import stability_report

        bs = next(b for b in CATALOG if b.name == t2)
        sc = bench_scenario(bs, "admittance", {})
        rep = stability_report(sc)
        stable = {b: stability_report(sc.with_overrides({"controller.B_r": b}))["stable"] for b in B_R_GRID}
        lagged = [t.overrides["robot.servo_lag"] for t in TUNING_SET if t.overrides.get("robot.servo_lag")]
        lines += ["", "Contact is lost by " + ", ".join(f"`{r['law']}` (B_r {_fmt(r['tuned'].get('B_r', 40.0))})" for r in lost)
                  + f": with the {_fmt(1e3 * sc.robot.servo_lag)} ms servo lag the admittance loop at K_e = "
                  f"{K_true:g} N/m needs B_r above {_fmt(rep['B_r_min'])} N s/m (`forcetrack stability` on this "
                  f"setting: B_r = {', '.join(f'{b:g}' for b in B_R_GRID if not stable[b])} unstable, "
                  f"{', '.join(f'{b:g}' for b in B_R_GRID if stable[b])} stable); the laws "
                  "whose tuning chose a higher damping (or that schedule it) hold the force. "
                  f"{len(lagged)} of the tuning set's {len(TUNING_SET)} scenarios "
                  f"{'has' if len(lagged) == 1 else 'have'} a servo lag"
                  + (f" ({', '.join(f'{1e3 * v:g}' for v in lagged)} ms)" if lagged else "")
                  + ", which is why some laws were tuned to B_r = "
                  + " or ".join(sorted({_fmt(r['tuned'].get('B_r', 40.0)) for r in lost}, key=float)) + "."]
    lines += ["", "The whole benchmark (all scenarios, all laws, the published figures beside) is in BENCHMARKS.md."]
    return "\n".join(lines)
