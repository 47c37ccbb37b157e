"""The paper's Sect. 4 (simulation studies, Figs. 5-14) reproduced: figures, a metrics table and the
``section4`` block of REPRODUCTION.md.

Set-up (Sect. 4): M_r = 1 N s^2/m, B_r = 40 N s/m, F_d = 50 N, K_e = K_e_nominal = 5000 N/m,
T_s = 2 ms, a spring contact (Eq. 15). Surfaces (the paper gives no dimensions; ours are the packaged
example's): ``curved`` and ``complex`` (``plants.surfaces``), amplitude A = 0.01 m, wavelength
lambda = 0.2 m, feed 0.02 m/s, the controller told the real surface. Robot stiffness sets
(Sects. 4.1, 4.2): curved Case I 0.1 / 0.2 / 0.3, Case II 0.6 / 1 / 1.6 N/m; complex Case I 0.25 /
0.5 / 0.75, Case II 0.8 / 1.25 / 1.75 N/m. Each with the damping compensation off (the paper's
"before compensation", c = 0) and on (c = 1, Eqs. 23-25).

Runs: one ``simulate_batch`` per (surface, variant, force source) -- the variant of Eq. 25
("consistent" is the default, "as-printed" is Eq. 25 exactly) and the force of Eq. 24 (the sensor,
"measured", or the model K*_e (X_e - X_t), "model") change the computation's structure, so they
cannot vary inside a batch; K_r and the compensation flag can (12 members per batch).

Everything REPRODUCTION.md says is computed here: from the runs, or from the closed forms below
(:func:`stiffness_closed_form`, :func:`D_required`, :func:`quasi_static_force`). The only typed-in
results are the paper's own, in :data:`PAPER_SECTION4`.
"""

from __future__ import annotations

import csv
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .. import __version__, default_scenario
from .. import plots
from ..analysis.metrics import METRIC_KEYS
from ..laws import oiac
from ..plants.surfaces import Profile
from ..safety import STUDY_LIMITS
from ..io.results import Trace
from ..run import BatchResult, simulate_batch
from ..scenario import Scenario
from . import reproduction_file, update_marked_block

__all__ = ["reproduce_section4", "Section4Result", "section4_base", "batch_members",
           "PAPER_SECTION4", "SECTION4_PARAMETERS", "K_R_SETS", "SURFACES", "VARIANTS",
           "FORCE_SOURCES", "START_GAP", "FIGURES", "stiffness_closed_form", "D_required",
           "quasi_static_force", "velocity_coefficient", "TABLE_COLUMNS", "stiffness_times_K_r",
           "K_r_for_product", "PRODUCT_FITS"]

BLOCK = "section4"
COMMAND = "forcetrack reproduce section4 --out {out} --reproduction {md}"

#: The paper's own Sect. 4 results (typed in from the paper; everything else is computed).
#: ``K_r`` pairs each value with the robot stiffness it is reported for (None: not stated).
PAPER_SECTION4: dict[str, dict[str, Any]] = {
    "stiffness_curved_I": {
        "surface": "curved", "case": "I", "K_r": (0.1, 0.2, 0.3), "values": (500.0, 1000.0, 1500.0),
        "unit": "N/m", "F_d": 50.0,
        "source": "Sect. 4.2, closing paragraph ('500, 1000, and 1500 N/m ... for the curved surface'); Fig. 9, Case I"},
    "stiffness_curved_II": {
        "surface": "curved", "case": "II", "K_r": (0.6, 1.0, 1.6), "values": (3000.0, 5000.0, 8000.0),
        "unit": "N/m", "F_d": 50.0,
        "source": "Sect. 4.2, closing paragraph ('3000, 5000, and 8000 N/m for the curved surface'); Fig. 9, Case II"},
    "stiffness_complex": {
        "surface": "complex", "case": None, "K_r": None, "values": (1500.0, 2800.0, 3800.0),
        "unit": "N/m", "F_d": 50.0,
        "source": "Sect. 4.2, closing paragraph ('1500, 2800, and 3800 N/m for the complex surface'); Fig. 14 (which K_r set is not stated)"},
    "stiffness_abstract": {
        "surface": ("curved", "complex"), "case": ("II", "II"), "K_r": (0.6, 0.8), "values": (8500.0, 9000.0),
        "unit": "N/m", "F_d": 50.0,
        "source": "Abstract ('robot stiffnesses of (0.6) and (0.8) N/m and environment stiffnesses of (8500) and (9000) N/m for both surfaces at a force of 50 N'); Sect. 6 pairs them with the curved and complex cases"},
    "force_after_compensation": {
        "value": 50.0, "unit": "N",
        "source": "Sect. 4.2, closing paragraph ('the contact forces were accurate at around 50 N'); Sect. 7"},
    "start_X_t_complex": {
        "value": 0.15, "unit": "m", "source": "Sect. 4.2 ('and Xt = 0.15 m')"},
}

#: The Sect. 4 set-up applied over the packaged example (Sect. 4, first paragraph; A, lambda and
#: the feed are not in the paper: these are the example's).
SECTION4_PARAMETERS: dict[str, Any] = {
    "controller.law": "oiac",
    "controller.M_r": 1.0,            # N s^2/m
    "controller.B_r": 40.0,           # N s/m
    "controller.F_d": 50.0,           # N
    "controller.K_e_nominal": 5000.0,  # N/m, the K_e of Eq. 22
    "controller.filter_cutoff": 0.0,  # Hz
    "environment.contact": "spring",  # Eq. 15
    "environment.K_e": 5000.0,        # N/m
    "environment.B_e": 0.0,           # N s/m
    "surface.amplitude": 0.01,        # m
    "surface.wavelength": 0.2,        # m
    "surface.feed": 0.02,             # m/s
    "surface.reference_offset": 0.0,  # m: the controller is told the real surface
    "surface.reference_tilt": 0.0,    # m/m
    "robot.servo_lag": 0.0,           # s: "the robot has a perfect model, X_a = X_t" (Sect. 3.1)
    "robot.delay_steps": 0,
    "sensor.noise_std": 0.0,          # N: "without external disturbance" (Sect. 4)
    "sensor.bias": 0.0,
    "sensor.vibration_amplitude": 0.0,
    "run.Ts": 0.002,                  # s
}

SURFACES = ("curved", "complex")
#: Robot stiffness sets K_r (N/m) per surface and case (Sects. 4.1, 4.2).
K_R_SETS: dict[str, dict[str, tuple[float, ...]]] = {
    "curved": {"I": (0.1, 0.2, 0.3), "II": (0.6, 1.0, 1.6)},
    "complex": {"I": (0.25, 0.5, 0.75), "II": (0.8, 1.25, 1.75)},
}
VARIANTS = ("consistent", "as-printed")
FORCE_SOURCES = ("measured", "model")
#: The combination the figures show.
DEFAULT_VARIANT, DEFAULT_FORCE_SOURCE = "consistent", "measured"
#: A measured stiffness within this relative difference of a reported one is said to agree.
STIFFNESS_AGREES = 0.01
#: ... and within this one, said to come near (when looking for a unit reading that would explain it).
STIFFNESS_NEAR = 0.10
#: K_e_nominal |Khat_e| (Eq. 22 without its 1/K_r) within this relative difference of a reported
#: set's every value is said to fit it (the curved sets come within 0.032 %).
PRODUCT_FITS = 4e-4

#: Start: the tool at rest START_GAP (m) above the real surface, on both surfaces. The paper's
#: "X_t = 0.15 m" (Sect. 4.2) is a coordinate in its own frame, whose origin it does not give; read
#: as a gap it only lengthens the free approach (measured: see REPRODUCTION.md).
START_GAP = 0.005
#: The sensitivity run takes the paper's 0.15 m as the start gap.
START_GAP_PAPER = PAPER_SECTION4["start_X_t_complex"]["value"]

