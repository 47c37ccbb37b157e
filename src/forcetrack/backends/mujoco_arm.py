"""The simulated arm as a robot: a UR5e (or your MJCF arm) in MuJoCo with the polishing tool, its
F/T sensor and a part, behind the :class:`~forcetrack.backends.base.Backend` interface.

Per control period Ts (500 Hz by default), :meth:`MujocoArm.exchange` takes a TCP pose target and

1. turns it into joint targets by one damped-least-squares IK step on MuJoCo's Jacobian
   (``plants/ik.py``; joint limits respected, joint speed limited), delayed by ``delay_steps``
   periods, for the joint position servos (or, with ``servo``, for UR's servoJ model in front of
   them, ``backends/ur_servo.py``, stepped every physics step);
2. runs physics ``Ts / physics_dt`` steps (1 ms by default) with the polisher's vibration as a real
   force on the tool (along its axis, at rpm/60 and 2 rpm/60) and, on a freeform part, the contact
   force computed from the surface (``plants.parts.PenaltyContact``);
3. returns the state: time, TCP pose, joint positions and the wrench, the force the tool feels
   from the part: the F/T reading compensated for the tool's gravity and inertia with the tool's
   acceleration (an accelerometer at its centre of mass: exact in simulation), its axial component
   read through the sensor model (``plants/sensor.py``: gain error, bias, noise, quantisation), in
   the base frame. Simulation also reports the true normal contact force (``F_true``).

Contact stiffness and damping on the curved part are set through MuJoCo's direct soft-contact
parameters: solref = (-K (1 - d) A, -B (1 - d) A) with solimp d_min = d_max = d = ``CONTACT_D`` and
A the tool body's inverse weight, which makes F = K delta + B delta_dot in quasi-static contact,
both geoms with the same parameters, elliptic friction cones (with pyramidal ones the same rule
gives about 20x the stiffness). This module knows nothing of scenarios, paths or laws.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.random import default_rng  # loaded with the backend (numpy imports it lazily), not in start()

from ..plants.arm_model import PART_CONAFFINITY, PART_CONTYPE, ArmModel, ToolNames, ToolSpec, build_arm
from ..plants.ik import ik_stepper, solve_ik
from ..plants.parts import Part, PenaltyContact
from ..plants.sensor import Sensor
from ..plants.ur5e import HOME_Q
from . import ur_servo
from .base import BackendError, PoseTarget, RobotState

__all__ = ["MujocoArmConfig", "MujocoArm", "CONTACT_D", "JOINT_SPEED"]

#: solimp impedance of the curved part's soft contact (simulation-facts.md: use 0.2-0.5).
CONTACT_D = 0.3
#: joint speed limit of the IK step, rad/s (UR5e: pi for joints 1-3; the smallest is used).
JOINT_SPEED = math.pi


@dataclass(frozen=True)
class MujocoArmConfig:
    """What the simulated robot is (SI units), built by ``runtime.build`` from a scenario.

    Ts, physics_dt: control period and physics step, s (Ts a whole multiple).
    arm: "ur5e" (built in) or "mjcf" (``model_path``, the tool attached at ``flange_site``).
    tool: the polisher on its F/T sensor; rpm (1/min) and vibration (N at 1x and 2x rpm/60).
    part: the real workpiece; contact ("spring", "kelvin-voigt", "hunt-crossley"), K_e (N/m, or
      N/m^n), B_e (N s/m), exponent n, friction (-).
    sensor: the F/T sensor's axial-force model; seed: of its noise.
    delay_steps: periods of command delay before the joint servos; ik_damping: DLS damping (m).
    start: the TCP pose the arm starts at, still.
    """

    Ts: float
    physics_dt: float
    arm: str
    model_path: Path | None
    flange_site: str
    tool: ToolSpec
    rpm: float
    vibration: tuple[float, float]
    part: Part
    contact: str
    K_e: float
    B_e: float
    exponent: float
    friction: float
    sensor: Sensor
    seed: int
    delay_steps: int
    ik_damping: float
    start: PoseTarget = field(repr=False)
    servo: Any = None  # a ur_servo.ServoConfig: UR's servoJ in the command path; None: the joint PD alone


def _cross(a: Any, b: Any) -> tuple[float, float, float]:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


_mat2quat = mujoco.mju_mat2Quat
_new_tuple = tuple.__new__
_quat2mat, _mj_step = mujoco.mju_quat2Mat, mujoco.mj_step
_contact_force = mujoco.mj_contactForce
_sin, _floor = math.sin, math.floor
_EPS = ur_servo._EPS
#: np.empty bound once (numpy's module has a __getattr__: Python does not specialise np.<name>)
_empty = np.empty


def _only_pair(m: mujoco.MjModel, g1: int, g2: int) -> bool:
    """True if geoms g1 and g2 are the only pair of m that can make a contact (no explicit pairs,
    no flexes, and no other two geoms of different bodies whose contype / conaffinity match)."""
    if m.npair or getattr(m, "nflex", 0) or g1 < 0 or g2 < 0:
        return False
    ct, ca, body = m.geom_contype.tolist(), m.geom_conaffinity.tolist(), m.geom_bodyid.tolist()
    want = {g1, g2}
    for i in range(m.ngeom):
        for j in range(i + 1, m.ngeom):
            if body[i] != body[j] and (ct[i] & ca[j] or ct[j] & ca[i]) and {i, j} != want:
                return False
    return True


def quat_to_mat(quat: Any) -> np.ndarray:
    """(3, 3) rotation matrix of a unit quaternion (w, x, y, z)."""
    m = np.empty(9)
    mujoco.mju_quat2Mat(m, np.asarray(quat, dtype=float))
    return m.reshape(3, 3)


def mat_to_quat(R: Any) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix."""
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).ravel())
    return q


