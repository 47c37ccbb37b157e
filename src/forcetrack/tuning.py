"""Gain tuning under stability margins: ``forcetrack tune`` (docs/tune.md).

The problem: over numeric ``[controller]`` keys (gains), each in a range, minimise the steady RMS
force error (``force_error_rms``, N) over a set of scenarios (1-D axis or arm), its mean (``objective =
"mean"``, default) or its worst (``"max"``) over the set, subject to every scenario's sampled loop
being stable with a phase margin >= ``min_phase_margin`` (deg) and a gain margin >=
``min_gain_margin_db`` (dB), as ``analysis.stability.loop_analysis`` (the analysis
``stability_report`` prints) gives them: keys ``stable``, ``phase_margin_deg``, ``gain_margin_db``.

The search, within a budget of ``trials`` candidates in all:

1. round 0: the scenarios' own values of the keys (when the scenarios agree on them and they lie in
   the ranges: the incumbent), and a scrambled Sobol sample (``scipy.stats.qmc``, seeded by
   ``seed``) over the whole box, half the budget together;
2. rounds 1-3: Sobol samples in a box around the incumbent (the best feasible trial so far, or,
   while none is feasible, the one nearest to feasibility), its width 1/3, 1/9, 1/27 of the ranges
   (in the coordinates the ranges are sampled in: log for a range with LO > 0, else linear), moved
   inside the ranges where it would leave them; the other half of the budget.

Each round runs one batch per axis scenario (``run.simulate_batch``, every candidate at once, all
on the same noise realisation: ``common_noise``, the scenario's ``run.seed``) and, on an arm
scenario, one MuJoCo run per candidate (``run.simulate``, in this process, with the scenario's
``run.seed``: the same noise for every candidate; its check before moving refuses an unstable
loop, which makes the candidate infeasible), and the loop analysis per candidate and scenario
(``loop_analysis(..., search=False)``: the verdict and the margins, without the K_e / B_r scans; on
an arm, of the loop with the arm's servo as its step test measures it, the check's analysis). Candidate values are rounded to 6 significant digits before they run, so the
printed values reproduce the run exactly (``forcetrack simulate SCENARIO --set KEY=VALUE``).

A candidate is feasible when, on every scenario, the run was not stopped by the supervisor, its
error is finite, the loop analysis exists (a law or configuration without a linearisation,
``laws.base.NotLinearizable``, makes the candidate infeasible and says why) and the loop is stable
with both margins at or above the minimums (an infinite margin, no crossover, meets any minimum).
The margins reported for a candidate are its worst over the scenarios.

SI units: gains in their schema units (``forcetrack schema``), errors N, phase margin deg, gain
margin dB, times s. No I/O except :func:`plot_tune` and :func:`write_tune_page`, which write the
file they are given.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .errors import ForcetrackError, SafetyStop
from .scenario import Scenario, simulate_command

__all__ = ["KeyRange", "Trial", "TuneResult", "tune", "parse_keys", "parse_range", "default_range",
           "plot_tune", "write_tune_page", "summary_lines", "DEFAULT_TRIALS", "DEFAULT_MIN_PHASE_MARGIN",
           "DEFAULT_MIN_GAIN_MARGIN_DB", "DEFAULT_SPAN", "OBJECTIVES", "REFINE_ROUNDS", "SIGNIFICANT"]

#: candidates evaluated in all when ``trials`` is not given
DEFAULT_TRIALS = 64
#: deg, the phase margin every scenario's loop must have
DEFAULT_MIN_PHASE_MARGIN = 45.0
#: dB, the gain margin every scenario's loop must have
DEFAULT_MIN_GAIN_MARGIN_DB = 6.0
#: the default range of a key: its value / DEFAULT_SPAN to its value x DEFAULT_SPAN (a decade either side)
DEFAULT_SPAN = 10.0
#: how the per-scenario errors make one number
OBJECTIVES = ("mean", "max")
#: refinement rounds after the first sample; each shrinks the box by REFINE_FACTOR
REFINE_ROUNDS = 3
REFINE_FACTOR = 3.0
#: a best value within this fraction of a range's end (in its sampled coordinates) is said to be at the edge
EDGE = 0.05
#: significant digits of every candidate value
SIGNIFICANT = 6
#: [controller] keys that are not gains: the set-point
_NOT_GAINS = {"F_d": "the desired force, the set-point the error is measured from, not a gain"}


# ----------------------------------------------------------------------------------------------
# keys and ranges
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class KeyRange:
    """The range a key is searched over: [lo, hi] in the key's unit, sampled in log coordinates
    (``log``) or linear ones; ``given``: from ``--range`` (else the default, :func:`default_range`)."""

    key: str
    lo: float
    hi: float
    log: bool
    unit: str
    given: bool

    def to_unit(self, v: np.ndarray) -> np.ndarray:
        """Values -> [0, 1] coordinates."""
        v = np.asarray(v, dtype=float)
        if self.log:
            return (np.log(v) - math.log(self.lo)) / (math.log(self.hi) - math.log(self.lo))
        return (v - self.lo) / (self.hi - self.lo)

    def from_unit(self, u: np.ndarray) -> np.ndarray:
        """[0, 1] coordinates -> values, rounded to SIGNIFICANT digits and kept in [lo, hi]."""
        u = np.asarray(u, dtype=float)
        if self.log:
            v = np.exp(math.log(self.lo) + u * (math.log(self.hi) - math.log(self.lo)))
        else:
            v = self.lo + u * (self.hi - self.lo)
        v = np.array([_round_sig(x) for x in np.ravel(v)]).reshape(np.shape(v))
        return np.minimum(np.maximum(v, self.lo), self.hi)  # only the rounding can step outside

    def to_dict(self) -> dict[str, Any]:
        return {"lo": self.lo, "hi": self.hi, "scale": "log" if self.log else "linear", "unit": self.unit,
                "given": self.given}


def _round_sig(x: float) -> float:
    return float(f"{float(x):.{SIGNIFICANT}g}")


def _controller_fields() -> dict[str, Any]:
    from .scenario import ControllerConfig

    return ControllerConfig.model_fields


def _bounds(name: str) -> dict[str, float]:
    """The schema's bounds of [controller] ``name``: {"gt"|"ge"|"lt"|"le": value}."""
    out: dict[str, float] = {}
    for m in _controller_fields()[name].metadata:
        for attr in ("gt", "ge", "lt", "le"):
            v = getattr(m, attr, None)
            if v is not None:
                out[attr] = float(v)
    return out