#: Figure file names (the paper's numbers).
FIGURES: dict[str, dict[str, str]] = {
    "curved": {"positions": "fig05_positions_curved.png", "force_before": "fig06_force_before_curved.png",
               "compensation": "fig07_compensation_curved.png", "force_after": "fig08_force_after_curved.png",
               "stiffness": "fig09_stiffness_curved.png", "variants": "extra_variants_curved.png"},
    "complex": {"positions": "fig10_positions_complex.png", "force_before": "fig11_force_before_complex.png",
                "compensation": "fig12_compensation_complex.png", "force_after": "fig13_force_after_complex.png",
                "stiffness": "fig14_stiffness_complex.png", "variants": "extra_variants_complex.png"},
}
PAPER_FIGURES = {"positions": (5, 10), "force_before": (6, 11), "compensation": (7, 12),
                 "force_after": (8, 13), "stiffness": (9, 14)}

TABLE_COLUMNS = ("surface", "case", "K_r", "compensation", "variant", "force_source", *METRIC_KEYS,
                 "stiffness_expected", "first_contact_time", "steady_force_mean",
                 "steady_error_expected_max", "steady_residual_max", "velocity_coefficient",
                 "velocity_coefficient_expected")


# ---------------------------------------------------------------------------------------------
# closed forms (what the equations give)

def stiffness_closed_form(K_e_nominal: Any, K_r: Any, F_d: Any = 50.0, axis_sign: float = 1.0) -> Any:
    """|K*_e| (N/m) that Eq. 22 returns for the reference the controller is given.

    X_d = X_e + F_d / K_e_nominal on this package's axis (positive into the part), so
    D = X_e - X_d = -F_d / K_e_nominal whatever the force, the surface or the run, and Eq. 22,
    K*_e = K_e F_d / (K_r D - F_d), gives K*_e = -K_e^2 / (K_e + K_r): |K*_e| = K_e^2 / (K_e + K_r).
    ``axis_sign = -1``: the paper's axis (out of the part, D = +F_d / K_e): K_e^2 / (K_e - K_r).
    Computed with the law's own ``oiac.K_star``.
    """
    D = -axis_sign * F_d / K_e_nominal
    return np.abs(oiac.K_star(K_e_nominal, F_d, K_r, D))


def D_required(K_target: Any, K_e: Any, F_d: Any, K_r: Any) -> tuple[Any, Any]:
    """The two D = X_e - X_d (m) for which |Eq. 22| = K_target (N/m): |K_r D - F_d| = K_e F_d / K_target,

        D = (F_d - K_e F_d / K_target) / K_r   and   D = (F_d + K_e F_d / K_target) / K_r,

    K_r in N/m (pass 1000 K_r for a K_r read in N/mm). The first is the root with K*_e < 0 (the sign
    the reference gives), the second the root beyond the singularity K_r D = F_d.
    """
    q = K_e * F_d / K_target
    return (F_d - q) / K_r, (F_d + q) / K_r


def stiffness_times_K_r(K_e_nominal: Any, K_r: Any, F_d: Any = 50.0) -> Any:
    """K_e_nominal |Khat_e| = K_r |K*_e| (N^2/m^2): Eq. 22 without its 1/K_r, for the reference the
    controller is given (D = -F_d / K_e_nominal): K_e^2 K_r / (K_e + K_r), about K_e_nominal K_r.
    Not a stiffness; it is the reading under which the paper's curved-surface sets (Fig. 9) come out.
    Computed with the law's own ``oiac.K_hat`` (Eq. 21)."""
    D = -F_d / K_e_nominal
    return K_e_nominal * np.abs(oiac.K_hat(F_d, K_r, D))


def K_r_for_product(target: Any, K_e_nominal: Any) -> Any:
    """The K_r (N/m) for which :func:`stiffness_times_K_r` equals ``target``: K_r = v K_e / (K_e^2 - v)."""
    return target * K_e_nominal / (K_e_nominal ** 2 - target)


def quasi_static_force(variant: str, force_source: str, c: Any, *, B_r: Any, K_r: Any, F_d: Any,
                       K_e_nominal: Any, K_e: Any, X_d: Any, Xdot_d: Any) -> Any:
    """The contact force (N) the loop holds while tracking a surface moving at Xdot_d (m/s) normal to
    itself: Eq. 25's bracket (or the consistent one) set to zero with Xdot_t = Xdot_d,
    Xddot_t = Xddot_d and X_a = X_t (ideal servo, no delay), delta = X_t - X_e the penetration:

    - consistent:  F_d - k delta + (c - 1) B_r Xdot_d - K_r (delta - F_d / K_e_nominal) = 0
    - as-printed:  F_d - k delta + (1 + c) B_r Xdot_d - K_r X_d = 0
      (-B_r (Xdot_t - 2 Xdot_d) = +B_r Xdot_d: with c B_r Xdot_d of Eq. 24, (1 + c) in all)

    with k the stiffness of the force the law is given, K_e (Eq. 15, ``measured``) or |K*_e| (Eq. 22,
    ``model``); then F = K_e delta. So with the measured force the steady error F - F_d is
    K_e (c - 1) B_r Xdot_d / (K_e + K_r) (consistent: -B_r Xdot_d before compensation, 0 after) and
    (1 + c) B_r Xdot_d - K_r X_d (as-printed). Neglected: M_r (Xddot_t - Xddot_d) and
    B_r (Xdot_t - Xdot_d), which the residual in the table measures.
    """
    k = K_e if force_source == "measured" else stiffness_closed_form(K_e_nominal, K_r, F_d)
    if variant == "consistent":
        delta = (F_d + (c - 1.0) * B_r * Xdot_d + K_r * F_d / K_e_nominal) / (k + K_r)
    elif variant == "as-printed":
        delta = (F_d + (1.0 + c) * B_r * Xdot_d - K_r * X_d) / k
    else:
        raise ValueError(f"variant {variant!r}: allowed {VARIANTS}")
    return K_e * delta


def velocity_coefficient(err: np.ndarray, B_r_Xdot_d: np.ndarray) -> float:
    """Least-squares slope beta of err = beta (B_r Xdot_d) + const: the steady force error in units
    of the damping force B_r Xdot_d (consistent: c - 1; as-printed: 1 + c)."""
    x = B_r_Xdot_d - B_r_Xdot_d.mean()
    den = float(np.dot(x, x))
    return float(np.dot(x, err - err.mean()) / den) if den > 0 else math.nan


# ---------------------------------------------------------------------------------------------
# scenarios and runs

def section4_base(surface: str, variant: str = DEFAULT_VARIANT, force_source: str = DEFAULT_FORCE_SOURCE,
                  *, duration: float | None = None, start_gap: float = START_GAP,
                  base: Scenario | None = None) -> Scenario:
    """The Sect. 4 scenario of one surface and one (variant, force source), from the packaged
    example (``forcetrack/data/scenarios/paper-curved-case2.toml``) with :data:`SECTION4_PARAMETERS`."""
    if surface not in K_R_SETS:
        raise ValueError(f"surface {surface!r}: allowed {SURFACES}")
    sc = base if base is not None else default_scenario()
    ov: dict[str, Any] = {**SECTION4_PARAMETERS, **STUDY_LIMITS}  # the model as published (safety.STUDY_LIMITS)
    ov.update({"name": f"section4-{surface}-{variant}-{force_source}", "surface.profile": surface,
               "surface.reference_profile": surface, "controller.variant": variant,
               "controller.force_source": force_source, "robot.start_gap": float(start_gap)})
    if duration is not None:
        ov["run.duration"] = float(duration)
    return sc.with_overrides(ov)


def batch_members(surface: str) -> list[tuple[str, float, bool]]:
    """(case, K_r [N/m], compensation) of each member of a surface's batch, in batch order:
    Case I then Case II, all without compensation, then all with."""
    sets = K_R_SETS[surface]
    ks = [(case, k) for case in ("I", "II") for k in sets[case]]
    return [(case, k, comp) for comp in (False, True) for case, k in ks]


def _overrides(members: Sequence[tuple[str, float, bool]]) -> dict[str, list[Any]]:
    return {"controller.K_r": [m[1] for m in members], "controller.compensation": [m[2] for m in members]}


