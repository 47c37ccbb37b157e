"""The benchmark: every force-tracking law on one catalog of scenarios, in the same runs.

``run_bench(plant="axis", quick=False)`` runs ``CATALOG`` x ``LAWS`` with each law's tuned parameters
(the packaged ones, or ``tuned_path``'s); ``write_benchmarks_md`` / ``write_json`` write the report and
the results to the files they are given; ``forcetrack bench`` is the command. Each plant has its own tuning: ``data/tuned.toml`` made by ``tune()`` on ``TUNING_SET`` (the
1-D axis), ``data/tuned-ur5e.toml`` made by ``tune(plant="ur5e")`` on ``ARM_TUNING_SET`` (the UR5e);
neither set shares a scenario with the catalog.

Fair tuning (``tune``): for each law the same procedure. The grid is B_r in ``B_R_GRID`` (on the arm
``ARM_B_R_GRID``: the UR5e driven through UR's servoJ needs a few hundred N s/m) times, for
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
import math
import time
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ..analysis.metrics import to_json_value
from ..errors import SafetyStop
from ..laws import LAWS, law_parameters
from ..safety import STUDY_LIMITS
from ..run import simulate, simulate_batch
from ..scenario import Scenario, scenario_from_dict

B_R_GRID = (20.0, 40.0, 80.0, 160.0)
#: the arm's B_r grid: the default UR5e runs through UR's servoJ model, whose lag and delay (15 periods
#: + 21 ms at lookahead 0.03 s, gain 2000) need B_r above about 210-230 N s/m (the check's limits)
ARM_B_R_GRID = (200.0, 300.0, 400.0, 600.0)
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
    #: arm: told the surface a first pass learned (``workpiece.reference = 'map'``): the catalog row
    #: whose ``oiac-plus`` run learns it (``workpiece.learn_surface``), once, before every law runs
    learn_from: str = ""


def _axis_base() -> dict[str, Any]:
    """The axis benchmark's base: the paper's 1-D model as published, so with the supervisor's
    command limits opened (``safety.STUDY_LIMITS``; its NaN and finite checks stay)."""
    return {"name": "bench", "controller": {"law": "admittance", "M_r": 1.0, "B_r": 40.0, "K_r": 0.0,
                                            "F_d": 50.0, "K_e_nominal": 5000.0},
            "environment": {"K_e": 5000.0}, "run": {"duration": 10.0},
            "safety": {k.split(".", 1)[1]: v for k, v in STUDY_LIMITS.items()}}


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
    # held out: freeform parts no tuning saw (``plants.parts.freeform_terms``), told flat, with the
    # paper's FT300 noise and the polisher's vibration (the freeform example's sensor and tool)
    *(BenchScenario(f"freeform-{k}-told-flat", f"a freeform nickel part no tuning saw "
                    f"(workpiece.freeform_seed = {k}), the controller told a flat one", {}, told_wrong=True,
                    arm={"path.kind": "horizontal", "workpiece.reference": "flat", "workpiece.freeform_seed": k},
                    axis=False, arm_base="paper-ur5e-complex.toml") for k in (1, 2)),
    # the same, the tool stood on the normal the task estimates from the contact (docs/surface.md)
    BenchScenario("curved-told-flat-estimated", "the paper's curved part told flat, the tool on the normal "
                  "estimated from the contact (workpiece.estimate_normal)", {}, told_wrong=True,
                  arm={"path.kind": "horizontal", "workpiece.reference": "flat", "workpiece.estimate_normal": True},
                  axis=False),
    *(BenchScenario(f"freeform-{k}-estimated", f"freeform-{k}-told-flat, the tool on the normal estimated from "
                    "the contact (workpiece.estimate_normal)", {}, told_wrong=True,
                    arm={"path.kind": "horizontal", "workpiece.reference": "flat", "workpiece.freeform_seed": k,
                         "workpiece.estimate_normal": True},
                    axis=False, arm_base="paper-ur5e-complex.toml") for k in (1, 2)),
    # the same parts told the surface a first pass learned from the contact (sensing.surface_map)
    BenchScenario("curved-told-flat-learned", "the paper's curved part, told the surface oiac-plus learned on "
                  "curved-told-flat-estimated, its path 8 mm longer at each end (workpiece.learn_surface, then "
                  "workpiece.reference = 'map')", {},
                  told_wrong=True, arm={"path.kind": "horizontal"}, axis=False,
                  learn_from="curved-told-flat-estimated"),
    *(BenchScenario(f"freeform-{k}-learned", f"freeform-{k}-told-flat, told the surface oiac-plus learned on "
                    f"freeform-{k}-estimated, its path 8 mm longer at each end (workpiece.learn_surface, then "
                    "workpiece.reference = 'map')", {},
                    told_wrong=True, arm={"path.kind": "horizontal", "workpiece.freeform_seed": k},
                    axis=False, arm_base="paper-ur5e-complex.toml", learn_from=f"freeform-{k}-estimated")
      for k in (1, 2)),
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
    is told the servo lag + transport delay (``oiacp_lag``, s), as the stability analysis or a step
    test of the servo reports it: on the axis servo_lag + delay_steps Ts, its model; on an arm the
    check's step test (``safety.check.measured_stability``: the fitted lag + delay periods Ts).
    No other law has such a key."""
    if law != "oiac-plus":
        return {}
    if sc.robot.plant == "axis":
        return {"oiacp_lag": float(sc.robot.servo_lag + sc.robot.delay_steps * sc.run.Ts)}
    from ..safety.check import measured_stability

    m = measured_stability(sc).get("servo_measured") or {}
    if "servo_lag" not in m:
        return {}
    return {"oiacp_lag": float(m["servo_lag"] + m["delay_steps"] * sc.run.Ts)}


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
    # every law at its tuned gains, those the check before moving calls unstable too: the comparison
    # shows what they do, under the supervisor (a stop is a result: the row says which rule)
    ov = {"controller.law": law, **{f"controller.{k}": v for k, v in {**fixed, **params}.items()},
          **(bs.arm or {}), "run.duration": duration, "safety.allow_unstable": True}
    sc = default_scenario(bs.arm_base).with_overrides(ov)
    known = {f"controller.{k}": v for k, v in law_knowledge(law, sc).items() if k not in params}
    return (sc.with_overrides(known) if known else sc).model_copy(update={"name": bs.name})


