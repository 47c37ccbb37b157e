"""Polishing a part along a path: the told-surface frame, the TCP targets, and the phases.

The law acts along the normal of the surface the controller is told (``told``: the part, or a flat
stand-in, shifted by ``offset`` along its normal). At path time tau the path (``paths.ToolPath``)
gives the point (x, y) on the part; the told surface gives the point p and its outward normal n
there (base frame). A command X (m, along the normal, positive into the part, 0 at the told
surface) is the TCP target p - X n with the tool axis along -n (its x axis along the part's x,
projected on the tangent plane). The measured position along the normal is X_a = -(tcp - p).n.

The phases, in order: ``settle`` (the arm hangs still; the sensor is tared over the last
``tare_window`` s), ``approach`` (guarded, at ``approach_speed`` until the force reaches
``contact_threshold`` F_d), ``dwell`` (the law holds the force at the path's start), ``track`` (the
path runs while the law acts along the normal), ``retreat`` (the tool lifts ``retreat`` m along the
normal at the approach speed). No I/O, no clock, no law: the runtime drives it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..backends.base import PoseTarget
from ..paths import ToolPath
from ..plants.parts import Part
from ..sensing import axial_force
from ..sensing import tool_axis as _axis

__all__ = ["PHASES", "TaskTimes", "PolishingTask"]

#: The task's phases, in order (the log's ``phase`` column is the index).
PHASES = ("settle", "approach", "dwell", "track", "retreat")
_DWELL, _TRACK, _RETREAT = PHASES.index("dwell"), PHASES.index("track"), PHASES.index("retreat")

_F64 = np.dtype(np.float64)
#: numpy's names the per-period code uses, bound once (numpy's module has a __getattr__, so
#: Python does not specialise ``np.<name>`` lookups: each costs a module lookup)
_ndarray, _empty = np.ndarray, np.empty


@dataclass(frozen=True)
class TaskTimes:
    """The phases' settings (SI units).

    settle: s the arm hangs still at the start; tare_window: s at its end over which the sensor is
    tared. start_gap: m above the told surface where the tool starts. approach_speed: m/s.
    contact_threshold: fraction of F_d that ends the approach. dwell: s. retreat: m.
    """

    settle: float = 0.2
    tare_window: float = 0.1
    start_gap: float = 0.005
    approach_speed: float = 0.01
    contact_threshold: float = 0.3
    dwell: float = 0.5
    retreat: float = 0.01


def _mat2quat() -> Any:
    """mujoco.mju_mat2Quat, imported on first use (this module does not need MuJoCo otherwise)."""
    global _MAT2QUAT
    if _MAT2QUAT is None:
        import mujoco

        _MAT2QUAT = mujoco.mju_mat2Quat
    return _MAT2QUAT


_MAT2QUAT: Any = None
_new_tuple = tuple.__new__
_copysign = math.copysign


def _cross(a: Any, b: Any) -> tuple[float, float, float]:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


class PolishingTask:
    """The told-surface frame along a path, and the settings of the phases (see the module doc)."""

    #: the phase a run starts in
    first_phase = PHASES.index("settle")

    def __init__(self, told: Part, offset: float, path: ToolPath, times: TaskTimes) -> None:
        self.told, self.offset, self.path, self.times = told, float(offset), path, times
        #: ``sensing.surface.NormalEstimator`` or None (:meth:`use_estimator`): with one,
        #: :meth:`observe` learns the normal from the contact and the tool stands on it
        self.estimator: Any = None
        #: ``sensing.surface_map.SurfaceMap`` or None (:meth:`learn_surface`): the surface learned
        self.surface_map: Any = None
        self.pad_radius = 0.0
        #: K_e (N/m) the told surface is moved to the approach's contact point with
        #: (:meth:`rebase_at_contact`); None: the told surface stays where it was told
        self.rebase_K: float | None = None
        #: how far the told surface moved at the contact (m, into the part; 0.0: it did not)
        self.contact_shift = 0.0
        self._n_est: Any = None  # the estimated normal the tool stands on (None: the told one)
        self._up: Any = None  # the tool's measured "up", last observed
        self._s_path = 0.0  # m travelled along the path in contact (the estimator's chord)
        self._ex = told.dir_to_world((1.0, 0.0, 0.0))
        self._quat = np.empty(4)
        self._R9 = np.empty(9)
        self._last_q: tuple[Any, Any, Any, Any] = (math.nan, math.nan, math.nan, None)  # n and its quaternion
        self._last_n: Any = None  # the normal of the last target, if a tuple (frame()'s)
        self._last: tuple[float, Any] = (math.nan, None)
        self._place = (told._cs[0], told._cs[1], told.position)  # type: ignore[attr-defined]

    def frame(self, tau: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """(p, n): the told surface point (m) and its outward unit normal at path time tau (s)."""
        last_tau, last = self._last
        if tau == last_tau:  # the path holds still (before the track phase): the same frame
            return last
        x, y, _, _, _ = self.path.at(tau)
        told = self.told
        f, nl = told.height_normal(x, y)
        # told.dir_to_world(nl) and told.to_world(...), written out (the same arithmetic)
        c, s, P = self._place
        n0, n1, n2 = nl
        n = (c * n0 - s * n1, s * n0 + c * n1, n2)
        o = self.offset
        qx, qy = x + o * n0, y + o * n1
        p = (P[0] + c * qx - s * qy, P[1] + s * qx + c * qy, P[2] + (f + o * n2))
        out = (p, n)
        self._last = (tau, out)
        return out

    def observe(self, st: Any, phase: int, F: float, tau: float) -> None:
        """With an estimator or a surface map, one period of the robot's state ``st``, the phase's
        index in ``PHASES``, the tared force along the tool axis ``F`` (N) and the path time ``tau``
        (s): in the dwell and the track the estimator learns the normal from the contact and the map
        takes the contact point; elsewhere the told normal holds. Without either the loop does not
        call it."""
        est = self.estimator
        if phase != _DWELL and phase != _TRACK:
            if phase != _RETREAT and est is not None:  # before contact: the told normal (the retreat keeps the last estimate)
                self._n_est = None
                self._s_path = 0.0
                est.reset_path()
            if self.surface_map is not None:
                self.surface_map.new_pass()
            return
        x, y, vx, vy, _ = self.path.at(tau)
        told = self.told
        _, nl = told.height_normal(x, y)
        n_told = told.dir_to_world(nl)
        a = _axis(st.tcp_quat)
        self._up = up = (-a[0], -a[1], -a[2])  # the tool's measured "up" (along_normal's pad centre)
        w = st.wrench
        f = (float(w[0]), float(w[1]), float(w[2]))
        raw = -(a[0] * f[0] + a[1] * f[1] + a[2] * f[2])  # the axial force before the tare
        z = raw - F  # the tare, along the tool axis
        f = (f[0] + z * a[0], f[1] + z * a[1], f[2] + z * a[2])
        if est is not None:
            self._s_path += math.sqrt(vx * vx + vy * vy) * est.s.Ts  # the plan's travel, m
            feed = told.dir_to_world((vx, vy, 0.0))
            k = math.sqrt(feed[0] ** 2 + feed[1] ** 2 + feed[2] ** 2)
            feed = (feed[0] / k, feed[1] / k, feed[2] / k) if k > 0.0 else (0.0, 0.0, 0.0)
            n = est.update(st.tcp_pos, f, F, feed, n_told, self._s_path)
            # until the estimator has had a normal, the told one, on the told paths (the same run)
            self._n_est = n if est.updates else None
        smap = self.surface_map
        if smap is not None:  # the contact point, on the normal the tool stands on
            n_est = self._n_est
            smap.add(st.tcp_pos, up, n_told if n_est is None else n_est, F, f)

    def rebase_at_contact(self, K_e: float) -> None:
        """Start from the approach's contact point (``workpiece.reference = 'estimated'``): when
        the guarded approach touches, the told surface moves along its normal to where the contact
        is, so that the law's X_e = 0 is the real surface there, not the told one's height. The
        contact point is the tool's position along the normal less the penetration of the force
        read at the touch, F / ``K_e`` (N/m, the law's nominal stiffness)."""
        self.rebase_K = float(K_e)

    def rebase(self, X_a: float, F: float) -> float:
        """Move the told surface to the contact (:meth:`rebase_at_contact`), given the tool's position
        X_a (m, along the normal from the told surface, into the part) and the force F (N) read at
        the touch. Returns the shift X_s = X_a - F / K_e (m, into the part): a command X along the
        normal from the old surface is X - X_s from the new one."""
        K = self.rebase_K
        if K is None:
            return 0.0
        X_s = float(X_a) - float(F) / K
        self.offset -= X_s
        self.contact_shift += X_s
        self._last = (math.nan, None)  # frame()'s cache: the surface moved
        return X_s

    def estimate_summary(self) -> dict[str, Any] | None:
        """What the task estimated of the surface (None: nothing): ``normal``, the estimator's
        summary (``sensing.surface.NormalEstimator.summary``) or None, and ``contact_shift`` (m,
        how far the told surface moved into the part at the approach's touch:
        :meth:`rebase_at_contact`) or None."""
        if self.estimator is None and self.rebase_K is None:
            return None
        return {"normal": self.estimator.summary() if self.estimator is not None else None,
                "contact_shift": self.contact_shift if self.rebase_K is not None else None}

    def learn_surface(self, surface_map: Any) -> None:
        """Keep the surface the contact finds along the path in ``surface_map``
        (``sensing.surface_map.SurfaceMap``): each period in the dwell and the track, the contact
        point under the pad's centre along the normal the tool stands on (the estimated one, with an
        estimator; else the told one). The run is the same with it as without."""
        self.surface_map = surface_map

    def use_estimator(self, estimator: Any, pad_radius: float) -> None:
        """Learn the normal from the contact (``sensing.surface.NormalEstimator``) and stand the
        tool on it. The law still acts along the told normal n, on the pad's centre (the centre of
        its sphere, ``pad_radius`` m above the face): the centre follows p - (X - r) n whatever the
        tool's orientation, and the tool turns about it, so turning the tool does not move the
        contact of a spherical pad; X_a is the measured centre's position along n, less r. Until the
        estimator has a normal (and outside the dwell and track phases) the told one holds."""
        self.estimator, self.pad_radius = estimator, float(pad_radius)
        self.target = self._target_pivot  # type: ignore[method-assign]
        self.along_normal = self._along_normal_pivot  # type: ignore[method-assign]
        self._last = (math.nan, None)

    def _target_pivot(self, p: Any, n: Any, X: float) -> PoseTarget:
        u = self._n_est
        if u is None:
            return PolishingTask.target(self, p, n, X)
        r = self.pad_radius
        k = X - r  # the pad centre c = p - (X - r) n, the TCP c - r u, the tool axis along -u
        pos, R = self.pose(p, u, 0.0)
        pos[0], pos[1], pos[2] = p[0] - k * n[0] - r * u[0], p[1] - k * n[1] - r * u[1], p[2] - k * n[2] - r * u[2]
        quat = _empty(4)
        (_MAT2QUAT or _mat2quat())(quat, R.ravel())
        return _new_tuple(PoseTarget, (pos, quat))

    def _along_normal_pivot(self, tcp: Any, p: Any, n: Any) -> float:
        up = self._up
        if self._n_est is None or up is None:
            return PolishingTask.along_normal(tcp, p, n)
        r = self.pad_radius
        c = (float(tcp[0]) + r * up[0], float(tcp[1]) + r * up[1], float(tcp[2]) + r * up[2])
        return r - ((c[0] - p[0]) * n[0] + (c[1] - p[1]) * n[1] + (c[2] - p[2]) * n[2])

    def pose(self, p: Any, n: Any, X: float) -> tuple[np.ndarray, np.ndarray]:
        """(position (3,) m, rotation (3, 3)) of the TCP for the command X (m, along -n from p),
        the tool axis along -n."""
        z = (-n[0], -n[1], -n[2])
        ex = self._ex
        dot = ex[0] * z[0] + ex[1] * z[1] + ex[2] * z[2]
        xa = (ex[0] - dot * z[0], ex[1] - dot * z[1], ex[2] - dot * z[2])
        k = 1.0 / math.sqrt(xa[0] ** 2 + xa[1] ** 2 + xa[2] ** 2)
        xa = (xa[0] * k, xa[1] * k, xa[2] * k)
        ya = _cross(z, xa)
        R = np.array([[xa[0], ya[0], z[0]], [xa[1], ya[1], z[1]], [xa[2], ya[2], z[2]]])
        pos = np.array([p[0] - X * n[0], p[1] - X * n[1], p[2] - X * n[2]])
        return pos, R

    def target(self, p: Any, n: Any, X: float) -> PoseTarget:
        """The PoseTarget (position, quaternion w, x, y, z) of :meth:`pose`."""
        # pose(), on floats into a reused buffer for the quaternion (the same arithmetic)
        n0, n1, n2 = n[0], n[1], n[2]
        l0, l1, l2, q_last = self._last_q
        same = n is self._last_n  # frame()'s own tuple again: the path holds still
        if not same and n0 == l0 and n1 == l1 and n2 == l2:  # the same normal to the bit, a zero's sign too?
            cs = _copysign
            same = ((n0 or cs(1.0, n0) == cs(1.0, l0)) and (n1 or cs(1.0, n1) == cs(1.0, l1))
                    and (n2 or cs(1.0, n2) == cs(1.0, l2)))
        if same:  # the same quaternion
            quat = q_last.copy()
        else:
            z0, z1, z2 = -n0, -n1, -n2
            ex = self._ex
            dot = ex[0] * z0 + ex[1] * z1 + ex[2] * z2
            a0, a1, a2 = ex[0] - dot * z0, ex[1] - dot * z1, ex[2] - dot * z2
            k = 1.0 / math.sqrt(a0 ** 2 + a1 ** 2 + a2 ** 2)
            a0, a1, a2 = a0 * k, a1 * k, a2 * k
            R9 = self._R9
            R9[:] = (a0, z1 * a2 - z2 * a1, z0, a1, z2 * a0 - z0 * a2, z1, a2, z0 * a1 - z1 * a0, z2)
            quat = _empty(4)
            (_MAT2QUAT or _mat2quat())(quat, R9)
            self._last_q = (n0, n1, n2, quat.copy())
        self._last_n = n if type(n) is tuple else None  # a tuple cannot have changed since
        pos = _empty(3)
        pos[0], pos[1], pos[2] = p[0] - X * n0, p[1] - X * n1, p[2] - X * n2
        return _new_tuple(PoseTarget, (pos, quat))  # PoseTarget(pos, quat), without its Python __new__

    def start_target(self) -> PoseTarget:
        """Where the tool starts: ``start_gap`` above the told surface at the path's start."""
        p, n = self.frame(0.0)
        return self.target(p, n, -self.times.start_gap)

    @staticmethod
    def sense(st: Any) -> float:
        """The force along the tool axis (N) of a robot state (``sensing.axial_force``)."""
        return axial_force(st.wrench, st.tcp_quat)

    def start_command(self, st: Any) -> float:
        """The command along the normal the run starts from: ``start_gap`` above the told surface."""
        return -self.times.start_gap

    @staticmethod
    def along_normal(tcp: Any, p: Any, n: Any) -> float:
        """X_a (m): the TCP's position along the told normal, positive into the part."""
        if type(tcp) is _ndarray and tcp.dtype is _F64:
            tcp = tcp.tolist()  # Python floats: the same values as numpy's scalars, faster
        return -((tcp[0] - p[0]) * n[0] + (tcp[1] - p[1]) * n[1] + (tcp[2] - p[2]) * n[2])

    def planned_duration(self, duration_cap: float) -> float:
        """The simulated time the task should take (s), for progress."""
        t = self.times
        return min(duration_cap, t.settle + (t.start_gap + 0.005) / t.approach_speed + t.dwell
                   + self.path.duration + t.retreat / t.approach_speed)
