"""Inverse kinematics of the tcp: damped least squares on MuJoCo's site Jacobian.

One step from joint positions q toward a target pose (p_t, R_t), all in the world frame:

    e  = [p_t - p(q);  log(R_t R(q)^T)]          (m; rad: the rotation vector, world frame)
    dq = gain J^T (J J^T + lambda^2 I)^-1 e        (J: the tcp's 6 x n Jacobian, rows [linear; angular])
    dq scaled down as a whole so that |dq_i| <= max_dq;  q_new = clip(q + dq, joint range)

The control tick calls ``ik_step`` once a period, so it is written for speed (about 9 us on the
UR5e here; ``benchmark_ik_step`` measures it): MuJoCo's own mju_* routines for the 6 x 6 Cholesky
solve and the quaternion error, buffers and views into the MjData allocated once per arm and
unpacked at once, no np.cross, no np.linalg, no clip where every joint is well inside its range.
``ik_stepper`` (the loop's step) takes the quaternion error's last three routines on Python floats
(:func:`rotation_error`, the same floats to the bit).
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable

import mujoco
import numpy as np

from .arm_model import ArmModel

__all__ = ["dls_step", "pose_error", "ik_step", "ik_stepper", "rotation_error", "solve_ik", "benchmark_ik_step",
           "DEFAULT_DAMPING", "DEFAULT_MAX_DQ"]

#: lambda of the DLS step (m for the linear rows, rad for the angular: one number for both).
DEFAULT_DAMPING = 1e-2
#: Largest joint change of one step (rad or m). In a control loop pass velocity_limit * Ts.
DEFAULT_MAX_DQ = 0.1

_F64 = np.dtype(np.float64)
_ndarray = np.ndarray
# MuJoCo's routines, looked up once (the per-period step calls about fifteen of them)
_kinematics, _fwd_kinematics, _jac_site = mujoco.mj_kinematics, mujoco.mj_fwdKinematics, mujoco.mj_jacSite
_subtract = np.subtract
_sub3, _mat2quat, _neg_quat, _mul_quat, _quat2vel = (mujoco.mju_sub3, mujoco.mju_mat2Quat, mujoco.mju_negQuat,
                                                     mujoco.mju_mulQuat, mujoco.mju_quat2Vel)
_mul_mat_mat_t, _add_to_scl, _chol_factor, _chol_solve, _mul_mat_t_vec, _scl = (
    mujoco.mju_mulMatMatT, mujoco.mju_addToScl, mujoco.mju_cholFactor, mujoco.mju_cholSolve,
    mujoco.mju_mulMatTVec, mujoco.mju_scl)
_atan2, _sqrt = math.atan2, math.sqrt
_PI, _MINUS_TWO_PI = math.pi, -2.0 * math.pi
#: mjMINVAL: below it mju_normalize3 gives the x axis
_MINVAL = 1e-15


def rotation_error(a: Any, c: Any) -> tuple[float, float, float]:
    """The rotation vector (rad, angle in (-pi, pi]) of the quaternion a * conj(c), for unit
    quaternions a and c (w, x, y, z; four floats each): what ``mju_negQuat(cn, c)``,
    ``mju_mulQuat(e, a, cn)``, ``mju_quat2Vel(r, e, 1.0)`` write into r, on Python floats: the
    same operations in the same order as libmujoco (4.0.1, the version pinned) makes them, as its
    compiler arranged them (read from its machine code: each component of the product is
    (a0 b_i +- a1 b_j) + (+-a2 b_k +- a3 b_l)), so the same floats to the bit (a NaN's sign
    aside; tests/test_loop_fast.py holds them equal on random and odd inputs). Three calls into
    MuJoCo cost more than this arithmetic in the per-period IK step (``ik_stepper``)."""
    a0, a1, a2, a3 = a
    c0, c1, c2, c3 = c
    b1, b2, b3 = -c1, -c2, -c3  # mju_negQuat: conj(c) = (c0, b1, b2, b3)
    # mju_mulQuat(e, a, conj(c))
    e0 = (a0 * c0 - a1 * b1) + (-a2 * b2 + -a3 * b3)
    e1 = (a0 * b1 + a1 * c0) + (a2 * b3 + -a3 * b2)
    e2 = (a0 * b2 - a1 * b3) + (a2 * c0 + a3 * b1)
    e3 = (a0 * b3 + a1 * b2) + (-a2 * b1 + a3 * c0)
    # mju_quat2Vel(r, e, 1): the axis normalised (mju_normalize3), twice atan2(|axis|, e0) wrapped
    # into (-pi, pi], times the axis (the division by dt = 1 changes nothing)
    norm = _sqrt(e1 * e1 + e2 * e2 + e3 * e3)
    speed = _atan2(norm, e0)
    speed = speed + speed
    if speed > _PI:
        speed = speed + _MINUS_TWO_PI
    if norm < _MINVAL:  # the axis (1, 0, 0)
        return speed, 0.0 * speed, 0.0 * speed
    inv = 1.0 / norm
    return e1 * inv * speed, e2 * inv * speed, e3 * inv * speed


def dls_step(J: np.ndarray, err6: np.ndarray, damping: float) -> np.ndarray:
    """dq = J^T (J J^T + damping^2 I)^-1 err6 (a linear solve, not an inverse).

    J: (m, n) Jacobian; err6: (m,) task error; damping: lambda, in the task's units. The reference
    implementation (numpy); ``ik_step`` computes the same with preallocated buffers.
    """
    J = np.asarray(J, dtype=float)
    A = J @ J.T
    A[np.diag_indices_from(A)] += damping * damping
    return J.T @ np.linalg.solve(A, np.asarray(err6, dtype=float))


class _Work:
    """Buffers of one arm's IK (allocated once, reused every step)."""

    def __init__(self, arm: ArmModel) -> None:
        nv, n = arm.model.nv, arm.n
        self.jac = np.zeros((6, nv))
        self.jacp, self.jacr = self.jac[:3], self.jac[3:]
        self.all_dofs = nv == n and bool(np.all(arm.dof_adr == np.arange(n)))
        self.A = np.zeros((6, 6))
        self.A_flat = self.A.reshape(36)
        self.eye_flat = np.eye(6).reshape(36)
        self.err = np.zeros(6)
        self.err_p, self.err_r = self.err[:3], self.err[3:]  # views: mju_* write into err
        self.y = np.zeros(6)
        self.dq = np.zeros(n)
        self.qc = np.zeros(4)
        self.qt = np.zeros(4)
        self.qcn = np.zeros(4)
        self.qe = np.zeros(4)
        self.tmat = np.zeros(9)
        self.lo = arm.jnt_range[:, 0].copy()
        self.hi = arm.jnt_range[:, 1].copy()
        self.clip = bool(np.any(np.isfinite(self.lo)) or np.any(np.isfinite(self.hi)))
        # q inside [max(lo), min(hi)] everywhere: inside every joint's range (no clip needed)
        self.inner = (float(np.max(self.lo)), float(np.min(self.hi))) if n else (-math.inf, math.inf)
        qa = arm.qpos_adr
        self.qslice = slice(int(qa[0]), int(qa[0]) + n) if np.all(np.diff(qa) == 1) else qa
        self.data = None  # the MjData the views below are of
        self.xpos = self.xmat = None