def arm_run(sc: Scenario) -> tuple[Any, dict[str, Any] | None]:
    """(RunResult, the safety stop or None): an arm run the supervisor stopped is a result too."""
    try:
        return simulate(sc), None
    except SafetyStop as exc:
        res = exc.partial
        return res, res.safety


# ----------------------------------------------------------------------------------------------
# tuning
# ----------------------------------------------------------------------------------------------
def _grid(law: str, plant: str = "axis") -> list[dict[str, Any]]:
    knobs: list[tuple[str, list[Any]]] = [("B_r", list(B_R_GRID if plant == "axis" else ARM_B_R_GRID))]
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
        grid = [g for g in _grid(law, plant) if all(_accepts(law, ts, g, plant) for ts in tset)]
        cost = np.zeros(len(grid))
        for ts in tset:
            if plant == "axis":
                sc = bench_scenario(ts, law, {}, duration)
                ov = {f"controller.{k}": [g[k] for g in grid] for k in grid[0]}
                cost += _cost(simulate_batch(sc, ov, common_noise=True).metrics)
            else:  # the same seed for every point: the same sensor-noise realisation
                runs = [arm_run(arm_scenario(ts, law, g, duration)) for g in grid]
                cost += np.array([math.inf if stop else _cost(r.metrics) for r, stop in runs])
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
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text("\n".join(lines), encoding="utf-8")
    return p


def _parse_tuned(text: str, where: str) -> dict[str, dict[str, Any]]:
    """The tables of a tuned-parameters TOML file (law -> {key: number}), without the cost.
    Anything else than tables of numbers is a ForcetrackError naming ``where``."""
    from ..errors import ForcetrackError

    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ForcetrackError(f"{where}: not a tuned-parameters TOML file ({e})") from None
    out: dict[str, dict[str, Any]] = {}
    for law, vals in data.items():
        if not isinstance(vals, dict):
            raise ForcetrackError(f"{where}: '{law}' must be a table [\"{law}\"] of numbers (as write_tuned "
                                  f"writes), got {type(vals).__name__} {vals!r}")
        for k, v in vals.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ForcetrackError(f"{where}: [\"{law}\"] {k} = {v!r}: must be a number")
        out[law] = {k: v for k, v in vals.items() if k != "cost"}
    return out