@dataclass
class Section4Result:
    """What :func:`reproduce_section4` made.

    ``rows``: the metrics table (one dict per surface x case x K_r x compensation x variant x force
    source, keys :data:`TABLE_COLUMNS`); ``batches``: the runs, keyed (surface, variant,
    force_source), each with its trace; ``members``: surface -> (case, K_r, compensation) per batch
    member; ``stiffness``: the paper's reported stiffnesses beside ours and the D they would need;
    ``summary``: the other numbers of REPRODUCTION.md; ``wall_time`` in s.
    """

    out_dir: Path
    figures: dict[str, Path]
    table_csv: Path
    table_md: Path
    reproduction_path: Path | None
    rows: list[dict[str, Any]] = field(repr=False)
    batches: dict[tuple[str, str, str], BatchResult] = field(repr=False)
    members: dict[str, list[tuple[str, float, bool]]] = field(repr=False)
    stiffness: list[dict[str, Any]] = field(repr=False)
    summary: dict[str, Any] = field(default_factory=dict, repr=False)
    wall_time: float = 0.0

    def __str__(self) -> str:
        """A few lines for the CLI: what was written, and the headline numbers."""
        def pick(**kw: Any) -> list[dict[str, Any]]:
            return [r for r in self.rows if all(r[k] == v for k, v in kw.items())]

        lines = [f"section4: {len(self.rows)} runs in {self.wall_time:.1f} s"]
        for surface in SURFACES:
            before = pick(surface=surface, compensation="before", variant=DEFAULT_VARIANT,
                          force_source=DEFAULT_FORCE_SOURCE)
            after = pick(surface=surface, compensation="after", variant=DEFAULT_VARIANT,
                         force_source=DEFAULT_FORCE_SOURCE)
            ks = [r["stiffness_estimate"] for r in after]
            lines.append(f"  {surface}: steady max |F - F_d| before {max(r['force_error_max'] for r in before):.4f} N, "
                         f"after {max(r['force_error_max'] for r in after):.4f} N; |K*_e| {min(ks):.2f} - {max(ks):.2f} N/m")
        lines.append(f"  figures: {len(self.figures)} PNG in {self.out_dir}")
        lines.append(f"  table:   {self.table_csv}, {self.table_md}")
        if self.reproduction_path is not None:
            lines.append(f"  wrote the section4 block of {self.reproduction_path}")
        return "\n".join(lines)

    def row(self, surface: str, case: str, K_r: float, compensation: bool,
            variant: str = DEFAULT_VARIANT, force_source: str = DEFAULT_FORCE_SOURCE) -> dict[str, Any]:
        """The table row of one run."""
        comp = "after" if compensation else "before"
        for r in self.rows:
            if (r["surface"], r["case"], r["compensation"], r["variant"], r["force_source"]) == \
                    (surface, case, comp, variant, force_source) and math.isclose(r["K_r"], K_r):
                return r
        raise KeyError((surface, case, K_r, compensation, variant, force_source))


def reproduce_section4(out_dir: str | Path, reproduction_path: str | Path | None = None,
                       progress: Callable[[float, str], None] | None = None, *,
                       duration: float | None = None, start_gap: float = START_GAP,
                       base: Scenario | None = None) -> Section4Result:
    """Reproduce the paper's Sect. 4: run, plot Figs. 5-14, tabulate, write REPRODUCTION.md's block.

    ``out_dir``: where the PNGs (``fig05_positions_curved.png`` ... ``fig14_stiffness_complex.png``,
    plus ``extra_variants_*.png``) and the table (``metrics.csv``, ``metrics.md``) go.
    ``reproduction_path``: the Markdown file whose ``section4`` block is regenerated (created if
    missing; None: ``out_dir/REPRODUCTION.md``, so nothing outside ``out_dir`` is written unless named).
    ``progress(fraction, message)`` is called as the work goes.
    ``duration`` (s): simulated time per run (default: the example's 10 s, one wavelength at the
    feed); the steady-state window is its last half. ``start_gap`` (m): see :data:`START_GAP`.
    """
    t_start = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    combos = [(v, s) for v in VARIANTS for s in FORCE_SOURCES]
    n_units = len(SURFACES) * len(combos) + 1 + len(SURFACES) * len(FIGURES["curved"]) + 1
    done = [0]

    def report(msg: str, sub: float = 1.0) -> None:
        if progress is not None:
            progress(min((done[0] + sub) / n_units, 1.0), msg)

    def unit_done(msg: str) -> None:
        done[0] += 1
        report(msg, 0.0)

    batches: dict[tuple[str, str, str], BatchResult] = {}
    members = {s: batch_members(s) for s in SURFACES}
    for surface in SURFACES:
        for variant, source in combos:
            sc = section4_base(surface, variant, source, duration=duration, start_gap=start_gap, base=base)
            label = f"{surface}, {variant}, {source}"
            batches[(surface, variant, source)] = simulate_batch(
                sc, _overrides(members[surface]), trace=True,
                progress=(lambda f, lb=label: report(f"running {lb}", f)) if progress else None)
            unit_done(f"ran {label}")

    # the paper's start, taken as a gap, on the complex surface (no trace needed)
    sc_gap = section4_base("complex", duration=duration, start_gap=START_GAP_PAPER, base=base)
    gap_batch = simulate_batch(sc_gap, _overrides(members["complex"]), trace=False)
    unit_done("ran the start-position check")

    rows = _table_rows(batches, members)
    table_csv, table_md = _write_tables(rows, out)
    figures = _figures(batches, members, out, unit_done)
    stiffness = _stiffness_rows(batches, members)
    summary = _summary(batches, members, rows, gap_batch)
    summary["duration"] = batches[("curved", DEFAULT_VARIANT, DEFAULT_FORCE_SOURCE)].base.run.duration
    summary["start_gap"] = start_gap
    result = Section4Result(out, figures, table_csv, table_md, None, rows, batches, members,
                            stiffness, summary)
    rp = reproduction_file(out, reproduction_path)
    update_marked_block(rp, BLOCK, _markdown(result, rp))
    result.reproduction_path = rp
    unit_done(f"wrote {rp.name}")
    result.wall_time = time.perf_counter() - t_start
    return result


# ---------------------------------------------------------------------------------------------
# table

def _controller(b: BatchResult) -> Any:
    return b.base.controller


def _time(b: BatchResult) -> np.ndarray:
    """The time column (s) as 1-D (a batch's trace stores every column as (n_steps, batch))."""
    t = b.trace.columns["t"]  # type: ignore[union-attr]
    return t if t.ndim == 1 else t[:, 0]


def _steady_mask(b: BatchResult) -> np.ndarray:
    return _time(b) >= b.base.steady_state_start - 1e-12


def _prediction(b: BatchResult, members: Sequence[tuple[str, float, bool]]) -> np.ndarray:
    """Quasi-static force (N) of every member over the whole trace, shape (n_steps, batch)."""
    c = _controller(b)
    cols = b.trace.columns  # type: ignore[union-attr]
    K_r = np.array([m[1] for m in members])
    comp = np.array([1.0 if m[2] else 0.0 for m in members])
    return quasi_static_force(c.variant, c.force_source, comp, B_r=c.B_r, K_r=K_r, F_d=c.F_d,
                              K_e_nominal=c.K_e_nominal, K_e=b.base.environment.K_e,
                              X_d=cols["X_d"], Xdot_d=cols["Xdot_d"])


