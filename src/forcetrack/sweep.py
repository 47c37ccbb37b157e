"""Parameter sweeps: one scenario, many members that differ in numeric keys (``forcetrack sweep``).

A sweep is a scenario and a set of varied keys: ``--grid KEY=a:b:n`` (n points from a to b, both
included: ``numpy.linspace``) or ``--grid KEY=v1,v2,...`` (a list); several grids give their
Cartesian product (the last key varies fastest, as ``itertools.product``), or ``--random N`` draws N
members uniformly within each ``a:b`` (a list: one of its values), reproducible from ``--seed``.

Every member is reproducible on its own: member m runs with its own ``run.seed`` (a column of the
results) and draws its sensor noise and gain error from its own generator
(``simulate_batch(seeds=...)``), so ``forcetrack simulate SCENARIO --set KEY=VALUE ... --set
run.seed=SEED`` gives its metrics to the last bit (``real_time_factor``, a wall-clock figure,
aside). The seed of member m is ``2**32 * S + m`` with S the sweep's ``--seed`` (default: the
scenario's ``run.seed``); ``common_noise`` gives every member the scenario's ``run.seed`` (one noise
realisation for all), and a varied ``run.seed`` is the member's seed.

On the 1-D axis members run as vectorised batches (``run.simulate_batch``) of at most ``chunk``
members; keys that change the computation's structure (``run.STRUCTURAL_KEYS`` but ``run.seed``,
and ``faults.*``) cannot vary within a batch, so the members are grouped by their values and each
group runs as its own batches. On an arm each member is one ``simulate_arm`` run. Tasks (a chunk
of members) run in this process (``jobs`` = 1), in ``jobs`` worker processes (spawned: MuJoCo is
not fork-safe) or as Ray tasks (``engine = "ray"``). The results are written by the driver, each
finished task as its own Parquet file ``OUT/parts/part-NNNNN.parquet`` (complete, footer and all,
so a killed sweep keeps every finished task) and its rows appended to ``OUT/results.csv``; at the
end ``OUT/results.parquet`` holds every part, sorted by member. ``OUT/sweep.json`` holds the
sweep's definition: a rerun with the same OUT and definition skips the members already done, one
with a different definition is refused. docs/sweep.md.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import os
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

import numpy as np

from .analysis.metrics import METRIC_KEYS
from .errors import ForcetrackError, SafetyStop, ScenarioError
from .scenario import Scenario, _SECTIONS, scenario_from_dict, simulate_command, toml_value

__all__ = ["GridAxis", "SweepPlan", "SweepSummary", "parse_grid", "plan_sweep", "run_sweep", "member_seed",
           "AXIS_METRICS", "ARM_METRICS", "SAFETY_COLUMNS", "MAX_MEMBERS", "DEFAULT_CHUNK", "RAY_HINT"]

#: the axis's metrics, in the order of the columns
AXIS_METRICS = tuple(METRIC_KEYS) + ("first_contact_time", "force_true_max")
#: an arm's: the axis's, the tool's angle off the real normal, and the real-time factor (simulated /
#: wall time: not reproducible to the bit)
ARM_METRICS = AXIS_METRICS + ("normal_error_max", "real_time_factor")
#: the supervisor's verdict per member: stopped (bool), the rule that tripped, when (s), the value and
#: the limit (in the rule's unit), the clamps; ``refused``: why the member did not run ('' if it did)
SAFETY_COLUMNS = ("stopped", "rule", "stop_t", "stop_value", "stop_limit", "clamps", "refused")
#: more members than this need ``yes`` (``--yes``): per plant
MAX_MEMBERS = {"axis": 1_000_000, "arm": 10_000}
#: members per task (and per part file) by default: per plant
DEFAULT_CHUNK = {"axis": 10_000, "arm": 1}
RAY_HINT = "pip install 'forcetrack[cluster]' (or pip install 'ray>=2.40')"
_SEED_STRIDE = 2 ** 32  # member m of sweep seed S: run.seed = S * 2**32 + m
_MAX_SWEEP_SEED = 2 ** 31 - 1


class SweepError(ForcetrackError):
    """A sweep that cannot run as asked (one line, exit 2 from the CLI)."""


# --- the varied keys ------------------------------------------------------------------------

@dataclass(frozen=True)
class GridAxis:
    """One varied key: a range ``a:b:n`` (n points, linspace; ``--random``: uniform in [min, max]) or
    a list of values. ``integer``: the key is a whole number (its values are ints)."""

    key: str
    text: str
    integer: bool
    lo: float | None = None
    hi: float | None = None
    n: int | None = None
    values: tuple[Any, ...] = ()

    @property
    def is_range(self) -> bool:
        return self.lo is not None

    @property
    def size(self) -> int:
        """The number of grid points along this key (without making them)."""
        if not self.is_range:
            return len(self.values)
        if self.n is None:
            raise SweepError(f"--grid {self.key}={self.text}: a grid needs a:b:n (n points from a to b); "
                             "a:b without n is for --random only")
        return self.n

    def grid_values(self) -> np.ndarray:
        """The grid's points along this key."""
        if not self.is_range:
            return np.asarray(self.values, dtype=np.int64 if self.integer else float)
        v = np.linspace(self.lo, self.hi, self.size)
        if self.integer:
            if not np.all(v == np.round(v)):
                raise SweepError(f"--grid {self.key}={self.text}: {self.key} is a whole number and "
                                 f"linspace({self.lo:g}, {self.hi:g}, {self.n}) is not whole at every point; "
                                 "choose n so that the step is whole, or give a list")
            return np.round(v).astype(np.int64)
        return v

    def draw(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """n random values: uniform within [min(a, b), max(a, b)] (whole numbers: each equally
        likely), or a list's values, each equally likely."""
        if not self.is_range:
            vals = np.asarray(self.values, dtype=np.int64 if self.integer else float)
            return vals[rng.integers(0, len(self.values), n)]
        lo, hi = min(self.lo, self.hi), max(self.lo, self.hi)
        if self.integer:
            return rng.integers(int(lo), int(hi), n, endpoint=True).astype(np.int64)
        return rng.uniform(lo, hi, n)

    def extremes(self) -> list[Any]:
        """The values the bounds are checked on: a range's ends, a list's distinct values."""
        if self.is_range:
            ends = [self.lo, self.hi]
            return sorted({int(v) for v in ends}) if self.integer else sorted(set(ends))
        return sorted(set(self.values))

    def to_dict(self) -> dict[str, Any]:
        return {"key": self.key, "text": self.text}


def _key_kind(key: str) -> str:
    """'float', 'int', or why the key cannot vary."""
    parts = key.split(".")
    if len(parts) != 2 or parts[0] not in _SECTIONS:
        raise SweepError(f"--grid {key}: not a scenario key (section.key, sections: {', '.join(_SECTIONS)}; "
                         "forcetrack schema lists every key)")
    section, name = parts
    model = _SECTIONS[section]
    if name not in model.model_fields:
        raise SweepError(f"--grid {key}: unknown key; allowed keys in [{section}]: "
                         f"{', '.join(sorted(model.model_fields))}")
    ann = model.model_fields[name].annotation
    if ann is float or ann == float | None:
        return "float"
    if ann is int:
        return "int"
    allowed = {bool: "true or false", str: "a string"}.get(ann, "not a number")
    raise SweepError(f"--grid {key}: not a numeric key ({allowed}); a sweep varies numbers (a number or "
                     "a whole number: forcetrack schema)")


def _number(key: str, raw: str, whole: bool) -> Any:
    try:
        v = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        v = None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise SweepError(f"--grid {key}: {raw.strip()!r} is not a finite number")
    if whole:
        if float(v) != round(float(v)):
            raise SweepError(f"--grid {key}: {raw.strip()!r}: {key} is a whole number")
        return int(v)
    return float(v)


def parse_grid(text: str) -> GridAxis:
    """``KEY=a:b:n`` (n >= 1 points from a to b, a > b descending; n = 1 only with a = b),
    ``KEY=a:b`` (for ``--random``) or ``KEY=v1,v2,...``: a :class:`GridAxis`, or SweepError."""
    if "=" not in text:
        raise SweepError(f"--grid {text!r}: not of the form KEY=a:b:n or KEY=v1,v2,...")
    key, spec = (s.strip() for s in text.split("=", 1))
    whole = _key_kind(key) == "int"
    if not spec:
        raise SweepError(f"--grid {key}=: empty; give a:b:n (n points from a to b) or a list v1,v2,...")
    if ":" in spec:
        parts = spec.split(":")
        if len(parts) not in (2, 3) or not all(p.strip() for p in parts):
            raise SweepError(f"--grid {key}={spec}: a range is a:b:n (n points) or a:b (--random)")
        lo, hi = _number(key, parts[0], whole), _number(key, parts[1], whole)
        n = None
        if len(parts) == 3:
            try:
                n = int(parts[2])
            except ValueError:
                raise SweepError(f"--grid {key}={spec}: n = {parts[2]!r} must be a whole number >= 1") from None
            if n < 1:
                raise SweepError(f"--grid {key}={spec}: n = {n} must be a whole number >= 1")
            if n == 1 and lo != hi:
                raise SweepError(f"--grid {key}={spec}: n = 1 is one point: give a:a:1 or a list")
            if n > 1 and lo == hi:
                raise SweepError(f"--grid {key}={spec}: a = b gives {n} copies of one value: give a:a:1 or "
                                 "a different b")
        elif lo == hi:
            raise SweepError(f"--grid {key}={spec}: a = b is no range to draw from")
        return GridAxis(key, spec, whole, float(lo), float(hi), n)
    items = spec.split(",")
    if not all(s.strip() for s in items):
        raise SweepError(f"--grid {key}={spec}: an empty value in the list; give v1,v2,...")
    return GridAxis(key, spec, whole, values=tuple(_number(key, s, whole) for s in items))


def member_seed(sweep_seed: int, member: int) -> int:
    """The ``run.seed`` of member ``member`` of a sweep seeded ``sweep_seed``: 2**32 S + m (numpy
    hashes every seed through SeedSequence, so neighbouring seeds give independent streams)."""
    return _SEED_STRIDE * int(sweep_seed) + int(member)


# --- the plan -------------------------------------------------------------------------------

@dataclass
class SweepPlan:
    """A sweep, resolved: the scenario, the varied keys, the members (generated, never stored)."""

    scenario: Scenario
    source: str
    sets: tuple[str, ...]
    axes: tuple[GridAxis, ...]
    random: int | None
    seed: int
    common_noise: bool
    plant: str  # "axis" or "arm"
    n: int
    _columns: dict[str, np.ndarray] | None = field(default=None, repr=False)

    @property
    def keys(self) -> list[str]:
        return [a.key for a in self.axes]

    def definition(self) -> dict[str, Any]:
        """What the results depend on (a resume must match it): the scenario and the members' rule."""
        return {"scenario": self.scenario.to_dict(), "grid": [a.to_dict() for a in self.axes],
                "random": self.random, "seed": self.seed, "common_noise": self.common_noise, "members": self.n}

    def values(self, members: np.ndarray) -> dict[str, np.ndarray]:
        """The varied keys' values and ``run.seed`` of these members (indices)."""
        members = np.asarray(members, dtype=np.int64)
        out: dict[str, np.ndarray] = {}
        if self.random is not None:
            if self._columns is None:  # drawn once, key by key in the order given, from the seed
                rng = np.random.default_rng([0x5EEB, self.seed])
                self._columns = {a.key: a.draw(rng, self.random) for a in self.axes}
            out = {k: v[members] for k, v in self._columns.items()}
        else:
            grids = [a.grid_values() for a in self.axes]
            idx = np.unravel_index(members, tuple(len(g) for g in grids)) if members.size else [members] * len(grids)
            out = {a.key: g[i] for a, g, i in zip(self.axes, grids, idx)}
        if "run.seed" not in out:
            out["run.seed"] = (np.full(members.shape, self.scenario.run.seed, dtype=np.int64) if self.common_noise
                               else _SEED_STRIDE * np.int64(self.seed) + members)
        return out

    def columns(self) -> list[str]:
        metrics = AXIS_METRICS if self.plant == "axis" else ARM_METRICS
        return ["member", *self.keys, *(["run.seed"] if "run.seed" not in self.keys else []),
                *metrics, *SAFETY_COLUMNS]

    def reproduce(self, row: Mapping[str, Any]) -> str:
        """The ``forcetrack simulate`` command that runs one row on its own."""
        return simulate_command(self.source, [*self.sets, *(f"{k}={toml_value(row[k])}"
                                                            for k in dict.fromkeys([*self.keys, "run.seed"]))])


def plan_sweep(scenario: Scenario, grids: Sequence[str], *, random: int | None = None, seed: int | None = None,
               common_noise: bool = False, yes: bool = False, source: str = "", sets: Sequence[str] = ()) -> SweepPlan:
    """Check a sweep before anything runs or is written: the keys (known, numeric, not repeated), the
    ranges, every key's extremes against its bounds (and the corners of the box against the
    scenario's cross-checks), the size (``MAX_MEMBERS`` without ``yes``). SweepError or ScenarioError."""
    if not grids:
        raise SweepError("sweep: no --grid: give at least one --grid KEY=a:b:n or KEY=v1,v2,... "
                         "(--random N draws within the grids' ranges)")
    if random is not None and random < 1:
        raise SweepError(f"sweep: --random {random}: must be a whole number >= 1")
    S = scenario.run.seed if seed is None else int(seed)
    if not 0 <= S <= _MAX_SWEEP_SEED:
        raise SweepError(f"sweep: --seed {S}: must be a whole number from 0 to {_MAX_SWEEP_SEED}")
    axes = tuple(parse_grid(g) for g in grids)
    keys = [a.key for a in axes]
    dup = next((k for k in keys if keys.count(k) > 1), None)
    if dup:
        raise SweepError(f"sweep: --grid {dup} given twice; give each key once")
    if "run.seed" in keys and common_noise:
        raise SweepError("sweep: --grid run.seed varies the seed and --common-noise holds it: give one")
    plant = "axis" if scenario.robot.plant == "axis" else "arm"
    n = math.prod(a.size for a in axes) if random is None else int(random)
    if n > MAX_MEMBERS[plant] and not yes:
        raise SweepError(f"sweep: {n} members on the {plant}: more than {MAX_MEMBERS[plant]:,} needs --yes")
    if random is None:
        for a in axes:  # a whole-number key's points must be whole
            if a.integer:
                a.grid_values()
    from .run import _validate_values

    for a in axes:  # each key's bounds, on its extremes
        _validate_values(scenario, a.key, np.asarray(a.extremes()))
    corners = list(itertools.product(*[(min(a.extremes()), max(a.extremes())) for a in axes]))
    if len(corners) <= 256:  # the scenario's cross-checks (monotone in each key) on the box's corners
        for c in corners:
            scenario.with_overrides({k: _py(v) for k, v in zip(keys, c)})
    return SweepPlan(scenario, source, tuple(sets), axes, random, S, common_noise, plant, n)


def _py(v: Any) -> Any:
    return v.item() if isinstance(v, np.generic) else v


# --- tasks: run in this process, in workers or on Ray -----------------------------------------

def _group_keys(plan: SweepPlan) -> list[str]:
    from .run import STRUCTURAL_KEYS

    return [k for k in plan.keys if (k in STRUCTURAL_KEYS and k != "run.seed") or k.startswith("faults.")]


def _tasks(plan: SweepPlan, todo: np.ndarray, chunk: int) -> Iterator[dict[str, Any]]:
    """The work, as tasks of at most ``chunk`` members, in member order; on the axis, the members of
    a task share their structural values (grouped within blocks of ``_BLOCK`` members, so memory
    stays bounded however many members there are)."""
    group_keys = _group_keys(plan) if plan.plant == "axis" else []
    for start in range(0, todo.size, _BLOCK):
        block = todo[start:start + _BLOCK]
        vals = plan.values(block)
        groups = [np.arange(block.size)]
        if group_keys:
            labels = np.stack([np.asarray(vals[k], dtype=float) for k in group_keys], axis=1)
            inverse = np.unique(labels, axis=0, return_inverse=True)[1].ravel()
            groups = sorted((np.flatnonzero(inverse == g) for g in np.unique(inverse)), key=lambda ix: int(ix[0]))
        for ix in groups:
            for s in range(0, ix.size, chunk):
                sel = ix[s:s + chunk]
                yield {"members": block[sel], "values": {k: v[sel] for k, v in vals.items()}}


_BLOCK = 200_000  # members whose values are generated at a time


def _payload(plan: SweepPlan, task: Mapping[str, Any], kernel: str = "numpy") -> dict[str, Any]:
    """What a worker needs: plain data (it pickles to a spawned process or a Ray node)."""
    return {"scenario": plan.scenario.to_dict(), "base_dir": plan.scenario.base_dir, "plant": plan.plant,
            "kernel": kernel,
            "keys": plan.keys, "group_keys": _group_keys(plan) if plan.plant == "axis" else [],
            "members": np.asarray(task["members"]), "values": dict(task["values"]),
            "columns": plan.columns()}


#: the numeric keys the scenario's cross-checks read (``scenario.Scenario._cross_checks``): only a
#: combination of these can make a member invalid when each key's values are valid on their own (the
#: bounds are intervals, checked on each key's extremes before the sweep runs), so a task validates
#: the distinct combinations of these alone; tests/test_sweep.py holds this set against the checks
CROSS_CHECKED = frozenset({
    "controller.filter_cutoff", "controller.F_d", "run.Ts", "run.duration", "run.steady_state_from",
    "run.physics_dt", "robot.servo_lag", "sensor.range", "safety.force_max", "safety.force_factor",
    "safety.clamp_fraction",
})


def _refusals(base: Scenario, vals: Mapping[str, np.ndarray], n: int) -> list[str]:
    """Why each member would be refused ('' if it would not): its combination of cross-checked
    values, validated once per distinct combination."""
    out = [""] * n
    keys = [k for k in vals if k in CROSS_CHECKED]
    if not keys or n == 0:
        return out
    stacked = np.stack([np.asarray(vals[k], dtype=float) for k in keys], axis=1)
    _, first, inverse = np.unique(stacked, axis=0, return_index=True, return_inverse=True)
    msgs = []
    for i in first:
        try:
            base.with_overrides({k: _py(vals[k][i]) for k in keys})
            msgs.append("")
        except ScenarioError as exc:
            msgs.append(str(exc))
    return [msgs[j] for j in inverse.ravel()]


def run_task(payload: Mapping[str, Any]) -> dict[str, list[Any]]:
    """Run one task (in whatever process): its rows, as columns (``SweepPlan.columns``). A member
    the scenario's checks refuse is a row with ``refused`` (the one-line reason) and no metrics."""
    base = scenario_from_dict(payload["scenario"], base_dir=payload["base_dir"])
    members = np.asarray(payload["members"], dtype=np.int64)
    vals = {k: np.asarray(v) for k, v in payload["values"].items()}
    n = members.size
    arm = payload["plant"] != "axis"
    rows = _Rows(n, ARM_METRICS if arm else AXIS_METRICS)
    rows.refused = _refusals(base, vals, n)
    ok = np.asarray([i for i in range(n) if not rows.refused[i]], dtype=np.int64)
    if ok.size:
        if not arm:
            _run_axis(base, payload, vals, ok, rows)
        else:
            for i in ok:
                _run_arm(base, {k: _py(v[i]) for k, v in vals.items()}, int(i), rows)
    cols = {"member": members.tolist(), **{k: v.tolist() for k, v in vals.items()}, **rows.columns()}
    return {c: cols[c] for c in payload["columns"]}


class _Rows:
    """A task's metrics and verdicts, as arrays (NaN: none)."""

    def __init__(self, n: int, metrics: Sequence[str]) -> None:
        self.metrics = {k: np.full(n, np.nan) for k in metrics}
        self.stopped = np.zeros(n, bool)
        self.rule = [""] * n
        self.refused = [""] * n
        self.stop = {k: np.full(n, np.nan) for k in ("stop_t", "stop_value", "stop_limit")}
        self.clamps = np.zeros(n, np.int64)

    def columns(self) -> dict[str, list[Any]]:
        out = {k: _floats(v) for k, v in self.metrics.items()}
        out.update(stopped=self.stopped.tolist(), rule=self.rule, refused=self.refused,
                   clamps=self.clamps.tolist(), **{k: _floats(v) for k, v in self.stop.items()})
        return out


def _floats(a: np.ndarray) -> list[float | None]:
    return [x if math.isfinite(x) else None for x in np.asarray(a, dtype=float).tolist()]


def _run_axis(base: Scenario, payload: Mapping[str, Any], vals: Mapping[str, np.ndarray], ok: np.ndarray,
              rows: _Rows) -> None:
    """One batch per task (its members share the structural values): per-member seeds, so each
    member is the run it would be alone. A stop of the whole batch (a non-finite command) runs its
    members one at a time, each with its own verdict."""
    from .run import simulate_batch

    group = {k: _py(vals[k][ok[0]]) for k in payload["group_keys"]}
    gbase = base.with_overrides(group) if group else base
    varied = {k: vals[k][ok] for k in vals if k not in group and k != "run.seed"}
    seeds = vals["run.seed"][ok].astype(np.int64)
    try:
        res = simulate_batch(gbase, varied, seeds=seeds, members=None if varied else ok.size,
                             kernel=payload.get("kernel", "numpy"))
    except SafetyStop as exc:
        if ok.size == 1:
            rows.stopped[ok[0]], rows.rule[ok[0]] = True, "non-finite command"
            rows.stop["stop_t"][ok[0]] = float(getattr(exc.partial, "t_end", np.nan))
            return
        for j in ok:
            _run_axis(base, payload, vals, np.asarray([j]), rows)
        return
    for k, arr in rows.metrics.items():
        if k in res.metrics:
            arr[ok] = np.asarray(res.metrics[k], dtype=float)
    s = res.safety or {}
    if s and np.ndim(s.get("stopped")):
        rows.clamps[ok] = np.asarray(s["clamps"], dtype=np.int64)
        st = np.asarray(s["stopped"], dtype=bool)
        rows.stopped[ok] = st
        for j in np.flatnonzero(st):
            i = ok[j]
            rows.rule[i] = str(s["rule"][j])
            rows.stop["stop_t"][i] = float(s["t"][j])
            rows.stop["stop_value"][i] = float(s["value"][j])
            rows.stop["stop_limit"][i] = float(s["limit"][j])


def _run_arm(base: Scenario, overrides: Mapping[str, Any], i: int, rows: _Rows) -> None:
    from .run import simulate

    try:
        res = simulate(base.with_overrides(dict(overrides)))
    except SafetyStop as exc:
        res = exc.partial
        if res is None or not hasattr(res, "metrics"):
            rows.stopped[i], rows.rule[i] = True, str(exc)
            return
    except ScenarioError as exc:  # refused by the check before moving (an unstable loop, ...)
        rows.refused[i] = str(exc)
        return
    for k, arr in rows.metrics.items():
        v = res.metrics.get(k)
        arr[i] = np.nan if v is None else float(v)
    v = res.safety or {}
    rows.clamps[i] = int(v.get("clamps") or 0)
    if v.get("stopped"):
        rows.stopped[i] = True
        rows.rule[i] = str(v.get("rule") or v.get("reason") or "")
        for col, key in (("stop_t", "t"), ("stop_value", "value"), ("stop_limit", "limit")):
            rows.stop[col][i] = np.nan if v.get(key) is None else float(v[key])


def _metric(v: Any) -> float | None:
    if v is None:
        return None
    f = float(v)
    return f if math.isfinite(f) else None


# --- the results ------------------------------------------------------------------------------

def _schema(plan: SweepPlan) -> Any:
    import pyarrow as pa

    types = []
    whole = {a.key for a in plan.axes if a.integer}
    for c in plan.columns():
        if c in ("member", "run.seed", "clamps") or c in whole:
            t = pa.int64()
        elif c == "stopped":
            t = pa.bool_()
        elif c in ("rule", "refused"):
            t = pa.string()
        else:
            t = pa.float64()
        types.append(pa.field(c, t))
    return pa.schema(types)


class _Results:
    """OUT/parts/part-NNNNN.parquet (one a task, each complete), OUT/results.csv (appended and
    flushed), and at the end OUT/results.parquet (every part, sorted by member)."""

    def __init__(self, out: Path, plan: SweepPlan) -> None:
        self.out, self.plan = out, plan
        self.parts = out / "parts"
        self.csv_path = out / "results.csv"
        self.schema = _schema(plan)
        self.columns = plan.columns()

    def part_files(self) -> list[Path]:
        return sorted(self.parts.glob("part-*.parquet"))

    def done(self) -> np.ndarray:
        """The members already in a part."""
        import pyarrow.parquet as pq

        got = [pq.read_table(p, columns=["member"]).column("member").to_numpy() for p in self.part_files()]
        return np.unique(np.concatenate(got)) if got else np.empty(0, np.int64)

    def open(self) -> None:
        """Start or resume: stray temporary files removed, the CSV rewritten from the parts (so it
        holds exactly what the parts hold, whatever a kill cut short), open for appending."""
        import pyarrow.parquet as pq

        self.parts.mkdir(parents=True, exist_ok=True)
        for p in self.parts.glob("*.tmp"):
            p.unlink()
        files = self.part_files()
        self._next = 1 + max((int(p.stem.split("-")[1]) for p in files), default=0)
        tmp = self.csv_path.with_suffix(".csv.tmp")
        with tmp.open("w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(self.columns)
            for p in files:
                t = pq.read_table(p).to_pydict()
                w.writerows(_csv_rows(t, self.columns))
        os.replace(tmp, self.csv_path)
        self._csv = self.csv_path.open("a", newline="", encoding="utf-8")
        self._writer = csv.writer(self._csv)

    def add(self, cols: Mapping[str, list[Any]]) -> None:
        """A finished task: its part (written whole, then renamed into place), then its CSV rows."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.table({c: cols[c] for c in self.columns}, schema=self.schema)
        path = self.parts / f"part-{self._next:05d}.parquet"
        tmp = path.with_suffix(".parquet.tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, path)
        self._next += 1
        self._writer.writerows(_csv_rows(cols, self.columns))
        self._csv.flush()

    def close(self) -> None:
        if getattr(self, "_csv", None) is not None:
            self._csv.close()
            self._csv = None

    def finish(self) -> Path:
        """OUT/results.parquet: every part, sorted by member (read one part at a time, then sorted)."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        tables = [pq.read_table(p) for p in self.part_files()]
        table = pa.concat_tables(tables) if tables else self.schema.empty_table()
        table = table.sort_by("member")
        path = self.out / "results.parquet"
        tmp = path.with_suffix(".parquet.tmp")
        pq.write_table(table, tmp, row_group_size=100_000)
        os.replace(tmp, path)
        return path


def _csv_rows(cols: Mapping[str, list[Any]], columns: Sequence[str]) -> Iterator[list[Any]]:
    for vals in zip(*(cols[c] for c in columns)):
        yield ["" if v is None else (repr(v) if isinstance(v, float) else v) for v in vals]


# --- the driver -------------------------------------------------------------------------------

@dataclass
class SweepSummary:
    """What a sweep did: members run now, skipped (done before), refused, stopped; wall time (s);
    the best member by force_error_rms (its row, or None); the files written."""

    members: int
    done: int
    skipped: int
    refused: int
    stopped: int
    wall_time: float
    best: dict[str, Any] | None
    reproduce: str | None
    files: list[Path]


def _definition_diff(old: Mapping[str, Any], new: Mapping[str, Any], prefix: str = "") -> str | None:
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k, "<absent>"), new.get(k, "<absent>")
        if isinstance(a, dict) and isinstance(b, dict):
            d = _definition_diff(a, b, f"{prefix}{k}.")
            if d:
                return d
        elif a != b:
            return f"{prefix}{k}: {json.dumps(a)} before, {json.dumps(b)} now"
    return None


def _check_resume(out: Path, plan: SweepPlan, arguments: Mapping[str, Any]) -> None:
    from . import __version__

    path = out / "sweep.json"
    new = json.loads(json.dumps(plan.definition()))
    if path.is_file():
        try:
            old = json.loads(path.read_text(encoding="utf-8"))["definition"]
        except (ValueError, KeyError):
            raise SweepError(f"sweep: {path} is not a sweep's sweep.json; give another --out") from None
        diff = _definition_diff(old, new)
        if diff:
            raise SweepError(f"sweep: --out {out} holds another sweep ({diff}); rerun it with the same "
                             "arguments to resume, or give another --out")
    elif out.exists() and any(out.iterdir()):
        raise SweepError(f"sweep: --out {out} is not empty and holds no sweep.json; give an empty or new folder")
    out.mkdir(parents=True, exist_ok=True)
    doc = {"forcetrack_version": __version__, "command": "sweep", "arguments": dict(arguments),
           "definition": new, "columns": plan.columns(),
           "members_how": ("member m: the Cartesian product of the grids in order, the last key fastest "
                           "(numpy.unravel_index(m, sizes)); a:b:n = numpy.linspace(a, b, n)"
                           if plan.random is None else
                           "members: numpy.random.default_rng([0x5EEB, seed]), each key in order: a:b "
                           "uniform(min, max, N) (whole numbers: integers(min, max, N, endpoint=True)), a list "
                           "its values[integers(0, len, N)]"),
           "seed_how": ("run.seed = the varied run.seed" if "run.seed" in plan.keys else
                        f"run.seed = {plan.scenario.run.seed} for every member (--common-noise)" if plan.common_noise
                        else f"run.seed = 2**32 * {plan.seed} + member"),
           "reproduce": simulate_command(plan.source, [*plan.sets, *(f"{k}=VALUE" for k in
                                                                    dict.fromkeys([*plan.keys, "run.seed"]))])}
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def run_sweep(plan: SweepPlan, out: str | Path, *, jobs: int = 1, engine: str = "local",
              address: str | None = None, chunk: int | None = None, kernel: str = "numpy",
              progress: Callable[..., None] | None = None, arguments: Mapping[str, Any] | None = None,
              _stop_after: int | None = None, _ray_init: Mapping[str, Any] | None = None) -> SweepSummary:
    """Run ``plan`` into ``out`` (see the module docstring), skipping the members already done there.
    ``jobs``: worker processes (local) or tasks in flight per CPU (ray: the cluster's CPUs);
    ``chunk``: members per task and per part file (default ``DEFAULT_CHUNK``). ``kernel``: the axis
    batches' (``run.simulate_batch``: "numpy", the reference; "numba", the compiled kernel; "auto",
    numba where it is installed and covers the batch). ``_stop_after``
    (tests): stop after that many tasks, as a kill would. ``_ray_init``: extra ``ray.init``
    arguments (tests: a local Ray with num_cpus = 2)."""
    if engine not in ("local", "ray"):
        raise SweepError(f"sweep: --engine {engine!r}: must be 'local' or 'ray'")
    if address and engine != "ray":
        raise SweepError("sweep: --address is the Ray cluster's: give --engine ray with it")
    if jobs < 1:
        raise SweepError(f"sweep: --jobs {jobs}: must be a whole number >= 1")
    from .run import KERNELS

    if kernel not in KERNELS:
        raise SweepError(f"sweep: --kernel {kernel!r}: must be one of {', '.join(KERNELS)}")
    if kernel == "numba" and plan.plant == "axis":  # said before anything runs, not per task
        from .kernels import INSTALL_HINT, numba_available

        if not numba_available():
            raise SweepError(f"sweep: --kernel numba: numba is not installed: {INSTALL_HINT}")
    chunk = DEFAULT_CHUNK[plan.plant] if chunk is None else int(chunk)
    if chunk < 1:
        raise SweepError(f"sweep: --chunk {chunk}: must be a whole number >= 1")
    ray = _import_ray() if engine == "ray" else None
    t0 = time.perf_counter()
    out = Path(out)
    _check_resume(out, plan, arguments or {})
    results = _Results(out, plan)
    done_before = results.done()
    todo = np.setdiff1d(np.arange(plan.n, dtype=np.int64), done_before)
    total, finished = plan.n, int(done_before.size)
    tasks = (_payload(plan, t, kernel) for t in _tasks(plan, todo, chunk))
    results.open()
    n_tasks = 0
    try:
        if progress is not None:
            progress(finished / total if total else 1.0, f"{finished}/{total} members")
        runner = (_run_ray(ray, tasks, address, jobs, _ray_init) if ray is not None
                  else _run_local(tasks, jobs))
        for cols in runner:
            results.add(cols)
            finished += len(cols["member"])
            n_tasks += 1
            if progress is not None:
                progress(finished / total, f"{finished}/{total} members")
            if _stop_after is not None and n_tasks >= _stop_after:
                runner.close()
                raise KeyboardInterrupt(f"stopped after {n_tasks} tasks (test hook)")
    finally:
        results.close()
    path = results.finish()
    best, refused, stopped = _scan(path)
    files = [path, results.csv_path, out / "sweep.json", results.parts]
    return SweepSummary(plan.n, int(todo.size), int(done_before.size), refused, stopped,
                        time.perf_counter() - t0, best, plan.reproduce(best) if best else None, files)


def _scan(path: Path) -> tuple[dict[str, Any] | None, int, int]:
    """The best row by force_error_rms (finite, not stopped), the refused and stopped counts."""
    import pyarrow.parquet as pq

    best, best_v, refused, stopped = None, math.inf, 0, 0
    pf = pq.ParquetFile(path)
    for rg in range(pf.num_row_groups):
        t = pf.read_row_group(rg)
        rms = t.column("force_error_rms").to_numpy(zero_copy_only=False).astype(float)
        st = t.column("stopped").to_numpy(zero_copy_only=False).astype(bool)
        ref = np.asarray([bool(x) for x in t.column("refused").to_pylist()])
        refused += int(ref.sum())
        stopped += int(st.sum())
        cand = np.where(np.isfinite(rms) & ~st & ~ref, rms, np.inf)
        if cand.size and cand.min() < best_v:
            j = int(np.argmin(cand))
            best_v = float(cand[j])
            best = {c: t.column(c)[j].as_py() for c in t.column_names}
    return best, refused, stopped


def _run_local(tasks: Iterable[dict[str, Any]], jobs: int) -> Iterator[dict[str, list[Any]]]:
    """In this process (jobs = 1), or in ``jobs`` spawned workers, at most 2 jobs tasks in flight."""
    if jobs == 1:
        for t in tasks:
            yield run_task(t)
        return
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as pool:
        it = iter(tasks)
        pending = set()
        try:
            for t in itertools.islice(it, 2 * jobs):
                pending.add(pool.submit(run_task, t))
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in sorted(done, key=lambda f: f.result()["member"][0]):
                    yield f.result()
                for t in itertools.islice(it, len(done)):
                    pending.add(pool.submit(run_task, t))
        finally:
            for f in pending:
                f.cancel()


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise SweepError(f"sweep: --engine ray needs Ray, which is not installed: {RAY_HINT}") from None
    return ray


def _run_ray(ray: Any, tasks: Iterable[dict[str, Any]], address: str | None, jobs: int,
             init: Mapping[str, Any] | None) -> Iterator[dict[str, list[Any]]]:
    """Each task a Ray task (1 CPU); the driver collects and writes. ``address``: a running cluster
    (HOST:6379, or 'auto'); none: a local Ray for this sweep (``jobs`` CPUs), shut down at the end."""
    import tempfile

    started, tmp = False, None
    if not ray.is_initialized():
        kw: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "logging_level": "warning"}
        if address:
            kw["address"] = address
        else:
            tmp = tempfile.mkdtemp(prefix="ft-ray-")  # short: Ray's socket paths must fit 107 bytes
            kw.update(num_cpus=jobs, _temp_dir=tmp)
        kw.update(init or {})
        try:
            ray.init(**kw)
        except Exception as exc:  # a wrong address, no cluster there: one line
            if tmp is not None:
                import shutil

                shutil.rmtree(tmp, ignore_errors=True)
            where = f"--address {address}" if address else "a local Ray"
            raise SweepError(f"sweep: --engine ray, {where}: Ray did not start: "
                             f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
        started = True
    try:
        remote = ray.remote(num_cpus=1)(run_task)
        cpus = max(int(ray.cluster_resources().get("CPU", 1)), 1)
        it = iter(tasks)
        pending = [remote.remote(t) for t in itertools.islice(it, 2 * cpus)]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                try:
                    cols = ray.get(ref)
                except Exception as exc:  # a user error inside a task: its one line, not Ray's traceback
                    cause = getattr(exc, "cause", None)
                    if isinstance(cause, ForcetrackError):
                        raise SweepError(str(cause).splitlines()[0]) from None
                    raise
                yield cols
            pending += [remote.remote(t) for t in itertools.islice(it, len(done))]
    finally:
        if started:
            ray.shutdown()
        if tmp is not None:
            import shutil

            shutil.rmtree(tmp, ignore_errors=True)