def load_tuned(plant: str = "axis", path: str | Path | None = None) -> dict[str, dict[str, Any]]:
    """Tuned parameters of a plant's benchmark (law -> [controller] keys), without the cost.

    ``path`` None: the packaged ones (``data/tuned.toml``; for the arm ``data/tuned-ur5e.toml`` over
    them: a law the plant's file lacks takes the axis values). ``path``: that TOML file only (the
    format :func:`write_tuned` writes); a missing or unreadable file, or one that is not tables of
    numbers, is a :class:`~forcetrack.errors.ForcetrackError` naming the file."""
    from ..errors import ForcetrackError

    if path is not None:
        p = Path(path)
        try:
            text = p.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise ForcetrackError(f"{p}: tuned-parameters file not found") from None
        except (OSError, UnicodeDecodeError) as e:
            raise ForcetrackError(f"{p}: cannot read the tuned-parameters file ({e})") from None
        return _parse_tuned(text, str(p))

    def read(name: str) -> dict[str, dict[str, Any]]:
        with resources.as_file(resources.files("forcetrack") / "data" / name) as p:
            if not p.is_file():
                return {}
            return _parse_tuned(p.read_text(encoding="utf-8"), str(p))

    out = read(TUNED_FILE)
    if plant != "axis":
        out.update(read(TUNED_FILES[plant]))
    return out


def packaged_tuned_file(plant: str = "axis") -> str:
    """How the benchmark report names the packaged tuned file of a plant (repo-relative)."""
    return f"src/forcetrack/data/{TUNED_FILES.get(plant, TUNED_FILE)}"


# ----------------------------------------------------------------------------------------------
# the benchmark
# ----------------------------------------------------------------------------------------------
@dataclass
class BenchResult:
    """What :func:`run_bench` measured. Each of ``results`` is one (scenario, law) run::

        {"scenario": NAME, "law": LAW, "metrics": {metric key: value, ...}, "F_d": N,
         "resolution": N, "K_e_nominal": N/m, "K_e": N/m, "tuned": {[controller] key: value}}

    plus ``"repeats": n`` where the metrics are the means over n noise realisations (n > 1).
    ``tuned_file``: the tuned-parameters file the run used (None: the packaged one)."""

    plant: str
    quick: bool
    results: list[dict[str, Any]] = field(default_factory=list)
    steps_per_second: dict[str, float] = field(default_factory=dict)
    wall_time: float = 0.0
    tuned_file: str | None = None

    def to_dict(self) -> dict[str, Any]:
        from .. import __version__

        return {"plant": self.plant, "quick": self.quick, "results": self.results,
                "steps_per_second": self.steps_per_second, "wall_time": self.wall_time,
                "tuned_file": self.tuned_file, "forcetrack_version": __version__}

    def __str__(self) -> str:
        return (f"bench ({self.plant}{', quick' if self.quick else ''}): {len(self.results)} runs, "
                f"{len({r['law'] for r in self.results})} laws, {self.wall_time:.1f} s")

    def row(self, scenario: str, law: str) -> dict[str, Any] | None:
        """The result of one (scenario, law) run, or None if it was not run."""
        return next((r for r in self.results if r["scenario"] == scenario and r["law"] == law), None)

    def metric(self, scenario: str, law: str, key: str = "force_error_rms") -> float | None:
        """One metric (``analysis.metrics``) of a (scenario, law) run; None if not run or not measured."""
        r = self.row(scenario, law)
        return None if r is None else r["metrics"].get(key)


#: noise realisations a scenario with a random sensor (noise or gain error) is run over; the
#: metrics are their means. Realisation i is the same for every law (same seed, same batch shape).
NOISE_REPEATS = 8


def noise_repeats(sc: Scenario) -> int:
    """NOISE_REPEATS if the scenario's sensor draws random numbers, else 1."""
    return NOISE_REPEATS if (sc.sensor.noise_std > 0 or sc.sensor.accuracy > 0) else 1


#: m the pass that learns a ``learn_from`` row's surface runs past each end of the row's path
#: (its ``path.margin`` less this). Started off the normal by theta, a pad of radius r touches
#: r sin(theta) ahead of its centre (4.6 mm on freeform-2). The next pass, standing on the normal,
#: touches under its centre, so it needs the surface from its path's very start (docs/surface.md).
LEARN_LEAD = 0.008


