"""The scenario schema: one TOML file describes one run.

Every key has a unit, a default and bounds (see :func:`schema_rows`, which also renders docs/scenarios.md's
table). Unknown keys are errors. Load with :func:`load_scenario`, build in code with
``Scenario.model_validate({...})`` or :func:`scenario_from_dict`, override with
:meth:`Scenario.with_overrides` (``{"controller.K_r": 1.0}``).

Axis convention (all plants): x is the coordinate along the surface normal at the tool,
**positive into the part**, in m. The paper's x points out of the part; see docs/conventions.md.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, Literal, Mapping

from pydantic import BaseModel, ConfigDict, Field, ValidationError, create_model, field_validator, model_validator

from .errors import ScenarioError

__all__ = [
    "toml_value",
    "simulate_command",
    "Scenario",
    "ControllerConfig",
    "EnvironmentConfig",
    "SurfaceConfig",
    "RobotConfig",
    "SensorConfig",
    "RunConfig",
    "SafetyConfig",
    "FaultsConfig",
    "load_scenario",
    "scenario_from_dict",
    "parse_override",
    "schema_rows",
]


def _f(default: Any, unit: str, doc: str, **bounds: Any) -> Any:
    """A field with a unit and a one-line description (both shown in errors and docs/scenarios.md)."""
    return Field(default, description=doc, json_schema_extra={"unit": unit}, **bounds)


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


class _ControllerBase(_Section):
    law: str = _f("oiac", "-", "control law: 'admittance' (Eq. 14), 'oiac' (Eqs. 19-25), or another "
                  "registered law (docs/laws.md)")
    variant: Literal["as-printed", "consistent"] = _f(
        "consistent", "-", "oiac: Eq. 25 'as-printed' or the 'consistent' reading")
    force_source: Literal["measured", "model"] = _f(
        "measured", "-", "oiac: force in Eq. 24, the sensor ('measured') or K*_e (X_e - X_t) ('model')")
    M_r: float = _f(1.0, "N s^2/m", "admittance mass", gt=0.0, le=1e4)
    B_r: float = _f(40.0, "N s/m", "admittance damping", ge=0.0, le=1e6)
    K_r: float = _f(0.6, "N/m", "admittance ('robot') stiffness", ge=0.0, le=1e7)
    F_d: float = _f(50.0, "N", "desired contact force", gt=0.0, le=1e4)
    K_e_nominal: float = _f(5000.0, "N/m", "nominal environment stiffness: the K_e of Eq. 22 and of X_d", gt=0.0, le=1e9)
    compensation: bool = _f(True, "-", "oiac: add the damping compensation B_r Xdot_d of Eqs. 23-25")
    filter_cutoff: float = _f(0.0, "Hz", "2nd-order Butterworth low-pass on the measured force; 0 = none", ge=0.0)
    notch_q: float = _f(0.0, "-", "Q of notch filters at the vibration frequency f and 2f on the measured "
                        "force (arm: f = tool.rpm/60; axis: sensor.vibration_frequency); 0 = none", ge=0.0, le=100.0)


    @field_validator("law")
    @classmethod
    def _known_law(cls, v: str) -> str:
        from .laws import LAWS

        if v not in LAWS:
            raise ValueError("@@@must be one of " + ", ".join(repr(n) for n in LAWS))
        return v


def _law_fields() -> dict[str, Any]:
    """The law-specific [controller] keys, from each law's PARAMETERS."""
    from .laws import law_parameters

    fields: dict[str, Any] = {}
    for key, d in law_parameters().items():
        bounds = {b: d[b] for b in ("ge", "gt", "le", "lt") if b in d}
        kind = type(d["default"])
        doc = f"{', '.join(d['laws'])}: {d['doc']}"
        fields[key] = (kind, _f(d["default"], d["unit"], doc, **bounds))
    return fields


ControllerConfig = create_model("ControllerConfig", __base__=_ControllerBase, **_law_fields())
ControllerConfig.__doc__ = "[controller]: the law and its gains (law-specific keys from each law's PARAMETERS)."


