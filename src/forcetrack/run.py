"""Scenario runs: scenario -> law x plant -> metrics (+ trace, + log), for one scenario or a batch.

``simulate(scenario)`` runs one; ``simulate_batch(base, {"controller.K_r": [...], ...})`` runs many
that differ in numeric keys, all at once as numpy arrays (one code path: the single run is a batch
of one). Arm scenarios go to ``arm_run``. The axis runs on the one runtime loop
(``runtime.loop.run_task``) with the axis backend (``backends.axis``) and task (``task.axis``); per
control period k (t_k = k Ts):

1. the plant's observation at t_k (position, force reading, true force);
2. the force the law is given: the reading, low-passed if ``controller.filter_cutoff`` > 0;
3. the reference from the surface the controller is told: X_e, X_d = X_e + F_d / K_e_nominal,
   Xdot_d, Xddot_d (``laws.base.Reference``);
4. the law's step -> position command X_t, through the axis supervisor (``safety.batch``: each
   member on its own; a single run that trips is a safety stop, exit 3 from the CLI), sent to the
   plant, which reaches t_{k+1}.

A single run is checked before it moves (``safety.check.axis_loop_verdict``: an unstable loop is
refused, exit 2, unless ``safety.allow_unstable``); a batch is not (a sweep maps both sides).

Metrics accumulate every period; the full trace is kept only when asked.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from . import signal
from .analysis.metrics import METRIC_KEYS, to_json_value
from .errors import SafetyStop, ScenarioError
from .laws import get_law, law_params
from .io.results import TRACE_COLUMNS, TRACE_UNITS, RunResult, Trace
from .log import META_RESULT, open_log
from .backends.axis import AxisBackend
from .plants import AxisPlant, Profile, Sensor, read_samples
from .plants.contact import told_penetration
from .runtime.loop import ControlSpec, run_task
from .scenario import Scenario
from .task.axis import AxisTask

#: Keys a batch cannot vary: they change the structure of the computation, not just numbers.
STRUCTURAL_KEYS = frozenset({
    "name", "controller.law", "environment.K_e_profile", "controller.variant", "controller.force_source", "environment.contact",
    "surface.profile", "surface.reference_profile", "surface.samples", "robot.plant",
    "robot.delay_steps", "run.Ts", "run.duration", "run.seed", "run.steady_state_from",
})

@dataclass
class BatchResult:
    """A batch's outcome: metrics as arrays over the batch, the overrides that made each member."""

    base: Scenario
    overrides: dict[str, np.ndarray]
    metrics: dict[str, np.ndarray]
    trace: Trace | None = None
    wall_time: float = 0.0
    size: int = 1
    #: the supervisor's verdicts (``safety.batch.BatchSupervisor.verdicts``: "stopped", "rule", "t",
    #: "value", "limit", "clamps" as arrays over the batch, and "limits"); on a stop of the whole
    #: batch (a non-finite command the supervisor did not see) {"stopped": True, "reason", "t"}
    safety: dict[str, Any] | None = None
    #: the time the run ended (s): the duration, or earlier when every member was stopped
    t_end: float = 0.0
    #: each member's own ``run.seed`` (``simulate_batch(seeds=...)``), or None
    seeds: np.ndarray | None = None

    def scenario(self, i: int) -> Scenario:
        """The full scenario of batch member i (with its own ``run.seed`` where it has one)."""
        ov = {k: _py(v[i]) for k, v in self.overrides.items()}
        if self.seeds is not None:
            ov["run.seed"] = int(self.seeds[i])
        return self.base.with_overrides(ov)

    def member(self, i: int) -> RunResult:
        """Member i's RunResult: its metrics, trace and safety verdict (stopped, and the trip if one)."""
        return RunResult(self.scenario(i), {k: to_json_value(v[i]) for k, v in self.metrics.items()},
                         self.trace.select(i) if self.trace else None, self.wall_time, self._verdict(i))

    def _verdict(self, i: int) -> dict[str, Any] | None:
        s = self.safety
        if s is None or np.ndim(s.get("stopped")) == 0:  # none, or the whole batch's stop
            return s
        out: dict[str, Any] = {"stopped": bool(s["stopped"][i])}
        if out["stopped"]:
            v, z = float(s["value"][i]), float(s["limit"][i])
            out.update(rule=s["rule"][i], t=float(s["t"][i]), value=v if np.isfinite(v) else None,
                       limit=z if np.isfinite(z) else None, unit=s["unit"][i], action=s["action"][i],
                       reason=s["reason"][i])
        out["clamps"], out["spikes_rejected"] = int(s["clamps"][i]), int(s["spikes_rejected"][i])
        out["limits"] = {k: (np.asarray(v)[i].item() if np.ndim(v) else v) for k, v in s["limits"].items()}
        return out