def _table_rows(batches: Mapping[tuple[str, str, str], BatchResult],
                members: Mapping[str, Sequence[tuple[str, float, bool]]]) -> list[dict[str, Any]]:
    rows = []
    for (surface, variant, source), b in batches.items():
        c = _controller(b)
        cols = b.trace.columns  # type: ignore[union-attr]
        ss = _steady_mask(b)
        pred = _prediction(b, members[surface])
        err = cols["F_true"] - c.F_d
        for i, (case, K_r, comp) in enumerate(members[surface]):
            # the slope of the quasi-static force in B_r Xdot_d (it is linear in Xdot_d)
            qs = [quasi_static_force(variant, source, 1.0 if comp else 0.0, B_r=c.B_r, K_r=K_r, F_d=c.F_d,
                                     K_e_nominal=c.K_e_nominal, K_e=b.base.environment.K_e, X_d=0.0,
                                     Xdot_d=v / c.B_r) for v in (0.0, 1.0)]
            beta_exp = float(qs[1] - qs[0])
            row: dict[str, Any] = {"surface": surface, "case": case, "K_r": K_r,
                                   "compensation": "after" if comp else "before",
                                   "variant": variant, "force_source": source}
            for k in METRIC_KEYS:
                row[k] = _num(b.metrics[k][i])
            row["stiffness_expected"] = float(stiffness_closed_form(c.K_e_nominal, K_r, c.F_d))
            row["first_contact_time"] = _num(b.metrics["first_contact_time"][i])
            row["steady_force_mean"] = float(np.mean(cols["F_true"][ss, i]))
            row["steady_error_expected_max"] = float(np.max(np.abs(pred[ss, i] - c.F_d)))
            row["steady_residual_max"] = float(np.max(np.abs(cols["F_true"][ss, i] - pred[ss, i])))
            row["velocity_coefficient"] = velocity_coefficient(err[ss, i], c.B_r * cols["Xdot_d"][ss, i])
            row["velocity_coefficient_expected"] = beta_exp
            rows.append(row)
    order = {s: j for j, s in enumerate(SURFACES)}
    rows.sort(key=lambda r: (order[r["surface"]], VARIANTS.index(r["variant"]),
                             FORCE_SOURCES.index(r["force_source"]), r["case"],
                             r["compensation"] == "after", r["K_r"]))
    return rows


def _num(x: Any) -> float | None:
    v = float(x)
    return None if math.isnan(v) else v


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def _write_tables(rows: Sequence[Mapping[str, Any]], out: Path) -> tuple[Path, Path]:
    csv_path, md_path = out / "metrics.csv", out / "metrics.md"
    with csv_path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(TABLE_COLUMNS)
        for r in rows:
            w.writerow(["" if r[k] is None else (repr(r[k]) if isinstance(r[k], float) else r[k])
                        for k in TABLE_COLUMNS])
    lines = ["# Sect. 4 metrics", "",
             "Forces in N, stiffness in N/m, times in s, K_r in N/m; errors on the true contact force over "
             "the steady-state window (the last half of each run). `steady_error_expected_max`: "
             "max |F - F_d| of the quasi-static formula (`quasi_static_force`); `steady_residual_max`: "
             "max |F - that formula|; `velocity_coefficient`: slope of F - F_d on B_r Xdot_d.", "",
             "| " + " | ".join(TABLE_COLUMNS) + " |", "|" + "---|" * len(TABLE_COLUMNS)]
    lines += ["| " + " | ".join(_cell(r[k]) for k in TABLE_COLUMNS) + " |" for r in rows]
    md_path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return csv_path, md_path


# ---------------------------------------------------------------------------------------------
# figures

def _figures(batches: Mapping[tuple[str, str, str], BatchResult],
             members: Mapping[str, Sequence[tuple[str, float, bool]]], out: Path,
             unit_done: Callable[[str], None]) -> dict[str, Path]:
    figs: dict[str, Path] = {}
    for j, surface in enumerate(SURFACES):
        b = batches[(surface, DEFAULT_VARIANT, DEFAULT_FORCE_SOURCE)]
        c = _controller(b)
        mem = members[surface]
        tr = b.trace
        assert tr is not None
        t = _time(b)
        t_ss = b.base.steady_state_start
        pred = _prediction(b, mem)
        names = FIGURES[surface]
        tag = f"{surface} surface, oiac {DEFAULT_VARIANT}, {DEFAULT_FORCE_SOURCE} force"

        def curves(case: str, comp: bool, **style: Any) -> list[plots.Curve]:
            return [plots.Curve(f"K_r = {k:g} N/m" + ("" if comp else " (before)"), tr.select(i), style)
                    for i, (cs, k, cp) in enumerate(mem) if cs == case and cp == comp]

        def idx(case: str, comp: bool) -> list[int]:
            return [i for i, (cs, _, cp) in enumerate(mem) if cs == case and cp == comp]

        def fig_no(kind: str) -> int:
            return PAPER_FIGURES[kind][j]

        # Figs. 5/10: positions
        panels = []
        for case in ("I", "II"):
            i0 = idx(case, False)[-1]
            ref = plots.Ref("quasi-static, before (Eq. 15)", (pred[:, i0] - c.F_d) / b.base.environment.K_e, t,
                            {"color": "black", "ls": ":", "lw": 1.4})
            panels.append(plots.Panel(f"Case {case}", curves(case, True) + curves(case, False, ls="--", lw=0.8),
                                      [ref]))
        figs[names["positions"]] = plots.plot_positions_panels(
            panels, out / names["positions"], f"Fig. {fig_no('positions')}: positions, {tag}", detail_from=t_ss)
        unit_done(f"plotted {names['positions']}")

        # Figs. 6/11 and 8/13: contact force before and after compensation
        for kind, comp in (("force_before", False), ("force_after", True)):
            panels = []
            for case in ("I", "II"):
                i0 = idx(case, comp)[-1]
                lab = "expected: -B_r dX_e/dt" if not comp else "expected: 0"
                panels.append(plots.Panel(f"Case {case}", curves(case, comp),
                                          [plots.Ref(lab, pred[:, i0], t, {"color": "black", "ls": ":", "lw": 1.4})]))
            which = "before" if not comp else "after"
            figs[names[kind]] = plots.plot_column_panels(
                panels, out / names[kind], column="F_true", ylabel="F_true (N)",
                title=f"Fig. {fig_no(kind)}: contact force {which} compensation, {tag}",
                zoom_from=t_ss, zoom_offset=c.F_d, zoom_ylabel="F_true - F_d (N)", hline=("F_d", c.F_d))
            unit_done(f"plotted {names[kind]}")

        # Figs. 7/12: the modified force error dF' with the compensation (Eq. 24)
        panels = []
        for case in ("I", "II"):
            panels.append(plots.Panel(f"Case {case}", curves(case, True),
                                      [plots.Ref("B_r dX_d/dt (compensation force)", c.B_r * tr.columns["Xdot_d"][:, 0], t,
                                                 {"color": "black", "ls": ":", "lw": 1.4})]))
        figs[names["compensation"]] = plots.plot_column_panels(
            panels, out / names["compensation"], column="dF", ylabel="dF' (N)",
            title=f"Fig. {fig_no('compensation')}: modified force error dF' = F_d - F + B_r dX_d/dt (Eq. 24), {tag}",
            zoom_from=t_ss, zoom_offset=0.0, zoom_ylabel="dF' (N)")
        unit_done(f"plotted {names['compensation']}")

        # Figs. 9/14: online stiffness |K*_e| (Eq. 22) beside the reported values
        panels = []
        for case in ("I", "II"):
            refs = [plots.Ref(f"paper: {v:g} N/m" + (f" (K_r = {k:g})" if k is not None else " (K_r set not stated)"), v)
                    for v, k in _paper_stiffness(surface, case)]
            panels.append(plots.Panel(f"Case {case}", curves(case, True), refs))
        top = max([float(np.max(np.abs(tr.columns["K_star"])))] +
                  [v for case in ("I", "II") for v, _ in _paper_stiffness(surface, case)])
        figs[names["stiffness"]] = plots.plot_stiffness_panels(
            panels, out / names["stiffness"], ylim=(0.0, 1.15 * top),
            title=f"Fig. {fig_no('stiffness')}: online stiffness |K*_e| (Eq. 22), {tag}; dotted: reported")
        unit_done(f"plotted {names['stiffness']}")

        # extra: as-printed vs consistent steady error, with the quasi-static expectation
        figs[names["variants"]] = _variants_figure(batches, members, surface, out / names["variants"])
        unit_done(f"plotted {names['variants']}")
    return figs


def _paper_stiffness(surface: str, case: str) -> list[tuple[float, float | None]]:
    """(reported |K*_e|, K_r it is reported for or None) for a surface's case panel."""
    out: list[tuple[float, float | None]] = []
    for entry in PAPER_SECTION4.values():
        if entry.get("surface") == surface and entry.get("case") in (case, None) and "values" in entry:
            ks = entry["K_r"] or (None,) * len(entry["values"])
            out += list(zip(entry["values"], ks))
    return out


