"""The paper's Sect. 5 (polishing experiments on a UR robot, Figs. 17-22, Table 1, Eqs. 39-41)
reproduced on the simulated UR5e: force bands, Figs. 19 / 22, removal, roughness, Table 1 and the
``section5`` block of REPRODUCTION.md.

Set-up: the packaged examples ``forcetrack/data/scenarios/paper-ur5e-curved.toml`` (aluminium cylinder
section R = 0.3 m, MuJoCo soft contact, K_e 8500 N/m, 5000 rpm) and ``paper-ur5e-complex.toml``
(nickel freeform, contact force computed from the surface, K_e 9000 N/m, 7000 rpm): F_d = 10 N,
M_r = 1, B_r = 40, K_r = 0.6 / 1 / 1.6 N/m (Sect. 5.1), T_s = 2 ms, an FT300-like sensor (0.1 N
noise, 0.2 N bias zeroed before contact, 2.5 % gain error bound, 0.002 N resolution), the orbital
tool's vibration 0.4 N at rpm/60 and 0.1 N at 2 rpm/60, the centre-line path at 25 mm/s.

On the freeform part the paper's B_r = 40 N s/m is unstable here (a limit cycle with contact loss),
so the freeform part is also run at the smallest of :data:`B_R_STABLE_CANDIDATES` that keeps
contact with all three K_r (:func:`run_is_stable`), and the removal and roughness of the freeform
part are computed from that run. The 1-D loop analysis (``analysis.stability.loop_analysis``) is
run beside it as a cross-check (:data:`STABILITY_CHECK`), and the arm's servo is measured with a
1 mm step of the normal command in free air (:func:`servo_step_response`).

Polishing (``analysis.polishing``): Preston removal under a Winkler pad along the executed path
(pad-centre positions ``tcp_pos`` in the part frame, true contact force, dt = T_s); the local radius
is the cylinder's R on the curved part and, on the freeform part, 1 / (mean curvature) where the
surface is convex and flat (inf) where it is not (:func:`local_radius`). Roughness: synthetic
initial profiles spanning the paper's ranges (``initial_profile_for``) along 15 mm of each centre
line at the part's centre, the removal depth along that line from the run, and the saturation model
``roughness_after``. What is predicted: the removal depth and its uniformity. What is assumed: K_p,
k_w, the orbit, h_c and Ra_inf (Ra_inf of P-60 is set so that the saturated profile spans the
paper's "after" ranges: those ranges come back by construction, not as a prediction).

Every number of the block comes from the runs or from a formula here; the paper's own numbers are in
:data:`PAPER_SECTION5` (with sources), ``polishing.PAPER_ROUGHNESS`` and
``uncertainty.PAPER_TABLE1``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .. import __version__, default_scenario
from ..analysis import polishing as pol
from ..analysis import uncertainty as unc
from ..analysis.servo import ServoStep, servo_step_response
from ..arm_run import PHASES, simulate_arm
from ..paths import plan, trapezoid_duration
from ..runtime.build import MATERIAL, make_part
from ..safety import STUDY_LIMITS
from ..scenario import Scenario
from . import reproduction_file, update_marked_block

__all__ = ["reproduce_section5", "Section5Result", "PAPER_SECTION5", "PARTS", "K_R_SET", "B_R_PAPER",
           "B_R_STABLE_CANDIDATES", "section5_scenario", "servo_step_response", "ServoStep",
           "force_band", "run_is_stable", "local_radius", "executed_removal", "line_removal",
           "centerline_uniformity", "roughness_rows", "stability_check", "STABILITY_CHECK",
           "QUICK_OVERRIDES", "FIGURES"]

BLOCK = "section5"
COMMAND = "forcetrack reproduce section5 --out {out} --reproduction {md}"

#: The paper's own Sect. 5 numbers (typed in from the paper; everything else is computed).
PAPER_SECTION5: dict[str, dict[str, Any]] = {
    "F_d": {"value": 10.0, "unit": "N", "source": "Sect. 5.1 ('A desired contact force is F_d = 10 N')"},
    "gains": {"M_r": 1.0, "B_r": 40.0, "K_r": (0.6, 1.0, 1.6), "unit": "N s^2/m, N s/m, N/m",
              "source": "Sect. 5.1 ('B_r = 40 N s/m, M_r = 1 N s^2/m, and K_r was 0.6, 1, and 1.6 N/m'); "
                        "Sect. 5.2 ('the same ... admittance parameters')"},
    "rpm": {"curved": 5000.0, "complex": 7000.0, "unit": "rev/min",
            "source": "Sect. 5.1 ('5000 rpm', aluminium); Sect. 5.2 ('7000 rpm', nickel)"},
    "Ts": {"value": 0.002, "unit": "s", "source": "Sect. 5 ('UDP with a sampling time of 2 ms')"},
    "sensor": {"accuracy_pct_FS": 2.5, "resolution": 0.002, "unit": "%, N",
               "source": "Sect. 5 ('force sensor with an accuracy of 2.5% FS and resolution of 0.002 N')"},
    "force_band": {"curved": 1.25, "complex": 1.3, "unit": "N",
                   "source": "Abstract ('did not exceed ± 1.25 and ± 1.3 N out of 10 N for both cases'); "
                             "Table 2 rows 5.1 / 5.2; Sect. 5.2 ('fluctuations reaching ± 1.25 N'); "
                             "Sect. 7 ('within an error of ± 1.25 ... for both surfaces')"},
    "stiffness": {"curved": 8500.0, "complex": 9000.0, "nominal": 5000.0, "unit": "N/m",
                  "source": "Table 2 (NES 5000, OES 8500 / 9000 N/m); abstract"},
    "tool_error": {"curved": 1.25, "complex": 1.3, "unit": "(as printed, no unit)",
                   "source": "Sect. 5.3 below Eq. 41 (E_tool(air-pressure) 'calculated as ± 1.25 and ± 1.3')"},
}

PARTS = ("curved", "complex")
SCENARIO_FILES = {"curved": "paper-ur5e-curved.toml", "complex": "paper-ur5e-complex.toml"}
K_R_SET = PAPER_SECTION5["gains"]["K_r"]
B_R_PAPER = PAPER_SECTION5["gains"]["B_r"]
#: Larger damping tried on the freeform part (N s/m); the smallest that is stable is used.
B_R_STABLE_CANDIDATES = (80.0, 120.0)
#: A run "keeps contact" when the true force never leaves this band around F_d over the track
#: phase (N) and the contact is never lost (a loose physical bound, not the paper's band).
STABLE_FORCE_BOUND = 5.0
#: ``quick=True``: one straight line and a few seconds of simulated time (tests).
QUICK_OVERRIDES: dict[str, Any] = {"path.kind": "horizontal", "run.duration": 5.0}
#: Roughness lines: 15 mm (the default of ``initial_profile_for``) centred on the part's centre.
PROFILE_LENGTH, PROFILE_DX = 15e-3, 5e-6
#: Removal map grid spacing (m).
GRID_DX = 0.5e-3
#: The "after" profile at saturation: repetitions of the executed path until the mean depth along
#: the line is SATURATION_DEPTHS x h_c (exp(-5) = 0.7 % of the initial excess roughness left).
SATURATION_DEPTHS = 5.0

#: The 1-D stability analysis cross-check: the scenario and overrides of the brief's command
#: ``forcetrack stability examples/paper-curved-case2.toml --set ...``.
STABILITY_CHECK = {
    "scenario": "paper-curved-case2.toml",
    "overrides": {"surface.profile": "flat", "surface.reference_profile": "flat", "robot.servo_lag": 0.012,
                  "robot.delay_steps": 1, "environment.K_e": 9000.0, "controller.F_d": 10.0},
    "B_r": (40.0, 80.0, 120.0),
}

FIGURES = {
    "fig19": "fig19_position_force_curved.png",
    "fig22": "fig22_position_force_complex.png",
    "servo": "extra_servo_step.png",
    "removal_curved": "removal_map_curved.png",
    "removal_complex": "removal_map_complex.png",
    "removal_complex_Br40": "extra_removal_map_complex_Br40.png",
}
PROFILE_FIGURES = {("curved", "horizontal"): "fig17_18_profiles_curved_horizontal.png",
                   ("curved", "vertical"): "fig17_18_profiles_curved_vertical.png",
                   ("complex", "horizontal"): "fig20_21_profiles_complex_horizontal.png",
                   ("complex", "vertical"): "fig20_21_profiles_complex_vertical.png"}

TRACK = PHASES.index("track")


# ---------------------------------------------------------------------------------------------
# scenarios and runs

#: Sect. 5 runs the paper's gains as printed. The check before moving refuses B_r = 40 N s/m on this
#: arm (docs/safety.md), and the supervisor would stop the freeform part's oscillation at 2.5 F_d;
#: the study allows the loop and opens the force limit (10 F_d), the contact-loss time and the command
#: bounds (their clamps would change the oscillation), so that
#: what the paper's gains do here shows in its figures instead of a stop.
PAPER_GAINS_SAFETY = {**STUDY_LIMITS, "safety.allow_unstable": True, "safety.force_max": 100.0,
                      "robot.servo_model": "pd"}


#: the damping of the default arm scenarios (stable by the check on both parts, through UR's servoJ)
DEFAULT_B_R = 400.0


def check_limits(part: str, default: bool = False) -> float:
    """The smallest stable B_r (N s/m) the check before moving finds for ``part``'s arm and contact,
    its servo measured by a step test: of the Sect. 5 runs (the joint PD, the paper's gains
    otherwise), or, ``default``, of the default scenario (UR's servoJ model)."""
    from ..safety.check import measured_stability

    sc = default_scenario(SCENARIO_FILES[part]) if default else section5_scenario(part, K_R_SET[0])
    return float(measured_stability(sc)["B_r_min"])


def section5_scenario(part: str, K_r: float, B_r: float = B_R_PAPER, *, quick: bool = False,
                      duration: float | None = None) -> Scenario:
    """The Sect. 5 scenario of ``part`` (``"curved"`` / ``"complex"``) from the packaged example,
    with K_r (N/m) and B_r (N s/m); ``quick``: :data:`QUICK_OVERRIDES`; ``duration`` (s) caps the run."""
    if part not in SCENARIO_FILES:
        raise ValueError(f"part {part!r}: allowed {PARTS}")
    ov: dict[str, Any] = {"controller.K_r": float(K_r), "controller.B_r": float(B_r),
                          "name": f"section5-{part}-Kr{K_r:g}-Br{B_r:g}", **PAPER_GAINS_SAFETY}
    if quick:
        ov.update(QUICK_OVERRIDES)
    if duration is not None:
        ov["run.duration"] = float(duration)
    return default_scenario(SCENARIO_FILES[part]).with_overrides(ov)


def force_band(trace: Any, F_d: float) -> dict[str, float]:
    """Force error over the track phase (N): max |F - F_d| and its 99th percentile, rms, of the true
    contact force (``true_*``) and of the sensor reading after zeroing (``sensor_*``); the fraction
    of track samples without contact (``contact_loss``) and the number of samples (``n``)."""
    c = trace.columns
    tr = c["phase"] == TRACK
    out: dict[str, float] = {"n": int(tr.sum())}
    for key, col in (("true", "F_true"), ("sensor", "F")):
        e = np.abs(c[col][tr] - F_d)
        out[f"{key}_max"] = float(e.max()) if e.size else math.nan
        out[f"{key}_p99"] = float(np.percentile(e, 99)) if e.size else math.nan
        out[f"{key}_rms"] = float(np.sqrt(np.mean(e * e))) if e.size else math.nan
    out["contact_loss"] = float(np.mean(c["F_true"][tr] <= 0.0)) if tr.any() else math.nan
    return out


def run_is_stable(band: Mapping[str, float], bound: float = STABLE_FORCE_BOUND) -> bool:
    """Contact kept over the track phase and max |F_true - F_d| < ``bound`` (N)."""
    return bool(band["contact_loss"] == 0.0 and band["true_max"] < bound)


# ---------------------------------------------------------------------------------------------
# the servo

# ---------------------------------------------------------------------------------------------
# polishing

def local_radius(part: Any, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Surface radius (m) for the Winkler pad at part-frame points: the cylinder's R on the curved
    part; elsewhere 1 / (mean curvature (1/R_x + 1/R_y) / 2) where that is convex, inf (flat) where
    it is concave or flat (the Winkler law here is for convex surfaces; a concave patch presses the
    pad flat, fully in contact, to first order)."""
    if part.kind == "curved":
        return np.full(np.shape(x), float(part.radius))
    if part.kind == "flat":
        return np.full(np.shape(x), math.inf)
    out = np.empty(np.shape(x))
    for i, (xi, yi) in enumerate(zip(np.ravel(x), np.ravel(y))):
        k = 0.0
        for d in ("x", "y"):
            r = part.curvature_radius(float(xi), float(yi), d)
            k += 0.0 if math.isinf(r) else 1.0 / r
        k *= 0.5
        out.flat[i] = 1.0 / k if k > 1e-9 else math.inf
    return out


def _material_params(sc: Scenario) -> tuple[str, pol.PolishingParams]:
    material = MATERIAL[sc.workpiece.kind] if sc.workpiece.material == "auto" else sc.workpiece.material
    return material, pol.DEFAULT_PARAMS.for_material(material)


def executed_removal(run: Any, grid_dx: float = GRID_DX) -> dict[str, Any]:
    """Preston removal map of one run (m), over the part plus one pad radius, and its mass balance.

    Returns ``h`` (ny, nx) m, ``gx``, ``gy`` (m, part frame, 0 on both axes), ``xy`` (n, 2) the pad
    centres, ``F`` (n,) N, ``R`` (n,) m, ``rpm``, ``material``, ``params``, ``volume_map`` (m^3,
    sum h dx dy), ``volume_expected`` (m^3, K_p v sum max(F, 0) dt: Q = K_p F v), ``balance``
    (map / expected - 1)."""
    sc = run.scenario
    part = make_part(sc)
    c = run.trace.columns
    loc = np.array([part.to_local(p) for p in c["tcp_pos"]])
    xy = loc[:, :2]
    F = np.asarray(c["F_true"], float)
    touching = F > 0
    R = np.full(F.shape, math.inf)
    R[touching] = local_radius(part, xy[touching, 0], xy[touching, 1])
    material, params = _material_params(sc)
    b = params.pad_radius
    nx = int(math.ceil((0.5 * part.length + b) / grid_dx))
    ny = int(math.ceil((0.5 * part.width + b) / grid_dx))
    gx, gy = np.arange(-nx, nx + 1) * grid_dx, np.arange(-ny, ny + 1) * grid_dx
    rpm, dt = sc.tool.rpm, sc.run.Ts
    h = pol.removal_map(xy, F, dt, rpm, R, params, gx, gy)
    vol = float(h.sum() * grid_dx * grid_dx)
    expected = float(params.K_p * pol.pad_speed(rpm, params.d_orbit) * np.sum(np.maximum(F, 0.0)) * dt)
    return {"h": h, "gx": gx, "gy": gy, "xy": xy, "F": F, "R": R, "rpm": rpm, "dt": dt, "material": material,
            "params": params, "volume_map": vol, "volume_expected": expected,
            "balance": vol / expected - 1.0 if expected > 0 else math.nan}


def line_removal(rem: Mapping[str, Any], line: str, s: np.ndarray) -> np.ndarray:
    """Removal depth (m) at positions ``s`` (m) along a centre line through the part's centre
    (``horizontal``: along x at y = 0; ``vertical``: along y at x = 0), computed exactly at those
    points with ``removal_map`` (one grid row / column)."""
    s = np.asarray(s, float)
    sc_dt = rem["dt"]
    if line == "horizontal":
        return pol.removal_map(rem["xy"], rem["F"], sc_dt, rem["rpm"], rem["R"], rem["params"], s,
                               np.array([0.0]))[0]
    if line == "vertical":
        return pol.removal_map(rem["xy"], rem["F"], sc_dt, rem["rpm"], rem["R"], rem["params"],
                               np.array([0.0]), s)[:, 0]
    raise ValueError(f"line {line!r}: horizontal or vertical")


def centerline_uniformity(rem: Mapping[str, Any], sc: Scenario) -> dict[str, dict[str, float]]:
    """Removal non-uniformity along each polished centre line of the path, one pad radius in from
    each end of the line (the approach, dwell and ramps), over the whole line (``*_line``) and away
    from the crossing of the two lines (|s| > pad radius, ``*_off_crossing``): (max - min) / mean,
    std / mean, mean (m). Lines the path does not polish are left out."""
    b = rem["params"].pad_radius
    hx, hy = 0.5 * sc.workpiece.length - sc.path.margin, 0.5 * sc.workpiece.width - sc.path.margin
    lines = {"centerlines": ("horizontal", "vertical"), "horizontal": ("horizontal",),
             "vertical": ("vertical",)}.get(sc.path.kind, ())
    out: dict[str, dict[str, float]] = {}
    gx, gy, h = rem["gx"], rem["gy"], rem["h"]
    for line in lines:
        if line == "horizontal":
            s, vals, half = gx, h[np.argmin(np.abs(gy)), :], hx
        else:
            s, vals, half = gy, h[:, np.argmin(np.abs(gx))], hy
        inner = (np.abs(s) <= half - b)
        polished = inner & (vals > 0)
        if polished.sum() < 3:
            continue
        row: dict[str, float] = {}
        for name, mask in (("line", polished), ("off_crossing", polished & (np.abs(s) > b))):
            if mask.sum() < 3:
                continue
            u = pol.removal_nonuniformity(vals, mask)
            row[f"ptp_{name}"], row[f"std_{name}"], row[f"mean_{name}"] = (
                u["ptp_over_mean"], u["std_over_mean"], u["mean"])
        row["covered"] = float(polished.sum() / max(inner.sum(), 1))
        out[line] = row
    return out


def _first_segment_force(run: Any) -> tuple[np.ndarray, float]:
    """True force (N) over the track phase while the path runs its first line, and its duration."""
    sc = run.scenario
    c = run.trace.columns
    p = plan(sc.path.kind, sc.workpiece.length, sc.workpiece.width, speed=sc.path.speed,
             accel=sc.path.accel, margin=sc.path.margin, step_over=sc.path.step_over)
    w = p.waypoints
    T0 = trapezoid_duration(float(np.hypot(*(w[1] - w[0]))), sc.path.speed, sc.path.accel)
    sel = (c["phase"] == TRACK) & (c["tau"] <= T0)
    return np.asarray(c["F_true"][sel], float), T0


def force_removal(run: Any, rem: Mapping[str, Any]) -> dict[str, float]:
    """``force_to_removal_variation`` of the first line's true force (straight pass at the path
    speed), with a representative radius: the median of the run's Winkler radii in contact."""
    F, _ = _first_segment_force(run)
    R = rem["R"][rem["F"] > 0]
    R_rep = float(np.median(R)) if R.size else math.inf
    out = pol.force_to_removal_variation(F, R_rep, rem["params"], dt=run.scenario.run.Ts,
                                         v_feed=run.scenario.path.speed)
    out["R"] = R_rep
    return out


def roughness_rows(case: str, rem: Mapping[str, Any], seed0: int = 0) -> list[dict[str, Any]]:
    """Per centre line of ``case``: the synthetic initial profile (paper's range), the removal depth
    along it from the run, the profile after the executed path once (``after1``) and after
    repeating it n times until the mean depth is SATURATION_DEPTHS x h_c (``after_sat``), with the
    ISO 4287 parameters of each (m). Heights after polishing are given against the datum lowered by
    the mean removal along the line (a uniform removal is not an offset; a non-uniform one shows);
    ``range_*_centred``: max and min about the profile's own mean (how the paper's after ranges,
    which straddle 0, read)."""
    rows = []
    params = rem["params"]
    for i, line in enumerate(("vertical", "horizontal")):
        x, z0 = pol.initial_profile_for(case, line, PROFILE_LENGTH, PROFILE_DX, seed=seed0 + i)
        s = x - 0.5 * (x[0] + x[-1])
        s_coarse = np.linspace(s[0], s[-1], 301)
        depth = np.interp(s, s_coarse, line_removal(rem, line, s_coarse))
        mean_h = float(depth.mean())
        n_sat = SATURATION_DEPTHS * params.h_c / mean_h if mean_h > 0 else math.inf
        z1 = pol.roughness_after(z0, depth, params, dx=PROFILE_DX) + mean_h
        zs = (pol.roughness_after(z0, depth * n_sat, params, dx=PROFILE_DX) + n_sat * mean_h
              if math.isfinite(n_sat) else z0)
        row: dict[str, Any] = {"case": case, "line": line, "x": x, "before": z0, "after1": z1,
                               "after_sat": zs, "depth": depth, "depth_mean": mean_h,
                               "depth_ptp": float((depth.max() - depth.min()) / mean_h) if mean_h > 0 else math.nan,
                               "n_saturation": n_sat, "paper": pol.PAPER_ROUGHNESS[case][line]}
        for key, z in (("before", z0), ("after1", z1), ("after_sat", zs)):
            row[f"iso_{key}"] = pol.roughness_parameters(z, PROFILE_DX)
            row[f"range_{key}"] = (float(z.max()), float(z.min()))
            zc = z - z.mean()
            row[f"range_{key}_centred"] = (float(zc.max()), float(zc.min()))
        rows.append(row)
    return rows


# ---------------------------------------------------------------------------------------------
# stability cross-check

def stability_check(servo: ServoStep | None = None) -> list[dict[str, Any]]:
    """``loop_analysis`` of :data:`STABILITY_CHECK` at each B_r, and the same with K_e = 8500 N/m
    (the curved part's), and with the servo fitted from ``servo`` (tau, d). Rows: label, K_e,
    servo_lag, delay_steps, B_r, stable, phase margin (deg), K_e_max (N/m), B_r_min (N s/m)."""
    from ..analysis.stability import loop_analysis

    base = default_scenario(STABILITY_CHECK["scenario"]).with_overrides(STABILITY_CHECK["overrides"])
    variants = [("brief (12 ms lag, 1 period)", {})]
    variants.append(("K_e of the curved part", {"environment.K_e": PAPER_SECTION5["stiffness"]["curved"]}))
    if servo is not None:
        variants.append(("servo as measured here", {"robot.servo_lag": round(servo.tau, 4),
                                                    "robot.delay_steps": int(servo.delay_steps)}))
    rows = []
    for label, ov in variants:
        sc = base.with_overrides(ov) if ov else base
        for B in STABILITY_CHECK["B_r"]:
            r = loop_analysis(sc, B_r=B)
            rows.append({"label": label, "K_e": sc.environment.K_e, "servo_lag": sc.robot.servo_lag,
                         "delay_steps": sc.robot.delay_steps, "B_r": B, "stable": r.stable,
                         "pm": r.phase_margin_deg, "K_e_max": r.K_e_max, "B_r_min": r.B_r_min})
    return rows


# ---------------------------------------------------------------------------------------------
# the study

@dataclass
class Section5Result:
    """What :func:`reproduce_section5` made. ``runs``: (part, K_r, B_r) -> RunResult (with trace);
    ``bands``: same keys -> :func:`force_band`; ``chosen_B_r``: the freeform part's working B_r;
    ``removal``: label -> :func:`executed_removal` (+ ``uniformity``, ``force_removal``);
    ``roughness``: :func:`roughness_rows` of both parts; ``table1``: ``uncertainty.table1()``;
    ``stability``: :func:`stability_check`; ``servo``: :func:`servo_step_response`; ``wall_time`` s."""

    out_dir: Path
    figures: dict[str, Path]
    reproduction_path: Path | None
    runs: dict[tuple[str, float, float], Any] = field(repr=False)
    bands: dict[tuple[str, float, float], dict[str, float]] = field(repr=False)
    chosen_B_r: float | None
    stable_B_r: dict[float, bool] = field(repr=False)
    removal: dict[str, dict[str, Any]] = field(repr=False)
    roughness: list[dict[str, Any]] = field(repr=False)
    table1: list[dict[str, Any]] = field(repr=False)
    stability: list[dict[str, Any]] = field(repr=False)
    servo: ServoStep = field(repr=False)
    quick: bool = False
    wall_time: float = 0.0

    def band(self, part: str, K_r: float, B_r: float = B_R_PAPER) -> dict[str, float]:
        for (p, k, b), v in self.bands.items():
            if p == part and math.isclose(k, K_r) and math.isclose(b, B_r):
                return v
        raise KeyError((part, K_r, B_r))

    def __str__(self) -> str:
        lines = [f"section5: {len(self.runs)} arm runs in {self.wall_time:.1f} s" + (" (quick)" if self.quick else "")]
        for part in PARTS:
            bs = [self.band(part, k) for k in K_R_SET]
            lines.append(f"  {part}, B_r 40: max |F_true - F_d| {min(b['true_max'] for b in bs):.2f}-"
                         f"{max(b['true_max'] for b in bs):.2f} N, contact lost "
                         f"{100 * max(b['contact_loss'] for b in bs):.0f} % (paper ±{PAPER_SECTION5['force_band'][part]} N)")
        if self.chosen_B_r is not None:
            bs = [self.band("complex", k, self.chosen_B_r) for k in K_R_SET]
            lines.append(f"  complex, B_r {self.chosen_B_r:g}: max |F_true - F_d| "
                         f"{max(b['true_max'] for b in bs):.2f} N")
        lines.append(f"  servo: t63 {1e3 * self.servo.t63:.1f} ms, fit {1e3 * self.servo.tau:.1f} ms + "
                     f"{self.servo.delay_steps} periods")
        lines.append(f"  figures: {len(self.figures)} PNG in {self.out_dir}")
        if self.reproduction_path is not None:
            lines.append(f"  wrote the section5 block of {self.reproduction_path}")
        return "\n".join(lines)


def reproduce_section5(out_dir: str | Path, reproduction_path: str | Path | None = None,
                       progress: Callable[[float, str], None] | None = None, *,
                       duration: float | None = None, quick: bool = False) -> Section5Result:
    """Reproduce the paper's Sect. 5: run both parts with K_r = 0.6 / 1 / 1.6 N/m at B_r = 40 (and
    the freeform part at :data:`B_R_STABLE_CANDIDATES`), plot Figs. 19 / 22, the removal maps and
    the profiles (Figs. 17-18, 20-21), tabulate, and write REPRODUCTION.md's ``section5`` block.

    ``out_dir``: the PNGs (:data:`FIGURES`, :data:`PROFILE_FIGURES`). ``reproduction_path``: the
    Markdown file whose block is regenerated (created if missing; None: ``out_dir/REPRODUCTION.md``). ``progress(fraction, message)``.
    ``duration`` (s): cap on each run's simulated time (default: the examples' 120 s cap; the runs
    end after the retreat). ``quick``: :data:`QUICK_OVERRIDES` (one line, 5 s a run; for tests).
    """
    t_start = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    plan_runs = [(p, k, B_R_PAPER) for p in PARTS for k in K_R_SET]
    plan_runs += [("complex", k, b) for b in B_R_STABLE_CANDIDATES for k in K_R_SET]
    n_units = len(plan_runs) + 5
    done = [0]

    def tick(msg: str) -> None:
        done[0] += 1
        if progress is not None:
            progress(min(done[0] / n_units, 1.0), msg)

    if progress is not None:
        progress(0.0, "starting")
    runs: dict[tuple[str, float, float], Any] = {}
    bands: dict[tuple[str, float, float], dict[str, float]] = {}
    for part, K_r, B_r in plan_runs:
        sc = section5_scenario(part, K_r, B_r, quick=quick, duration=duration)
        r = simulate_arm(sc, trace=True)
        runs[(part, K_r, B_r)] = r
        bands[(part, K_r, B_r)] = force_band(r.trace, sc.controller.F_d)
        tick(f"ran {part}, K_r {K_r:g}, B_r {B_r:g}")
    stable_B = {b: all(run_is_stable(bands[("complex", k, b)]) for k in K_R_SET) for b in B_R_STABLE_CANDIDATES}
    chosen = next((b for b in B_R_STABLE_CANDIDATES if stable_B[b]), None)

    servo = servo_step_response(section5_scenario("curved", K_R_SET[0]))  # the servo of the runs above (the PD)
    stab = stability_check(servo)
    tick("measured the servo and ran the stability cross-check")

    removal: dict[str, dict[str, Any]] = {}
    sources = {"curved": ("curved", K_R_SET[0], B_R_PAPER), "complex_Br40": ("complex", K_R_SET[0], B_R_PAPER)}
    if chosen is not None:
        sources["complex"] = ("complex", K_R_SET[0], chosen)
    for label, key in sources.items():
        r = runs[key]
        rem = executed_removal(r)
        rem["key"] = key
        rem["uniformity"] = centerline_uniformity(rem, r.scenario)
        try:
            rem["force_removal"] = force_removal(r, rem)
        except ValueError:
            rem["force_removal"] = {}
        removal[label] = rem
    tick("computed the removal maps")

    rough: list[dict[str, Any]] = []
    for case, label in (("curved", "curved"), ("complex", "complex" if chosen is not None else "complex_Br40")):
        rough += roughness_rows(case, removal[label], seed0=0 if case == "curved" else 10)
    tick("computed the roughness")

    figures = _figures(out, runs, chosen, removal, rough, servo)
    tick("plotted")
    t1 = unc.table1()
    result = Section5Result(out, figures, None, runs, bands, chosen, stable_B, removal, rough, t1, stab,
                            servo, quick)
    result.wall_time = time.perf_counter() - t_start
    rp = reproduction_file(out, reproduction_path)
    update_marked_block(rp, BLOCK, _markdown(result, rp))
    result.reproduction_path = rp
    tick(f"wrote {rp.name}")
    result.wall_time = time.perf_counter() - t_start
    return result


# ---------------------------------------------------------------------------------------------
# figures

def _position_force_panels(axes_col: Sequence[Any], run: Any, band: float, title: str) -> None:
    c = run.trace.columns
    t = c["t"]
    F_d = run.scenario.controller.F_d
    ax = axes_col[0]
    ax.plot(t, c["X_t"] * 1e3, lw=0.8, label="X_t (command)")
    ax.plot(t, c["X_a"] * 1e3, lw=0.8, label="X_a (actual)")
    ax.plot(t, c["X_e"] * 1e3, lw=0.8, ls="--", color="k", label="X_e (surface)")
    ax.set_ylabel("position along the normal (mm)\n(+ into the part, 0 = told surface)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    ax.grid(alpha=0.3)
    ax = axes_col[1]
    ax.plot(t, c["F"], lw=0.4, color="0.6", label="sensor reading (zeroed)")
    ax.plot(t, c["F_true"], lw=0.7, color="tab:blue", label="true contact force")
    ax.axhline(F_d, color="k", lw=0.8, label=f"F_d = {F_d:g} N")
    ax.axhspan(F_d - band, F_d + band, color="tab:green", alpha=0.15, label=f"paper's ±{band:g} N")
    tr = c["phase"] == TRACK
    if tr.any():
        ax.axvspan(t[tr][0], t[tr][-1], color="tab:orange", alpha=0.06, label="track phase")
    ax.set_ylim(min(-1.0, float(np.min(c["F_true"])) - 1.0), max(F_d + 4 * band, float(np.percentile(c["F_true"], 99.9)) + 1))
    ax.set_ylabel("polishing force (N)")
    ax.set_xlabel("time (s)")
    ax.legend(fontsize=7, loc="upper right")
    ax.grid(alpha=0.3)


def _figures(out: Path, runs: Mapping[tuple[str, float, float], Any], chosen: float | None,
             removal: Mapping[str, Mapping[str, Any]], rough: Sequence[Mapping[str, Any]],
             servo: ServoStep) -> dict[str, Path]:
    from ..plots import new_figure, save_figure

    figs: dict[str, Path] = {}
    k0 = K_R_SET[0]
    fig, axes = new_figure(2, 1, 8.0, 6.5, sharex=True)
    _position_force_panels(axes[:, 0], runs[("curved", k0, B_R_PAPER)], PAPER_SECTION5["force_band"]["curved"],
                           f"curved part (aluminium, 5000 rpm), K_r = {k0:g} N/m, B_r = {B_R_PAPER:g} N s/m")
    fig.suptitle("Like Fig. 19: position and polishing force, curved surface")
    figs["fig19"] = save_figure(fig, out / FIGURES["fig19"])
    cols = [B_R_PAPER] + ([chosen] if chosen is not None else [])
    fig, axes = new_figure(2, len(cols), 6.0 * len(cols), 6.5, sharex=True)
    for j, B in enumerate(cols):
        _position_force_panels(axes[:, j], runs[("complex", k0, B)], PAPER_SECTION5["force_band"]["complex"],
                               f"complex part (nickel, 7000 rpm), K_r = {k0:g} N/m, B_r = {B:g} N s/m")
    fig.suptitle("Like Fig. 22: position and polishing force, complex surface")
    figs["fig22"] = save_figure(fig, out / FIGURES["fig22"])

    fig, axes = new_figure(1, 1, 6.5, 4.0)
    ax = axes[0, 0]
    ax.plot(servo.t * 1e3, servo.y, "o", ms=2.5, label="X_a (arm, MuJoCo)")
    ax.plot(servo.t * 1e3, servo.model(), lw=1.0,
            label=f"fit: {servo.delay_steps} period(s) delay + {1e3 * servo.tau:.1f} ms lag")
    ax.axhline(0.632, color="0.5", lw=0.6, ls=":")
    ax.set_xlim(0, 120)
    ax.set_xlabel("time after the step (ms)")
    ax.set_ylabel("X_a / step")
    ax.set_title(f"1 mm step of the normal command in free air: t63 = {1e3 * servo.t63:.1f} ms", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    figs["servo"] = save_figure(fig, out / FIGURES["servo"])

    for label, rem in removal.items():
        part, K_r, B_r = rem["key"]
        touch = rem["F"] > 0
        figs[f"removal_{label}"] = pol.plot_removal_map(
            rem["h"], rem["gx"], rem["gy"], rem["xy"][touch], out / FIGURES[f"removal_{label}"],
            title=f"Preston removal, {part} ({rem['material']}), K_r {K_r:g}, B_r {B_r:g}")
    for row in rough:
        key = (row["case"], row["line"])
        n = row["n_saturation"]
        figs[f"profile_{key[0]}_{key[1]}"] = pol.plot_profiles(
            row["x"], row["before"], row["after_sat"], out / PROFILE_FIGURES[key],
            title=(f"{key[0]}, {key[1]} centre line: synthetic before (paper's range); after = model, "
                   f"executed path x {n:.0f}"))
    return figs


# ---------------------------------------------------------------------------------------------
# REPRODUCTION.md

def _f(x: Any, nd: int = 2) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-" if x is None or math.isnan(x) else ("inf" if x > 0 else "-inf")
    return f"{x:.{nd}f}"


def _g(x: Any, nd: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return _f(x)
    return f"{x:.{nd}g}"


def _span(vals: Sequence[float], nd: int = 2) -> str:
    lo, hi = _f(min(vals), nd), _f(max(vals), nd)
    return lo if lo == hi else f"{lo}-{hi}"


def _rel(path: Path, start: Path) -> str:
    try:
        return Path(path).resolve().relative_to(start.resolve()).as_posix()
    except ValueError:
        return Path(path).as_posix()


def _markdown(res: Section5Result, repro_path: Path) -> str:
    root = repro_path.parent
    out_rel = _rel(res.out_dir, root)
    P = PAPER_SECTION5
    sc_c = next(iter(res.runs.values())).scenario
    sc0 = {p: res.runs[(p, K_R_SET[0], B_R_PAPER)].scenario for p in PARTS}
    L: list[str] = []
    a = L.append
    a("## Sect. 5: polishing experiments (UR robot, curved and complex parts)")
    a("")
    a(f"Generated by `{COMMAND.format(out=out_rel, md=repro_path.name)}` (forcetrack {__version__}; in Python "
      "`forcetrack.experiments.section5.reproduce_section5`)" + (" with `quick=True` (one line, short runs: "
      "not the full reproduction)" if res.quick else "") + ". Do not edit between the markers. Every number "
      "below comes from the runs or from a formula in `section5.py` / `analysis`, except the paper's "
      "(`PAPER_SECTION5`, `polishing.PAPER_ROUGHNESS`, `uncertainty.PAPER_TABLE1`, with sources). "
      f"{len(res.runs)} arm runs, {res.wall_time:.0f} s wall in all.")
    a("")
    a("### Set-up")
    a("")
    a("| quantity | curved (Sect. 5.1) | complex (Sect. 5.2) | from |")
    a("|---|---|---|---|")
    a(f"| scenario | `forcetrack/data/scenarios/{SCENARIO_FILES['curved']}` | "
      f"`forcetrack/data/scenarios/{SCENARIO_FILES['complex']}` | packaged examples |")
    a(f"| part | cylinder section R = {sc0['curved'].workpiece.radius:g} m, {sc0['curved'].workpiece.length * 1e3:g} x "
      f"{sc0['curved'].workpiece.width * 1e3:g} mm, aluminium, MuJoCo soft contact | analytic freeform (amplitude "
      f"{sc0['complex'].workpiece.amplitude * 1e3:g} mm), nickel, contact force computed from the surface | "
      "the paper gives no geometry |")
    a(f"| F_d; M_r, B_r; K_r | {P['F_d']['value']:g} N; {P['gains']['M_r']:g} N s^2/m, {P['gains']['B_r']:g} N s/m; "
      f"{' / '.join(f'{k:g}' for k in K_R_SET)} N/m | same, plus B_r = {' / '.join(f'{b:g}' for b in B_R_STABLE_CANDIDATES)} "
      "N s/m | Sect. 5.1, 5.2 |")
    a(f"| K_e (true contact), B_e | {sc0['curved'].environment.K_e:g} N/m, {sc0['curved'].environment.B_e:g} N s/m | "
      f"{sc0['complex'].environment.K_e:g} N/m, {sc0['complex'].environment.B_e:g} N s/m | the paper's 'online' "
      "stiffnesses (Table 2), used as the parts' true stiffness |")
    a(f"| K_e_nominal (Eq. 22, X_d) | {sc0['curved'].controller.K_e_nominal:g} N/m | "
      f"{sc0['complex'].controller.K_e_nominal:g} N/m | Table 2 (NES) |")
    a(f"| tool | {sc0['curved'].tool.rpm:g} rpm | {sc0['complex'].tool.rpm:g} rpm | Sect. 5.1, 5.2 |")
    a(f"| vibration | {sc_c.tool.vibration_1x:g} N at rpm/60, {sc_c.tool.vibration_2x:g} N at 2 rpm/60 | same | "
      "notes (1 g mm unbalance); 'noisy because of machining vibration' (Sect. 5.2) |")
    a(f"| sensor | noise {sc_c.sensor.noise_std:g} N, bias {sc_c.sensor.bias:g} N zeroed before contact, "
      f"resolution {sc_c.sensor.resolution:g} N, gain error <= {100 * sc_c.sensor.accuracy:g} % | same | Sect. 5 "
      "(2.5 % FS, 0.002 N); FT300-like noise |")
    a(f"| path | `{sc0['curved'].path.kind}` at {sc0['curved'].path.speed * 1e3:g} mm/s, T_s = "
      f"{sc0['curved'].run.Ts * 1e3:g} ms | same | the paper measured roughness on the centre lines; "
      "speed not given |")
    a("")
    a("### Force band over the path (Figs. 19, 22; abstract, Table 2)")
    a("")
    a("Over the track phase (the path; the approach, dwell and retreat excluded). `true`: the contact "
      "force; `sensor`: the F/T reading after zeroing (noise, vibration, tool inertia included), which is "
      "what the paper could plot.")
    a("")
    a("| part | K_r (N/m) | B_r (N s/m) | max abs(F_true - F_d) (N) | p99 (N) | rms (N) | max abs(F_sensor - F_d) (N) | "
      "p99 (N) | contact lost | paper's band (N) |")
    a("|---|---|---|---|---|---|---|---|---|---|")
    for (p, k, b), v in res.bands.items():
        a(f"| {p} | {k:g} | {b:g} | {_f(v['true_max'])} | {_f(v['true_p99'])} | {_f(v['true_rms'], 3)} | "
          f"{_f(v['sensor_max'])} | {_f(v['sensor_p99'])} | {100 * v['contact_loss']:.1f} % | "
          f"±{P['force_band'][p]:g} |")
    a("")
    bc = [res.band("curved", k) for k in K_R_SET]
    bx = [res.band("complex", k) for k in K_R_SET]
    a(f"- Curved part, the paper's gains: max abs(F_true - F_d) {_span([b['true_max'] for b in bc])} N "
      f"and of the reading {_span([b['sensor_max'] for b in bc])} N against the paper's ±{P['force_band']['curved']:g} N; "
      f"the 99th percentile of the reading is {_span([b['sensor_p99'] for b in bc])} N, of the true force "
      f"{_span([b['true_p99'] for b in bc])} N. "
      "K_r barely matters (it enters Eq. 14 as K_r (X_t - X_d) with K_r << K_e).")
    a(f"- Complex part, the paper's B_r = {B_R_PAPER:g} N s/m is **unstable** here: a limit cycle, contact lost "
      f"{_span([100 * b['contact_loss'] for b in bx], 0)} % of the track, "
      f"max abs(F_true - F_d) {_f(max(b['true_max'] for b in bx))} N. So the paper's ±{P['force_band']['complex']:g} N "
      "is not reproduced with its gains on a pure spring-damper contact of 9000 N/m.")
    for b in B_R_STABLE_CANDIDATES:
        bb = [res.band("complex", k, b) for k in K_R_SET]
        a(f"- Complex part at B_r = {b:g} N s/m: {'stable' if res.stable_B_r[b] else 'NOT stable'} "
          f"(max abs(F_true - F_d) {_f(max(x['true_max'] for x in bb))} N, reading {_f(max(x['sensor_max'] for x in bb))} N, "
          f"contact lost {100 * max(x['contact_loss'] for x in bb):.1f} %; criterion: contact kept and max < "
          f"{STABLE_FORCE_BOUND:g} N, `run_is_stable`).")
    a(f"- Working freeform result: B_r = {_g(res.chosen_B_r)} N s/m (the smallest stable of "
      f"{', '.join(f'{b:g}' for b in B_R_STABLE_CANDIDATES)}); the removal and roughness of the complex part below use it.")
    a("- Why the curved part tracks at B_r = 40 and the freeform part does not: same K_e order (8500 / 9000 N/m) and "
      "B_e, but different contact models. The 1-D loop analysis below predicts instability at B_r = 40 for both "
      "stiffnesses, which the penalty (spring-damper) contact of the freeform part shows; MuJoCo's soft contact "
      "on the cylinder is evidently more damped than its nominal solref suggests (not measured here: doubtful).")
    lim = {part: check_limits(part) for part in PARTS}
    lim_ur = {part: check_limits(part, default=True) for part in PARTS}
    a(f"- The runs above drive the arm's joint servos directly (`robot.servo_model = \"pd\"`: the paper's own "
      f"UDP servo controller, not UR's servoJ). The check before moving (docs/safety.md: the loop's stability with "
      f"the arm's servo measured by a step test) refuses the paper's B_r = {B_R_PAPER:g} N s/m on both parts even "
      f"so: the smallest stable B_r is {lim['curved']:.3g} N s/m on the curved part and {lim['complex']:.3g} N s/m "
      f"on the freeform one (conservative on the curved part, which tracks at {B_R_PAPER:g} here). The runs allow "
      f"it, with the supervisor's limits opened (`PAPER_GAINS_SAFETY`), to show what the paper's gains do. The "
      f"default scenarios (`forcetrack run`, `--workpiece complex`) drive the arm through UR's servoJ model "
      f"(lookahead 0.03 s, gain 2000; docs/ur-servo.md), where the limits are {lim_ur['curved']:.3g} and "
      f"{lim_ur['complex']:.3g} N s/m, and use B_r = {DEFAULT_B_R:g} N s/m, inside both.")
    kst = [res.runs[('curved', k, B_R_PAPER)].metrics.get('stiffness_estimate') for k in K_R_SET]
    a(f"- Stiffness: the paper reports 8500 / 9000 N/m (Table 2) as identified online; here they are **inputs** "
      f"(the parts' true contact stiffness). Eq. 22 with X_d = X_e + F_d / K_e_nominal returns |K*_e| = "
      f"{_g(min(kst), 5)}-{_g(max(kst), 5)} N/m on the curved runs (K_e_nominal^2 / (K_e_nominal + K_r), see section4), "
      "not 8500 / 9000.")
    a("")
    a("### The arm's servo and the stability cross-check")
    a("")
    s = res.servo
    a(f"`servo_step_response()`: a {s.step * 1e3:g} mm step of the normal command in free air (tool "
      f"{sc_c.robot.start_gap * 1e3:g} mm above the curved part, vibration off). t63 = {1e3 * s.t63:.1f} ms, "
      f"10-90 % rise {1e3 * s.rise_10_90:.1f} ms, overshoot {100 * s.overshoot:.1f} %, gain {s.gain:.4f}; "
      f"a first-order-plus-delay fit gives **{s.delay_steps} period(s) of delay + tau = {1e3 * s.tau:.1f} ms** "
      f"(rms misfit {100 * s.fit_rms:.1f} % of the step: the response is closer to second order). Before the step "
      f"the tool hangs {1e3 * s.sag:.2f} mm below the command (gravity against the joint position servos; "
      "the admittance takes it out in contact).")
    a("")
    a("`loop_analysis` (the 1-D discrete loop: law, spring contact, first-order servo, delay) of "
      f"`forcetrack stability examples/{STABILITY_CHECK['scenario']} "
      + " ".join(f"--set {k}={v}" for k, v in STABILITY_CHECK["overrides"].items()) + "`, and two variants:")
    a("")
    a("| variant | K_e (N/m) | servo lag (ms) | delay (periods) | B_r (N s/m) | stable | phase margin (deg) | "
      "K_e_max (N/m) | B_r_min (N s/m) |")
    a("|---|---|---|---|---|---|---|---|---|")
    for r in res.stability:
        a(f"| {r['label']} | {r['K_e']:g} | {1e3 * r['servo_lag']:g} | {r['delay_steps']} | {r['B_r']:g} | "
          f"{'yes' if r['stable'] else 'no'} | {_f(r['pm'], 1)} | {_g(r['K_e_max'], 4)} | {_g(r['B_r_min'], 3)} |")
    a("")
    def verdict(label: str) -> str:
        return ", ".join(f"B_r {r['B_r']:g}: {'stable' if r['stable'] else 'unstable'}" for r in res.stability
                         if r["label"] == label)
    runs_v = ", ".join([f"B_r {B_R_PAPER:g}: {'stable' if all(run_is_stable(b) for b in bx) else 'unstable'}"]
                       + [f"B_r {b:g}: {'stable' if res.stable_B_r[b] else 'unstable'}" for b in B_R_STABLE_CANDIDATES])
    a(f"Freeform arm runs: {runs_v}. Analysis with the brief's servo: {verdict(res.stability[0]['label'])}"
      + (f"; with the servo fitted here: {verdict('servo as measured here')}" if res.servo is not None else "")
      + (". The brief's servo model agrees with the runs" if verdict(res.stability[0]["label"]) == runs_v
         else ". The brief's servo model does NOT agree with the runs everywhere")
      + (f"; the fitted model ({res.servo.delay_steps} periods + {1e3 * res.servo.tau:.1f} ms) does not: a "
         "first-order-plus-delay fit over-states the phase lag of a response that is rounder, closer to second "
         "order" if verdict("servo as measured here") != runs_v else "; so does the fitted one")
      + ". At K_e = 8500 N/m the analysis also says B_r = 40 is unstable, "
      "while the curved arm runs (MuJoCo soft contact) are stable: see the note above. (The paper's own analysis, "
      "Eqs. 26-38, leaves out the environment, the servo and the delay, and says stable for any B_r > 0.)")
    a("")
    a("### Polishing: removal along the executed path")
    a("")
    pr = pol.DEFAULT_PARAMS
    a(f"Preston (dh/dt = K_p p v) under a Winkler pad (k_w = {pr.k_w:.3g} N/m^3, 2-inch disc, orbit "
      f"{pr.d_orbit * 1e3:g} mm: v = {pol.pad_speed(5000.0):.2f} m/s at 5000 rpm, {pol.pad_speed(7000.0):.2f} m/s "
      f"at 7000 rpm), K_p = {pol.MATERIALS['aluminium'].K_p:.3g} (aluminium) / {pol.MATERIALS['nickel'].K_p:.3g} "
      "(nickel) Pa^-1 (Archard priors, not measured), pad centres = `tcp_pos` in the part frame "
      f"(`Part.to_local`, x and y: the projection; on the R = 0.3 m cylinder arc length and projection differ by "
      f"< 1 %), force = F_true, dt = T_s, grid {GRID_DX * 1e3:g} mm. Radius: the cylinder's R on the curved part; on "
      "the freeform part 1 / mean curvature where convex, flat where concave (`local_radius`).")
    a("")
    a("| run | volume from the map (mm^3) | K_p v int F dt (mm^3) | balance | line | removal (max-min)/mean | "
      "std/mean | mean depth (um) | (max-min)/mean off the crossing | covered |")
    a("|---|---|---|---|---|---|---|---|---|---|")
    for rem in res.removal.values():
        p, k, b = rem["key"]
        first = True
        for line, u in rem["uniformity"].items():
            head = (f"{p}, K_r {k:g}, B_r {b:g} | {rem['volume_map'] * 1e9:.3f} | {rem['volume_expected'] * 1e9:.3f} | "
                    f"{100 * rem['balance']:+.2f} %") if first else " | | | "
            a(f"| {head} | {line} | {_f(u.get('ptp_line'), 3)} | {_f(u.get('std_line'), 3)} | "
              f"{_f(1e6 * u.get('mean_line', math.nan), 3)} | {_f(u.get('ptp_off_crossing'), 3)} | {100 * u['covered']:.0f} % |")
            first = False
    a("")
    a("Along each polished centre line, one pad radius in from its ends. The crossing of the two lines is "
      "polished twice, which dominates (max-min)/mean over the whole line. Off the crossing the spread comes from "
      "the path too: the transition from the horizontal line's end to the vertical line's start runs in contact "
      "(see the removal map) and overlaps the horizontal line's end; the force error (and, on the freeform part, "
      "the varying contact radius) adds the rest. The vertical line (100 mm) has no part more than a pad radius "
      "from both its ends and the crossing ('-').")
    a("")
    a("How the force error shows up as removal (`force_to_removal_variation`, first line of the path, straight pass):")
    a("")
    a("| run | R used (m) | force (max-min)/mean | std/mean | local volume rate | track-centre depth, quasi-static "
      "(max-min)/mean | depth exponent | depth left along the line (max-min)/mean | std/mean |")
    a("|---|---|---|---|---|---|---|---|---|")
    for rem in res.removal.values():
        p, k, b = rem["key"]
        v = rem["force_removal"]
        if not v:
            continue
        a(f"| {p}, B_r {b:g} | {_g(v['R'])} | {_f(v['force_ptp'], 3)} | {_f(v['force_std'], 4)} | = force | "
          f"{_f(v['depth_ptp'], 3)} | {_f(v['depth_exponent'], 3)} | {_f(v.get('track_ptp'), 4)} | {_f(v.get('track_std'), 5)} |")
    a("")
    lab40 = "complex_Br40"
    if lab40 in res.removal and "complex" in res.removal:
        v40, vch = res.removal[lab40]["volume_expected"], res.removal["complex"]["volume_expected"]
        a(f"On the freeform part the B_r = 40 limit cycle removes {100 * (v40 / vch - 1):+.1f} % of the volume of the "
          f"stable B_r = {res.chosen_B_r:g} run: the admittance holds the *mean* force at F_d even while bouncing, and "
          "Preston removal is linear in F, so the instability barely shows in the removal; what it would do on a real "
          "part (chatter marks, pad wear at impacts) is outside this model.")
        a("")
    a("The volume rate follows the force exactly (Q = K_p F v); the depth at the track centre goes as F^0.75 on a "
      "curve with the pad partly in contact (1 when flat); and the pad averages the force over its transit "
      "time 2a / v_feed (about 1-2 s), so the vibration and sensor noise (83-233 Hz) vanish from the depth left "
      "behind: the removal non-uniformity is set by slow force changes, not by the ± band of the force trace.")
    a("")
    a("### Roughness (Figs. 17-18, 20-21)")
    a("")
    a(f"Synthetic initial profiles along {PROFILE_LENGTH * 1e3:g} mm of each centre line at the part's centre, "
      "spanning the paper's before-polishing range exactly (`initial_profile_for`: Gaussian, 50 um correlation "
      "length, an assumption); the removal depth along the line from the run above; the profile after "
      "(`roughness_after`: mean line lowered by the local depth, roughness scaled by the saturation model "
      f"Ra(h) = Ra_inf + (Ra0 - Ra_inf) exp(-h / h_c), Ra_inf = {pr.Ra_inf * 1e6:g} um (P-60), h_c = {pr.h_c * 1e6:g} um). "
      "Heights after polishing are against the datum lowered by the mean removal along the line. ISO 4287 "
      "parameters after the ISO 16610-21 Gaussian filter, cut-off by the ISO 4288 rule. `after x1`: the "
      f"executed path once (the prediction); `after sat.`: the path repeated n times so that the mean depth is "
      f"{SATURATION_DEPTHS:g} h_c (the paper gives no polishing time or number of passes).")
    a("")
    a("| part | line | paper before (um) | paper after (um) | ours before: range (um) | Ra / Rq / Rz (um) | "
      "removal per pass, mean (um) | (max-min)/mean | after x1: Ra (um) | n for saturation | after sat.: range about "
      "its mean (um) | Ra / Rq / Rz / Rt (um) | cut-off before / after (mm) |")
    a("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in res.roughness:
        pb, pa = r["paper"]["before"], r["paper"]["after"]
        ib, i1, isat = r["iso_before"], r["iso_after1"], r["iso_after_sat"]
        rb, rs = r["range_before"], r["range_after_sat_centred"]
        a(f"| {r['case']} | {r['line']} | {pb[0]:g} … {pb[1]:g} | {pa[0]:g} … {pa[1]:g} | {rb[0] * 1e6:.1f} … {rb[1] * 1e6:.1f} | "
          f"{ib['Ra'] * 1e6:.2f} / {ib['Rq'] * 1e6:.2f} / {ib['Rz'] * 1e6:.1f} | {r['depth_mean'] * 1e6:.4f} | "
          f"{_f(r['depth_ptp'], 3)} | {i1['Ra'] * 1e6:.2f} | {r['n_saturation']:.0f} | {rs[0] * 1e6:.2f} … {rs[1] * 1e6:.2f} | "
          f"{isat['Ra'] * 1e6:.2f} / {isat['Rq'] * 1e6:.2f} / {isat['Rz'] * 1e6:.1f} / {isat['Rt'] * 1e6:.1f} | "
          f"{ib['cutoff'] * 1e3:g} / {isat['cutoff'] * 1e3:g} |")
    a("")
    a("- Predicted: the removal depth per pass (a fraction of a micrometre at 10 N, 25 mm/s with these K_p) and its "
      "uniformity. One pass of the executed path cannot take 40-240 um peak-to-valley profiles down to the paper's "
      "5.5-10.75 um: Ra changes by about a percent. The paper's result needs hundreds of passes (or minutes of "
      "dwell) at these rates; it does not say how long it polished.")
    a("- Assumed: the 'after' ranges. Ra_inf was chosen from the paper's after ranges for these synthetic "
      "profiles, so after saturation they come back **by construction** (the ranges above beside the paper's are "
      "a consistency check of the model, not a prediction). What the model adds is that a uniform force gives a "
      "uniform removal, so the whole line saturates together. The model keeps the initial waviness (longer than "
      "the cut-off: a compliant pad would also smooth it, not modelled) and multiplies the removal's "
      "non-uniformity along the line by n, so the saturated full-profile range exceeds the paper's where the "
      "before profile was wavy or the depth varied along the line; the roughness-only Rt is the number to set "
      "beside the paper's after ranges.")
    a("")
    a("### Table 1 (Eqs. 39-41): uncertainty")
    a("")
    a(unc.format_table1_markdown(res.table1))
    a("")
    fc = unc.force_consistency_check()
    a(f"- The force rows do not reproduce exactly: with E_tool = ±1.25 / ±1.3 (the paper's values, Sect. 5.3) "
      f"and every other component the same on both parts, the paper's ±2.804 / ±2.824 % need U^2 - E_tool^2 = "
      f"{fc['rest_sq_curved']:.4f} and {fc['rest_sq_complex']:.4f} (±{fc['rest_sq_curved_halfwidth']:.4f} from "
      "rounding): different, so no single set of sensor components gives both. The natural reading (E_r = 0.002 N / "
      "10 N, E_a = 2.5 % FS, E_tool read as %) is in the table; the closest found (E_r = 0.2) gives "
      + " / ".join(f"±{x['curved']:.3f} / ±{x['complex']:.3f}" for x in unc.force_interpretations()
                   if x["name"] == "resolution_x100") + " %.")
    a("- E_tool (±1.25 / ±1.3) equals the force band the paper reports for the same parts: the tool's 'air-pressure' "
      "error and the controller's force fluctuation appear to be the same number read two ways; in N they are "
      "12.5 / 13 % of F_d, which would make U_f ≈ "
      + " / ".join(f"±{x['curved']:.2f} / ±{x['complex']:.2f}" for x in unc.force_interpretations()
                   if x["name"] == "tool_pct_of_Fd") + " %.")
    rr = res.table1[2]
    E_r, E_a = rr["components"]["E_r"], rr["components"]["E_a"]
    a(f"- Roughness: ±{rr['ours']:.3f} % is {rr['agreement']}, not reproduced: sqrt({E_r:g}^2 + {E_a:g}^2) = "
      f"{rr['ours']:.3f} takes the microscope's resolution in nm ({1e6 * unc.MICROSCOPE_RESOLUTION:g} um = "
      f"{E_r:g} nm) and its accuracy in µm ({E_a:g} um) and reads the result as %; in one unit the two give "
      f"{1e6 * unc.roughness_uncertainty(unc.MICROSCOPE_RESOLUTION, unc.MICROSCOPE_ACCURACY):.4f} um, "
      f"±{rr['consistent_at_1um']:.2f} % of Ra = 1 um.")
    a("")
    a("### The paper's Sect. 5 numbers beside ours")
    a("")
    a("| quantity | paper | here | why they differ |")
    a("|---|---|---|---|")
    a(f"| environment stiffness | 8500 / 9000 N/m (identified online) | inputs; Eq. 22 gives {_g(min(kst), 5)} N/m | "
      "in SI units Eq. 22 returns ≈ K_e_nominal^2 / (K_e_nominal + K_r) whatever the contact (section4) |")
    cs = [res.band("curved", k)["sensor_max"] for k in K_R_SET]
    a(f"| force band, curved | ±1.25 N | max: reading {_span(cs)} N, true {_span([b['true_max'] for b in bc])} N; "
      f"p99: reading {_span([b['sensor_p99'] for b in bc])} N | the simulated noise/vibration are assumptions (0.1 N, 0.4 + 0.1 N); "
      "the max comes from the path's transients |")
    if res.chosen_B_r is not None:
        bxc = [res.band("complex", k, res.chosen_B_r) for k in K_R_SET]
        comp_here = (f"B_r 40: unstable (contact lost); B_r {res.chosen_B_r:g}: reading "
                     f"{_span([b['sensor_max'] for b in bxc])} N max, p99 {_span([b['sensor_p99'] for b in bxc])} N")
    else:
        comp_here = "B_r 40 unstable, no candidate stable"
    a(f"| force band, complex | ±1.3 N | {comp_here} | a stiff spring-damper contact with the arm's servo lag needs "
      "more damping than 40 N s/m (stability table) |")
    for r in res.roughness:
        pa = r["paper"]["after"]
        rs = r["range_after_sat_centred"]
        rt = r["iso_after_sat"]["Rt"]
        a(f"| roughness after, {r['case']} {r['line']} | {pa[0]:g} … {pa[1]:g} um | one pass: Ra "
          f"{r['iso_before']['Ra'] * 1e6:.2f} -> {r['iso_after1']['Ra'] * 1e6:.2f} um; saturated: "
          f"{rs[0] * 1e6:.2f} … {rs[1] * 1e6:.2f} um about the mean, roughness Rt {rt * 1e6:.1f} um | Ra_inf is assumed "
          "from the paper's after ranges; the kept waviness and the non-uniform depth x n add to the range |")
    for row in res.table1:
        a(f"| Table 1: {row['parameter']} | ±{row['paper']:.3f} % | ±{row['ours']:.3f} % | "
          f"{row['agreement']} ({row['interpretation'].split(':')[0]}) |")
    a("")
    a("Figures (in `" + out_rel + "/`): " + ", ".join(f"`{Path(p).name}`" for p in res.figures.values()) + ".")
    return "\n".join(L)