def _bind(w: _Work, arm: ArmModel, data: mujoco.MjData) -> None:
    """Views into data's arrays (cached for the last data used), and everything ``ik_step`` reads
    in one tuple (unpacked at once: cheaper than an attribute each)."""
    w.data = data
    w.xpos, w.xmat = data.site_xpos[arm.tcp_site], data.site_xmat[arm.tcp_site]
    qpos = data.qpos[w.qslice] if isinstance(w.qslice, slice) else None  # a view
    J = w.jac if w.all_dofs else None
    w.fast = (arm.model, arm.tcp_site, qpos, w.xpos, w.xmat, w.err, w.err_p, w.err_r, w.qc, w.qt, w.qcn,
              w.qe, w.jacp, w.jacr, J, w.A, w.A_flat, w.eye_flat, w.y, w.dq, w.clip, w.inner)


def _work(arm: ArmModel) -> _Work:
    w = arm.__dict__.get("_ik_work")
    if w is None:
        w = _Work(arm)
        arm.__dict__["_ik_work"] = w
    return w


def _error_at(arm: ArmModel, data: mujoco.MjData, w: _Work, q, target_pos, target_rot) -> None:
    """Kinematics of data at q, then w.err = [p_t - p; rotation vector of R_t R^T] (world)."""
    data.qpos[w.qslice] = q
    _kinematics(arm.model, data)
    if w.data is not data:
        _bind(w, arm, data)
    _sub3(w.err_p, target_pos, w.xpos)  # p_t - p
    _mat2quat(w.qc, w.xmat)
    if type(target_rot) is np.ndarray and target_rot.dtype is _F64:
        _mat2quat(w.qt, target_rot.reshape(9))  # a view where it is contiguous
    else:
        w.tmat[:] = np.reshape(target_rot, 9)
        _mat2quat(w.qt, w.tmat)
    _neg_quat(w.qcn, w.qc)
    _mul_quat(w.qe, w.qt, w.qcn)  # R_t R^T as a quaternion
    _quat2vel(w.err_r, w.qe, 1.0)  # its rotation vector, angle in (-pi, pi]