def _variants_figure(batches: Mapping[tuple[str, str, str], BatchResult],
                     members: Mapping[str, Sequence[tuple[str, float, bool]]], surface: str, path: Path) -> Path:
    mem = members[surface]
    k_sel = K_R_SETS[surface]["II"][0]
    panels = []
    for comp in (False, True):
        curves, refs = [], []
        for j, variant in enumerate(VARIANTS):
            b = batches[(surface, variant, DEFAULT_FORCE_SOURCE)]
            c = _controller(b)
            i = next(n for n, (cs, k, cp) in enumerate(mem) if cs == "II" and k == k_sel and cp == comp)
            ss = _steady_mask(b)
            cols = b.trace.columns  # type: ignore[union-attr]
            t = _time(b)[ss]
            err = cols["F_true"][ss, i] - c.F_d
            pred = _prediction(b, mem)[ss, i] - c.F_d
            color = plots.COLORS[j]
            curves.append(plots.Curve(f"{variant}", Trace({"t": t, "err": err}), {"color": color, "lw": 1.6}))
            refs.append(plots.Ref(f"{variant}, quasi-static", pred, t, {"color": "black", "ls": ":" if j else "--",
                                                                          "lw": 1.0}))
        panels.append(plots.Panel(f"{'after' if comp else 'before'} compensation (c = {int(comp)}), K_r = {k_sel:g} N/m",
                                  curves, refs))
    return plots.plot_column_panels(panels, path, column="err", ylabel="F_true - F_d (N)",
                                    title=f"Eq. 25 as printed vs consistent, steady state, {surface} surface, measured force")


# ---------------------------------------------------------------------------------------------
# numbers for REPRODUCTION.md

def _stiffness_rows(batches: Mapping[tuple[str, str, str], BatchResult],
                    members: Mapping[str, Sequence[tuple[str, float, bool]]]) -> list[dict[str, Any]]:
    """Each reported stiffness beside |K*_e| measured for its K_r and the D that Eq. 22 would need."""
    out = []

    def measured(surface: str, K_r: float) -> tuple[float, float, float, float]:
        b = batches[(surface, DEFAULT_VARIANT, DEFAULT_FORCE_SOURCE)]
        i = next(n for n, (_, k, cp) in enumerate(members[surface]) if math.isclose(k, K_r) and cp)
        cols = b.trace.columns  # type: ignore[union-attr]
        D = cols["X_e_told"][:, ] - cols["X_d"]
        return (float(b.metrics["stiffness_estimate"][i]),
                float(np.max(np.abs(cols["K_star"][:, i]))) - float(np.min(np.abs(cols["K_star"][:, i]))),
                float(np.mean(D)), float(np.max(np.abs(D - np.mean(D)))))

    for key, entry in PAPER_SECTION4.items():
        if "values" not in entry:
            continue
        F_d = entry["F_d"]
        surfaces = entry["surface"] if isinstance(entry["surface"], tuple) else (entry["surface"],) * 3
        if entry["K_r"] is None:  # not stated: pair with both K_r sets of the surface
            pairs = [(surfaces[n], case, K_R_SETS[surfaces[n]][case][n], v)
                     for case in ("I", "II") for n, v in enumerate(entry["values"])]
        else:
            cases = entry["case"] if isinstance(entry["case"], tuple) else (entry["case"],) * 3
            pairs = [(surfaces[n], cases[n], k, v) for n, (k, v) in enumerate(zip(entry["K_r"], entry["values"]))]
        for surface, case, K_r, v in pairs:
            K_nom = SECTION4_PARAMETERS["controller.K_e_nominal"]
            K_meas, K_span, D_mean, D_dev = measured(surface, K_r)
            d_si = D_required(v, K_nom, F_d, K_r)
            d_mm = D_required(v, K_nom, F_d, 1000.0 * K_r)
            out.append({"key": key, "source": entry["source"], "surface": surface, "case": case,
                        "paired": entry["K_r"] is not None, "K_r": K_r, "paper": v, "measured": K_meas,
                        "measured_span": K_span, "closed_form": float(stiffness_closed_form(K_nom, K_r, F_d)),
                        "closed_form_paper_axis": float(stiffness_closed_form(K_nom, K_r, F_d, axis_sign=-1.0)),
                        "Nmm_this_axis": float(stiffness_closed_form(K_nom, 1000.0 * K_r, F_d)),
                        "Nmm_paper_axis": float(stiffness_closed_form(K_nom, 1000.0 * K_r, F_d, axis_sign=-1.0)),
                        "D_reference": D_mean, "D_reference_dev": D_dev,
                        "D_SI": d_si, "D_Nmm": d_mm,
                        # Eq. 22 without its 1/K_r: measured (K_r x the run's |K*_e|) and closed form
                        "product": K_r * K_meas,
                        "product_closed_form": float(stiffness_times_K_r(K_nom, K_r, F_d)),
                        "K_r_for_product": float(K_r_for_product(v, K_nom))})
    return out


def _summary(batches: Mapping[tuple[str, str, str], BatchResult],
             members: Mapping[str, Sequence[tuple[str, float, bool]]], rows: Sequence[Mapping[str, Any]],
             gap_batch: BatchResult) -> dict[str, Any]:
    s: dict[str, Any] = {}
    for surface in SURFACES:
        b = batches[(surface, DEFAULT_VARIANT, DEFAULT_FORCE_SOURCE)]
        sc = b.base
        prof = Profile(surface, sc.surface.amplitude, sc.surface.wavelength)
        t = _time(b)
        ss = _steady_mask(b)
        _, v, _ = prof.along_path(t[ss], sc.surface.feed)
        s[(surface, "v_max")] = float(np.max(np.abs(v)))
        # X_t spread across K_r (same compensation): how little K_r changes the motion
        X_t = b.trace.columns["X_t"]  # type: ignore[union-attr]
        for comp in (False, True):
            ids = [i for i, m in enumerate(members[surface]) if m[2] == comp]
            spread = np.ptp(X_t[:, ids], axis=1)
            s[(surface, comp, "X_t_spread")] = float(np.max(spread[ss]))
            s[(surface, comp, "X_t_spread_all")] = float(np.max(spread))
    # the formula for the curved surface: B_r A 2 pi feed / lambda
    sc = batches[("curved", DEFAULT_VARIANT, DEFAULT_FORCE_SOURCE)].base
    s["curved_formula"] = sc.controller.B_r * sc.surface.amplitude * 2 * math.pi * sc.surface.feed / sc.surface.wavelength
    # start position: the paper's 0.15 m as a gap vs ours
    b5 = batches[("complex", DEFAULT_VARIANT, DEFAULT_FORCE_SOURCE)]
    diff = {k: float(np.max(np.abs(gap_batch.metrics[k] - b5.metrics[k]))) for k in ("force_error_rms", "force_error_max")}
    s["gap"] = {
        "first_contact": (float(np.max(b5.metrics["first_contact_time"])), float(np.max(gap_batch.metrics["first_contact_time"]))),
        "overshoot": (float(np.max(b5.metrics["force_overshoot"])), float(np.max(gap_batch.metrics["force_overshoot"]))),
        "settling": (float(np.nanmax(b5.metrics["settling_time"])), float(np.nanmax(gap_batch.metrics["settling_time"]))),
        "steady_diff": diff,
        "as_printed_origin_term": max(K_R_SETS["complex"]["II"]) * START_GAP_PAPER,
    }
    return s


# ---------------------------------------------------------------------------------------------
# REPRODUCTION.md

def _f(x: Any, nd: int = 3) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    return f"{x:.{nd}f}"


def _g(x: Any, nd: int = 4) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    return f"{x:.{nd}g}"


def _rng(vals: Sequence[float], fmt: Callable[[Any], str]) -> str:
    lo, hi = min(vals), max(vals)
    return fmt(lo) if fmt(lo) == fmt(hi) else f"{fmt(lo)} - {fmt(hi)}"


def _sel(rows: Sequence[Mapping[str, Any]], **kw: Any) -> list[Mapping[str, Any]]:
    return [r for r in rows if all(r[k] == v for k, v in kw.items())]