class EnvironmentConfig(_Section):
    contact: Literal["spring", "kelvin-voigt", "hunt-crossley"] = _f(
        "spring", "-", "contact model: spring (Eq. 15), kelvin-voigt, hunt-crossley")
    K_e: float = _f(5000.0, "N/m", "true environment stiffness (N/m^n for hunt-crossley)", gt=0.0, le=1e9)
    B_e: float = _f(0.0, "N s/m", "contact damping (lambda, N s/m^(n+1), for hunt-crossley)", ge=0.0, le=1e7)
    exponent: float = _f(1.0, "-", "n, the hunt-crossley exponent", ge=1.0, le=3.0)
    friction: float = _f(0.3, "-", "arm: Coulomb friction coefficient of the pad on the part", ge=0.0, le=2.0)
    K_e_profile: Literal["constant", "sine", "steps"] = _f(
        "constant", "-", "axis: K_e in time: constant; K_e + K_e_variation sin(2 pi t / K_e_period) (Cao); "
        "or K_e + K_e_variation during the middle third of the run (Jin)")
    K_e_variation: float = _f(0.0, "N/m", "axis: amplitude or step of the stiffness variation", ge=-1e9, le=1e9)
    K_e_period: float = _f(4.0, "s", "axis: period of the sine variation", gt=0.0, le=1e4)


_Profile = Literal["flat", "slope", "curved", "complex", "samples"]


class SurfaceConfig(_Section):
    profile: _Profile = _f("curved", "-", "the real surface h(s): flat, slope, curved, complex, samples")
    amplitude: float = _f(0.01, "m", "A of curved and complex", ge=0.0, le=1.0)
    wavelength: float = _f(0.2, "m", "lambda of curved and complex", gt=0.0, le=100.0)
    slope: float = _f(0.0, "m/m", "dh/ds of the slope profile", ge=-10.0, le=10.0)
    samples: str = _f("", "path", "CSV of s [m], height [m] rows (optional '#' header), relative to the scenario file")
    feed: float = _f(0.02, "m/s", "speed along the path, s = feed * t", ge=0.0, le=10.0)
    reference_profile: _Profile = _f("curved", "-", "the surface the controller is told")
    reference_offset: float = _f(0.0, "m", "told minus real, along the normal", ge=-1.0, le=1.0)
    reference_tilt: float = _f(0.0, "m/m", "told minus real, growing along the path", ge=-10.0, le=10.0)


class RobotConfig(_Section):
    plant: Literal["axis", "ur5e", "mjcf"] = _f(
        "axis", "-", "'axis': the 1-D normal axis; 'ur5e': the built-in UR5e in MuJoCo; 'mjcf': your arm")
    model: str = _f("", "path", "mjcf: the arm's MJCF file, relative to the scenario file")
    flange_site: str = _f("flange", "-", "mjcf: the site where the F/T sensor and the tool are attached")
    servo_lag: float = _f(0.0, "s", "axis: time constant of a first-order position servo; 0 = ideal", ge=0.0, le=10.0)
    delay_steps: int = _f(0, "periods", "whole control periods of transport delay of the command", ge=0, le=1000)
    start_gap: float = _f(0.005, "m", "distance of the tool above the real surface at t = 0", ge=0.0, le=1.0)
    ik_damping: float = _f(0.01, "-", "arm: damping lambda of the damped-least-squares IK", gt=0.0, le=10.0)
    servo_model: Literal["auto", "pd", "ur"] = _f(
        "auto", "-", "arm: 'ur', UR's servoJ with lookahead_time and servo_gain between the IK and the joint "
        "position servos (docs/ur-servo.md); 'pd', the joint servos follow the IK's targets; 'auto': 'ur' "
        "on the built-in UR5e, 'pd' on an MJCF arm")
    ur_command: Literal["servoL", "servoJ"] = _f(
        "servoL", "-", "a UR (--robot ur://HOST): stream TCP poses with servoL or joint positions with servoJ")
    lookahead_time: float = _f(0.1, "s", "UR servoL/servoJ: look-ahead that smooths the trajectory "
                               "(ur_rtde's default)", ge=0.03, le=0.2)
    servo_gain: float = _f(300.0, "-", "UR servoL/servoJ: proportional gain for following the target "
                           "(ur_rtde's default)", ge=100.0, le=2000.0)
    watchdog_periods: int = _f(10, "periods", "remote robots: periods without a valid packet before the "
                               "client stops (exit 3) and the server holds the arm", ge=2, le=5000)