def pose_error(arm: ArmModel, data: mujoco.MjData, q, target_pos, target_rot) -> np.ndarray:
    """(6,) error [p_t - p(q) (m); rotation vector of R_t R(q)^T (rad)] of the tcp, world frame.
    data is a scratch MjData of arm.model (its qpos is overwritten)."""
    w = _work(arm)
    _error_at(arm, data, w, q, target_pos, target_rot)
    return w.err.copy()


def ik_step(arm: ArmModel, data: mujoco.MjData | None, q, target_pos, target_rot,
            damping: float = DEFAULT_DAMPING, max_dq=DEFAULT_MAX_DQ, gain: float = 1.0) -> np.ndarray:
    """One DLS step from arm joints q (n,) toward the tcp pose (target_pos (3,) m, target_rot (3, 3)).

    data: a scratch MjData of arm.model whose qpos is overwritten (None: ``arm.scratch``); never
    the simulation's data. damping: lambda (m / rad). max_dq: largest |dq_i| (rad or m; a float or
    one per joint); the step is scaled as a whole, keeping its direction. gain: fraction of the
    step taken (1 = full Gauss-Newton-like step). Returns q_new (n,), within the joint limits.
    """
    if data is None:
        data = arm.scratch
    if not isinstance(max_dq, float):
        max_dq = float(max_dq) if np.ndim(max_dq) == 0 else np.asarray(max_dq, dtype=float)
    damping, gain = float(damping), float(gain)
    w = arm.__dict__.get("_ik_work") or _work(arm)
    if w.data is not data:
        _bind(w, arm, data)
    (m, site, qpos, xpos, xmat, err, err_p, err_r, qc, qt, qcn, qe, jacp, jacr, J, A, A_flat, eye_flat, y,
     dq, clip, inner) = w.fast
    # _error_at(), with MuJoCo's comPos (which mj_jacSite needs) in the same call as the kinematics
    if qpos is not None:
        qpos[:] = q
    else:
        data.qpos[w.qslice] = q
    _fwd_kinematics(m, data)
    _sub3(err_p, target_pos, xpos)  # p_t - p
    _mat2quat(qc, xmat)
    if type(target_rot) is np.ndarray and target_rot.dtype is _F64:
        _mat2quat(qt, target_rot.reshape(9))  # a view where it is contiguous
    else:
        w.tmat[:] = np.reshape(target_rot, 9)
        _mat2quat(qt, w.tmat)
    _neg_quat(qcn, qc)
    _mul_quat(qe, qt, qcn)  # R_t R^T as a quaternion
    _quat2vel(err_r, qe, 1.0)  # its rotation vector, angle in (-pi, pi]
    # the DLS step
    _jac_site(m, data, jacp, jacr, site)
    if J is None:
        J = np.ascontiguousarray(w.jac[:, arm.dof_adr])
    _mul_mat_mat_t(A, J, J)
    _add_to_scl(A_flat, eye_flat, damping * damping)
    _chol_factor(A, 0.0)
    _chol_solve(y, A, err)
    _mul_mat_t_vec(dq, J, y)
    if gain != 1.0:
        dq *= gain
    if isinstance(max_dq, float):
        d = dq.tolist()
        big = max(-min(d), max(d))  # max |dq_i|
        if big > max_dq:
            _scl(dq, dq, max_dq / big)
    else:
        big = float(np.max(np.abs(dq) / max_dq))
        if big > 1.0:
            dq /= big
    q_new = dq + q
    if clip:
        ql = q_new.tolist()
        lo, hi = inner
        # where every entry is inside every joint's range the clip changes nothing (a NaN first
        # entry fails the test; a NaN elsewhere is kept, as np.maximum / np.minimum keep it)
        if not (ql and min(ql) >= lo and max(ql) <= hi):
            np.maximum(q_new, w.lo, out=q_new)
            np.minimum(q_new, w.hi, out=q_new)
    return q_new