class MujocoArm:
    """The simulated robot (see the module docstring). ``kind`` = "mujoco"."""

    kind = "mujoco"

    def __init__(self, cfg: MujocoArmConfig) -> None:
        self.cfg = cfg
        self.Ts = cfg.Ts
        self.n_sub = int(round(cfg.Ts / cfg.physics_dt))
        self.part = cfg.part
        self.tool = cfg.tool
        self.arm: ArmModel = build_arm(cfg.arm, cfg.model_path, cfg.flange_site, cfg.tool, extra=self._add_part)
        m = self.arm.model
        self.model, self.data = m, self.arm.data
        m.opt.timestep = cfg.physics_dt
        self.pad_geom = m.geom(self.arm.names.pad).id
        self.acc_adr = int(m.sensor_adr[m.sensor("tool_acc").id])
        self.penalty: PenaltyContact | None = None
        if cfg.part.kind == "curved":
            self.part_geom = m.geom("workpiece").id
            A = float(m.body_invweight0[self.arm.tool_body, 0])
            d = CONTACT_D
            B = cfg.B_e if cfg.contact == "kelvin-voigt" else 0.0
            for g in (self.part_geom, self.pad_geom):  # MuJoCo mixes the two geoms' parameters
                m.geom_solimp[g] = [d, d, 0.001, 0.5, 2.0]
                m.geom_solref[g] = [-cfg.K_e * (1 - d) * A, -max(B, 1e-9) * (1 - d) * A]
                m.geom_friction[g, 0] = cfg.friction
            m.opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
        else:
            self.part_geom = -1
            B = cfg.B_e if cfg.contact != "spring" else 0.0
            self.penalty = PenaltyContact(cfg.part, cfg.K_e, B, cfg.exponent, cfg.friction)
        self.omega = 2.0 * math.pi * cfg.rpm / 60.0
        self.vib = cfg.vibration
        self.delay = cfg.delay_steps
        self.damping = cfg.ik_damping
        self.max_dq = JOINT_SPEED * cfg.Ts
        self.mass = cfg.tool.mass
        self._buf6 = np.zeros(6)
        self._k = 0
        self._F_true = 0.0
        self._closed = False
        # views into data's arrays (MjData never reallocates them) and ids, for the per-period
        # code: reading them through data's attributes costs more than the arithmetic
        d, arm = self.data, self.arm
        self._tb = arm.tool_body
        self._xf = d.xfrc_applied[arm.tool_body]
        self._tcp_xmat = d.site_xmat[arm.tcp_site]
        self._tcp_xpos = d.site_xpos[arm.tcp_site]
        self._pad_xpos = d.geom_xpos[self.pad_geom]
        self._sensordata = d.sensordata
        self._ft_adr = int(arm.ft_force_adr)
        qa = np.asarray(arm.qpos_adr)
        contiguous = qa.size > 0 and bool(np.all(np.diff(qa) == 1))
        self._qpos = d.qpos[int(qa[0]):int(qa[0]) + qa.size] if contiguous else None
        self._obj_geom = int(mujoco.mjtObj.mjOBJ_GEOM)
        self._read = None
        self._lateral: _LateralNoise | None = None
        self._zeros6 = np.zeros(6)
        ids = np.asarray(arm.actuator_ids)
        self._ctrl = (d.ctrl[int(ids[0]):int(ids[0]) + ids.size]
                      if ids.size and bool(np.all(np.diff(ids) == 1)) else None)
        self._gear = np.asarray(arm.actuator_gear, dtype=float)
        self._unit_gear = bool(np.all(self._gear == 1.0))
        self._dt = float(m.opt.timestep)  # set above; m.opt.timestep costs ~0.3 us a read
        # on the curved part: every contact MuJoCo can make is the pad's on the part, so
        # contact_force() need not look at the contacts' geoms
        self._pad_part_only = self.penalty is None and _only_pair(m, self.pad_geom, self.part_geom)
        # the IK step with its settings fixed (ik_step's arithmetic, its checks made once), and
        # buffers for the target's rotation
        self._ik = ik_stepper(self.arm, self.arm.scratch, self.damping, self.max_dq)
        self._R, self._qt = np.empty(9), np.empty(4)
        # on the curved part the tool force is the vibration alone: exchange() writes it out in its
        # substep loop (unless a subclass, a recorder, overrides _apply_forces)
        self._vibration_only = self.penalty is None and type(self)._apply_forces is MujocoArm._apply_forces
        # UR's servoJ: its state as Python floats (q, qd lists, phase: ``_srv`` gives it as a
        # ur_servo.State), its tick on them (ur_servo.step's arithmetic), written out in exchange();
        # _servo_fast False runs ur_servo.step itself each substep (the reference, for the tests)
        self._sq: list[float] | None = None
        self._sqd: list[float] | None = None
        self._sph = 0.0
        # True while ctrl holds gear * _sq as the fast path last wrote it (nothing else has written
        # ctrl or the setpoint since: start(), hold() and the _srv setter clear it), so a substep
        # without a tick need not write the same values again
        self._ctrl_sq = False
        self._servo_fast = cfg.servo is not None
        self._tick = ur_servo.ticker(cfg.servo, self.arm.n) if cfg.servo is not None else None
        self._h = float(cfg.servo.internal_dt) if cfg.servo is not None else 0.0
        self._plans: dict[float, tuple[tuple[int, ...], float]] = {}

    def _phase_plan(self, ph: float) -> tuple[tuple[int, ...], float]:
        """From the servo's phase ph (s): the internal ticks ur_servo.step runs in each of a
        period's physics steps and the phase after them (step's arithmetic: the same floats), kept
        for the next period that starts at ph (a period's ticks depend on its phase alone)."""
        h, dt, ticks = self._h, self._dt, []
        ph0 = ph
        for _ in range(self.n_sub):
            ph += dt
            nt = int(_floor(ph / h + _EPS))
            if nt:
                ph -= nt * h
                if abs(ph) < _EPS * h:
                    ph = 0.0
            ticks.append(nt)
        plan = (tuple(ticks), ph)
        if len(self._plans) < 64:  # a few phases recur (one: 0.0, where h divides Ts)
            self._plans[ph0] = plan
        return plan

    @property
    def _srv(self) -> ur_servo.State | None:
        """The servo's state (None: no servo, or not started), built from its floats."""
        if self._sq is None:
            return None
        return ur_servo.State(np.array(self._sq), np.array(self._sqd), self._sph)

    @_srv.setter
    def _srv(self, state: ur_servo.State | None) -> None:
        self._ctrl_sq = False  # a new setpoint: ctrl no longer holds it
        if state is None:
            self._sq = self._sqd = None
            self._sph = 0.0
        else:
            self._sq, self._sqd, self._sph = state.q.tolist(), state.qd.tolist(), state.phase

    # -- the model ------------------------------------------------------------------------------
    def _add_part(self, spec: mujoco.MjSpec) -> None:
        tool = spec.body(ToolNames().tool_body)
        L = self.tool.tool_length
        tool.add_site(name="tool_com", pos=[0.0, 0.0, L / 2.0], size=[0.004, 0, 0], group=3)
        spec.add_sensor(name="tool_acc", type=mujoco.mjtSensor.mjSENS_ACCELEROMETER,
                        objtype=mujoco.mjtObj.mjOBJ_SITE, objname="tool_com")
        part = self.part
        cy, sy = math.cos(part.yaw / 2), math.sin(part.yaw / 2)
        wb = spec.worldbody
        if part.kind == "curved":
            # cylinder axis (local z) along the part's y: Rx(-90 deg), then the yaw about world z
            qx = (math.cos(-math.pi / 4), math.sin(-math.pi / 4), 0.0, 0.0)
            q = (cy * qx[0] - sy * qx[3], cy * qx[1] - sy * qx[2], cy * qx[2] + sy * qx[1], cy * qx[3] + sy * qx[0])
            wb.add_geom(name="workpiece", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                        size=[part.radius, part.width / 2, 0], pos=list(part.to_world((0, 0, -part.radius))),
                        quat=list(q), rgba=[0.75, 0.77, 0.8, 1], contype=PART_CONTYPE,
                        conaffinity=PART_CONAFFINITY, condim=3)
        else:  # visual only: the contact force is computed from the surface
            nx, ny = 81, 61
            xs = np.linspace(-part.length / 2, part.length / 2, nx)
            ys = np.linspace(part.width / 2, -part.width / 2, ny)  # first row at +y (simulation-facts.md)
            h = np.array([[part.surface(float(x), float(y))[0] for x in xs] for y in ys])
            lo, hi = float(h.min()), float(h.max())
            span = max(hi - lo, 1e-6)
            hf = spec.add_hfield(name="workpiece_hf", size=[part.length / 2, part.width / 2, span, 0.02],
                                 nrow=ny, ncol=nx, userdata=((h - lo) / span).ravel().tolist())
            wb.add_geom(name="workpiece", type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname=hf.name,
                        pos=list(part.to_world((0, 0, lo))), quat=[cy, 0, 0, sy],
                        rgba=[0.6, 0.62, 0.55, 1], contype=0, conaffinity=0)

    # -- Backend --------------------------------------------------------------------------------
    def start(self) -> RobotState:
        """The arm at rest at the configured start pose (IK from the UR5e's home, or the MJCF
        model's own joint positions); raises BackendError if the pose is out of reach."""
        m, d, cfg = self.model, self.data, self.cfg
        mujoco.mj_resetData(m, d)
        self._rng = default_rng(cfg.seed)
        self._sensor = cfg.sensor.with_gain_error(self._rng, ())
        # the sensor read on floats, its noise drawn from _rng in blocks (the same stream)
        self._read = self._sensor.scalar_reader(self._rng) if self._sensor.is_scalar else None
        # the lateral force components' noise (the same noise_std as the axis), from a generator of
        # its own, so the axial reading's stream is the one it always was
        std = float(np.max(np.asarray(cfg.sensor.noise_std, float)))
        self._lateral = _LateralNoise(std, cfg.seed) if std > 0.0 else None
        R = quat_to_mat(cfg.start.quat)
        q, ok, err = solve_ik(self.arm, np.asarray(cfg.start.pos, dtype=float), R,
                              HOME_Q if cfg.arm == "ur5e" else self.arm.q(d), tol=1e-9, iters=300)
        if not ok:
            raise BackendError(f"start pose out of the arm's reach (IK error {np.linalg.norm(err[:3]):.3g} m)")
        self.arm.set_joints(d, q)
        mujoco.mj_forward(m, d)
        self.q_cmd = q.copy()
        self._buf = [q.copy() for _ in range(self.delay)]
        self._k = 0
        self._F_true = 0.0
        self._hold_q: np.ndarray | None = None
        self._srv = ur_servo.init(cfg.servo, q) if cfg.servo is not None else None
        return self._state(0.0)

    def exchange(self, target: PoseTarget | None) -> RobotState:
        """One period toward ``target`` (None: hold the joints where they are commanded now)."""
        if target is None:
            q_in = self.q_cmd if self._hold_q is None else self._hold_q
        else:
            self._hold_q = None
            # the IK is given the target's rotation matrix as ik_step's quaternion of it (the
            # round trip rounds, so it is kept)
            R, qt = self._R, self._qt
            _quat2mat(R, target.quat)
            _mat2quat(qt, R)
            self.q_cmd = q_in = self._ik(self.q_cmd, target.pos, qt)
            if self.delay:
                self._buf.append(q_in)
                q_in = self._buf.pop(0)
        m, d = self.model, self.data
        if self._sq is None:  # the joint position servos follow the IK's targets directly
            ctrl = self._ctrl
            if ctrl is None:
                d.ctrl[self.arm.actuator_ids] = self.arm.actuator_gear * q_in
            elif self._unit_gear:  # gear 1 (the UR5e's): gear * q is q, copied into a view of ctrl
                ctrl[:] = q_in
            else:  # gear * q into a view of ctrl (the same products)
                np.multiply(self._gear, q_in, ctrl)
            n, dt = self.n_sub, self._dt
            k0 = self._k * n
            if self._vibration_only:  # _apply_forces(), written out (the same arithmetic)
                xf, zx, omega = self._xf, self._tcp_xmat, self.omega
                v1, v2 = self.vib
                xf[3], xf[4], xf[5] = 0.0, 0.0, 0.0  # no torque (mj_step leaves xfrc_applied as it is)
                for i in range(n):
                    w = omega * ((k0 + i) * dt)
                    fv = v1 * _sin(w) + v2 * _sin(2.0 * w + 0.5)
                    z = zx.tolist()  # the tool axis (world) is its column 2
                    xf[0], xf[1], xf[2] = fv * z[2], fv * z[5], fv * z[8]
                    _mj_step(m, d)
            else:
                tb = self._tb
                for i in range(n):
                    self._apply_forces((k0 + i) * dt, tb)
                    _mj_step(m, d)
        elif self._servo_fast:  # UR's servoJ: the general path below, written out (the same arithmetic:
            # the ticks of each substep from the phase as ur_servo.step counts them, ur_servo.ticker's
            # tick on the state's floats, the setpoint into ctrl as step's is every substep, written
            # where it changed: the general path writes the same values again)
            sq, sqd, tick = self._sq, self._sqd, self._tick
            q_t = q_in.tolist()
            n, dt = self.n_sub, self._dt
            ph = self._sph
            plan = self._plans.get(ph)
            if plan is None:
                plan = self._phase_plan(ph)
            k0 = self._k * n
            ctrl, unit = self._ctrl, self._unit_gear
            vib = self._vibration_only
            xf, zx, omega = self._xf, self._tcp_xmat, self.omega
            v1, v2 = self.vib
            tb = self._tb
            ticks = plan[0]
            written, self._ctrl_sq = self._ctrl_sq, False  # (True again once the substeps are done)
            if vib:
                xf[3], xf[4], xf[5] = 0.0, 0.0, 0.0  # no torque (mj_step leaves xfrc_applied as it is)
            for i in range(n):
                nt = ticks[i]  # ur_servo.step's ticks in this physics step; the setpoint held between
                if nt:
                    tick(sq, sqd, q_t)
                    if nt > 1:
                        for _ in range(nt - 1):
                            tick(sq, sqd, q_t)
                    written = False
                if not written:  # (after no tick since ctrl was set, the same values are there)
                    if ctrl is None:
                        d.ctrl[self.arm.actuator_ids] = self.arm.actuator_gear * np.array(sq)
                    elif unit:  # gear 1: gear * q is q
                        ctrl[:] = sq
                    else:
                        np.multiply(self._gear, np.array(sq), ctrl)
                    written = True
                if vib:  # _apply_forces(), written out (its zero torque set above)
                    w = omega * ((k0 + i) * dt)
                    fv = v1 * _sin(w) + v2 * _sin(2.0 * w + 0.5)
                    z = zx.tolist()
                    xf[0], xf[1], xf[2] = fv * z[2], fv * z[5], fv * z[8]
                else:
                    self._apply_forces((k0 + i) * dt, tb)
                _mj_step(m, d)
            self._ctrl_sq = True
            self._sph = plan[1]
        else:  # UR's servoJ (lookahead_time, gain) turns them into setpoints each physics step
            arm = self.arm
            for i in range(self.n_sub):
                q_set, self._srv = ur_servo.step(self.cfg.servo, self._srv, q_in, m.opt.timestep)
                d.ctrl[arm.actuator_ids] = arm.actuator_gear * q_set
                self._apply_forces((self._k * self.n_sub + i) * m.opt.timestep, arm.tool_body)
                mujoco.mj_step(m, d)
        self._k += 1
        return self._state(self._k * self.Ts)

    def hold(self) -> None:
        """Hold the joints at where they are now (the next exchanges with None keep them there)."""
        self._hold_q = self.arm.q(self.data).copy()
        self.data.ctrl[self.arm.actuator_ids] = self.arm.actuator_gear * self._hold_q
        self._ctrl_sq = False
        if self._srv is not None:  # the servo's setpoint stops there too
            self._srv = ur_servo.init(self.cfg.servo, self._hold_q)

    def close(self) -> None:
        if not self._closed:
            self._closed = True

    def stats(self) -> dict[str, Any]:
        return {}

    # -- physics --------------------------------------------------------------------------------
    def _apply_forces(self, t: float, tb: int) -> None:
        xf = self._xf if tb == self._tb else self.data.xfrc_applied[tb]
        zx = self._tcp_xmat  # the tool axis (world) is its column 2
        v1, v2 = self.vib
        w = self.omega * t
        fv = v1 * math.sin(w) + v2 * math.sin(2.0 * w + 0.5)
        if self.penalty is None:
            z = zx.tolist()
            xf[0], xf[1], xf[2], xf[3], xf[4], xf[5] = fv * z[2], fv * z[5], fv * z[8], 0.0, 0.0, 0.0
            return
        d = self.data
        z = zx.tolist()
        z0, z1, z2 = z[2], z[5], z[8]
        F0, F1, F2 = fv * z0, fv * z1, fv * z2
        T0 = T1 = T2 = 0.0
        v = self._buf6
        mujoco.mj_objectVelocity(self.model, d, self._obj_geom, self.pad_geom, v, 0)
        Fn, Fc, cp, _ = self.penalty.force(self._pad_xpos.tolist(), v.tolist()[3:], self.tool.pad_radius)
        self._F_true = Fn
        if Fn > 0.0:
            F0 += Fc[0]
            F1 += Fc[1]
            F2 += Fc[2]
            com = d.xipos[tb].tolist()
            T0, T1, T2 = _cross((cp[0] - com[0], cp[1] - com[1], cp[2] - com[2]), Fc)
        xf[0], xf[1], xf[2], xf[3], xf[4], xf[5] = F0, F1, F2, T0, T1, T2

    def contact_force(self) -> float:
        """The true normal contact force (N) on the pad now."""
        if self.penalty is not None:
            return self._F_true
        d = self.data
        total = 0.0
        ncon = d.ncon
        if ncon == 0:
            return total
        buf = self._buf6
        if self._pad_part_only:  # every contact is the pad's on the part
            m = self.model
            for i in range(ncon):
                mujoco.mj_contactForce(m, d, i, buf)
                total += buf.item(0)  # a float: the same value as buf[0]
            return total
        pad, part = self.pad_geom, self.part_geom
        con = d.contact
        g1, g2 = con.geom1.tolist(), con.geom2.tolist()
        for i in range(ncon):
            a, b = g1[i], g2[i]
            if (a == pad and b == part) or (a == part and b == pad):
                mujoco.mj_contactForce(self.model, d, i, buf)
                total += buf.item(0)
        return total

    def axial_force(self) -> float:
        """The F/T sensor's force along the tool axis (N, positive pushing the tool back), gravity
        and inertia compensated, before the sensor model."""
        d, arm = self.data, self.arm
        return -(self.mass * d.sensordata[self.acc_adr + 2] - d.sensordata[arm.ft_force_adr + 2])

    def _state(self, t: float) -> RobotState:
        # Python floats throughout: the same operations as on numpy's scalars, fewer conversions
        xmat = self._tcp_xmat
        R0, R1, R2, R3, R4, R5, R6, R7, R8 = xmat.tolist()
        sd = self._sensordata.tolist()
        a, f, mass = self.acc_adr, self._ft_adr, self.mass
        F_ax = -(mass * sd[a + 2] - sd[f + 2])  # axial_force()
        read = self._read
        F_axial = read(F_ax, t) if read is not None else float(self._sensor.read(F_ax, t, self._rng))
        # the compensated force in the sensor frame (ft_site is parallel to the tcp): its lateral
        # components exact, its axial one as read; the tool axis z points into the part, so the
        # force the part exerts on the tool is -F_axial along z
        fx, fy = mass * sd[a] - sd[f], mass * sd[a + 1] - sd[f + 1]
        lateral = self._lateral
        if lateral is not None:  # the sensor's noise on its lateral axes too
            nx, ny = lateral.draw()
            fx, fy = fx + nx, fy + ny
        fz = -F_axial
        wrench = self._zeros6.copy()  # [force; 0, 0, 0]
        wrench[0], wrench[1], wrench[2] = R0 * fx + R1 * fy + R2 * fz, R3 * fx + R4 * fy + R5 * fz, \
            R6 * fx + R7 * fy + R8 * fz
        quat = _empty(4)
        _mat2quat(quat, xmat)
        qpos = self._qpos
        q = qpos.copy() if qpos is not None else self.arm.q(self.data).copy()
        if self._pad_part_only:  # contact_force(), written out for the curved part
            d = self.data
            F_true = 0.0
            ncon = d.ncon
            if ncon:
                m, buf = self.model, self._buf6
                for i in range(ncon):
                    _contact_force(m, d, i, buf)
                    F_true += buf.item(0)
        else:
            F_true = self.contact_force()
        # RobotState(...) without the namedtuple's Python-level __new__ (the same tuple)
        return _new_tuple(RobotState, (t, self._tcp_xpos.copy(), quat, q, wrench, F_true, t, self._k))

    # -- simulation only ------------------------------------------------------------------------
    def true_normal_error(self, tcp: Any, quat: Any) -> float:
        """The angle (deg) between the tool axis (the TCP's z, into the part) and the real part's
        inward normal under the TCP: how far off the normal the tool stands. Simulation only (a
        robot does not know its part)."""
        part = self.part
        px, py, _ = tcp.tolist() if type(tcp) is np.ndarray else tcp
        w, x, y, z = quat.tolist() if type(quat) is np.ndarray else quat
        cs, sn = part._cs  # part.to_local() and dir_to_world(), written out (the same arithmetic)
        P = part.position
        dx, dy = px - P[0], py - P[1]
        n0, n1, nz = part.height_normal(cs * dx + sn * dy, -sn * dx + cs * dy)[1]
        nx, ny = cs * n0 - sn * n1, sn * n0 + cs * n1
        c = -((2.0 * (x * z + w * y)) * nx + (2.0 * (y * z - w * x)) * ny + (1.0 - 2.0 * (x * x + y * y)) * nz)
        return math.degrees(math.acos(1.0 if c > 1.0 else (-1.0 if c < -1.0 else c)))

    def true_surface_offset(self, p: Any, n: Any) -> float:
        """Where the real part is along the told normal n at the told point p (m, positive into the
        part): for logs and plots only (a robot does not know it)."""
        lx, ly, _ = self.part.to_local(p)
        q = self.part.to_world(self.part.point(lx, ly))
        return -((q[0] - p[0]) * n[0] + (q[1] - p[1]) * n[1] + (q[2] - p[2]) * n[2])


class _LateralNoise:
    """Gaussian noise (N, standard deviation ``std``) on the F/T sensor's two lateral force axes,
    from ``default_rng([seed, 1])`` (not the axial reading's generator), drawn in blocks."""

    def __init__(self, std: float, seed: int, block: int = 1024) -> None:
        self.std, self._rng, self._block = std, default_rng([int(seed), 1]), block
        self._buf: list[float] = []
        self._i = 0

    def draw(self) -> tuple[float, float]:
        i = self._i
        if i + 2 > len(self._buf):
            self._buf = (self.std * self._rng.standard_normal(2 * self._block)).tolist()
            i = 0
        self._i = i + 2
        return self._buf[i], self._buf[i + 1]
