"""The runtime loop: one control loop for every backend (the 1-D axis, batched; the MuJoCo arm
in-process; the UDP link to ``forcetrack serve``; a real UR; a replayed log).

Per control period, in this order:

1. **read**: the backend's state (time, TCP pose, joint positions, wrench; in simulation also the
   true contact force);
2. **sense**: the force the task reads from the state (``task.sense``: on an arm the force along the
   tool axis, ``sensing.axial_force``), less the tare, through the force filters (``signal``); the
   tool's position along the told normal (``task.along_normal``); a task with a surface estimator
   learns the normal from this state (``task.observe``: docs/surface.md);
3. **task**: the phase (settle and tare, guarded approach, dwell, path, retreat) and the
   told-surface frame at the path time, and the reference (constant along the normal on an arm;
   Fig. 2's, along the feed, on the axis: ``task.reference``);
4. **law**: in the dwell and track phases, the law's step along the normal;
5. **check**: the supervisor (``safety.supervisor.Supervisor`` for one robot, on its reading
   before the law and its command and target after; ``safety.batch.BatchSupervisor`` for the axis,
   each member on its own) clamps, rejects, retreats or stops; a clamp sets the law's position and
   speed to the command sent (anti-windup); a stop holds the robot and ends the run with
   :class:`SafetyStop`, and without a supervisor a non-finite command does;
6. **command**: the target (``task.target``: a TCP pose on an arm, the position on the axis) to the
   backend, which returns the next state;
7. **sinks**: the row to the log (written as the run goes) and the trace.

The axis runs the same loop with array state: every member of a batch at once (its task,
``task.axis.AxisTask``, starts in the track phase, as the paper's Sects. 2-4 do).

The metrics use the true contact force where the backend knows it (simulation), else the measured
force less the tare (a robot: its states carry F_true = NaN).

Every exit path, normal or not (an exception, Ctrl-C, a lost link), holds the robot and closes the
backend. The clock paces the periods: :class:`~forcetrack.runtime.clocks.SimClock` (as fast as
possible) or :class:`~forcetrack.runtime.clocks.WallClock` (real time, with period start, compute
time and lateness logged per period). Remote backends pace themselves on the robot's state stream.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from .. import signal
from ..analysis.metrics import MetricsAccumulator, to_json_value
from ..backends.base import Backend, StreamEnded
from ..errors import SafetyStop
from ..io.results import ARM_COLUMNS as LOG_COLUMNS
from ..io.results import ARM_UNITS as LOG_UNITS
from ..laws import Reference
from ..sensing import Tare
from ..safety.batch import BatchSupervisor
from ..safety.supervisor import Supervisor
from ..task.polishing import PHASES, PolishingTask
from .clocks import PeriodStats, SimClock, period_metrics

__all__ = ["ControlSpec", "LoopOutcome", "run_task", "LOG_COLUMNS", "LOG_UNITS"]

#: ``normal_error_max`` samples the tool's angle off the normal every this many periods (100 Hz at
#: Ts = 2 ms: the orientation moves with the servo's lag, tens of ms; a few us a sample)
NORMAL_EVERY = 5
#: how many times the settle lifts a sagging arm's command before it stops the run
SAG_LIFTS = 5
#: the phases' indices in ``PHASES`` (the loop compares integers)
SETTLE, APPROACH, DWELL, TRACK, RETREAT = (PHASES.index(name) for name in
                                           ("settle", "approach", "dwell", "track", "retreat"))

@dataclass(frozen=True)
class ControlSpec:
    """The law and its settings for one run (SI units).

    law: the law module; p: its Params; ref: the reference along the normal (X_e = 0 at the told
    surface, X_d = the penetration at F_d); filters: ``signal.force_filters(...)``; F_d: N.
    duration: s, the cap on the run's time; steady_from: s or None (None: the whole track phase);
    settling_band: N; tare: zero the sensor at the end of the settle phase. shape: the batch's
    shape (the axis; () for one robot), F_d and the settings may be arrays of it.
    """

    law: Any
    p: Any
    ref: Reference
    filters: Any
    F_d: float
    duration: float
    steady_from: float | None
    settling_band: float
    tare: bool = True
    shape: tuple[int, ...] = ()
    #: the supervisor's limits (``safety.supervisor.SafetyLimits``); None: only a non-finite
    #: command is refused (the axis batch, a model study)
    safety: Any = None


@dataclass
class LoopOutcome:
    """What the loop measured: metrics (JSON-ready for one robot; arrays over a batch), the trace
    rows if asked, the stop if any; ``raw``: the accumulator's metrics as arrays."""

    metrics: dict[str, Any]
    rows: list[dict[str, Any]] | None
    t_end: float
    wall_time: float
    stopped: str | None = None
    link: dict[str, Any] = field(default_factory=dict)
    raw: dict[str, Any] = field(default_factory=dict)
    #: the supervisor's verdict: {"stopped": bool, the trip's rule, t, value, limit, unit, action
    #: and reason if one tripped, "clamps", "spikes_rejected", "limits"}; {} without a supervisor
    safety: dict[str, Any] = field(default_factory=dict)