def _py(v: Any) -> Any:
    return v.item() if isinstance(v, np.generic) else v


def simulate(scenario: Scenario, *, trace: bool = False, log: str | Path | None = None,
             progress: Callable[[float], None] | None = None) -> RunResult:
    """Run one scenario. ``trace``: keep the time series; ``log``: also write them to this file as
    the run goes. Returns metrics (see ``analysis.metrics``). Arm plants run in ``arm_run``."""
    if scenario.robot.plant != "axis":
        from .arm_run import simulate_arm

        return simulate_arm(scenario, trace=trace, log=log, progress=progress)
    if not scenario.safety.allow_unstable:  # the check before moving: an unstable loop is refused
        from .safety.check import axis_loop_verdict

        why, _ = axis_loop_verdict(scenario)
        if why is not None:
            raise ScenarioError(f"stability check: {why}; set safety.allow_unstable = true to run it anyway "
                                "(the supervisor then keeps it within its limits)")
    try:
        res = simulate_batch(scenario, {}, trace=trace, log=log, progress=progress)
    except SafetyStop as exc:  # the partial run, with its stop, as a RunResult
        batch = exc.partial
        one = batch.member(0)
        one.safety = batch.safety
        raise SafetyStop(str(exc), partial=one) from None
    one = res.member(0)
    if one.safety is not None and one.safety["stopped"]:  # the supervisor stopped it: exit 3 from the CLI
        raise SafetyStop(f"safety stop at t = {res.t_end:.3f} s: {one.safety['reason']}", partial=one)
    return one


def simulate_batch(base: Scenario, overrides: Mapping[str, Sequence[Any]] | None = None, *,
                   trace: bool = False, log: str | Path | None = None,
                   progress: Callable[[float], None] | None = None,
                   common_noise: bool = False, members: int | None = None,
                   seeds: Sequence[int] | None = None, kernel: str = "numpy") -> BatchResult:
    """Run ``base`` with numeric keys varied over a batch: ``{"controller.K_r": [0.6, 1, 1.6]}``
    (all lists the same length N; member i takes element i of each). Values are validated against
    the schema like a scenario's. ``members`` = N without overrides runs N copies of ``base`` (N noise
    realisations). Each member draws its own sensor noise and gain error from the run's seed, unless
    ``common_noise``: then all members share one draw (common random numbers, for comparing designs
    on the same realisation). Memory grows with N only (metrics accumulate as the run goes), unless
    ``trace`` asks for the full time series (n_steps x N per column).

    ``seeds`` (N whole numbers >= 0): member i draws its gain error and noise from its own generator
    seeded ``seeds[i]``, so member i equals ``simulate(base.with_overrides({..., "run.seed":
    seeds[i]}))`` to the last bit (what ``forcetrack sweep`` uses); without it (None) the batch draws
    from one generator seeded ``run.seed`` and member i's noise is not that of a run alone.

    ``kernel``: "numpy" (the reference: the runtime loop on numpy arrays), "numba" (the compiled
    kernel ``kernels.axis_jit``: the same numbers; a one-line ScenarioError where it does not apply,
    e.g. a law without a kernel, faults, a trace, or numba not installed: ``pip install
    'forcetrack[fast]'``) or "auto" (numba where it is installed and applies, else numpy)."""
    if base.robot.plant != "axis":
        raise ScenarioError(f"batch error: robot.plant = {base.robot.plant!r}: batches run on the 'axis' "
                            "plant; run arm scenarios one at a time with simulate()")
    ov = {k: np.asarray(v) for k, v in (overrides or {}).items()}
    sizes = {len(v) for v in ov.values() if v.ndim == 1}
    if any(v.ndim != 1 for v in ov.values()) or len(sizes) > 1:
        raise ScenarioError("batch error: every override must be a 1-D list, all of the same length")
    for key, values in ov.items():
        if key in STRUCTURAL_KEYS or key.startswith("faults."):
            raise ScenarioError(f"batch error: {key} cannot vary within a batch (it changes the "
                                "computation's structure); run one batch per value")
        _validate_values(base, key, values)
    n = sizes.pop() if sizes else (members or 1)
    if members is not None and members != n:
        raise ScenarioError(f"batch error: members = {members} but the overrides have {n} values each")
    seed_arr = None
    if seeds is not None:
        seed_arr = np.asarray(seeds)
        if seed_arr.shape != (n,) or seed_arr.dtype.kind not in "iu" or np.any(seed_arr < 0):
            raise ScenarioError(f"batch error: seeds must be {n} whole numbers >= 0 (one per member), "
                                f"got shape {seed_arr.shape} of {seed_arr.dtype}")
        if common_noise:
            raise ScenarioError("batch error: seeds (one generator per member) and common_noise (one draw "
                                "for all): give one")
    if log is not None and n != 1:
        raise ScenarioError("batch error: a run log is written for a single scenario only")
    compiled = _use_kernel(kernel, base, ov, trace, log)
    t0 = time.perf_counter()
    if compiled:
        from .kernels.axis_jit import run_axis_batch

        metrics, tr, stop, verdicts, t_end = run_axis_batch(base, ov, (n,), progress, common_noise, seed_arr)
    else:
        metrics, tr, stop, verdicts, t_end = _execute(base, ov, (n,), trace, log, progress, common_noise, seed_arr)
    res = BatchResult(base, ov, metrics, tr, time.perf_counter() - t0, n, verdicts, t_end, seed_arr)
    if stop is not None:
        res.safety = stop
        raise SafetyStop(f"safety stop at t = {stop['t']:.3f} s: {stop['reason']}", partial=res)
    return res