class SensorConfig(_Section):
    noise_std: float = _f(0.0, "N", "standard deviation of Gaussian force noise", ge=0.0, le=1e4)
    bias: float = _f(0.0, "N", "constant offset of the reading", ge=-1e4, le=1e4)
    resolution: float = _f(0.002, "N", "quantisation step of the reading; 0 = none", ge=0.0, le=100.0)
    vibration_amplitude: float = _f(0.0, "N", "amplitude of a sinusoid added to the reading", ge=0.0, le=1e4)
    vibration_frequency: float = _f(0.0, "Hz", "frequency of that sinusoid", ge=0.0, le=1e5)
    accuracy: float = _f(0.0, "-", "bound of a gain error drawn once per run (0.025: the paper's 2.5 %)",
                         ge=0.0, le=0.5)
    zero_before_contact: bool = _f(False, "-", "arm: tare the reading in the air before the approach")
    range: float = _f(0.0, "N", "the F/T sensor's measuring range along the tool axis: a reading at or beyond "
                      "it is saturated (a safety stop), F_d and safety.force_max must be below it; 0 = not known",
                      ge=0.0, le=1e5)


class WorkpieceConfig(_Section):
    kind: Literal["curved", "complex"] = _f(
        "curved", "-", "arm: 'curved' cylinder section (aluminium) or 'complex' freeform (nickel)")
    material: Literal["auto", "aluminium", "nickel"] = _f(
        "auto", "-", "'auto': aluminium for curved, nickel for complex")
    length: float = _f(0.20, "m", "size along the part's x", gt=0.01, le=2.0)
    width: float = _f(0.15, "m", "size along the part's y", gt=0.01, le=2.0)
    radius: float = _f(0.30, "m", "curved: cylinder radius (axis along the part's y)", gt=0.0, le=100.0)
    amplitude: float = _f(0.008, "m", "complex: scale of the analytic freeform surface", ge=0.0, le=0.1)
    height_map: str = _f("", "path", "complex: a CSV or NPY grid of heights (m), rows along y; "
                         "relative to the scenario file; '' = the analytic surface")
    freeform_seed: int = _f(0, "-", "complex, analytic: 0 = the paper-like freeform; k >= 1 = another "
                            "freeform of its scales, drawn from seed k (parts a tuning never saw)", ge=0, le=1_000_000)
    position: list[float] = _f([-0.50, -0.13, 0.20], "m", "world position of the centre of the part's top (the UR5e faces -x)")
    yaw: float = _f(0.0, "rad", "rotation of the part about world z", ge=-7.0, le=7.0)
    reference: Literal["part", "flat", "estimated", "map"] = _f(
        "part", "-", "the surface the controller is told: the part, the flat plane through its centre, "
        "'estimated': that plane as the start, moved at the approach's touch to the contact point, the normal "
        "learned from the contact (estimate_normal on), or 'map': the height map reference_map (a surface an earlier "
        "pass learned: learn_surface)")
    reference_map: str = _f("", "path", "with reference = 'map': a CSV or NPY grid of heights (m), rows along y, "
                            "over the part's length x width (what learn_surface writes); relative to the scenario file")
    learn_surface: bool = _f(False, "-", "arm: keep the surface the contact finds along the path as a height map, "
                             "written beside the run's log as NAME-surface.csv (docs/surface.md)")
    map_cell: float = _f(0.002, "m", "learn_surface: the distance between the map's nodes", ge=0.0005, le=0.05)
    estimate_normal: bool = _f(False, "-", "arm: turn the tool onto the surface normal estimated from the "
                               "contact force and the path so far, about the pad's centre (docs/surface.md); on "
                               "with reference = 'estimated'")
    estimate_force_min: float = _f(0.5, "-", "the least force, as a fraction of F_d, the normal is estimated "
                                   "from (lighter: the told normal)", gt=0.0, le=2.0)
    estimate_noise_max: float = _f(15.0, "deg", "the most scatter of the measured normals the estimate is used "
                                   "with (noisier: the told normal)", gt=0.0, le=45.0)
    estimate_baseline: float = _f(0.004, "m", "the travel along the path whose chord gives the slope along the "
                                  "feed", gt=0.0, le=0.1)
    estimate_rate_max: float = _f(5.0, "deg/s", "the fastest the tool turns onto the estimated normal",
                                  gt=0.0, le=3600.0)
    estimate_tau: float = _f(0.3, "s", "the estimate's smoothing time constant", gt=0.0, le=10.0)
    reference_offset: float = _f(0.0, "m", "told minus real, along the normal (out of the part)", ge=-0.1, le=0.1)