def _unit(name: str) -> str:
    info = _controller_fields()[name]
    return str((info.json_schema_extra or {}).get("unit", ""))  # type: ignore[union-attr]


def parse_keys(text: str | Sequence[str]) -> list[str]:
    """``"controller.B_r,controller.K_r"`` (or a list of such strings) -> the keys, checked: each a
    numeric [controller] key of the schema, none twice, not the set-point F_d. One-line
    ForcetrackError otherwise."""
    parts = [text] if isinstance(text, str) else list(text)
    keys = [k.strip() for p in parts for k in p.split(",")]
    if not keys or any(not k for k in keys):
        raise ForcetrackError(f"tune: --keys {','.join(parts)!r}: give comma-separated keys, e.g. "
                              "controller.B_r,controller.K_r")
    from .scenario import _ControllerBase  # the keys every law shares (a law's own: forcetrack schema)

    fields = _controller_fields()
    numeric = [n for n, f in fields.items() if f.annotation in (float, int)]
    shared = ", ".join(f"controller.{n}" for n, f in _ControllerBase.model_fields.items()
                       if f.annotation in (float, int) and n not in _NOT_GAINS)
    allowed = f"numeric keys: {shared}, or a law's own (forcetrack schema)"
    for key in keys:
        section, _, name = key.partition(".")
        if section != "controller" or not name:
            raise ForcetrackError(f"tune: --keys {key}: tune varies [controller] gains only; {allowed}")
        if name not in fields:
            raise ForcetrackError(f"tune: --keys {key}: not a [controller] key; {allowed}")
        if name not in numeric:
            from .scenario import _allowed_text  # the schema's own wording of what the key takes

            raise ForcetrackError(f"tune: --keys {key}: not numeric ({_allowed_text(fields[name])}); tune varies "
                                  "numeric gains")
        if name in _NOT_GAINS:
            raise ForcetrackError(f"tune: --keys {key}: {_NOT_GAINS[name]}; set it with --set {key}=VALUE")
        if keys.count(key) > 1:
            raise ForcetrackError(f"tune: --keys {key}: given twice")
    return keys