def _rel(path: Path, start: Path) -> str:
    try:
        return Path(os.path.relpath(path.resolve(), start.resolve())).as_posix()
    except ValueError:  # another drive
        return path.resolve().as_posix()


def _markdown(res: Section4Result, repro_path: Path) -> str:
    rows, s = res.rows, res.summary
    b0 = res.batches[("curved", DEFAULT_VARIANT, DEFAULT_FORCE_SOURCE)]
    sc = b0.base
    ctl, env = sc.controller, sc.environment
    out_rel = _rel(res.out_dir, repro_path.parent)
    K = ctl.K_e_nominal
    L: list[str] = []
    a = L.append
    a("## Sect. 4: simulation studies (curved and complex surfaces)")
    a("")
    a(f"Generated by `{COMMAND.format(out=out_rel, md=repro_path.name)}` (forcetrack {__version__}; in Python "
      "`forcetrack.experiments.section4.reproduce_section4`). Do not edit between the markers: the "
      "command rewrites this block. Every number below comes from the runs or from a closed form in "
      "`section4.py`, except the paper's own (`PAPER_SECTION4`, with sources).")
    a("")
    a(f"Outputs in `{out_rel}/`: the figures listed at the end, `metrics.csv` / `metrics.md` "
      f"({len(rows)} rows: surface x case x K_r x compensation x variant x force source).")
    a("")
    a("### Set-up")
    a("")
    a("| quantity | value | from |")
    a("|---|---|---|")
    a(f"| M_r, B_r | {ctl.M_r:g} N s^2/m, {ctl.B_r:g} N s/m | Sect. 4 |")
    a(f"| F_d | {ctl.F_d:g} N | Sect. 4 |")
    a(f"| K_e (true, spring of Eq. 15) = K_e_nominal (Eq. 22, X_d) | {env.K_e:g} N/m = {K:g} N/m | Sect. 4 |")
    a(f"| T_s | {sc.run.Ts * 1e3:g} ms | Sect. 4 / Sect. 5 (2 ms UDP) |")
    a(f"| surfaces | `curved`: A sin(2 pi s/lambda); `complex`: three sines (`plants.surfaces`), "
      f"A = {sc.surface.amplitude:g} m, lambda = {sc.surface.wavelength:g} m, feed {sc.surface.feed:g} m/s; "
      "the controller is told the real surface | not in the paper: the packaged example's |")
    a("| K_r sets | " + "; ".join(f"{surf} Case {case}: " + " / ".join(f"{k:g}" for k in ks) + " N/m"
                            for surf, sets in K_R_SETS.items() for case, ks in sets.items()) + " | Sects. 4.1, 4.2 |")
    a(f"| run | {sc.run.duration:g} s ({sc.n_steps} periods) per run, steady-state window t >= "
      f"{sc.steady_state_start:g} s; ideal servo, no delay, no noise, sensor resolution "
      f"{sc.sensor.resolution:g} N | Sect. 3.1 'X_a = X_t'; Sect. 4 'without external disturbance' |")
    a(f"| start | tool at rest {s['start_gap'] * 1e3:g} mm above the real surface (`START_GAP`), both surfaces | see below |")
    a("")
    a("### Conventions and interpretations")
    a("")
    a("- Axis: x along the surface normal, positive into the part (the paper's points out of it). The "
      "force error that drives the admittance is F_d - F.")
    a("- Variants of Eq. 25: `consistent` (the default; B_r Xdot_d carried once, by dF', and "
      "-K_r (X_t - X_d) as in Eq. 14) and `as-printed` (Eq. 25 exactly: -B_r (Xdot_t(t-1) - 2 Xdot_d(t)) "
      "and -K_r X_d(t)). Both were run; the figures show `consistent`.")
    a("- Compensation: c = 0 is the paper's 'before compensation' (dF' = F_d - F), c = 1 'after' "
      "(dF' = F_d - F + B_r Xdot_d, Eqs. 23-24).")
    a("- Force in Eq. 24: `measured` (the sensor reading; the figures and the headline numbers) and "
      "`model` (|K*_e| (X_t - X_e), the spring of Eq. 15 with the identified stiffness); both are in the table.")
    a("- Online stiffness: |K*_e| of Eq. 22, evaluated every period from the reference "
      "(X_e told, X_d = X_e + F_d/K_e_nominal); the paper reports it 'as an absolute value'.")
    a("- Metrics are on the true contact force, over the steady-state window "
      "(`analysis.metrics`).")
    g = s["gap"]
    a(f"- Start position: the paper's 'X_t = {START_GAP_PAPER:g} m' (Sect. 4.2) is a coordinate in a frame "
      "whose origin it does not give (Sect. 4.1 has 'X_r = X_a = 0'), so it cannot be placed relative to "
      f"the surface. We start {s['start_gap'] * 1e3:g} mm above the surface. Taken as a {START_GAP_PAPER:g} m "
      f"gap instead (complex surface, all 12 runs), first contact moves from {_f(g['first_contact'][0])} s to "
      f"{_f(g['first_contact'][1])} s and the worst first-contact overshoot from {_f(g['overshoot'][0], 1)} N to "
      f"{_f(g['overshoot'][1], 1)} N; the steady-state rms and max errors change by at most "
      f"{_g(max(g['steady_diff'].values()), 2)} N. Only the as-printed variant depends on where the origin "
      f"is (its -K_r X_d): an origin {START_GAP_PAPER:g} m away would add up to K_r x {START_GAP_PAPER:g} m = "
      f"{_f(g['as_printed_origin_term'])} N (K_r = {max(K_R_SETS['complex']['II']):g} N/m) to its steady error.")
    a("")

    # --- paper vs us
    a("### The paper's Sect. 4 numbers beside this implementation")
    a("")
    a("| reported quantity | source | paper | this implementation | why they differ |")
    a("|---|---|---|---|---|")
    for r in res.stiffness:
        label = f"{r['surface']} Case {r['case']}, K_r = {r['K_r']:g} N/m: abs(K*_e)"
        if not r["paired"]:
            label += " (K_r set not stated; paired by order)"
        src = r["source"].split(" (")[0].split(";")[0]
        dev = r["measured"] / r["paper"] - 1.0
        why = (f"Eq. 22 with D = X_e - X_d = -F_d/K_e_nominal gives K_e^2/(K_e + K_r) = {r['closed_form']:.2f} N/m "
               f"whatever K_r: K_r D = {r['K_r'] * r['D_reference']:.4g} N against F_d = {ctl.F_d:g} N")
        if abs(dev) < STIFFNESS_AGREES:
            why = (f"agrees ({100 * dev:+.2f} %): the reported value is K_e_nominal itself, which Eq. 22 "
                   "returns for any K_r here")
        a(f"| {label} | {src} | {r['paper']:g} N/m | {r['measured']:.2f} N/m ({100 * dev:+.1f} %) | {why} |")
    fa = PAPER_SECTION4["force_after_compensation"]
    for surface in SURFACES:
        rr = _sel(rows, surface=surface, compensation="after", variant=DEFAULT_VARIANT, force_source=DEFAULT_FORCE_SOURCE)
        a(f"| {surface}: contact force after compensation | {fa['source'].split(' (')[0]} | 'around {fa['value']:g} N' | "
          f"steady mean {_rng([x['steady_force_mean'] for x in rr], lambda v: _f(v, 4))} N, "
          f"max abs(F - F_d) {_rng([x['force_error_max'] for x in rr], lambda v: _f(v, 4))} N (all six K_r) | "
          f"agrees; the residual is the sensor's {sc.sensor.resolution:g} N resolution and the neglected "
          "M_r (Xddot_t - Xddot_d) |")
    a("")
    a(f"The stiffness does not depend on K_r because D does not depend on anything: X_d = X_e + F_d/K_e_nominal "
      f"makes D = -F_d/K_e_nominal = {res.stiffness[0]['D_reference']:.6g} m in every period (measured spread "
      f"{max(r['D_reference_dev'] for r in res.stiffness):.2g} m), so Eq. 22, K*_e = K_e F_d/(K_r D - F_d), "
      f"is K_e F_d/(-K_r F_d/K_e - F_d) = -K_e^2/(K_e + K_r) for any force, any surface, any time "
      f"(the identification returns its own assumption). K_r D is at most "
      f"{max(abs(r['K_r'] * r['D_reference']) for r in res.stiffness):.4g} N here, so |K*_e| stays within "
      f"{100 * max(1 - r['closed_form'] / K for r in res.stiffness):.3f} % of K_e_nominal = {K:g} N/m; "
      "measured |K*_e| equals the closed form to "
      f"{max(abs(x['stiffness_estimate'] / x['stiffness_expected'] - 1) for x in rows):.1e} (relative, all "
      f"{len(rows)} runs) and is constant in time (largest change over a run "
      f"{max(r['measured_span'] for r in res.stiffness):.1e} N/m). On the paper's own axis (D = +F_d/K_e) "
      f"it would be K_e^2/(K_e - K_r), e.g. {res.stiffness[0]['closed_form_paper_axis']:.2f} N/m for "
      f"K_r = {res.stiffness[0]['K_r']:g} N/m: the same conclusion.")
    a("")
    a("What D Eq. 22 would need to give each reported value, |K_r D - F_d| = K_e F_d / |K*_e| "
      "(`D_required`; two roots: the first keeps K*_e < 0 like the reference, the second lies beyond "
      "the singularity K_r D = F_d). 'SI': K_r in N/m as printed; 'N/mm': K_r read as N/mm (x 1000), "
      f"D in m. The reference gives D = {res.stiffness[0]['D_reference']:.4g} m; the last two columns are "
      "what Eq. 22 returns with K_r in N/mm and that D, on this axis (D = -F_d/K_e) and on the paper's "
      "(D = +F_d/K_e).")
    a("")
    a("| surface, case | K_r as printed (N/m) | reported abs(K*_e) (N/m) | D needed, SI (m) | D needed, K_r in N/mm (m) "
      "| abs(K*_e), K_r in N/mm, D = -F_d/K_e (N/m) | same, D = +F_d/K_e (N/m) |")
    a("|---|---|---|---|---|---|---|")
    for r in res.stiffness:
        tag = "" if r["paired"] else " (pairing assumed)"
        a(f"| {r['surface']} {r['case']}{tag} | {r['K_r']:g} | {r['paper']:g} | {r['D_SI'][0]:.5g} or "
          f"{r['D_SI'][1]:.5g} | {r['D_Nmm'][0]:.4g} or {r['D_Nmm'][1]:.4g} | {r['Nmm_this_axis']:.0f} | "
          f"{r['Nmm_paper_axis']:.0f} |")
    same = [r for r in res.stiffness if abs(r["paper"] / K - 1.0) < STIFFNESS_AGREES]

    def smallest(r: Mapping[str, Any], key: str) -> float:
        return min(abs(x) for x in r[key])

    a("")
    if same:
        listed = ", ".join(f"{r['paper']:g} N/m at K_r = {r['K_r']:g} N/m" for r in same)
        a(f"A reported value equal to K_e_nominal ({listed}) needs D = 0 in any units; the reference's D "
          "differs from 0 by F_d/K_e_nominal only, which is why that one agrees. The smallest offset "
          "|D| needed by the others:")
    else:
        a("The smallest offset |D| that would give each reported value:")
    a("")
    groups: dict[tuple[str, str, bool], list[Mapping[str, Any]]] = {}
    for r in res.stiffness:
        if abs(r["paper"] / K - 1.0) >= STIFFNESS_AGREES:
            groups.setdefault((r["surface"], r["case"], r["paired"]), []).append(r)
    for (surface, case, paired), rr in groups.items():
        si = [smallest(r, "D_SI") for r in rr]
        mm = [smallest(r, "D_Nmm") for r in rr]
        values = ", ".join(format(r["paper"], "g") for r in rr)
        a(f"- {surface} Case {case}{'' if paired else ' (pairing assumed)'}, reported {values} N/m: "
          f"SI {_rng(si, lambda v: _g(v, 4))} m; K_r in N/mm {_rng([x * 1e3 for x in mm], lambda v: _g(v, 4))} mm.")
    near = []
    for r in res.stiffness:
        for name, v in (("SI, this axis", r["measured"]), ("SI, paper's axis", r["closed_form_paper_axis"]),
                        ("N/mm, this axis", r["Nmm_this_axis"]), ("N/mm, paper's axis", r["Nmm_paper_axis"])):
            if abs(v / r["paper"] - 1.0) < STIFFNESS_NEAR:
                near.append(f"{r['paper']:g} N/m at K_r = {r['K_r']:g} ({r['surface']} {r['case']}; {name}: "
                            f"{v:.0f} N/m)")
    a("")
    a(f"The surface's amplitude is {sc.surface.amplitude * 1e3:g} mm and the reference's offset "
      f"{abs(res.stiffness[0]['D_reference']) * 1e3:g} mm. Readings that land within "
      f"{100 * STIFFNESS_NEAR:g} % of a reported value: " + ("; ".join(near) if near else "none") + ". "
      "No single reading reproduces a whole reported set: in each set the reported values rise "
      "with K_r, while Eq. 22 with this reference changes by at most "
      f"{100 * max(abs(r['closed_form'] / K - 1) for r in res.stiffness):.3f} % in SI.")
    a("")
    _product_section(a, res, K)

    # --- force errors
    a("### Force error before and after compensation (consistent variant, measured force)")
    a("")
    a("Expected before compensation (`quasi_static_force`): F - F_d = -K_e B_r Xdot_d/(K_e + K_r), about -B_r times "
      f"the surface's normal velocity; its amplitude on the curved surface is B_r A 2 pi feed/lambda = "
      f"{s['curved_formula']:.4f} N; on the complex surface B_r max abs(Xdot_e) over the window = "
      f"{ctl.B_r * s[('complex', 'v_max')]:.4f} N. After compensation: 0.")
    a("")
    a("| surface | case | compensation | rms (N) | max (N) | expected max (N) | residual max (N) | beta = d(F - F_d)/d(B_r Xdot_d) | overshoot (N) | settling (s) |")
    a("|---|---|---|---|---|---|---|---|---|---|")
    for surface in SURFACES:
        for case in ("I", "II"):
            for comp in ("before", "after"):
                rr = _sel(rows, surface=surface, case=case, compensation=comp, variant=DEFAULT_VARIANT,
                          force_source=DEFAULT_FORCE_SOURCE)
                a(f"| {surface} | {case} | {comp} | {_rng([x['force_error_rms'] for x in rr], lambda v: _f(v, 4))} | "
                  f"{_rng([x['force_error_max'] for x in rr], lambda v: _f(v, 4))} | "
                  f"{_rng([x['steady_error_expected_max'] for x in rr], lambda v: _f(v, 4))} | "
                  f"{_rng([x['steady_residual_max'] for x in rr], lambda v: _f(v, 4))} | "
                  f"{_rng([x['velocity_coefficient'] for x in rr], lambda v: _f(v, 3))} | "
                  f"{_rng([x['force_overshoot'] for x in rr], lambda v: _f(v, 1))} | "
                  f"{_rng([x['settling_time'] for x in rr], lambda v: _f(v, 3))} |")
    a("")
    a("Ranges are over the three K_r of the case. K_r hardly matters (K_r << K_e): in the steady state "
      "the commands X_t of all six K_r of a surface differ by at most " + ", ".join(
          f"{s[(surf, comp, 'X_t_spread')] * 1e6:.3g} um ({surf}, {'after' if comp else 'before'})"
          for surf in SURFACES for comp in (False, True)) + " (over the whole run, first contact included, "
      f"{max(s[(surf, comp, 'X_t_spread_all')] for surf in SURFACES for comp in (False, True)) * 1e6:.3g} um). "
      "The first-contact overshoot comes from the "
      "free approach at up to F_d/B_r = " f"{ctl.F_d / ctl.B_r:g} m/s onto a {env.K_e:g} N/m spring.")
    a("")

    # --- variants
    a("### Eq. 25 as printed vs the consistent reading (measured force)")
    a("")
    a("Expected (`quasi_static_force`): as printed, -B_r (Xdot_t - 2 Xdot_d) = +B_r Xdot_d in steady "
      "tracking, which with c B_r Xdot_d of Eq. 24 leaves F - F_d = (1 + c) B_r Xdot_d - K_r X_d: beta = 1 "
      "before and 2 after compensation, so the 'compensation' doubles the error. Consistent: beta = c - 1 "
      "(-1 before, 0 after). The difference as-printed - consistent is 2 B_r Xdot_d - K_r X_d for both c.")
    a("")
    a("| surface | compensation | max abs error, consistent (N) | max abs error, as-printed (N) | beta consistent: measured (expected) | beta as-printed: measured (expected) | residual max, as-printed (N) |")
    a("|---|---|---|---|---|---|---|")
    for surface in SURFACES:
        for comp in ("before", "after"):
            rc = _sel(rows, surface=surface, compensation=comp, variant="consistent", force_source="measured")
            rp = _sel(rows, surface=surface, compensation=comp, variant="as-printed", force_source="measured")
            a(f"| {surface} | {comp} | {_rng([x['force_error_max'] for x in rc], lambda v: _f(v, 4))} | "
              f"{_rng([x['force_error_max'] for x in rp], lambda v: _f(v, 4))} | "
              f"{_rng([x['velocity_coefficient'] for x in rc], lambda v: _f(v, 3))} "
              f"({_rng([x['velocity_coefficient_expected'] for x in rc], lambda v: _f(v, 3))}) | "
              f"{_rng([x['velocity_coefficient'] for x in rp], lambda v: _f(v, 3))} "
              f"({_rng([x['velocity_coefficient_expected'] for x in rp], lambda v: _f(v, 3))}) | "
              f"{_rng([x['steady_residual_max'] for x in rp], lambda v: _f(v, 4))} |")
    rb = _sel(rows, surface="curved", compensation="before", variant="as-printed", force_source="measured")
    ra = _sel(rows, surface="curved", compensation="after", variant="as-printed", force_source="measured")
    ratio = [x["force_error_rms"] / y["force_error_rms"] for x, y in zip(ra, rb)]
    a("")
    a(f"Measured on the curved surface, as printed, rms error after / before compensation = "
      f"{_rng(ratio, lambda v: _f(v, 3))} (expected (1 + 1)/(1 + 0) = 2; counting B_r Xdot_d three times, "
      "(1 + 2c), would give 3).")
    a("")

    # --- model force
    a("### Model force (Eq. 24 with K*_e (X_e - X_t)) vs measured")
    a("")
    a("| surface | variant | compensation | rms, measured (N) | rms, model (N) | expected max, model (N) |")
    a("|---|---|---|---|---|---|")
    for surface in SURFACES:
        for variant in VARIANTS:
            for comp in ("before", "after"):
                rm = _sel(rows, surface=surface, compensation=comp, variant=variant, force_source="measured")
                ro = _sel(rows, surface=surface, compensation=comp, variant=variant, force_source="model")
                a(f"| {surface} | {variant} | {comp} | {_rng([x['force_error_rms'] for x in rm], lambda v: _f(v, 4))} | "
                  f"{_rng([x['force_error_rms'] for x in ro], lambda v: _f(v, 4))} | "
                  f"{_rng([x['steady_error_expected_max'] for x in ro], lambda v: _f(v, 4))} |")
    a("")
    a("With the model force the loop holds |K*_e| (X_t - X_e) at F_d, so the true force is "
      "K_e/|K*_e| = 1 + K_r/K_e_nominal times larger: a steady bias of F_d K_r/K_e_nominal "
      f"(up to {ctl.F_d * max(max(v) for sets in K_R_SETS.values() for v in sets.values()) / K:.4f} N here).")
    a("")

    # --- figures
    a("### Figures")
    a("")
    a("| paper | file | shows |")
    a("|---|---|---|")
    shows = {"positions": "X_e, X_d and X_t of each K_r (top, mm); X_a - X_d = (F - F_d)/K_e in the steady state (bottom, um), after (solid) and before (dashed) compensation",
             "force_before": "true contact force without compensation (top); F - F_d in the steady state with the expectation (bottom)",
             "compensation": "dF' = F_d - F + B_r Xdot_d with compensation, beside B_r Xdot_d",
             "force_after": "true contact force with compensation; steady F - F_d",
             "stiffness": "abs(K*_e) of each K_r against time, the paper's values dotted",
             "variants": "steady F - F_d, as printed vs consistent, before and after compensation, with the expectations"}
    for j, surface in enumerate(SURFACES):
        for kind, fname in FIGURES[surface].items():
            paper = f"Fig. {PAPER_FIGURES[kind][j]}" if kind in PAPER_FIGURES else "(extra)"
            a(f"| {paper} | `{out_rel}/{fname}` | {shows[kind]} |")
    return "\n".join(L)