class ToolConfig(_Section):
    mass: float = _f(0.5, "kg", "the polisher's mass (the paper's: 0.5 kg)", gt=0.0, le=20.0)
    pad_diameter: float = _f(0.0508, "m", "the pad's diameter (2 inch)", gt=0.005, le=0.5)
    length: float = _f(0.12, "m", "from the sensor's tool side to the pad face", gt=0.01, le=1.0)
    rpm: float = _f(5000.0, "1/min", "spindle speed (5000 on aluminium, 7000 on nickel in the paper)", ge=0.0, le=30000.0)
    vibration_1x: float = _f(0.4, "N", "amplitude of the vibration force at rpm/60, along the tool axis", ge=0.0, le=1e3)
    vibration_2x: float = _f(0.1, "N", "amplitude of the vibration force at 2 rpm/60", ge=0.0, le=1e3)


class PathConfig(_Section):
    kind: Literal["centerlines", "horizontal", "vertical", "raster"] = _f(
        "centerlines", "-", "the part's horizontal (x) and vertical (y) centerlines, one, or a raster")
    speed: float = _f(0.025, "m/s", "feed speed along the path", gt=0.0, le=0.5)
    accel: float = _f(0.25, "m/s^2", "acceleration of the rest-to-rest segments", gt=0.0, le=10.0)
    step_over: float = _f(0.01, "m", "raster: distance between lines", gt=0.0, le=1.0)
    margin: float = _f(0.025, "m", "distance of the path from the part's edges", ge=0.0, le=1.0)
    approach_speed: float = _f(0.02, "m/s", "speed of the guarded approach along the normal", gt=0.0, le=0.02)
    dwell: float = _f(0.5, "s", "time in contact before the path starts", ge=0.0, le=60.0)
    retreat: float = _f(0.02, "m", "distance of the retreat along the normal at the end", ge=0.0, le=0.5)


class RunConfig(_Section):
    Ts: float = _f(0.002, "s", "control period T_s", gt=0.0, le=0.1)
    duration: float = _f(10.0, "s", "simulated time", gt=0.0, le=3600.0)
    seed: int = _f(0, "-", "seed of the noise generator", ge=0)
    physics_dt: float = _f(0.001, "s", "arm: physics time step; Ts must be a whole multiple", gt=0.0, le=0.01)
    settling_band: float = _f(1.0, "N", "half-width of the band around F_d that settling_time uses", gt=0.0, le=1e4)
    steady_state_from: float | None = _f(
        None, "s", "start of the steady-state window; default: the last half of the run", ge=0.0)


class SafetyConfig(_Section):
    """[safety]: the supervisor's rules (docs/safety.md). It sits between the law and every robot."""

    force_max: float = _f(0.0, "N", "a measured force above this retreats the tool and stops the run; 0 = "
                          "force_factor F_d, never above the sensor's range or what the arm can press", ge=0.0, le=1e5)
    force_factor: float = _f(2.5, "-", "force_max = force_factor F_d when force_max = 0", ge=1.2, le=20.0)
    clamp_fraction: float = _f(0.8, "-", "above this fraction of force_max the command may not move further "
                               "into the part (clamp)", gt=0.0, le=1.0)
    speed_max: float = _f(0.25, "m/s", "the command's speed along the normal (clamped to it)", gt=0.0, le=5.0)
    accel_max: float = _f(25.0, "m/s^2", "the command's acceleration along the normal (clamped to it)", gt=0.0, le=1e4)
    tcp_speed_max: float = _f(0.5, "m/s", "the TCP target's speed: beyond it, a stop", gt=0.0, le=5.0)
    workspace_margin: float = _f(0.1, "m", "the TCP targets must stay in the part's box grown by this "
                                 "(and up to the start height plus this above it): beyond, a stop", ge=0.0, le=5.0)
    contact_lost_max: float = _f(0.5, "s", "on the path, a force below contact_level F_d for longer than this "
                                 "retreats and stops", gt=0.0, le=60.0)
    contact_level: float = _f(0.05, "-", "the fraction of F_d below which contact counts as lost", ge=0.0, le=1.0)
    stale_periods: int = _f(10, "periods", "a robot state that does not advance for this many periods: a stop",
                            ge=1, le=5000)
    frozen_periods: int = _f(50, "periods", "in contact, a wrench repeated to the bit for this many periods "
                             "(a frozen sensor): retreat and stop; 0 = not checked", ge=0, le=5000)
    spike_max: float = _f(0.0, "N", "a jump of the reading within one period above this is rejected (the law "
                          "keeps the last good one); 0 = force_max / 2", ge=0.0, le=1e5)
    spike_periods: int = _f(3, "periods", "that many rejected readings in a row: retreat and stop", ge=1, le=1000)
    overruns_max: int = _f(5, "periods", "real-time runs: that many late periods in a row: a stop", ge=1, le=5000)
    retreat_speed: float = _f(0.02, "m/s", "the speed of a safety retreat along the normal", gt=0.0, le=0.5)
    reapproach_speed: float = _f(0.0, "m/s", "arm: out of contact (the force below contact_level F_d) the command "
                                 "moves into the part no faster than this (clamp); 0 = path.approach_speed",
                                 ge=0.0, le=5.0)
    retreat_distance: float = _f(0.01, "m", "how far a safety retreat lifts the tool", gt=0.0, le=0.5)
    allow_unstable: bool = _f(False, "-", "run a loop the stability check calls unstable (the supervisor "
                              "must then catch it); false: refused before moving (exit 2)")