def parse_range(text: str) -> tuple[str, float, float, bool | None]:
    """``"controller.B_r=10:400"`` (optionally ``:log`` or ``:lin`` after HI) -> (key, lo, hi,
    log or None for the default scale). One-line ForcetrackError for anything else; the key and the
    bounds are checked against the keys and the schema by :func:`tune`."""
    what = f"tune: --range {text!r}"
    key, eq, spec = text.partition("=")
    parts = spec.split(":")
    if not eq or not key.strip() or len(parts) not in (2, 3):
        raise ForcetrackError(f"{what}: must be KEY=LO:HI (or KEY=LO:HI:log|lin), e.g. controller.B_r=10:400")
    try:
        lo, hi = float(parts[0]), float(parts[1])
    except ValueError:
        raise ForcetrackError(f"{what}: LO and HI must be numbers, got {parts[0]!r} and {parts[1]!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ForcetrackError(f"{what}: LO and HI must be finite numbers")
    if not lo < hi:
        raise ForcetrackError(f"{what}: LO = {lo:g} must be below HI = {hi:g}")
    scale: bool | None = None
    if len(parts) == 3:
        if parts[2] not in ("log", "lin"):
            raise ForcetrackError(f"{what}: the scale {parts[2]!r} must be 'log' or 'lin'")
        scale = parts[2] == "log"
        if scale and lo <= 0.0:
            raise ForcetrackError(f"{what}: a log scale needs LO > 0, got LO = {lo:g}")
    return key.strip(), lo, hi, scale


def default_range(key: str, values: Sequence[float]) -> tuple[float, float]:
    """The range of ``key`` when none is given: from the smallest of the scenarios' ``values`` /
    DEFAULT_SPAN to the largest x DEFAULT_SPAN, within the key's schema bounds. A value <= 0 has no
    such decade: a one-line ForcetrackError asking for --range."""
    name = key.split(".", 1)[1]
    if min(values) <= 0.0:
        raise ForcetrackError(f"tune: {key} = {min(values):g} in a scenario: no default range around a value "
                              f"<= 0; give --range {key}=LO:HI")
    lo, hi = min(values) / DEFAULT_SPAN, max(values) * DEFAULT_SPAN
    b = _bounds(name)
    if "ge" in b:
        lo = max(lo, b["ge"])
    if "gt" in b and lo <= b["gt"]:
        lo = b["gt"] + abs(b["gt"]) * 1e-9 + (1e-12 if b["gt"] == 0 else 0.0)
    if "le" in b:
        hi = min(hi, b["le"])
    if "lt" in b and hi >= b["lt"]:
        hi = b["lt"] - abs(b["lt"]) * 1e-6
    if not lo < hi:
        raise ForcetrackError(f"tune: {key}: no default range within its bounds; give --range {key}=LO:HI")
    return _round_sig(lo), _round_sig(hi)


def _ranges(scenarios: Sequence[Scenario], keys: Sequence[str],
            given: Mapping[str, tuple[float, float, bool | None]]) -> list[KeyRange]:
    for key in given:
        if key not in keys:
            raise ForcetrackError(f"tune: --range {key}: not one of --keys ({', '.join(keys)})")
    out = []
    for key in keys:
        name = key.split(".", 1)[1]
        if key in given:
            lo, hi, scale = given[key]
            for sc in scenarios:  # the schema's bounds, as a scenario's value would be checked
                for v in (lo, hi):
                    try:
                        sc.with_overrides({key: v})
                    except ForcetrackError as exc:
                        raise ForcetrackError(f"tune: --range {key}={lo:g}:{hi:g}: {exc}") from None
            log = (lo > 0.0) if scale is None else scale
            out.append(KeyRange(key, float(lo), float(hi), log, _unit(name), True))
        else:
            lo, hi = default_range(key, [float(getattr(sc.controller, name)) for sc in scenarios])
            out.append(KeyRange(key, lo, hi, True, _unit(name), False))
    return out


def _check_scenarios(scenarios: Sequence[Scenario], keys: Sequence[str]) -> None:
    from .laws import law_parameters

    if not scenarios:
        raise ForcetrackError("tune: give at least one SCENARIO")
    names = [sc.name for sc in scenarios]
    for sc in scenarios:
        if names.count(sc.name) > 1:
            raise ForcetrackError(f"tune: scenario {sc.name!r} given twice (each scenario once, by name)")
    own = law_parameters()
    for key in keys:
        name = key.split(".", 1)[1]
        for sc in scenarios:
            if name in own and sc.controller.law not in own[name]["laws"]:
                raise ForcetrackError(f"tune: --keys {key}: not a key of law {sc.controller.law!r} in scenario "
                                      f"{sc.name!r} (it belongs to {', '.join(own[name]['laws'])})")


# ----------------------------------------------------------------------------------------------
# trials
# ----------------------------------------------------------------------------------------------
@dataclass
class Trial:
    """One candidate: its ``values`` (key -> value, the key's unit), the ``errors`` per scenario
    (force_error_rms, N; None when the supervisor stopped the run or it has no steady window),
    ``objective`` (N; None when an error is missing), the loop analysis per scenario (``margins``:
    stable, spectral_radius, phase_margin_deg, gain_margin_db, gain_margin, or ``analysis``: why
    there is none), the worst margins over the scenarios (deg, dB; inf: no crossover; None: none),
    ``feasible`` and, when not, ``why``."""

    index: int
    round: int
    values: dict[str, float]
    baseline: bool = False
    errors: dict[str, float | None] = field(default_factory=dict)
    objective: float | None = None
    margins: dict[str, dict[str, Any]] = field(default_factory=dict)
    stable: bool = False
    phase_margin_deg: float | None = None
    gain_margin_db: float | None = None
    feasible: bool = False
    why: str | None = None
    violation: float = math.inf

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (non-finite numbers as None)."""
        return {"trial": self.index, "round": self.round, "baseline": self.baseline, "values": dict(self.values),
                "force_error_rms": _jf(self.objective), "errors": {k: _jf(v) for k, v in self.errors.items()},
                "stable": self.stable, "phase_margin_deg": _jf(self.phase_margin_deg),
                "gain_margin_db": _jf(self.gain_margin_db), "feasible": self.feasible, "why": self.why,
                "margins": {s: {k: (_jf(v) if isinstance(v, float) else v) for k, v in m.items()}
                            for s, m in self.margins.items()}}


def _jf(x: Any) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


@dataclass
class TuneResult:
    """What :func:`tune` found: every trial, the best feasible one (None when none is), the one
    nearest to feasibility when none is (``best_infeasible``), the scenarios' own values as a trial
    (``baseline``, when evaluated), and the problem as posed."""

    scenarios: list[str]
    keys: list[str]
    ranges: list[KeyRange]
    objective: str
    min_phase_margin: float
    min_gain_margin_db: float
    seed: int
    trials: list[Trial]
    best: Trial | None
    best_infeasible: Trial | None
    baseline: Trial | None
    baseline_note: str
    wall_time: float
    #: each scenario as it ran (``Scenario.to_dict``), by name
    configs: dict[str, Any] = field(default_factory=dict)

    @property
    def feasible_count(self) -> int:
        return sum(t.feasible for t in self.trials)

    def to_dict(self) -> dict[str, Any]:
        """The body of the ``tune`` JSON document (docs/json.md)."""
        return {
            "scenarios": list(self.scenarios), "keys": list(self.keys),
            "ranges": {r.key: r.to_dict() for r in self.ranges},
            "objective": self.objective, "min_phase_margin_deg": self.min_phase_margin,
            "min_gain_margin_db": self.min_gain_margin_db, "seed": self.seed,
            "trials_evaluated": len(self.trials), "feasible": self.feasible_count,
            "best": None if self.best is None else self.best.to_dict(),
            "best_infeasible": None if self.best_infeasible is None else self.best_infeasible.to_dict(),
            "baseline": None if self.baseline is None else self.baseline.to_dict(),
            "trials": [t.to_dict() for t in self.trials],
            "wall_time": self.wall_time,
            "configs": self.configs,
        }


def _margins_of(sc: Scenario) -> dict[str, Any]:
    """The loop analysis's verdict and margins for one scenario (``loop_analysis``, no scans); on
    an arm, of its loop with the servo as the step test measures it (``analysis.servo
    .arm_axis_equivalent``, the check before moving's analysis; measured once per arm)."""
    from .analysis.stability import loop_analysis

    if sc.robot.plant != "axis":
        from .analysis.servo import arm_axis_equivalent

        axis, info = arm_axis_equivalent(sc)
        if axis is None:
            return {"stable": None, "analysis": info["note"]}
        sc = axis
    try:
        la = loop_analysis(sc, search=False)
    except ForcetrackError as exc:  # NotLinearizable and kin: no analysis, said as it is
        return {"stable": None, "analysis": str(exc)}
    f = lambda x: None if x is None else float(x)  # noqa: E731
    return {"stable": bool(la.stable), "spectral_radius": float(la.spectral_radius),
            "phase_margin_deg": f(la.phase_margin_deg), "gain_margin_db": f(la.gain_margin_db),
            "gain_margin": f(la.gain_margin)}


def _errors(sc: Scenario, keys: Sequence[str], cands: Sequence[Trial]) -> list[tuple[float | None, str | None]]:
    """force_error_rms of every candidate on ``sc``, one batch, the same noise realisation for all:
    (error or None, why none)."""
    from .run import simulate_batch

    if sc.robot.plant != "axis":
        return [_arm_error(sc.with_overrides(t.values)) for t in cands]
    ov = {k: [t.values[k] for t in cands] for k in keys}
    try:
        b = simulate_batch(sc, ov, common_noise=True)
    except SafetyStop as exc:  # the whole batch stopped (a non-finite command): each on its own
        if len(cands) == 1:
            return [(None, f"{sc.name}: {exc}")]
        return [e for t in cands for e in _errors(sc, keys, [t])]
    err = np.asarray(b.metrics["force_error_rms"], dtype=float)
    s = b.safety or {}
    stopped = np.asarray(s.get("stopped", np.zeros(len(cands), bool)))
    out: list[tuple[float | None, str | None]] = []
    for i in range(len(cands)):
        if np.ndim(stopped) and bool(stopped[i]):
            out.append((None, f"{sc.name}: stopped by the supervisor ({s['reason'][i]})"))
        elif not math.isfinite(err[i]):
            out.append((None, f"{sc.name}: no finite force_error_rms"))
        else:
            out.append((float(err[i]), None))
    return out


def _arm_error(sc: Scenario) -> tuple[float | None, str | None]:
    """force_error_rms of one arm run (``run.simulate``: the check before moving, the supervisor;
    the scenario's ``run.seed``, so every candidate meets the same noise): (error or None, why)."""
    from .errors import ScenarioError
    from .run import simulate

    try:
        res = simulate(sc)
    except SafetyStop as exc:
        return None, f"{sc.name}: stopped by the supervisor ({exc})"
    except ScenarioError as exc:  # refused before moving (an unstable loop, an F_d it cannot press)
        return None, f"{sc.name}: refused before moving ({exc})"
    err = res.metrics.get("force_error_rms")
    if err is None or not math.isfinite(float(err)):
        return None, f"{sc.name}: no finite force_error_rms"
    return float(err), None


def _judge(t: Trial, names: Sequence[str], objective: str, min_pm: float, min_gm: float,
           whys: Sequence[str]) -> None:
    """Fill the trial's objective, worst margins, feasibility, why and violation (0 when feasible:
    the sum over scenarios of the margins' shortfalls relative to the minimums, +1000 per
    scenario unstable, without analysis or without an error)."""
    reasons = list(whys)
    viol = 0.0
    pms, gms, stable = [], [], True
    for name in names:
        m = t.margins[name]
        if m.get("stable") is None:
            reasons.append(f"{name}: no loop analysis ({m['analysis']})")
            viol += 1e3
            stable = False
            continue
        if not m["stable"]:
            reasons.append(f"{name}: loop unstable (spectral radius {m['spectral_radius']:.6g})")
            viol += 1e3
            stable = False
        pm = m["phase_margin_deg"]
        gm = m["gain_margin_db"]
        pms.append(-math.inf if pm is None else pm)
        gms.append(-math.inf if gm is None else gm)
        if m["stable"]:
            if pm is None or pm < min_pm:
                reasons.append(f"{name}: phase margin {_fmt(pm, ' deg')} < {min_pm:g} deg")
                viol += 1e3 if pm is None else (min_pm - pm) / max(min_pm, 1.0)
            if gm is None or gm < min_gm:
                reasons.append(f"{name}: gain margin {_fmt(gm, ' dB')} < {min_gm:g} dB")
                viol += 1e3 if gm is None else (min_gm - gm) / max(min_gm, 1.0)
    errs = [t.errors[n] for n in names]
    if any(e is None for e in errs):
        viol += 1e3
        t.objective = None
    else:
        t.objective = float(np.mean(errs)) if objective == "mean" else float(np.max(errs))
    t.stable = stable
    t.phase_margin_deg = min(pms) if pms else None
    t.gain_margin_db = min(gms) if gms else None
    if t.phase_margin_deg == -math.inf:
        t.phase_margin_deg = None
    if t.gain_margin_db == -math.inf:
        t.gain_margin_db = None
    t.feasible = not reasons
    t.why = None if t.feasible else "; ".join(reasons)
    t.violation = 0.0 if t.feasible else viol


def _fmt(x: float | None, unit: str = "") -> str:
    if x is None:
        return "none"
    if math.isinf(x):
        return f"inf{unit}"
    return f"{x:.4g}{unit}"


def _rank_feasible(t: Trial) -> tuple[float, int]:
    return (t.objective if t.objective is not None else math.inf, t.index)


def _rank_infeasible(t: Trial) -> tuple[float, float, int]:
    return (t.violation, t.objective if t.objective is not None else math.inf, t.index)


def _incumbent(trials: Sequence[Trial]) -> Trial | None:
    feas = [t for t in trials if t.feasible]
    if feas:
        return min(feas, key=_rank_feasible)
    return min(trials, key=_rank_infeasible) if trials else None


def _sobol(d: int, n: int, rng: np.random.Generator) -> np.ndarray:
    from scipy.stats import qmc

    with warnings.catch_warnings():  # the balance warning for n not a power of 2: we want n points
        warnings.simplefilter("ignore")
        return qmc.Sobol(d, scramble=True, rng=rng).random(n)


def _round_sizes(trials: int, first: int) -> list[int]:
    """Candidates per refinement round (up to REFINE_ROUNDS rounds, the rest of the budget)."""
    rest = trials - first
    if rest <= 0:
        return []
    k = min(REFINE_ROUNDS, rest)
    return [rest // k + (1 if i < rest % k else 0) for i in range(k)]


def tune(scenarios: Sequence[Scenario], keys: Sequence[str] | str = ("controller.B_r",),
         ranges: Mapping[str, tuple[float, float] | tuple[float, float, bool | None]] | None = None, *,
         objective: str = "mean", min_phase_margin: float = DEFAULT_MIN_PHASE_MARGIN,
         min_gain_margin_db: float = DEFAULT_MIN_GAIN_MARGIN_DB, trials: int = DEFAULT_TRIALS, seed: int = 0,
         progress: Callable[[float, str], None] | None = None) -> TuneResult:
    """Tune ``keys`` ([controller] gains, e.g. ``["controller.B_r", "controller.K_r"]``) on the axis
    ``scenarios``: the values in ``ranges`` (key -> (lo, hi) or (lo, hi, log); default
    :func:`default_range`) that minimise the ``objective`` ("mean" or "max" over the scenarios) of
    force_error_rms (N), subject to every scenario's loop being stable with phase margin >=
    ``min_phase_margin`` (deg) and gain margin >= ``min_gain_margin_db`` (dB), with ``trials``
    candidates in all (see the module doc for the search), ``seed`` seeding the sampler (the noise
    is each scenario's ``run.seed``). ``progress(fraction, message)`` is called after each batch.

    Returns a :class:`TuneResult`; ``best`` is None when no trial is feasible (then
    ``best_infeasible`` is the one nearest to it). Bad input is a one-line ForcetrackError."""
    t0 = time.perf_counter()
    keys = parse_keys(keys if isinstance(keys, str) else ",".join(keys))
    if objective not in OBJECTIVES:
        raise ForcetrackError(f"tune: objective {objective!r}: must be one of {', '.join(OBJECTIVES)}")
    if isinstance(trials, bool) or not isinstance(trials, (int, np.integer)) or trials < 1:
        raise ForcetrackError(f"tune: trials = {trials!r}: must be a whole number >= 1")
    if not (math.isfinite(min_phase_margin) and 0.0 <= min_phase_margin < 180.0):
        raise ForcetrackError(f"tune: minimum phase margin = {min_phase_margin:g}°: must be >= 0 and < 180 deg")
    if not (math.isfinite(min_gain_margin_db) and min_gain_margin_db >= 0.0):
        raise ForcetrackError(f"tune: minimum gain margin = {min_gain_margin_db:g} dB: must be a finite number >= 0 dB")
    scenarios = list(scenarios)
    _check_scenarios(scenarios, keys)
    given = {}
    for k, r in (ranges or {}).items():
        lo, hi, *rest = r
        given[k] = (float(lo), float(hi), rest[0] if rest else None)
    rngs = _ranges(scenarios, keys, given)
    names = [sc.name for sc in scenarios]
    rng = np.random.default_rng(seed)
    d = len(keys)
    all_trials: list[Trial] = []

    # the scenarios' own values: the incumbent, when they agree and lie in the ranges
    own = [[float(getattr(sc.controller, k.split(".", 1)[1])) for k in keys] for sc in scenarios]
    baseline_note = ""
    first: list[Trial] = []
    if any(o != own[0] for o in own):
        baseline_note = "the scenarios' own values differ: no baseline trial"
    elif not all(r.lo <= v <= r.hi for r, v in zip(rngs, own[0])):
        baseline_note = "the scenarios' own values lie outside the ranges: not evaluated"
    else:
        first.append(Trial(0, 0, dict(zip(keys, own[0])), baseline=True))
    n_first = max(1, math.ceil(trials / 2))
    sizes = _round_sizes(trials, n_first)

    def sample(n: int, lo_u: np.ndarray, width: float, rnd: int) -> list[Trial]:
        u = lo_u + width * _sobol(d, n, rng)
        cols = [r.from_unit(u[:, j]) for j, r in enumerate(rngs)]
        return [Trial(len(all_trials) + len(first) * (rnd == 0) + i, rnd,
                      {k: float(cols[j][i]) for j, k in enumerate(keys)}) for i in range(n)]

    total = trials * len(scenarios)
    done = 0

    def evaluate(cands: list[Trial], rnd: int) -> None:
        nonlocal done
        whys: list[list[str]] = [[] for _ in cands]
        for sc in scenarios:
            for i, (e, why) in enumerate(_errors(sc, keys, cands)):
                cands[i].errors[sc.name] = e
                if why:
                    whys[i].append(why)
            for t in cands:
                t.margins[sc.name] = _margins_of(sc.with_overrides(t.values))
            done += len(cands)
            if progress:
                progress(done / total, f"round {rnd}, {sc.name}")
        for t, w in zip(cands, whys):
            _judge(t, names, objective, min_phase_margin, min_gain_margin_db, w)
        all_trials.extend(cands)

    n_sobol = n_first - len(first)
    cands = first + (sample(n_sobol, np.zeros(d), 1.0, 0) if n_sobol > 0 else [])
    evaluate(cands, 0)
    for name in names:  # a law or configuration with no analysis at any of these gains: refused
        ms = [t.margins[name] for t in all_trials]
        if all(m.get("stable") is None for m in ms):
            raise ForcetrackError(f"tune: scenario {name!r}: no candidate's loop can be analysed ({ms[0]['analysis']}); "
                                  "tune needs the margins: use a scenario forcetrack stability analyses")
    width = 1.0
    for rnd, n in enumerate(sizes, start=1):
        width /= REFINE_FACTOR
        inc = _incumbent(all_trials)
        centre = np.array([r.to_unit(inc.values[r.key]) for r in rngs])
        lo_u = np.clip(centre - width / 2.0, 0.0, 1.0 - width)
        evaluate(sample(n, lo_u, width, rnd), rnd)

    feas = [t for t in all_trials if t.feasible]
    best = min(feas, key=_rank_feasible) if feas else None
    best_inf = None if feas else min(all_trials, key=_rank_infeasible)
    base = next((t for t in all_trials if t.baseline), None)
    return TuneResult(names, keys, rngs, objective, float(min_phase_margin), float(min_gain_margin_db), int(seed),
                      all_trials, best, best_inf, base, baseline_note, time.perf_counter() - t0,
                      {sc.name: sc.to_dict() for sc in scenarios})


# ----------------------------------------------------------------------------------------------
# reporting
# ----------------------------------------------------------------------------------------------
def _describe(r: TuneResult, t: Trial, label: str) -> list[str]:
    units = {k.key: k.unit for k in r.ranges}
    own = ", the scenarios' own values" if t.baseline else ""
    lines = [f"{label} (trial {t.index}{own}):"]
    for k, v in t.values.items():
        lines.append(f"  {k:<28} {v:.{SIGNIFICANT}g} {units[k]}".rstrip())
    err = "null" if t.objective is None else f"{t.objective:.6g}"
    lines.append(f"  {'force_error_rms (' + r.objective + ')':<28} {err} N")
    if len(t.errors) > 1:
        for s, e in t.errors.items():
            lines.append(f"    {s:<26} {'null' if e is None else f'{e:.6g}'} N")
    lines.append(f"  {'phase_margin_deg (worst)':<28} {_fmt(t.phase_margin_deg, ' deg')}")
    lines.append(f"  {'gain_margin_db (worst)':<28} {_fmt(t.gain_margin_db, ' dB')}")
    if t.why:
        lines.append(f"  infeasible: {t.why}")
    return lines


def summary_lines(r: TuneResult, sources: Sequence[str] | None = None, sets: Sequence[str] = ()) -> list[str]:
    """What ``forcetrack tune`` prints: the problem, how many trials were feasible, the best
    trial's values, error and margins (or the nearest to feasible), the scenarios' own values, and
    the command that reproduces the best one on each scenario (``sources``: how each scenario was
    named, a file or a built-in name, default its name; ``sets``: the ``--set`` overrides it was
    tuned with)."""
    lines = [f"tune {', '.join(r.scenarios)}: {len(r.trials)} trials, {r.feasible_count} feasible (stable, "
             f"phase margin >= {r.min_phase_margin:g} deg, gain margin >= {r.min_gain_margin_db:g} dB on every "
             f"scenario); objective: {r.objective} force_error_rms; {r.wall_time:.3g} s"]
    if r.best is not None:
        lines += _describe(r, r.best, "best")
    elif r.best_infeasible is not None:
        lines += _describe(r, r.best_infeasible, "no feasible trial; nearest to feasible")
    if r.baseline is not None and r.baseline is not r.best:
        b = r.baseline
        vals = ", ".join(f"{k} {v:g}" for k, v in b.values.items())
        lines.append(f"the scenarios' own values ({vals}): force_error_rms "
                     f"{'null' if b.objective is None else f'{b.objective:.6g}'} N, phase margin "
                     f"{_fmt(b.phase_margin_deg, ' deg')}, gain margin {_fmt(b.gain_margin_db, ' dB')}, "
                     f"{'feasible' if b.feasible else 'infeasible'}")
    elif r.baseline_note:
        lines.append(r.baseline_note)
    if r.best is not None:
        for k in r.ranges:
            u = float(k.to_unit(r.best.values[k.key]))
            if u <= EDGE or u >= 1.0 - EDGE:
                lines.append(f"note: the best {k.key} = {r.best.values[k.key]:g} is at the {'low' if u <= EDGE else 'high'} "
                             f"end of its range [{k.lo:g}, {k.hi:g}] {k.unit}: widen --range {k.key}=LO:HI to look further")
        best = [f"{k}={v:.{SIGNIFICANT}g}" for k, v in r.best.values.items()]
        for src in (sources or r.scenarios):
            lines.append(f"reproduce: {simulate_command(src, [*sets, *best])}")
    return lines


def _plot_xy(trials: Sequence[Trial], attr: str) -> tuple[np.ndarray, np.ndarray, float]:
    """(margin, error) of the trials that have both, infinite margins drawn at a right edge."""
    x = np.array([math.nan if getattr(t, attr) is None else getattr(t, attr) for t in trials], dtype=float)
    y = np.array([math.nan if t.objective is None else t.objective for t in trials], dtype=float)
    fin = x[np.isfinite(x)]
    edge = (float(fin.max()) + 0.1 * max(float(np.ptp(fin)), 1.0)) if fin.size else 1.0
    x = np.where(np.isposinf(x), edge, x)
    return x, y, edge


def plot_tune(r: TuneResult, path: str | Path) -> Path:
    """The trade-off (PNG): the error of every trial against its worst phase margin (left) and gain
    margin (right), feasible and infeasible marked, the minimums dashed, the best circled, the
    scenarios' own values starred. Trials without an error or a margin are not drawn (counted in the
    title); an infinite margin is drawn at the right edge."""
    from .plots import new_figure, save_figure

    fig, axes = new_figure(1, 2, 11.0, 4.4)
    feas = np.array([t.feasible for t in r.trials])
    drawn = 0
    for ax, attr, mn, label in ((axes[0, 0], "phase_margin_deg", r.min_phase_margin, "phase margin (deg)"),
                                (axes[0, 1], "gain_margin_db", r.min_gain_margin_db, "gain margin (dB)")):
        x, y, edge = _plot_xy(r.trials, attr)
        ok = np.isfinite(x) & np.isfinite(y) & (y > 0)
        drawn = max(drawn, int(ok.sum()))
        ax.scatter(x[ok & feas], y[ok & feas], s=18, color="#2ca02c", label="feasible", zorder=3)
        ax.scatter(x[ok & ~feas], y[ok & ~feas], s=22, marker="x", color="#d62728", label="infeasible", zorder=2)
        ax.axvline(mn, color="#555555", ls="--", lw=1, label=f"minimum, {mn:g} {label.split('(')[1][:-1]}")
        for t, style in ((r.baseline, dict(marker="*", s=160, facecolors="none", edgecolors="#1f77b4",
                                            label="scenarios' own values")),
                         (r.best, dict(marker="o", s=240, facecolors="none", edgecolors="black", lw=1.6,
                                       label="best"))):
            if t is not None:
                i = r.trials.index(t)
                if ok[i]:
                    ax.scatter([x[i]], [y[i]], zorder=4, **style)
        ax.set_xlabel(label + (f"; inf drawn at {edge:.3g}" if np.isposinf(
            [getattr(t, attr) or 0.0 for t in r.trials]).any() else ""))
        ax.set_ylabel(f"force_error_rms, {r.objective} over the scenarios (N)")
        if ok.any():
            ax.set_yscale("log")
        else:
            ax.text(0.5, 0.5, "no trial has both an error and this margin", ha="center", va="center",
                    transform=ax.transAxes)
        ax.grid(True, which="both", alpha=0.3)
    axes[0, 1].legend(fontsize=8, loc="best")
    missing = len(r.trials) - drawn
    fig.suptitle(f"tune {', '.join(r.scenarios)}: {len(r.trials)} trials, {r.feasible_count} feasible"
                 + (f" ({missing} not drawn: no error or no margin)" if missing else ""), fontsize=10)
    return save_figure(fig, path)


def write_tune_page(r: TuneResult, path: str | Path) -> Path:
    """The same trade-off as an interactive page (plotly, ``pages.Page``): hover shows each trial's
    values, errors and why it is infeasible; then the best trial and the problem as tables."""
    import plotly.graph_objects as go

    from .pages import Page, layout

    page = Page(f"tune: {', '.join(r.scenarios)}",
                f"{len(r.trials)} trials, {r.feasible_count} feasible; objective: {r.objective} force_error_rms; "
                f"phase margin >= {r.min_phase_margin:g} deg, gain margin >= {r.min_gain_margin_db:g} dB")
    for attr, mn, label, div in (("phase_margin_deg", r.min_phase_margin, "phase margin (deg)", "pm"),
                                 ("gain_margin_db", r.min_gain_margin_db, "gain margin (dB)", "gm")):
        x, y, edge = _plot_xy(r.trials, attr)
        fig = go.Figure()
        for flag, name, sym, col in ((True, "feasible", "circle", "#2ca02c"), (False, "infeasible", "x", "#d62728")):
            idx = [i for i, t in enumerate(r.trials) if t.feasible == flag and math.isfinite(x[i])
                   and math.isfinite(y[i])]
            text = ["<br>".join([f"trial {r.trials[i].index} (round {r.trials[i].round})"]
                                + [f"{k} = {v:g}" for k, v in r.trials[i].values.items()]
                                + ([r.trials[i].why] if r.trials[i].why else [])) for i in idx]
            fig.add_trace(go.Scatter(x=[x[i] for i in idx], y=[y[i] for i in idx], mode="markers", name=name,
                                     marker={"symbol": sym, "color": col, "size": 8}, text=text,
                                     hovertemplate="%{text}<br>error %{y:.4g} N<br>margin %{x:.4g}<extra></extra>"))
        if r.best is not None:
            i = r.trials.index(r.best)
            fig.add_trace(go.Scatter(x=[x[i]], y=[y[i]], mode="markers", name="best",
                                     marker={"symbol": "circle-open", "size": 20, "color": "black",
                                             "line": {"width": 2}}, hoverinfo="skip"))
        fig.add_vline(x=mn, line_dash="dash", line_color="#555555")
        fig.update_layout(**layout(xaxis_title=label, yaxis_title="force_error_rms (N)", yaxis_type="log",
                                   hovermode="closest", height=420))
        page.figure(fig, div, f"error against the worst {label} over the scenarios; the dashed line is the minimum"
                    + ("; an infinite margin is drawn at the right edge" if np.isposinf(
                        [getattr(t, attr) or 0.0 for t in r.trials]).any() else ""))
    page.heading("Result")
    page.pre("\n".join(summary_lines(r)))
    page.table(["key", "lo", "hi", "scale", "unit", "from"],
               [[k.key, f"{k.lo:g}", f"{k.hi:g}", "log" if k.log else "linear", k.unit,
                 "--range" if k.given else "default"] for k in r.ranges])
    return page.write(path, "tune: the page")