def ik_stepper(arm: ArmModel, data: mujoco.MjData | None = None, damping: float = DEFAULT_DAMPING,
               max_dq: float = DEFAULT_MAX_DQ) -> Callable[[np.ndarray, Any, Any], np.ndarray]:
    """``ik_step`` with its settings fixed, for a control loop: ``step(q, target_pos, target_quat)``
    returns what ``ik_step(arm, data, q, target_pos, R, damping, max_dq)`` does, bit for bit, where
    target_quat (w, x, y, z: a float64 array, or four floats) is ``mju_mat2Quat`` of R.

    ik_step's checks and conversions are made here, once: max_dq is one float and the gain 1, the
    buffers and the views into data are the step's own (data: a scratch MjData of arm.model, None:
    ``arm.scratch``), read from the closure. Taking the quaternion saves ik_step's conversion of R
    (and the caller's of its quaternion into R).
    """
    if data is None:
        data = arm.scratch
    w = _Work(arm)  # its own buffers: a step never shares them with ik_step's
    m, site = arm.model, arm.tcp_site
    xpos, xmat = data.site_xpos[site], data.site_xmat[site]
    qslice = w.qslice
    qpos = data.qpos[qslice] if isinstance(qslice, slice) else None  # a view
    jac, jacp, jacr, A, A_flat, eye_flat = w.jac, w.jacp, w.jacr, w.A, w.A_flat, w.eye_flat
    err, err_p, qc, y, dq = w.err, w.err_p, w.qc, w.y, w.dq
    J = jac if w.all_dofs else None
    dof_adr = arm.dof_adr
    damping = float(damping)
    damping2 = damping * damping
    max_dq = float(max_dq)
    neg_max_dq = -max_dq
    clip, (inner_lo, inner_hi), lo, hi = w.clip, w.inner, w.lo, w.hi

    def step(q: np.ndarray, target_pos: Any, target_quat: Any) -> np.ndarray:
        # ik_step from its kinematics on (the same calls in the same order)
        if qpos is not None:
            qpos[:] = q
        else:
            data.qpos[qslice] = q
        _fwd_kinematics(m, data)
        _subtract(target_pos, xpos, err_p)  # p_t - p: mju_sub3's differences, by numpy (a cheaper call)
        _mat2quat(qc, xmat)
        # R_t R^T as a quaternion and its rotation vector: ik_step's mju_negQuat, mju_mulQuat and
        # mju_quat2Vel, on floats (rotation_error), into err's last three entries
        err[3], err[4], err[5] = rotation_error(
            target_quat.tolist() if type(target_quat) is _ndarray else target_quat, qc.tolist())
        _jac_site(m, data, jacp, jacr, site)
        Jd = J if J is not None else np.ascontiguousarray(jac[:, dof_adr])
        _mul_mat_mat_t(A, Jd, Jd)
        _add_to_scl(A_flat, eye_flat, damping2)
        _chol_factor(A, 0.0)
        _chol_solve(y, A, err)
        _mul_mat_t_vec(dq, Jd, y)
        # ik_step's two tests, each entry compared in a loop first (min() and max() of a short
        # list cost more than the loop): where no entry is out of bounds, ik_step's tests change
        # nothing either (a NaN entry neither scales the step nor changes in the clip)
        d = dq.tolist()
        for v in d:
            if v > max_dq or v < neg_max_dq:  # one out of bounds: ik_step's test itself
                big = max(-min(d), max(d))  # max |dq_i|
                if big > max_dq:
                    _scl(dq, dq, max_dq / big)
                break
        q_new = dq + q
        if clip:
            for v in q_new.tolist():
                if v < inner_lo or v > inner_hi:  # one out of every joint's range: the clip
                    np.maximum(q_new, lo, out=q_new)
                    np.minimum(q_new, hi, out=q_new)
                    break
        return q_new

    return step