_F64 = np.dtype(np.float64)
#: numpy's names the per-period code uses, bound once (numpy's module has a __getattr__, so
#: Python does not specialise ``np.<name>`` lookups: each costs a module lookup)
_ndarray = np.ndarray


def _finite(target: Any) -> bool:
    if type(target) is _ndarray:  # the axis: a position per member
        return bool(np.isfinite(target).all())
    p, q = target.pos, target.quat
    if type(p) is _ndarray and type(q) is _ndarray and p.dtype is _F64 and q.dtype is _F64:
        p, q = p.tolist(), q.tolist()  # the same floats, without a conversion per entry
        isf = math.isfinite
        # a finite sum has no inf or NaN in it (a sum that overflows is checked entry by entry)
        return isf(p[0] + p[1] + p[2] + q[0] + q[1] + q[2] + q[3]) or (
            isf(p[0]) and isf(p[1]) and isf(p[2]) and isf(q[0]) and isf(q[1]) and isf(q[2]) and isf(q[3]))
    return all(math.isfinite(float(v)) for v in (p[0], p[1], p[2], q[0], q[1], q[2], q[3]))


def _show(X: Any) -> str:
    """A command for a message: the value, or a batch's first non-finite entry and its index."""
    if type(X) is np.ndarray and X.ndim:
        bad = np.flatnonzero(~np.isfinite(X))
        i = int(bad[0]) if bad.size else 0
        return f"{float(X.flat[i])!r} m (batch member {i})"
    return f"{float(X)!r} m"