KERNELS = ("numpy", "numba", "auto")


def _use_kernel(kernel: str, base: Scenario, ov: Mapping[str, np.ndarray], trace: bool,
                log: str | Path | None) -> bool:
    """Whether the batch runs on the compiled kernel (``simulate_batch``'s ``kernel``)."""
    if kernel not in KERNELS:
        raise ScenarioError(f"batch error: kernel = {kernel!r}; allowed: {', '.join(KERNELS)}")
    if kernel == "numpy":
        return False
    from .kernels import INSTALL_HINT, KernelUnsupported, numba_available

    if not numba_available():
        if kernel == "auto":
            return False
        raise ScenarioError(f"batch error: kernel = 'numba': numba is not installed: {INSTALL_HINT}")
    from .kernels.axis_jit import check_supported

    try:
        check_supported(base, ov, trace=trace, log=log)
    except KernelUnsupported as exc:
        if kernel == "auto":
            return False
        raise ScenarioError(f"batch error: kernel = 'numba': {exc.reason}") from None
    return True


def _validate_values(base: Scenario, key: str, values: np.ndarray) -> None:
    """Bounds are intervals, so checking the extremes (or each distinct value) checks all."""
    uniq = np.unique(values)
    probe = uniq if uniq.size <= 8 or values.dtype.kind not in "fiu" else uniq[[0, -1]]
    for v in probe:
        base.with_overrides({key: _py(v)})