class FaultsConfig(_Section):
    """[faults]: faults injected between the loop and the robot, off by default (docs/safety.md)."""

    packet_loss: float = _f(0.0, "-", "the fraction of commands and of states lost (each at random)", ge=0.0, le=0.9)
    dropout_at: float = _f(0.0, "s", "from this time every command and state is lost ...", ge=0.0, le=3600.0)
    dropout_for: float = _f(0.0, "s", "... for this long; 0 = no dropout", ge=0.0, le=3600.0)
    sensor_nan_at: float = _f(0.0, "s", "from this time the wrench reads NaN; 0 = never", ge=0.0, le=3600.0)
    sensor_spike_at: float = _f(0.0, "s", "at this time one reading is multiplied by spike_factor; 0 = never",
                                ge=0.0, le=3600.0)
    spike_factor: float = _f(10.0, "-", "the factor of that spike", ge=-1e4, le=1e4)
    sensor_freeze_at: float = _f(0.0, "s", "from this time the wrench stays at its last value; 0 = never",
                                 ge=0.0, le=3600.0)
    servo_saturation: float = _f(1.0, "-", "simulated arms: the fraction of each actuator's torque limit it "
                                 "can give (1 = all)", gt=0.0, le=1.0)
    seed: int = _f(0, "-", "seed of the packet-loss draws", ge=0)