class _LearnedMaps:
    """The surfaces the ``learn_from`` rows are told: each learned once by ``oiac-plus`` on its row
    (``workpiece.learn_surface``), over that row's path run ``LEARN_LEAD`` past each end, into a
    temporary folder removed when the benchmark ends."""

    def __init__(self, tuned: Mapping[str, Mapping[str, Any]], duration: float) -> None:
        self.tuned, self.duration = tuned, duration
        self._dir: Any = None
        self._paths: dict[str, str] = {}

    def path(self, name: str) -> str:
        if name not in self._paths:
            import tempfile

            if self._dir is None:
                self._dir = tempfile.TemporaryDirectory(prefix="forcetrack-bench-")
            bs = {b.name: b for b in CATALOG}[name]
            sc = arm_scenario(bs, "oiac-plus", self.tuned.get("oiac-plus", {}), self.duration)
            r, _ = arm_run(sc.with_overrides({"workpiece.learn_surface": True,
                                              "path.margin": max(sc.path.margin - LEARN_LEAD, 0.0)}))
            self._paths[name] = str(r.surface.save(Path(self._dir.name) / f"{name}-surface.csv"))
        return self._paths[name]

    def __enter__(self) -> "_LearnedMaps":
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._dir is not None:
            self._dir.cleanup()