def _values(base: Scenario, ov: Mapping[str, np.ndarray], section: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in getattr(base, section).model_dump().items():
        arr = ov.get(f"{section}.{key}")
        if arr is None:
            out[key] = value
        elif arr.dtype.kind in "iu":
            out[key] = arr.astype(float)
        else:
            out[key] = arr
    return out


def _profile(kind: str, s: dict[str, Any], samples: Any, told: bool) -> Profile:
    return Profile(kind, s["amplitude"], s["wavelength"], s["slope"],
                   s["reference_offset"] if told else 0.0, s["reference_tilt"] if told else 0.0,
                   samples if kind == "samples" else None)


def make_plant(base: Scenario, ov: Mapping[str, np.ndarray], shape: tuple[int, ...],
               common_noise: bool = False, member_seeds: np.ndarray | None = None) -> AxisPlant:
    """The plant of a scenario (``robot.plant``), with batch overrides applied; ``common_noise``: one
    noise draw for the whole batch; ``member_seeds``: one generator per member (``AxisPlant``)."""
    s, e, r, z = (_values(base, ov, sec) for sec in ("surface", "environment", "robot", "sensor"))
    samples = read_samples(base.samples_path()) if "samples" in (s["profile"], s["reference_profile"]) else None
    return AxisPlant(base.run.Ts, _profile(s["profile"], s, samples, False), s["feed"], e["contact"],
                     e["K_e"], e["B_e"], e["exponent"], r["servo_lag"], int(r["delay_steps"]),
                     r["start_gap"], Sensor(z["noise_std"], z["bias"], z["resolution"],
                                            z["vibration_amplitude"], z["vibration_frequency"], z["accuracy"]),
                     base.run.seed, shape, e["K_e_profile"], e["K_e_variation"], e["K_e_period"],
                     base.run.duration, common_noise, member_seeds)


def told_profile(base: Scenario, ov: Mapping[str, np.ndarray] | None = None) -> Profile:
    """The surface the controller is told (``surface.reference_*``)."""
    s = _values(base, ov or {}, "surface")
    samples = read_samples(base.samples_path()) if s["reference_profile"] == "samples" else None
    return _profile(s["reference_profile"], s, samples, True)


def axis_task(base: Scenario, ov: Mapping[str, np.ndarray], plant: AxisPlant) -> AxisTask:
    """The 1-D task of a scenario: the told surface (the true one, and the true penetration at F_d,
    for a law told the truth) and Fig. 2's reference along the feed."""
    c, e = _values(base, ov, "controller"), _values(base, ov, "environment")
    feed = _values(base, ov, "surface")["feed"]
    truth = bool(getattr(get_law(c["law"]), "USES_TRUTH", False))  # told the real surface, and its stiffness
    return AxisTask(plant.surface if truth else told_profile(base, ov), feed,
                    told_penetration(truth, e["contact"], c["F_d"], e["K_e"], e["exponent"], c["K_e_nominal"]))


class _TraceSink:
    """The trace's columns, filled as the rows come (n_steps x batch per column)."""

    def __init__(self, n_steps: int, shape: tuple[int, ...]) -> None:
        self.cols = {k: np.empty((n_steps,) + shape) for k in TRACE_COLUMNS}
        self.k = 0

    def append(self, row: Mapping[str, Any]) -> None:
        k = self.k
        for key, arr in self.cols.items():
            arr[k] = row[key]
        self.k = k + 1


def _execute(base: Scenario, ov: Mapping[str, np.ndarray], shape: tuple[int, ...],
             want_trace: bool, log_path: str | Path | None,
             progress: Callable[[float], None] | None,
             common_noise: bool = False, member_seeds: np.ndarray | None = None,
             ) -> tuple[dict[str, np.ndarray], Trace | None, dict[str, Any] | None, dict[str, Any] | None, float]:
    """The axis batch on the runtime loop (``runtime.loop.run_task``), on the sim clock, under the
    axis supervisor (``safety.batch``): the metrics, the trace (up to the end), the stop of the
    whole batch if one ended it, the supervisor's verdicts per member and the end time (s)."""
    from .runtime.build import safety_limits, with_faults  # (here: build imports MuJoCo, the axis needs none)

    Ts = base.run.Ts
    c = _values(base, ov, "controller")
    law = get_law(c["law"])
    plant = make_plant(base, ov, shape, common_noise, member_seeds)
    task = axis_task(base, ov, plant)
    z = _values(base, ov, "sensor")
    limits = safety_limits(base, values={"controller": c, "sensor": z, "safety": _values(base, ov, "safety")})
    ctl = ControlSpec(law, law_params(law, c, Ts), task.reference(0.0),
                      signal.force_filters(c["filter_cutoff"], c["notch_q"], z["vibration_frequency"], Ts),
                      c["F_d"], base.n_steps * Ts, base.steady_state_start,
                      _values(base, ov, "run")["settling_band"], tare=False, shape=shape, safety=limits)
    trace = _TraceSink(base.n_steps, shape) if want_trace else None
    log = (open_log(log_path, TRACE_COLUMNS, units=TRACE_UNITS, metadata={"scenario": base.to_dict()})
           if log_path is not None else None)
    stop = None
    try:
        try:
            out = run_task(with_faults(base, AxisBackend(plant)), task, ctl,
                           sinks=[s for s in (trace, log) if s is not None], progress=progress)
        except SafetyStop as exc:
            out = exc.partial
            stop = {"stopped": True, "reason": out.stopped, "t": out.t_end}
        if log is not None and hasattr(log, "add_metadata"):  # what the report shows (one member)
            log.add_metadata(META_RESULT, {"metrics": {k: to_json_value(np.ravel(v)[0]) for k, v in out.raw.items()},
                                           "safety": out.safety})
    finally:
        if log is not None:
            log.close()
    tr = Trace({key: col[:trace.k] for key, col in trace.cols.items()}) if trace is not None else None
    return out.raw, tr, stop, out.safety or None, out.t_end


__all__ = ["simulate", "simulate_batch", "RunResult", "BatchResult", "Trace", "TRACE_COLUMNS",
           "STRUCTURAL_KEYS", "METRIC_KEYS", "make_plant", "told_profile", "axis_task"]