class Scenario(BaseModel):
    """One run: controller, environment, surface, robot, sensor, run. SI units throughout."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    name: str = _f("scenario", "-", "a label for outputs")
    controller: ControllerConfig = Field(default_factory=ControllerConfig)
    environment: EnvironmentConfig = Field(default_factory=EnvironmentConfig)
    surface: SurfaceConfig = Field(default_factory=SurfaceConfig)
    robot: RobotConfig = Field(default_factory=RobotConfig)
    sensor: SensorConfig = Field(default_factory=SensorConfig)
    workpiece: WorkpieceConfig = Field(default_factory=WorkpieceConfig)
    tool: ToolConfig = Field(default_factory=ToolConfig)
    path: PathConfig = Field(default_factory=PathConfig)
    run: RunConfig = Field(default_factory=RunConfig)
    safety: SafetyConfig = Field(default_factory=SafetyConfig)
    faults: FaultsConfig = Field(default_factory=FaultsConfig)
    base_dir: str = Field(".", exclude=True, description="folder that relative paths are resolved against")

    @model_validator(mode="after")
    def _cross_checks(self) -> "Scenario":
        nyquist = 0.5 / self.run.Ts
        if self.controller.filter_cutoff >= nyquist:
            raise ValueError(
                f"@controller.filter_cutoff@{self.controller.filter_cutoff}@must be below the Nyquist "
                f"frequency 1/(2 Ts) = {nyquist:g} Hz (Hz)")
        if self.run.duration < 2 * self.run.Ts:
            raise ValueError(f"@run.duration@{self.run.duration}@must be at least 2 Ts = {2 * self.run.Ts:g} s (s)")
        ss = self.run.steady_state_from
        if ss is not None and ss >= self.run.duration:
            raise ValueError(f"@run.steady_state_from@{ss}@must be below run.duration = {self.run.duration:g} s (s)")
        arm = self.robot.plant != "axis"
        if arm:
            for sec in ("surface",):
                key, value = _first_changed(sec, getattr(self, sec))
                if key:
                    raise ValueError(f"@{key}@{value!r}@applies to robot.plant = 'axis' only; "
                                     "the arm plants use [workpiece], [tool] and [path]")
            if self.robot.servo_lag != 0.0:
                raise ValueError(f"@robot.servo_lag@{self.robot.servo_lag}@applies to robot.plant = 'axis' "
                                 "only (the arm has its own joint servos); leave it at 0")
            ratio = self.run.Ts / self.run.physics_dt
            if abs(ratio - round(ratio)) > 1e-9:
                raise ValueError(f"@run.physics_dt@{self.run.physics_dt}@must divide run.Ts = {self.run.Ts:g} s "
                                 "into a whole number of steps (s)")
            if self.robot.plant == "mjcf" and not self.robot.model:
                raise ValueError("@robot.model@''@must name an MJCF file when robot.plant = 'mjcf' (path)")
            if self.environment.K_e_profile != "constant":
                raise ValueError(f"@environment.K_e_profile@{self.environment.K_e_profile!r}@applies to "
                                 "robot.plant = 'axis' only")
            if self.environment.contact == "hunt-crossley" and self.workpiece.kind == "curved":
                raise ValueError("@environment.contact@'hunt-crossley'@is not available on the curved part "
                                 "(MuJoCo's soft contact): use 'spring' or 'kelvin-voigt'")
        else:
            for sec in ("workpiece", "tool", "path"):
                key, value = _first_changed(sec, getattr(self, sec))
                if key:
                    raise ValueError(f"@{key}@{value!r}@applies to the arm plants (robot.plant = 'ur5e' "
                                     "or 'mjcf') only")
        if len(self.workpiece.position) != 3:
            raise ValueError(f"@workpiece.position@{self.workpiece.position}@must be [x, y, z] in m (m)")
        z = self.sensor.range
        if z > 0.0 and self.controller.F_d >= z:
            raise ValueError(f"@controller.F_d@{self.controller.F_d}@must be below the sensor's range "
                             f"sensor.range = {z:g} N (N)")
        if z > 0.0 and self.safety.force_max >= z:
            raise ValueError(f"@safety.force_max@{self.safety.force_max}@must be below the sensor's range "
                             f"sensor.range = {z:g} N (N)")
        fm = self.safety.force_max
        if fm > 0.0 and fm <= self.controller.F_d:
            raise ValueError(f"@safety.force_max@{fm}@must be above controller.F_d = {self.controller.F_d:g} N (N)")
        s = self.safety
        fm_eff = fm if fm > 0.0 else s.force_factor * self.controller.F_d
        if z > 0.0:
            fm_eff = min(fm_eff, z)
        if s.clamp_fraction * fm_eff <= self.controller.F_d:
            raise ValueError(f"@safety.clamp_fraction@{s.clamp_fraction}@times the force limit "
                             f"({fm_eff:.4g} N) must be above controller.F_d = {self.controller.F_d:g} N, or the "
                             f"clamp keeps the force below the set point; raise safety.clamp_fraction, "
                             f"safety.force_max or safety.force_factor (-)")
        uses_samples = "samples" in (self.surface.profile, self.surface.reference_profile)
        if uses_samples and not self.surface.samples:
            raise ValueError("@surface.samples@''@must name a CSV file when a profile is 'samples' (path)")
        return self

    # -- derived quantities ------------------------------------------------------------------
    @property
    def n_steps(self) -> int:
        """Number of control periods: round(duration / Ts)."""
        return int(round(self.run.duration / self.run.Ts))

    @property
    def steady_state_start(self) -> float:
        """Start of the steady-state window, s."""
        ss = self.run.steady_state_from
        return 0.5 * self.run.duration if ss is None else ss

    def samples_path(self) -> Path:
        """The samples CSV, resolved against the scenario file's folder."""
        return self.resolve(self.surface.samples)

    def resolve(self, path: str) -> Path:
        """A path of the scenario, resolved against the scenario file's folder."""
        p = Path(path)
        return p if p.is_absolute() else Path(self.base_dir) / p

    def to_dict(self) -> dict[str, Any]:
        """The resolved scenario as plain data (what the JSON outputs embed)."""
        return self.model_dump(mode="json")

    def with_overrides(self, overrides: Mapping[str, Any]) -> "Scenario":
        """A copy with ``{"section.key": value}`` overrides applied and validated."""
        data = self.model_dump(mode="python")
        for dotted, value in overrides.items():
            _set_dotted(data, dotted, value)
        return scenario_from_dict(data, base_dir=self.base_dir)


def _first_changed(section: str, cfg: BaseModel) -> tuple[str, Any]:
    """The first key of a section whose value differs from its default: (section.key, value)."""
    default = type(cfg)()
    for key in type(cfg).model_fields:
        if getattr(cfg, key) != getattr(default, key):
            return f"{section}.{key}", getattr(cfg, key)
    return "", None