def run_bench(plant: str = "axis", quick: bool = False, laws: Sequence[str] | None = None,
              progress: Callable[[float, str], None] | None = None,
              tuned_path: str | Path | None = None, scenarios: Sequence[str] | None = None) -> BenchResult:
    """Run the catalog x laws; quick: 4 s runs (axis) / 3 s (arm) instead of the full durations.
    ``tuned_path``: the tuned parameters to use (:func:`load_tuned`; None: the packaged ones);
    ``scenarios``: catalog names to run (None: all the plant runs)."""
    from ..errors import ForcetrackError

    laws = list(laws or LAWS)
    if scenarios is not None:
        unknown = sorted(set(scenarios) - {bs.name for bs in CATALOG})
        if unknown:
            raise ForcetrackError(f"run_bench: unknown scenario(s) {', '.join(unknown)}; the catalog has "
                                  + ", ".join(bs.name for bs in CATALOG))
    tuned = load_tuned(plant, tuned_path)
    res = BenchResult(plant, quick, tuned_file=None if tuned_path is None else str(tuned_path))
    t0 = time.perf_counter()
    catalog = [bs for bs in CATALOG if (bs.axis if plant == "axis" else bs.arm is not None)
               and (scenarios is None or bs.name in scenarios)]
    steps = {law: 0 for law in laws}
    wall = {law: 0.0 for law in laws}
    total = len(catalog) * len(laws)
    with _LearnedMaps(tuned, 3.0 if quick else 12.0) as maps:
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
                else:
                    sc = arm_scenario(bs, law, params, 3.0 if quick else 12.0)
                    if bs.learn_from:  # told the surface oiac-plus learned on that row
                        sc = sc.with_overrides({"workpiece.reference": "map",
                                                "workpiece.reference_map": maps.path(bs.learn_from)})
                    reps = 1
                    r, stop = arm_run(sc)
                    wall[law] += r.wall_time
                    steps[law] += int(round(sc.run.duration / sc.run.Ts))
                    m = dict(r.metrics)
                row = {"scenario": bs.name, "law": law, "metrics": m, "F_d": sc.controller.F_d,
                       "resolution": sc.sensor.resolution, "K_e_nominal": sc.controller.K_e_nominal,
                       "K_e": sc.environment.K_e, "tuned": params}
                if plant != "axis" and stop:
                    row["safety_stop"] = {k: stop.get(k) for k in ("rule", "t", "value", "limit")}
                if reps > 1:
                    row["repeats"] = reps
                res.results.append(row)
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
        q = (res.row(s, ours) or {}).get("resolution") or 0.0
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
           f"(`{res.tuned_file or packaged_tuned_file(res.plant)}`). Metrics are on the "
           "true contact force over the steady-state window (docs/json.md)."
           + (" Every arm run goes through the safety supervisor (docs/safety.md), with the check before "
              "moving allowed (`safety.allow_unstable = true`: the comparison shows what each law does at its "
              "tuned gains); runs it stopped: "
              + (", ".join(f"`{r['scenario']}` / `{r['law']}` ({r['safety_stop']['rule']})"
                           for r in res.results if r.get("safety_stop")) or "none")
              + " (the JSON's `safety_stop`)." if res.plant != "axis" else ""), "",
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
    if res.plant != "axis":
        out += ["", "## The tool's largest angle off the real normal (deg), `normal_error_max`", "",
                "Over the track phase, between the tool axis and the real part's normal under the TCP "
                "(docs/json.md): a law acts along the normal it is told; told a flat surface, the tool stays "
                "upright on a curved part.", "",
                "| scenario | " + " | ".join(f"`{l}`" for l in laws) + " |", "|---|" + "---|" * len(laws)]
        for s in scen:
            out.append(f"| `{s}` | " + " | ".join(_fmt(res.metric(s, l, "normal_error_max")) for l in laws) + " |")
    q_res = max((r.get("resolution") or 0.0) for r in res.results)
    ident = [law for law in laws if any(r["law"] == law and r["metrics"].get("stiffness_estimate") is not None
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
        m = r["metrics"]
        oes = _fmt(m["stiffness_estimate"], 4) if m["stiffness_estimate"] is not None else "none"
        out.append(f"| `{law}` | {_fmt(r['F_d'])} | {_fmt(r['K_e_nominal'], 4)} | {oes} | "
                   f"+-{_fmt(m['force_error_max'])} |")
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


#: The Table 2 methods whose law is not implemented here (no row of theirs can be rebuilt).
TABLE2_NOT_IMPLEMENTED = ("Li et al. [16]", "Zhou et al. [33]", "Shen et al. [34]")
#: The benchmark scenario the Table 2 rebuild reads.
TABLE2_SCENARIO = "polishing-10N"


def knowledge_defaults(law: str, sc: Scenario) -> dict[str, Any]:
    """The keys :func:`law_knowledge` tells ``law`` on ``sc``, at the law's own defaults (what the
    law does when nobody tells it): {} for a law that is told nothing."""
    decl = law_parameters()
    return {k: decl[k]["default"] for k in law_knowledge(law, sc)}


def _catalog(name: str) -> BenchScenario:
    return next(b for b in CATALOG if b.name == name)


def _batch_run(bs: BenchScenario, law: str, params: Mapping[str, Any], quick: bool,
               trace: bool = False) -> tuple[Scenario, Any]:
    """One law on one axis catalog scenario exactly as :func:`run_bench` runs it (same duration,
    same noise realisations)."""
    sc = bench_scenario(bs, law, params, 4.0 if quick else None)
    return sc, simulate_batch(sc, members=noise_repeats(sc), trace=trace)


def run_untold(law: str, scenario: str = TABLE2_SCENARIO, quick: bool = False,
               tuned_path: str | Path | None = None) -> dict[str, Any]:
    """``law`` on an axis catalog scenario as in the benchmark (its tuned parameters, the same noise
    realisations), but NOT told what :func:`law_knowledge` tells it (those keys at the law's defaults).
    Returns a result row of :class:`BenchResult`'s shape plus ``"untold": {key: value}``."""
    bs = _catalog(scenario)
    params = dict(load_tuned("axis", tuned_path).get(law, {}))
    untold = knowledge_defaults(law, bench_scenario(bs, law, params, 1.0))
    sc, b = _batch_run(bs, law, {**params, **untold}, quick)
    row = {"scenario": bs.name, "law": law,
           "metrics": {k: to_json_value(np.mean(v)) for k, v in b.metrics.items()},
           "F_d": sc.controller.F_d, "resolution": sc.sensor.resolution,
           "K_e_nominal": sc.controller.K_e_nominal, "K_e": sc.environment.K_e, "tuned": params,
           "untold": untold}
    if b.size > 1:
        row["repeats"] = b.size
    return row


def oiac_vs_admittance(scenario: str = TABLE2_SCENARIO, quick: bool = False,
                       tuned_path: str | Path | None = None) -> dict[str, Any]:
    """``oiac`` (measured force, as the benchmark runs it) beside ``admittance`` with the same
    [controller] values (``oiac``'s tuned ones and its fixed K_r), same scenario, same noise: with the
    measured force the identified K*_e never reaches the command, so the traces agree.

    Returns the largest abs differences over the run and the realisations of the command X_t (m),
    the measured position X_a (m) and the true force F_true (N) (``max_dX_t``, ``max_dX_a``,
    ``max_dF_true``), the largest relative difference of a shared metric (``max_rel_metric``, the
    stiffness estimate left out: only ``oiac`` has one), whether the traces are bit for bit equal
    (``identical``), and the values used (``params``, ``repeats``)."""
    bs = _catalog(scenario)
    params = {**LAW_FIXED.get("oiac", {}), **load_tuned("axis", tuned_path).get("oiac", {})}
    sc_o, bo = _batch_run(bs, "oiac", params, quick, trace=True)
    sc_a, ba = _batch_run(bs, "admittance", params, quick, trace=True)
    if sc_o.controller.force_source != "measured":
        raise ValueError(f"oiac_vs_admittance: the benchmark's oiac runs force_source = "
                         f"{sc_o.controller.force_source!r}, not 'measured'")
    co, ca = bo.trace.columns, ba.trace.columns  # type: ignore[union-attr]
    diff = {f"max_d{k}": float(np.max(np.abs(np.asarray(co[k], float) - np.asarray(ca[k], float))))
            for k in ("X_t", "X_a", "F_true")}
    rel = 0.0
    for k, va in ba.metrics.items():
        if k == "stiffness_estimate":
            continue
        a_, o_ = np.asarray(va, float), np.asarray(bo.metrics[k], float)
        both = np.isfinite(a_) & np.isfinite(o_)
        if not np.array_equal(np.isfinite(a_), np.isfinite(o_)):
            rel = float("inf")
        elif both.any():
            rel = max(rel, float(np.max(np.abs(o_[both] - a_[both]) / np.maximum(np.abs(a_[both]), 1e-300))))
    identical = all(np.array_equal(co[k], ca[k]) for k in ("X_t", "X_a", "F_true"))
    return {**diff, "max_rel_metric": rel, "identical": identical, "params": params, "repeats": bo.size,
            "stiffness_estimate": float(np.mean(bo.metrics["stiffness_estimate"]))}


def reproduce_section6(out_dir: str | Path, reproduction_path: str | Path | None = None,
                       progress: Callable[[float, str], None] | None = None, *, quick: bool = False,
                       laws: Sequence[str] | None = None, tuned_path: str | Path | None = None,
                       scenarios: Sequence[str] | None = None) -> BenchResult:
    """Table 2 rebuilt from the simulated benchmark (the same work for every law), written as the
    ``section6`` block of ``reproduction_path`` (None: ``out_dir/REPRODUCTION.md``; created if
    missing) beside the paper's copied numbers. Also writes ``out_dir/bench.json``.

    ``quick``: 4 s runs; ``laws``, ``scenarios``: subsets of the benchmark's (for tests; the Table 2
    rebuild reads :data:`TABLE2_SCENARIO`); ``tuned_path``: see :func:`run_bench`."""
    from . import reproduction_file, update_marked_block

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    laws = list(laws or LAWS)
    if scenarios is not None and TABLE2_SCENARIO not in scenarios:
        scenarios = [*scenarios, TABLE2_SCENARIO]
    res = run_bench("axis", quick=quick, laws=laws, progress=progress, tuned_path=tuned_path,
                    scenarios=scenarios)
    write_json(res, out / "bench.json")
    extra: dict[str, Any] = {}
    if "oiac-plus" in laws:
        extra["untold"] = run_untold("oiac-plus", TABLE2_SCENARIO, quick, tuned_path)
    if "oiac" in laws:
        extra["oiac_vs_admittance"] = oiac_vs_admittance(TABLE2_SCENARIO, quick, tuned_path)
    rp = reproduction_file(out, reproduction_path)
    update_marked_block(rp, "section6", _section6_markdown(res, quick, extra, out, rp))
    return res


def _rel_path(path: Path, start: Path) -> str:
    import os

    try:
        return Path(os.path.relpath(Path(path).resolve(), start.resolve())).as_posix()
    except ValueError:  # another drive
        return Path(path).resolve().as_posix()


def _section6_markdown(res: BenchResult, quick: bool, extra: Mapping[str, Any] | None = None,
                       out_dir: Path | None = None, repro_path: Path | None = None) -> str:
    extra = extra or {}
    t2 = TABLE2_SCENARIO
    rows = [r for r in res.results if r["scenario"] == t2]
    K_true = rows[0]["K_e"] if rows else float("nan")
    cmd = "forcetrack reproduce section6"
    if out_dir is not None and repro_path is not None:
        cmd += f" --out {_rel_path(out_dir, repro_path.parent)} --reproduction {repro_path.name}"
    laws = [r["law"] for r in rows]
    lines = ["## Sect. 6: the comparison of Table 2, rebuilt for the laws implemented here", "",
             f"Generated by `{cmd}` ({'quick: 4 s runs' if quick else 'full runs'}; "
             "`forcetrack.experiments.bench.reproduce_section6`). Do not edit between the markers.", "",
             "The paper's Table 2 compares numbers copied from four other papers, each measured on "
             "different work (other robots, parts, forces, sensors). As printed:", "",
             "| method | D. force (N) | N. E. S (N/m) | O. E. S (N/m) | force error (N) |", "|---|---|---|---|---|"]
    lines += [f"| {m} | {f} | {n} | {o} | +-{e} |" for m, f, n, o, e in PAPER_TABLE2]
    nl = ", ".join(TABLE2_NOT_IMPLEMENTED[:-1]) + " and " + TABLE2_NOT_IMPLEMENTED[-1]
    lines += ["", f"{nl} are not implemented here, so their rows cannot be rebuilt; for Roveda and Piga [18] "
              "there is only a stand-in, `ekf` (a Roveda-style EKF on the contact's stiffness and place, not "
              "[18]'s sensorless estimator). What follows is the comparison rebuilt for the laws implemented "
              f"here ({len(laws)}: " + ", ".join(f"`{l}`" for l in laws) + ").", "",
              f"Every law on the same simulated work, scenario `{t2}` "
              f"(the paper's polishing setting on the 1-D axis: F_d = 10 N, true K_e = {K_true:g} N/m, "
              "K_e_nominal = 5000 N/m, the curved surface told correctly, FT300-class noise 0.1 N, 0.4 N "
              "vibration at 83 Hz, 8 ms servo lag), each law with its parameters tuned on the separate "
              "tuning set. Force error = the max abs(F - F_d) over the steady-state window (the paper's "
              "'fluctuation'), on the true contact force; O. E. S = the law's stiffness estimate at the end.", "",
              "| method | D. force (N) | N. E. S (N/m) | O. E. S (N/m) | force error (N) | rms (N) | contact lost | B_r (N s/m) |",
              "|---|---|---|---|---|---|---|---|"]

    def table_row(label: str, r: Mapping[str, Any]) -> str:
        m = r["metrics"]
        oes = _fmt(m["stiffness_estimate"], 4) if m["stiffness_estimate"] is not None else "none"
        return (f"| {label} | {_fmt(r['F_d'])} | {_fmt(r['K_e_nominal'], 4)} | {oes} | "
                f"+-{_fmt(m['force_error_max'])} | {_fmt(m['force_error_rms'])} | "
                f"{100 * (m['contact_loss_fraction'] or 0):.0f} % | {_fmt(r['tuned'].get('B_r', 40.0))} |")

    untold = extra.get("untold")
    for r in rows:
        lines.append(table_row(f"`{r['law']}`", r))
        if untold is not None and r["law"] == untold["law"]:
            lines.append(table_row(f"`{r['law']}`, not told the servo lag", untold))
    if rows:
        fmax = [r["metrics"]["force_error_max"] for r in rows]
        best = min(rows, key=lambda r: r["metrics"]["force_error_max"]
                   if r["metrics"]["force_error_max"] is not None else np.inf)
        oiac = next((r for r in rows if r["law"] == "oiac"), None)
        lines += ["", "Reading: on the same work the laws' force bands differ by "
                  f"{_fmt(min(fmax))} to {_fmt(max(fmax))} N; "
                  f"the smallest is `{best['law']}`'s. The paper's ordering of Table 2 (its method best at +-1.25 N "
                  "against +-2 to +-4.5 N) compares different experiments and cannot be read as a comparison of laws. "
                  + (f"Its own method (`oiac`, K_r = {_fmt(oiac['tuned'].get('K_r', LAW_FIXED['oiac']['K_r']))} N/m) "
                     f"reports {_fmt(oiac['metrics']['stiffness_estimate'], 4)} N/m as online "
                     f"stiffness here, against the true {K_true:g} N/m: Eq. 22 returns the nominal value (Sect. 4 block), "
                     "so the paper's 8500 and 9000 N/m cannot be its output." if oiac else "")]
    if untold is not None:
        told = next((r for r in rows if r["law"] == untold["law"]), None)
        bs = _catalog(t2)
        sc = bench_scenario(bs, untold["law"], untold["tuned"])
        known = law_knowledge(untold["law"], sc)
        decl = law_parameters()
        mu = untold["metrics"]

        def val(k: str, v: float) -> str:
            unit = decl[k].get("unit", "")
            return f"{1e3 * v:g} ms" if unit == "s" else f"{v:g} {unit}".rstrip()

        lag = f"the {_fmt(1e3 * sc.robot.servo_lag)} ms servo lag" + (
            f" + {sc.robot.delay_steps} period(s) of delay" if sc.robot.delay_steps else ", no delay")
        lines += ["", f"What each law is told: its tuned parameters, and nothing else, except `{untold['law']}`, "
                  "which alone is also told what a user knows of the robot (`bench.law_knowledge`): "
                  + ", ".join(f"`{k}` = {val(k, v)}" for k, v in known.items())
                  + f" here ({lag}), in its tuning as in the benchmark. Not told (" + ", ".join(
                      f"`{k}` = {val(k, v)}, the law's default" for k, v in untold["untold"].items())
                  + f"; the same tuned parameters and the same {untold.get('repeats', 1)} noise realisations), it "
                  f"gives +-{_fmt(mu['force_error_max'])} N, rms {_fmt(mu['force_error_rms'])} N, contact lost "
                  f"{100 * (mu['contact_loss_fraction'] or 0):.0f} %"
                  + (f" against +-{_fmt(told['metrics']['force_error_max'])} N, rms "
                     f"{_fmt(told['metrics']['force_error_rms'])} N told (not told / told: force error "
                     f"x{_fmt(mu['force_error_max'] / told['metrics']['force_error_max'], 3)}, rms "
                     f"x{_fmt(mu['force_error_rms'] / told['metrics']['force_error_rms'], 3)})"
                     if told and told["metrics"]["force_error_max"] and told["metrics"]["force_error_rms"] else "")
                  + f": the table's row '`{untold['law']}`, not told the servo lag'."]
    ova = extra.get("oiac_vs_admittance")
    if ova is not None:
        adm = next((r for r in rows if r["law"] == "admittance"), None)
        oi = next((r for r in rows if r["law"] == "oiac"), None)
        p = ova["params"]
        same = ("bit for bit" if ova["identical"] else
                f"to floating-point rounding (the two laws add the same terms in another order): largest "
                f"difference over the run and the {ova['repeats']} realisations {ova['max_dX_t']:.1e} m in X_t, "
                f"{ova['max_dF_true']:.1e} N in the true force, relative {ova['max_rel_metric']:.1e} in a metric")
        txt = ("With the measured force (the benchmark's, as in Sect. 4's figures) `oiac` computes exactly what "
               "`admittance` does: Eq. 24's force is the sensor's, dF' = F_d - F + B_r Xdot_d, and the consistent "
               "Eq. 25 is then Eq. 14; the identified stiffness (Eq. 22) never reaches the command. Measured on "
               f"`{t2}` with `oiac`'s values (" + ", ".join(
                   f"{k} = {v:g}" + {"K_r": " N/m", "B_r": " N s/m", "M_r": " N s^2/m"}.get(k, "")
                   for k, v in p.items())
               + f"), `admittance` gives the same trace, {same}.")
        if adm is not None and oi is not None:
            ca = bench_scenario(_catalog(t2), "admittance", adm["tuned"], 1.0).controller
            co = bench_scenario(_catalog(t2), "oiac", oi["tuned"], 1.0).controller
            units = {"M_r": "N s^2/m", "B_r": "N s/m", "K_r": "N/m"}
            dk = [k for k in units if getattr(ca, k) != getattr(co, k)]
            cells = [table_row("", r).split(" | ") for r in (adm, oi)]
            differ = [j for j, (x, y) in enumerate(zip(*cells)) if x != y]
            if differ == [3]:  # only the O. E. S column
                shows = "`oiac`'s row equal to `admittance`'s in every column but O. E. S"
            else:
                shows = "`oiac`'s row beside `admittance`'s"
            txt += (f" In the table above this shows as {shows} (the identified "
                    f"{_fmt(ova['stiffness_estimate'], 4)} N/m, reported and unused)"
                    + ("; the two rows are not the same run only because `admittance` runs "
                       + ", ".join(f"{k} = {getattr(ca, k):g}" for k in dk) + " and `oiac` "
                       + ", ".join(f"{k} = {getattr(co, k):g} {units[k]}" for k in dk)
                       + f" (rms {adm['metrics']['force_error_rms']:.6g} vs "
                       f"{oi['metrics']['force_error_rms']:.6g} N)" if dk else "") + ".")
        lines += ["", txt]
    lost = [r for r in rows if (r["metrics"]["contact_loss_fraction"] or 0) > 0]
    if lost:
        from ..analysis.stability import stability_report

        bs = _catalog(t2)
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