def _product_section(a: Callable[[str], None], res: Section4Result, K: float) -> None:
    """Figs. 9 and 14: the reported sets beside K_e_nominal |Khat_e| (Eq. 22 without its 1/K_r)."""
    st = res.stiffness
    a("### Figs. 9 and 14: the reported sets beside Eq. 22 without its 1/K_r")
    a("")
    a("So the reported stiffnesses cannot come out of Eq. 22, in SI or with K_r in N/mm. The curved surface's "
      "two sets (Fig. 9) do come out of Eq. 22 *without its 1/K_r*: K_r |K*_e| = K_e_nominal |Khat_e| "
      f"(Eq. 21 times K_e_nominal) = K_e^2 K_r/(K_e + K_r), about K_e_nominal K_r = {K:g} K_r "
      "(`stiffness_times_K_r`). Its unit is N^2/m^2: it is not a stiffness. 'measured' is K_r times the "
      "runs' |K*_e|; the closed form (`K_e_nominal * abs(oiac.K_hat)`) agrees with it to "
      f"{max(abs(r['product'] / r['product_closed_form'] - 1) for r in st):.1e} (relative). 'K_r it needs': the "
      "K_r for which the product equals the reported value.")
    a("")
    a("| surface, K_r set | K_r (N/m) | reported (N/m) | K_e_nominal abs(Khat_e), measured (N^2/m^2) | "
      "deviation | K_r it needs (N/m) |")
    a("|---|---|---|---|---|---|")
    for r in st:
        tag = f"{r['surface']} {r['case']}" + ("" if r["paired"] else " (pairing assumed)")
        if r["key"] == "stiffness_abstract":
            tag += " (Abstract)"
        a(f"| {tag} | {r['K_r']:g} | {r['paper']:g} | {r['product']:.2f} | "
          f"{100 * (r['product'] / r['paper'] - 1):+.3f} % | {r['K_r_for_product']:.3g} |")
    a("")
    groups: dict[tuple[str, str, str], list[Mapping[str, Any]]] = {}
    for r in st:
        groups.setdefault((r["key"], r["surface"], r["case"]), []).append(r)
    verdicts = []
    for (key, surface, case), rr in groups.items():
        dev = [r["product"] / r["paper"] - 1 for r in rr]
        worst = max(abs(d) for d in dev)
        values = " / ".join(f"{r['paper']:g}" for r in rr)
        ks = " / ".join(f"{r['K_r']:g}" for r in rr)
        if key == "stiffness_abstract":
            label = f"the Abstract's {values} N/m at K_r = {ks} N/m"
        elif rr[0]["paired"]:
            label = f"{surface} Case {case} ({values} N/m at K_r = {ks} N/m)"
        else:
            label = (f"{surface}, the reported {values} N/m with the Case {case} K_r ({ks} N/m; "
                     "the paper does not say which set)")
        if worst <= PRODUCT_FITS:
            verdicts.append(f"{label}: fits, within {100 * worst:.3f} %")
        else:
            verdicts.append(f"{label}: does not fit, " + " / ".join(f"{100 * d:+.1f}" for d in dev)
                            + " % (it would need K_r = " + " / ".join(f"{r['K_r_for_product']:.3g}" for r in rr)
                            + " N/m)")
    a("Within " f"{100 * PRODUCT_FITS:g} % of every value of a set counts as a fit. " + "; ".join(verdicts) + ".")
    a("")