def _set_dotted(data: dict[str, Any], dotted: str, value: Any) -> None:
    parts = dotted.split(".")
    if len(parts) == 1:
        if parts[0] not in Scenario.model_fields or parts[0] == "base_dir":
            raise ScenarioError(f"scenario error: unknown key '{dotted}'; use section.key, sections: "
                                f"{', '.join(_SECTIONS)}")
        data[parts[0]] = value
        return
    if len(parts) != 2:
        raise ScenarioError(f"scenario error: '{dotted}' is not of the form section.key")
    section, key = parts
    if section not in _SECTIONS:
        raise ScenarioError(f"scenario error: unknown section '{section}' in '{dotted}'; allowed: {', '.join(_SECTIONS)}")
    data.setdefault(section, {})[key] = value


_SECTIONS = {
    "controller": ControllerConfig,
    "environment": EnvironmentConfig,
    "surface": SurfaceConfig,
    "robot": RobotConfig,
    "sensor": SensorConfig,
    "workpiece": WorkpieceConfig,
    "tool": ToolConfig,
    "path": PathConfig,
    "run": RunConfig,
    "safety": SafetyConfig,
    "faults": FaultsConfig,
}


def _field_info(section: str | None, key: str) -> tuple[str, str]:
    """(unit, allowed) of a field, for error messages."""
    model = _SECTIONS.get(section) if section else Scenario
    if model is None or key not in model.model_fields:
        return "", ""
    info = model.model_fields[key]
    unit = (info.json_schema_extra or {}).get("unit", "")  # type: ignore[union-attr]
    return unit, _allowed_text(info)


def _allowed_text(info: Any) -> str:
    import typing

    ann = info.annotation
    if typing.get_origin(ann) is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(ann))
    parts = []
    for m in info.metadata:
        for attr, sym in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
            v = getattr(m, attr, None)
            if v is not None:
                parts.append(f"{sym} {v:g}")
    kind = {float: "a number", int: "a whole number", bool: "true or false", str: "a string"}.get(ann, "")
    if ann == float | None:
        kind = "a number"
    return (kind + (" " if kind and parts else "") + " and ".join(parts)).strip()


def _format_validation_error(err: ValidationError) -> str:
    first = err.errors()[0]
    more = len(err.errors()) - 1
    tail = f" (and {more} more error{'s' if more > 1 else ''})" if more else ""
    msg = str(first.get("msg", ""))
    if "@@@" in msg:  # from a field validator: "@@@what is allowed"
        key = ".".join(str(p) for p in first["loc"])
        return f"scenario error: {key} = {first.get('input')!r}: {msg.split('@@@', 1)[1]}{tail}"
    if "@" in msg:  # from a cross-field check: "@key@value@what is allowed"
        _, key, value, allowed = msg.split("@", 3)
        return f"scenario error: {key} = {value}: {allowed}{tail}"
    loc = [str(p) for p in first["loc"]]
    key = ".".join(loc)
    section = loc[0] if len(loc) == 2 else None
    field = loc[-1] if loc else ""
    if first["type"] == "extra_forbidden":
        model = _SECTIONS.get(section) if section else Scenario
        allowed = sorted(k for k in (model.model_fields if model else {}) if k != "base_dir")
        return f"scenario error: unknown key '{key}'; allowed keys here: {', '.join(allowed)}{tail}"
    if first["type"] in ("model_type", "dict_type") and len(loc) == 1:
        return f"scenario error: [{key}] must be a table of keys, got {first.get('input')!r}{tail}"
    unit, allowed = _field_info(section, field)
    value = first.get("input")
    unit_txt = f" ({unit})" if unit and unit != "-" else ""
    return f"scenario error: {key} = {value!r}: must be {allowed or msg}{unit_txt}{tail}"


def scenario_from_dict(data: Mapping[str, Any], base_dir: str | Path = ".") -> Scenario:
    """Validate plain data (as read from TOML) into a :class:`Scenario`, or raise ScenarioError."""
    payload = dict(data)
    payload["base_dir"] = str(base_dir)
    try:
        sc = Scenario.model_validate(payload)
    except ValidationError as err:
        raise ScenarioError(_format_validation_error(err)) from None
    if sc.workpiece.reference == "map" and not sc.workpiece.reference_map:
        raise ScenarioError("scenario error: workpiece.reference = 'map': needs workpiece.reference_map, the file "
                            "of the told heights (a CSV or NPY grid, m, rows along y)")
    for key, value in (("robot.model", sc.robot.model), ("workpiece.height_map", sc.workpiece.height_map),
                       ("workpiece.reference_map", sc.workpiece.reference_map if sc.workpiece.reference == "map" else "")):
        if value and sc.robot.plant != "axis" and (key != "robot.model" or sc.robot.plant == "mjcf") \
                and not sc.resolve(value).is_file():
            raise ScenarioError(f"scenario error: {key} = {value!r}: file not found at {sc.resolve(value)} "
                                "(relative to the scenario file)")
    if "samples" in (sc.surface.profile, sc.surface.reference_profile):
        path = sc.samples_path()
        if not path.is_file():
            raise ScenarioError(
                f"scenario error: surface.samples = {sc.surface.samples!r}: file not found at {path} "
                "(a CSV of s [m], height [m], relative to the scenario file)")
    return sc