def run_task(backend: Backend, task: PolishingTask, ctl: ControlSpec, *, clock: Any = None,
             sinks: Sequence[Any] = (), keep_rows: bool = False,
             progress: Callable[[float], None] | None = None,
             on_period: Callable[[Any, float], None] | None = None) -> LoopOutcome:
    """Run the polishing task on ``backend`` with the law of ``ctl`` (see the module docstring).

    ``clock``: SimClock (default) or WallClock. ``sinks``: objects with ``append(row)`` (run logs,
    written as the run goes); they are not closed here. ``keep_rows``: keep the trace in memory.
    ``progress(fraction)``: called about 50 times. ``on_period(backend, tau)``: a hook after each
    exchange (the viewer, the renderer). Raises SafetyStop (the robot held) where the run cannot go
    on; the metrics up to the stop are in its ``partial``.
    """
    clock = clock or SimClock(backend.Ts)
    law, p, ref, F_d = ctl.law, ctl.p, ctl.ref, ctl.F_d
    times = task.times
    Ts = backend.Ts
    filt = ctl.filters
    v_app = times.approach_speed
    max_steps = int(round(ctl.duration / Ts))
    approach_limit = (times.start_gap + 0.03) / v_app
    acc = MetricsAccumulator(ctl.shape, F_d, Ts, 0.0, ctl.settling_band)
    rows: list[dict[str, Any]] | None = [] if keep_rows else None
    want_rows = keep_rows or bool(sinks)
    periods = PeriodStats()
    truth = getattr(backend, "true_surface_offset", None)
    # the tool's angle off the real normal in the track phase (simulation: the backend knows its part)
    normal_err = getattr(backend, "true_normal_error", None) if ctl.shape == () else None
    normal_max = -math.inf
    # the task's surface estimator or map, if it has one (``task.polishing.PolishingTask.observe``)
    observe = task.observe if (getattr(task, "estimator", None) is not None
                               or getattr(task, "surface_map", None) is not None) else None
    # a task that starts from the approach's contact point (``PolishingTask.rebase_at_contact``)
    rebase = task.rebase if getattr(task, "rebase_K", None) is not None and ctl.shape == () else None
    planned = max(task.planned_duration(ctl.duration), Ts)
    every = max(max_steps // 50, 1)

    t_wall = time.perf_counter()
    phase, t_phase, tau = task.first_phase, 0.0, 0.0
    ref_at = getattr(task, "reference", None)  # a reference that moves (the axis); else ctl.ref
    X_cmd: Any = -times.start_gap
    state = law.init(p, X_cmd, ref)
    tare = Tare()
    zero = 0.0
    retreat_from = 0.0
    stopped: str | None = None
    k = 0
    st = None
    p_n = task.frame(0.0)
    # per-period constants and bound methods, looked up once (the same values as inline)
    settle, tare_from, dwell = times.settle, times.settle - times.tare_window, times.dwell
    threshold, retreat = times.contact_threshold * F_d, times.retreat
    step_app = v_app * Ts
    path_duration = task.path.duration
    steady_from = ctl.steady_from
    use_tare = ctl.tare
    stages = bool(filt.stages)
    chain_step = signal.chain_step
    along_normal, frame, target_of, sense = task.along_normal, task.frame, task.target, task.sense
    law_step, update = law.step, acc.update
    exchange = backend.exchange
    shaped = ctl.shape != ()
    # one robot whose law has a step on floats (the same arithmetic as its step, bit for bit; not
    # where its step was replaced) and a reference that holds still: that step
    step_scalar = getattr(law, "step_scalar", None)
    if (step_scalar is not None and getattr(step_scalar, "of", None) is law_step and not shaped
            and ref_at is None and law.scalar(p, ref)):
        law_step = step_scalar
    sup = Supervisor(ctl.safety) if ctl.safety is not None and not shaped else None
    if sup is not None:
        sup_reading, sup_force_command, sup_target = sup.reading, sup.force_command, sup.target
    guard = sup is not None  # checks on (off in a safety retreat)
    bsup = BatchSupervisor(ctl.safety, ctl.shape) if ctl.safety is not None and shaped else None  # the axis
    rescue = False  # a safety retreat is under way
    contact_F = ctl.safety.contact_level * F_d if sup is not None else 0.0
    min_clear, lifts = 0.5 * times.start_gap, 0  # the clearance the tare needs, m
    F_max_seen: Any = -math.inf
    wall_clock = getattr(clock, "kind", "") == "wall"  # the loop keeps the period itself: late periods count
    record_periods = type(clock) is not SimClock  # a sim clock's periods are all zeros: no metrics
    timed = record_periods or want_rows  # SimClock.wait() returns zeros and does nothing else
    try:
        st = backend.start()
        if ref_at is not None:
            ref = ref_at(st.t)
        X_cmd = X_hold = task.start_command(st)
        state = law.init(p, X_cmd, ref)
        fstate = signal.chain_init(filt, sense(st))
        clock.start()
        while k < max_steps:
            pt, n = p_n
            t = st.t
            F_meas = sense(st)
            if guard:
                F_meas = sup_reading(t, F_meas, st.wrench, F_meas - zero > contact_F)
            elif bsup is not None:
                F_meas = bsup.reading(t, F_meas)
            F_read = F_meas - zero
            if observe is not None:
                observe(st, phase, F_read, tau)
            if stages:
                F_ctrl, fstate = chain_step(filt, fstate, F_read)
            else:
                F_ctrl = F_read
            X_a = along_normal(st.tcp_pos, pt, n)
            if phase == TRACK:
                if normal_err is not None and k % NORMAL_EVERY == 0:
                    e = normal_err(st.tcp_pos, st.tcp_quat)
                    if e > normal_max:
                        normal_max = e
                X_cmd, state = law_step(p, state, F_ctrl, ref, X_a)
                tau += Ts
                if tau >= path_duration:
                    phase, t_phase, retreat_from = RETREAT, 0.0, X_cmd
            elif phase == SETTLE:
                X_cmd = X_hold  # (the supervisor ramps a lift to it)
                if guard and t_phase >= tare_from and X_a > -min_clear:
                    # the tool hangs within half the gap of the told surface (the arm sags): no tare
                    # there; lift the command by the sag and settle again, or stop
                    lifts += 1
                    if lifts > SAG_LIFTS:
                        sup.clearance(t, -X_a, min_clear)
                    else:
                        X_hold -= X_a + times.start_gap
                        t_phase, tare = -Ts, Tare()
                elif use_tare and t_phase >= tare_from:
                    tare.add(F_meas)
                if t_phase >= settle:
                    zero = tare.zero
                    fstate = signal.chain_init(filt, F_meas - zero)
                    phase, t_phase = APPROACH, 0.0
            elif phase == APPROACH:
                X_cmd += step_app
                if F_ctrl >= threshold or t_phase >= approach_limit:
                    if rebase is not None and F_ctrl >= threshold:  # the told surface to the contact
                        X_s = rebase(X_a, F_ctrl)
                        X_cmd, X_a = X_cmd - X_s, X_a - X_s
                        if guard:
                            sup.rebase(X_s)
                    state = law.init(p, X_cmd, ref)._replace(Xdot_t=v_app)
                    phase, t_phase = DWELL, 0.0
            elif phase == DWELL:
                X_cmd, state = law_step(p, state, F_ctrl, ref, X_a)
                if t_phase >= dwell:
                    phase, t_phase = TRACK, 0.0
            else:  # retreat
                X_cmd -= step_app
                if retreat_from - X_cmd >= retreat:
                    break
            F_m = st.F_true
            if type(F_m) is not _ndarray and F_m != F_m:  # a robot: the measured force
                F_m = F_read
            if shaped:
                F_max_seen = np.maximum(F_max_seen, F_m)
            elif F_m > F_max_seen:
                F_max_seen = F_m
            if phase != RETREAT:
                update(t, F_m, phase == TRACK and (steady_from is None or t >= steady_from - 1e-12))
            if guard:  # the supervisor: the force, the command along the normal, then its target
                # (a fast true rise is spikes in a row: a retreat)
                X_sent = sup_force_command(t, F_read, phase == TRACK, float(X_cmd))
                if X_sent != X_cmd and (phase == TRACK or phase == DWELL):  # clamped: the law goes on
                    state = state._replace(X_t=X_sent, Xdot_t=sup.rate)  # from the command sent (anti-windup)
                X_cmd = X_sent
            elif bsup is not None:  # the axis: each member on its own (a tripped one held or retreating)
                X_cmd = bsup.check(t, F_read, X_cmd, X_a, ref.X_e)
                if bsup.clamped.any():  # the law goes on from the command sent (anti-windup)
                    c = bsup.clamped
                    state = state._replace(X_t=np.where(c, X_cmd, state.X_t),
                                           Xdot_t=np.where(c, bsup.rate, state.Xdot_t))
                if bsup.new.any():
                    acc.freeze(bsup.new, law.stiffness_estimate(state))
                if bsup.done:  # every member stopped and still: the run is over
                    break
            p_n = frame(tau)
            target = target_of(p_n[0], p_n[1], X_cmd if shaped else float(X_cmd))
            if guard:
                sup_target(t, target.pos)
                if sup.trip is not None:
                    if sup.trip.action != "retreat":
                        stopped = sup.trip.message
                        break
                    # retreat along the normal from where the tool is, at the safe speed, then stop
                    guard, rescue = False, True
                    phase, t_phase = RETREAT, 0.0
                    retreat_from = min(float(X_cmd), X_a) if X_a == X_a else float(X_cmd)
                    X_cmd = retreat_from - ctl.safety.retreat_speed * Ts
                    step_app, retreat = ctl.safety.retreat_speed * Ts, ctl.safety.retreat_distance
                    target = target_of(p_n[0], p_n[1], X_cmd)
            elif not rescue and not _finite(target):
                stopped = f"command: the law's command X_t = {_show(X_cmd)} at t = {t:.4f} s is not finite"
                break
            if timed:
                start, compute, late = clock.wait()
                if record_periods:
                    periods.add(start, compute, late)
                    if guard and wall_clock:
                        sup.late(t, late)
            if want_rows:
                K = law.stiffness_estimate(state)
                row = {"t": t, "phase": float(phase), "tau": tau,
                       "X_e": truth(pt, n) if truth is not None else math.nan, "X_e_told": ref.X_e,
                       "told_offset": getattr(task, "offset", math.nan),
                       "X_d": ref.X_d, "Xdot_d": ref.Xdot_d,
                       "X_t": X_cmd, "X_a": X_a, "F_true": st.F_true, "F": F_read, "F_ctrl": F_ctrl,
                       "dF": getattr(state, "dF", math.nan), "F_d": F_d,
                       "K_star": math.nan if K is None else (K if shaped else float(K)), "q": st.q, "tcp_pos": st.tcp_pos,
                       "tcp_quat": st.tcp_quat, "wrench": st.wrench, "period_start": start,
                       "compute": compute, "late": late}
                if rows is not None:
                    rows.append(row)
                for s in sinks:
                    s.append(row)
            st = exchange(target)
            if ref_at is not None:
                ref = ref_at(st.t)
            if on_period is not None:
                on_period(backend, tau)
            t_phase += Ts
            k += 1
            if progress is not None and k % every == 0:
                progress(min(st.t / planned, 1.0))
    except StreamEnded:  # a replayed log is over: a normal end
        pass
    except SafetyStop as exc:
        stopped = str(exc)
        if sup is not None:
            sup.link(st.t if st is not None else 0.0, stopped)
    finally:  # the robot still, whatever happened; a failure here must not hide the first one
        for what, leave in (("hold", backend.hold), ("close", backend.close), ("clock close", clock.close)):
            try:
                leave()
            except Exception as exc:  # noqa: BLE001 - reported, and the next step still runs
                print(f"forcetrack: warning: {what}() failed: {type(exc).__name__}: {exc}", file=sys.stderr)
    wall = time.perf_counter() - t_wall
    t_end = st.t if st is not None else 0.0
    if rescue and stopped is None:  # the safety retreat is done: the run ends on the trip
        stopped = sup.trip.message
    raw = acc.result(law.stiffness_estimate(state))
    m: dict[str, Any] = {key: to_json_value(v) for key, v in raw.items()} if not shaped else dict(raw)
    m["force_true_max"] = (to_json_value(F_max_seen) if F_max_seen != -math.inf else None) if not shaped \
        else np.where(np.isfinite(F_max_seen), F_max_seen, np.nan)
    if normal_err is not None:
        m["normal_error_max"] = normal_max if math.isfinite(normal_max) else None
    m["real_time_factor"] = t_end / wall if wall > 0 else None
    m.update(period_metrics(periods, Ts))
    link = backend.stats()
    for key in ("packets_lost", "latency_p99"):
        if key in link:
            m[key] = link[key]
    verdict: dict[str, Any] = {}
    if sup is not None:
        verdict = sup.trip.as_dict() if sup.trip is not None else {"stopped": stopped is not None}
        if stopped is not None and sup.trip is None:
            verdict["reason"] = stopped
        verdict.update(sup.counts)
        verdict["limits"] = ctl.safety.describe()
    elif bsup is not None:
        verdict = bsup.verdicts()
        if stopped is not None:
            verdict["reason"] = stopped
    raw["force_true_max"] = m["force_true_max"] if shaped else np.asarray(
        np.nan if m["force_true_max"] is None else m["force_true_max"])
    out = LoopOutcome(m, rows, t_end, wall, stopped, link, raw, verdict)
    if stopped is not None:
        raise SafetyStop(f"safety stop at t = {t_end:.3f} s: {stopped}", partial=out)
    return out