def solve_ik(arm: ArmModel, target_pos, target_rot, q0, tol: float = 1e-6, iters: int = 100,
             damping: float = DEFAULT_DAMPING, max_dq=DEFAULT_MAX_DQ) -> tuple[np.ndarray, bool, np.ndarray]:
    """Iterate ``ik_step`` from q0 until |position error| < tol (m) and |rotation error| < tol (rad).

    Runs on ``arm.scratch``. Returns (q, converged, err): the last q (within the joint limits),
    whether both errors fell below tol within ``iters`` steps, and err (6,) = ``pose_error`` at q
    [position (m); rotation vector (rad)]. A target that needs a joint beyond its limit ends with
    that joint at the limit and converged False.
    """
    data = arm.scratch
    w = _work(arm)
    if not isinstance(max_dq, float):
        max_dq = float(max_dq) if np.ndim(max_dq) == 0 else np.asarray(max_dq, dtype=float)
    q = np.array(q0, dtype=float)
    for _ in range(iters):
        _error_at(arm, data, w, q, target_pos, target_rot)
        e = w.err
        if math.hypot(e[0], e[1], e[2]) < tol and math.hypot(e[3], e[4], e[5]) < tol:
            return q, True, e.copy()
        q = ik_step(arm, data, q, target_pos, target_rot, damping, max_dq, 1.0)
    err = pose_error(arm, data, q, target_pos, target_rot)
    ok = bool(np.linalg.norm(err[:3]) < tol and np.linalg.norm(err[3:]) < tol)
    return q, ok, err


def benchmark_ik_step(arm: ArmModel | None = None, n: int = 5000, repeats: int = 5) -> float:
    """Median time of one ``ik_step`` in microseconds (UR5e near HOME_Q by default)."""
    from .arm_model import build_arm
    from .ur5e import HOME_Q

    if arm is None:
        arm = build_arm()
    q0 = HOME_Q if arm.n == 6 else np.zeros(arm.n)
    p, R = arm.fk(np.asarray(q0) + 0.01)
    q = np.asarray(q0, dtype=float).copy()
    data = arm.scratch
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(n):
            ik_step(arm, data, q, p, R)
        times.append((time.perf_counter() - t) / n * 1e6)
    return float(np.median(times))