def builtin_scenarios() -> list[str]:
    """The names of the scenarios shipped in the package (``forcetrack/data/scenarios``), which
    every command and :func:`load_scenario` take by name from any folder."""
    from importlib import resources

    folder = resources.files("forcetrack").joinpath("data", "scenarios")
    return sorted(f.name[:-5] for f in folder.iterdir() if f.name.endswith(".toml"))


def load_builtin_scenario(name: str, overrides: Mapping[str, Any] | None = None) -> Scenario:
    """A built-in scenario by name (``.toml`` optional), whatever files the current folder holds."""
    from importlib import resources

    stem = name[:-5] if name.endswith(".toml") else name
    if stem not in builtin_scenarios():
        raise ScenarioError(f"scenario error: no built-in scenario {name!r} "
                            f"(built-in: {', '.join(builtin_scenarios())})")
    with resources.as_file(resources.files("forcetrack").joinpath("data", "scenarios", f"{stem}.toml")) as p:
        return load_scenario(p, overrides)


def load_scenario(path: str | Path, overrides: Mapping[str, Any] | None = None) -> Scenario:
    """Read a scenario TOML file, apply ``section.key`` overrides, validate. ``path`` is a file, or
    the name of a built-in scenario (:func:`builtin_scenarios`, with or without ``.toml``); a file
    of that name in the current folder wins."""
    p = Path(path)
    if not p.is_file():
        name = str(path)[:-5] if str(path).endswith(".toml") else str(path)
        if "/" not in name and "\\" not in name and name in builtin_scenarios():
            return load_builtin_scenario(name, overrides)
        raise ScenarioError(f"scenario error: {str(path)!r} is neither a file nor a built-in scenario "
                            f"(built-in: {', '.join(builtin_scenarios())})")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"scenario error: {p.name} is not valid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise ScenarioError(f"scenario error: {p.name} is not a UTF-8 text file") from None
    for dotted, value in (overrides or {}).items():
        _set_dotted(data, dotted, value)
    return scenario_from_dict(data, base_dir=p.resolve().parent)


def parse_override(text: str) -> tuple[str, Any]:
    """Parse ``section.key=value``; the value is read as a TOML value, else as a bare string."""
    if "=" not in text:
        raise ScenarioError(f"override error: {text!r} is not of the form section.key=value")
    key, raw = text.split("=", 1)
    key, raw = key.strip(), raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key, value


def schema_rows() -> list[tuple[str, str, str, str, str]]:
    """(key, default, unit, allowed, description) for every key, in file order."""
    rows = []
    for name, info in Scenario.model_fields.items():
        if name in _SECTIONS or name == "base_dir":
            continue
        rows.append((name, repr(info.default), "-", _allowed_text(info), info.description or ""))
    for section, model in _SECTIONS.items():
        for key, info in model.model_fields.items():
            unit = (info.json_schema_extra or {}).get("unit", "")  # type: ignore[union-attr]
            default = info.default
            dtxt = "none" if default is None else (str(default).lower() if isinstance(default, bool) else repr(default))
            rows.append((f"{section}.{key}", dtxt, unit, _allowed_text(info), info.description or ""))
    return rows


def toml_value(v: Any) -> str:
    """A value as TOML, as ``--set KEY=VALUE`` reads it back: booleans, whole numbers, floats at
    repr precision (nan, inf, -inf), strings, lists."""
    import json
    import math

    import numpy as np

    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return repr(f) if math.isfinite(f) else str(f)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return str(v)


def simulate_command(source: str, sets: "list[str] | tuple[str, ...]") -> str:
    """The ``forcetrack simulate SOURCE --set KEY=VALUE ...`` command line (shell-quoted) that runs a
    scenario with these overrides on its own."""
    import shlex

    return " ".join(["forcetrack simulate", shlex.quote(source), *(f"--set {shlex.quote(x)}" for x in sets)])
