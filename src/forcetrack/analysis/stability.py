"""Stability: the paper's Sect. 3.3 as written, and the discrete loop that really runs.

Two analyses, side by side, because they answer different questions:

``paper_analysis(M_r, B_r, K_r)``
    Sect. 3.3 exactly: the admittance M_r dx'' + B_r dx' + K_r dx = 0 (Eq. 27) alone, its poles
    (Eq. 31), natural frequency and damping ratio, and the range of the Lyapunov cross-term phi of
    Eqs. 36-37 for which V > 0 and Vdot < 0. The environment, the sample period, the servo and the
    delay are not in it.

``loop_analysis(scenario, K_e=None, B_r=None)``
    The closed loop that ``forcetrack.run.simulate`` executes, in contact, linearised: the law the
    scenario names, as its own module linearises it (``law.linearize``, next to its ``step``: the
    semi-implicit Euler of Eqs. 14 / 25 and whatever states the law adds, e.g. Jung's Phi), the
    optional force filters, the transport delay, the position servo and the contact stiffness, as
    discrete state-space systems (python-control), closed in feedback. Poles, margins, the largest
    stable K_e and the smallest stable B_r. This module has no per-law branches; a law that cannot
    be linearised is refused (``laws.base.NotLinearizable``), never analysed as another. This is the
    answer a user needs: the paper's poles say "stable" for every positive M_r, B_r, K_r, while the
    loop with K_e >> K_r, a servo lag and one sample of delay can oscillate.

``stability_report(scenario)`` puts both in one JSON-ready dict (what the CLI prints and writes).

Units (SI throughout): M_r N s^2/m, B_r N s/m, K_r and K_e N/m (hunt-crossley: K_e in N/m^n),
F_d N, positions m, Ts s, angular frequencies rad/s, frequencies Hz, phase deg.

Axis convention: x positive into the part, the force error is F_d - F (``laws.base``).
No I/O here.
"""

from __future__ import annotations

import cmath
import math
import warnings
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any, Sequence

import numpy as np

from .. import signal
from ..errors import ForcetrackError
from ..laws import get_law
from ..laws.base import LawLinearization, NotLinearizable, OperatingPoint, Reference
from ..plants.axis import servo_alpha
from ..plants.contact import linearised_stiffness, static_penetration
from ..plants.surfaces import Profile
from ..scenario import Scenario

__all__ = [
    "PaperStability",
    "paper_analysis",
    "paper_poles",
    "lyapunov_V_matrix",
    "lyapunov_Q_matrix",
    "LinearLoop",
    "linear_loop",
    "LoopStability",
    "loop_analysis",
    "stability_report",
    "STABILITY_TOL",
    "K_E_SCAN",
    "B_R_SCAN",
]

#: A discrete pole counts as stable when |z| < 1 - STABILITY_TOL.
STABILITY_TOL = 1e-9
#: (lowest, highest) K_e of the K_e_max search, N/m (N/m^n for hunt-crossley); 20 points per decade.
K_E_SCAN = (1.0, 1e9)
#: (lowest positive, highest) B_r of the B_r_min / B_r_max search, N s/m; B_r = 0 is tried first.
B_R_SCAN = (1e-3, 1e6)
_PER_DECADE = 20


# ----------------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------------
def _json_float(x: Any) -> float | None:
    """A finite float, or None (JSON has no inf / NaN)."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _json_poles(poles: Sequence[complex]) -> list[list[float]]:
    """Complex poles as [[re, im], ...]."""
    return [[float(np.real(p)), float(np.imag(p))] for p in poles]


def _sorted_poles(poles: Any) -> tuple[complex, ...]:
    """Poles sorted by decreasing modulus, then by real part, then imaginary part (stable order)."""
    p = [complex(z) for z in np.atleast_1d(poles)]
    return tuple(sorted(p, key=lambda z: (-round(abs(z), 12), -round(z.real, 12), -z.imag)))


# ----------------------------------------------------------------------------------------------
# 1. Sect. 3.3 as written
# ----------------------------------------------------------------------------------------------
def paper_poles(M_r: float, B_r: float, K_r: float) -> tuple[complex, complex]:
    """Eq. 31: lambda = (-B_r +- sqrt(B_r^2 - 4 K_r M_r)) / (2 M_r), in 1/s (complex when needed).

    These are the roots of lambda^2 + (B_r/M_r) lambda + K_r/M_r = 0, the characteristic equation
    of A in Eq. 29. Eq. 30 as printed, lambda^2 = (B_r/M_r) lambda + (K_r/M_r), has the wrong signs
    on its right-hand side (its roots would be the negatives of Eq. 31's, i.e. unstable); Eq. 31 is
    the correct solution of det(lambda I - A) = 0.

    Returned as (slow, fast): the root with the larger real part first. The slow real root is
    computed as -2 K_r / (B_r + sqrt(B_r^2 - 4 K_r M_r)) to avoid cancellation when B_r^2 >> K_r M_r.
    """
    M_r, B_r, K_r = float(M_r), float(B_r), float(K_r)
    disc = B_r * B_r - 4.0 * K_r * M_r
    if disc >= 0.0:
        r = math.sqrt(disc)
        fast = -(B_r + r) / (2.0 * M_r)
        slow = -2.0 * K_r / (B_r + r) if B_r + r > 0.0 else (-B_r + r) / (2.0 * M_r)
        return complex(slow, 0.0), complex(fast, 0.0)
    wi = math.sqrt(-disc) / (2.0 * M_r)
    re = -B_r / (2.0 * M_r)
    return complex(re, wi), complex(re, -wi)


def lyapunov_V_matrix(M_r: float, K_r: float, phi: float) -> np.ndarray:
    """P of Eq. 36: V = 1/2 [dx, dxdot] P [dx, dxdot]^T with P = [[K_r, phi M_r], [phi M_r, M_r]].

    V in J (N m) for dx in m, dxdot in m/s; phi in 1/s.
    """
    return np.array([[K_r, phi * M_r], [phi * M_r, M_r]], dtype=float)


def lyapunov_Q_matrix(M_r: float, B_r: float, K_r: float, phi: float) -> np.ndarray:
    """Q of Eq. 37: along Eq. 27, dV/dt = -[dx, dxdot] Q [dx, dxdot]^T (W), with
    Q = [[phi K_r, phi B_r / 2], [phi B_r / 2, B_r - phi M_r]].

    The paper prints -1/2 [.]^T Q [.] on the last line of Eq. 37; the line before it,
    (-B_r + phi M_r) dxdot^2 + phi (-K_r dx^2 - B_r dx dxdot), equals -[.]^T Q [.] without the 1/2.
    The factor does not change definiteness, so the phi range is the same either way.
    """
    return np.array([[phi * K_r, 0.5 * phi * B_r], [0.5 * phi * B_r, B_r - phi * M_r]], dtype=float)


@dataclass(frozen=True)
class PaperStability:
    """Sect. 3.3's analysis of the admittance alone (Eqs. 27-37). See :func:`paper_analysis`.

    M_r N s^2/m, B_r N s/m, K_r N/m; poles in 1/s; omega_n rad/s; zeta dimensionless (inf when
    K_r = 0 < B_r, None when K_r = B_r = 0); phi in 1/s.
    """

    M_r: float
    B_r: float
    K_r: float
    poles: tuple[complex, complex]
    omega_n: float
    zeta: float | None
    stable: bool
    phi_V_max: float
    phi_Q_max: float | None
    phi_range: tuple[float, float] | None

    def __repr__(self) -> str:
        p = ", ".join(f"{z.real:.6g}{z.imag:+.6g}j" if z.imag else f"{z.real:.6g}" for z in self.poles)
        zeta = "None" if self.zeta is None else f"{self.zeta:.6g}"
        phi = "None" if self.phi_range is None else f"({self.phi_range[0]:.6g}, {self.phi_range[1]:.6g})"
        return (f"PaperStability(M_r={self.M_r:g} N s^2/m, B_r={self.B_r:g} N s/m, K_r={self.K_r:g} N/m: "
                f"poles=[{p}] 1/s, omega_n={self.omega_n:.6g} rad/s, zeta={zeta}, "
                f"stable={self.stable}, phi_range={phi} 1/s)")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: poles as [[re, im], ...], non-finite numbers as None."""
        return {
            "M_r": self.M_r, "B_r": self.B_r, "K_r": self.K_r,
            "poles": _json_poles(self.poles),
            "omega_n": _json_float(self.omega_n),
            "zeta": _json_float(self.zeta),
            "stable": self.stable,
            "phi_V_max": _json_float(self.phi_V_max),
            "phi_Q_max": _json_float(self.phi_Q_max),
            "phi_range": None if self.phi_range is None else [float(v) for v in self.phi_range],
        }


def paper_analysis(M_r: float, B_r: float, K_r: float) -> PaperStability:
    """Sect. 3.3 as written, for the admittance M_r dx'' + B_r dx' + K_r dx = 0 (Eq. 27).

    - poles (Eq. 31): lambda = (-B_r +- sqrt(B_r^2 - 4 K_r M_r)) / (2 M_r), 1/s. Eq. 30 as printed,
      lambda^2 = (B_r/M_r) lambda + K_r/M_r, has the wrong signs: Eq. 31 solves
      lambda^2 + (B_r/M_r) lambda + K_r/M_r = 0.
    - omega_n = sqrt(K_r / M_r) (rad/s), zeta = B_r / (2 sqrt(K_r M_r)).
      With K_r = 0 one pole sits at 0 and zeta is reported as ``math.inf`` (the limit, B_r > 0), or
      None when B_r = 0 too; ``to_dict`` writes inf as None (JSON has no inf).
    - stable: both poles strictly in the left half plane (K_r = 0 gives a pole at 0: not
      asymptotically stable, so False).
    - phi range of Eqs. 36-37. V = 1/2 z^T P z, P = [[K_r, phi M_r], [phi M_r, M_r]] (z = [dx, dxdot])
      is positive definite iff K_r > 0 and K_r M_r - phi^2 M_r^2 > 0, i.e. |phi| < sqrt(K_r / M_r)
      (``phi_V_max``). Along Eq. 27, dV/dt = -z^T Q z with Q = [[phi K_r, phi B_r/2],
      [phi B_r/2, B_r - phi M_r]] (the paper writes -1/2 z^T Q z; the 1/2 does not change
      definiteness). Q is positive definite iff phi K_r > 0 and
      det Q = phi [K_r B_r - phi (K_r M_r + B_r^2/4)] > 0, i.e. 0 < phi < K_r B_r / (K_r M_r + B_r^2/4)
      (``phi_Q_max``; B_r - phi M_r > 0 then follows). ``phi_range`` = (0, min of the two), or None
      when it is empty (K_r = 0 or B_r = 0). By AM-GM, K_r M_r + B_r^2/4 >= B_r sqrt(K_r M_r), so
      phi_Q_max <= phi_V_max always, with equality at critical damping B_r = 2 sqrt(K_r M_r).

    M_r > 0 (N s^2/m), B_r >= 0 (N s/m), K_r >= 0 (N/m); phi in 1/s.
    """
    M_r, B_r, K_r = float(M_r), float(B_r), float(K_r)
    if not (M_r > 0.0 and B_r >= 0.0 and K_r >= 0.0) or not all(map(math.isfinite, (M_r, B_r, K_r))):
        raise ValueError(f"paper_analysis needs M_r > 0, B_r >= 0, K_r >= 0 (finite); got "
                         f"M_r={M_r}, B_r={B_r}, K_r={K_r}")
    poles = paper_poles(M_r, B_r, K_r)
    omega_n = math.sqrt(K_r / M_r)
    if K_r > 0.0:
        zeta: float | None = B_r / (2.0 * math.sqrt(K_r * M_r))
    else:
        zeta = math.inf if B_r > 0.0 else None
    stable = all(p.real < 0.0 for p in poles)
    phi_V = math.sqrt(K_r / M_r)
    phi_Q = K_r * B_r / (K_r * M_r + 0.25 * B_r * B_r) if (K_r > 0.0 or B_r > 0.0) else None
    hi = min(phi_V, phi_Q) if phi_Q is not None else 0.0
    phi_range = (0.0, hi) if (K_r > 0.0 and B_r > 0.0 and hi > 0.0) else None
    return PaperStability(M_r, B_r, K_r, poles, omega_n, zeta, stable, phi_V, phi_Q, phi_range)


# ----------------------------------------------------------------------------------------------
# 2. The discrete loop that really runs
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Spec:
    """Everything the linear loop depends on (SI units). The law is a module of ``laws`` (its own
    ``linearize``); ``values`` its [controller] values, B_r replaced by ``B_r``."""

    Ts: float
    law: ModuleType = field(compare=False)
    values: dict[str, Any] = field(compare=False)
    B_r: float
    F_d: float
    K_e_nominal: float
    contact: str
    K_e: float
    B_e: float
    exponent: float
    alpha: float
    delay_steps: int
    filters: tuple[tuple[str, signal.Biquad], ...]  # (label, biquad), in the loop's order
    filter_cutoff: float
    X_e: float  # real surface at t = 0, m
    X_e_told: float  # told surface at t = 0, m


def _surface_at_start(scenario: Scenario, told: bool) -> float:
    """The real (or told) surface location at t = 0, m; NaN for a 'samples' profile (its heights are
    in a file, and this module does no I/O)."""
    s = scenario.surface
    kind = s.reference_profile if told else s.profile
    if kind == "samples":
        return math.nan
    prof = Profile(kind, s.amplitude, s.wavelength, s.slope, s.reference_offset if told else 0.0,
                   s.reference_tilt if told else 0.0)
    return float(np.ravel(prof.along_path(0.0, s.feed)[0])[0])


def _filter_stages(c: Any, vibration_frequency: float, Ts: float) -> tuple[tuple[str, signal.Biquad], ...]:
    """The biquads ``run.simulate`` puts on the force (``signal.force_filters``), labelled."""
    f = float(vibration_frequency)
    stages = ((f"force low-pass {c.filter_cutoff:g} Hz", signal.lowpass2(c.filter_cutoff, Ts)),
              (f"notch {f:g} Hz (Q = {c.notch_q:g})", signal.notch(f, c.notch_q, Ts)),
              (f"notch {2.0 * f:g} Hz (Q = {c.notch_q:g})", signal.notch(2.0 * f, c.notch_q, Ts)))
    return tuple((label, bq) for label, bq in stages if not signal.is_identity(bq))


def _vibration_frequency(scenario: Scenario) -> float:
    """The frequency the notches are tuned to (Hz), as the run chooses it: the tool's rpm / 60 on an
    arm (``arm_run``), ``sensor.vibration_frequency`` on the axis."""
    if scenario.robot.plant != "axis":
        return float(scenario.tool.rpm) / 60.0
    return float(scenario.sensor.vibration_frequency)


def _spec(scenario: Scenario, K_e: float | None = None, B_r: float | None = None) -> _Spec:
    c, e, r = scenario.controller, scenario.environment, scenario.robot
    Ts = scenario.run.Ts
    return _Spec(
        Ts=Ts, law=get_law(c.law), values=c.model_dump(), B_r=c.B_r if B_r is None else float(B_r),
        F_d=c.F_d, K_e_nominal=c.K_e_nominal, contact=e.contact, K_e=e.K_e if K_e is None else float(K_e),
        B_e=e.B_e, exponent=e.exponent, alpha=float(servo_alpha(r.servo_lag, Ts)),
        delay_steps=int(r.delay_steps), filters=_filter_stages(c, _vibration_frequency(scenario), Ts),
        filter_cutoff=c.filter_cutoff, X_e=_surface_at_start(scenario, False),
        X_e_told=_surface_at_start(scenario, True))


def _contact_lin(sp: _Spec) -> tuple[float, float, float]:
    """(k [N/m], b [N s/m], delta_0 [m]): the contact linearised at F = F_d (``linearised_stiffness``)
    and the static penetration there (``static_penetration``)."""
    k, b = linearised_stiffness(sp.contact, sp.F_d, sp.K_e, sp.B_e, sp.exponent)
    d0 = static_penetration(sp.contact, sp.F_d, sp.K_e, sp.exponent)
    return float(k), float(b), float(d0)


def _operating_point(sp: _Spec) -> OperatingPoint:
    """Where the law is linearised: the reference the loop gives it at t = 0 on a still surface (the
    told surface plus F_d / K_e_nominal; a law that ``USES_TRUTH`` the real surface plus the true
    penetration, as ``run.simulate`` does), and the contact linearised at F_d."""
    k, b, d0 = _contact_lin(sp)
    if getattr(sp.law, "USES_TRUTH", False):
        X_e, X_d = sp.X_e, sp.X_e + d0
    else:
        X_e, X_d = sp.X_e_told, sp.X_e_told + sp.F_d / sp.K_e_nominal
    return OperatingPoint(Reference(X_e, X_d, 0.0, 0.0), sp.F_d, sp.Ts, sp.X_e, d0, k, b)


def _refusal(law: ModuleType, why: str) -> NotLinearizable:
    return NotLinearizable(f"stability: law {law.name!r} cannot be analysed: {why}")


def _law_linearizations(sp: _Spec) -> tuple[LawLinearization, ...]:
    """The law's own linearisation(s) (``law.linearize``; several = its regimes) at this spec, B_r
    replaced through the law's ``params``. A law without one, or that refuses this configuration,
    raises NotLinearizable (a ForcetrackError: one line, exit code 2 in the CLI): no other law is
    analysed in its place."""
    from ..laws import law_params

    law = sp.law
    fn = getattr(law, "linearize", None)
    if fn is None:
        raise _refusal(law, getattr(law, "LINEARIZE_REFUSAL", "it has no linearisation (laws.base: linearize)"))
    try:
        p = law_params(law, {**sp.values, "B_r": sp.B_r}, sp.Ts)
        with np.errstate(all="ignore"):
            out = fn(p, _operating_point(sp))
    except NotLinearizable as exc:
        why = str(exc)
        prefix = f"law {law.name!r}: "
        raise _refusal(law, why[len(prefix):] if why.startswith(prefix) else why) from None
    except ZeroDivisionError:
        raise _refusal(law, f"its step is not defined at these [controller] values (a division by zero; "
                            f"B_r = {sp.B_r:g} N s/m)") from None
    lins = tuple(out) if isinstance(out, (tuple, list)) else (out,)
    for lin in lins:
        if not all(np.all(np.isfinite(m)) for m in (lin.A, lin.B, lin.C, lin.D)):
            raise _refusal(law, f"its linearisation is not finite at these [controller] values (B_r = {sp.B_r:g} N s/m)")
    return lins


def _plant_mats(sp: _Spec) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, list[str]]:
    """Delay FIFO + servo + linearised contact, affine: input X_t(k) (m), output F(k) (N, true force).

    States [X_a(k), X_a(k-1) (only if the contact is damped), q_1 .. q_d] with q_1 the oldest
    command in the FIFO (the next one ``AxisPlant.step`` pops).
    X_a(k+1) = X_a(k) + alpha (X_in - X_a(k)), X_in = q_1 (or X_t(k) without delay);
    F(k) = F_d + k (X_a(k) - X_e - delta_0) + b (X_a(k) - X_a(k-1)) / Ts.
    Returns (A, B, C, d, names) with F = C x + d."""
    k, b, d0 = _contact_lin(sp)
    d, al, Ts = sp.delay_steps, sp.alpha, sp.Ts
    damped = b != 0.0
    names = ["X_a"] + (["X_a_prev"] if damped else []) + [f"q{i + 1}" for i in range(d)]
    n = len(names)
    iq = 2 if damped else 1
    A = np.zeros((n, n))
    Bm = np.zeros((n, 1))
    A[0, 0] = 1.0 - al
    if d:
        A[0, iq] = al
        for i in range(d - 1):
            A[iq + i, iq + i + 1] = 1.0
        Bm[iq + d - 1, 0] = 1.0
    else:
        Bm[0, 0] = al
    if damped:
        A[1, 0] = 1.0
    C = np.zeros((1, n))
    C[0, 0] = k + b / Ts
    if damped:
        C[0, 1] = -b / Ts
    return A, Bm, C, sp.F_d - k * (sp.X_e + d0), names


def _filter_mats(sp: _Spec) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[str]] | None:
    """The force filters in series (direct form II transposed each): input F (N), output F_ctrl (N);
    states [z1, z2] of the first biquad, [z3, z4] of the second, ...; None without filters.
    Each has unit DC gain, so there is no affine term."""
    if not sp.filters:
        return None
    A = np.zeros((0, 0))
    Bm = np.zeros((0, 1))
    C = np.zeros((1, 0))
    D = np.ones((1, 1))
    for _, c in sp.filters:
        a_i = np.array([[-c.a1, 1.0], [-c.a2, 0.0]])
        b_i = np.array([[c.b1 - c.a1 * c.b0], [c.b2 - c.a2 * c.b0]])
        c_i = np.array([[1.0, 0.0]])
        n = A.shape[0]
        # stage i takes the previous output y = C x + D u
        A = np.block([[A, np.zeros((n, 2))], [b_i @ C, a_i]])
        Bm = np.vstack([Bm, b_i @ D])
        C = np.hstack([c.b0 * C, c_i])
        D = c.b0 * D
    names = [f"z{i + 1}" for i in range(A.shape[0])]
    return A, Bm, C, D, names


@dataclass(frozen=True)
class _Closed:
    """The closed loop in absolute coordinates: x(k+1) = A x + B F_in + c, y = C x + D F_in + e with
    y = [X_t, X_a, F, F_ctrl]; states [law, plant, filter]."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    c: np.ndarray
    e: np.ndarray
    names: tuple[str, ...]
    n_law: int
    n_plant: int


def _close(lin: LawLinearization, sp: _Spec) -> _Closed:
    """Law x (plant, filters), closed: the law's input is the filtered force plus F_in (N)."""
    Ap, Bp, Cp, dp, pnames = _plant_mats(sp)
    fm = _filter_mats(sp)
    nl, npl = lin.A.shape[0], Ap.shape[0]
    nf = 0 if fm is None else fm[0].shape[0]
    n = nl + npl + nf
    pl, fl = slice(nl, nl + npl), slice(nl + npl, n)
    # F = CF x + dp ; F_ctrl = Cu x + du
    CF = np.zeros((1, n))
    CF[0, pl] = Cp[0]
    if fm is None:
        Cu, du = CF.copy(), dp
    else:
        Af, Bf, Cf, Df, _ = fm
        Cu = Df[0, 0] * CF
        Cu[0, fl] += Cf[0]
        du = Df[0, 0] * dp
    # X_t = CX x + DX F_in + eX
    CX = np.zeros((1, n))
    CX[0, :nl] = lin.C[0]
    CX += lin.D[0, 0] * Cu
    DX = lin.D[0, 0]
    eX = lin.y_c + lin.D[0, 0] * du
    A = np.zeros((n, n))
    B = np.zeros((n, 1))
    c = np.zeros(n)
    A[:nl, :nl] = lin.A
    A[:nl] += lin.B @ Cu
    B[:nl, 0] = lin.B[:, 0]
    c[:nl] = lin.x_c + lin.B[:, 0] * du
    A[pl, pl] = Ap
    A[pl] += Bp @ CX
    B[pl, 0] = Bp[:, 0] * DX
    c[pl] = Bp[:, 0] * eX
    if fm is not None:
        A[fl, fl] = Af
        A[fl] += Bf @ CF
        c[fl] = Bf[:, 0] * dp
    C = np.vstack([CX, np.eye(n)[nl:nl + 1], CF, Cu])
    D = np.array([[DX], [0.0], [0.0], [0.0]])
    e = np.array([eX, 0.0, dp, du])
    names = (*lin.states, *pnames, *([] if fm is None else fm[4]))
    return _Closed(A, B, C, D, c, e, tuple(names), nl, npl)


@dataclass(frozen=True)
class LinearLoop:
    """The linearised discrete loop of one scenario (deviations from the equilibrium X_star, F_star).

    law: the law's own linearisation (``law.linearize``) as a discrete system, input F_ctrl (N) ->
      output X_t (m), states ``law_linearization.states`` (e.g. [X_t, Xdot_t] for Eq. 14,
      [X_t, Xdot_t, Phi, dF] for jung).
    plant: input X_t (m) -> output F (N), states [X_a, (X_a_prev), q1..qd].
    filter: F (N) -> F_ctrl (N), the force filters in series, states [z1, z2, ...], or None.
    sensor: plant then filter, X_t -> F_ctrl.
    closed_loop: the law and the sensor in feedback (``control.feedback(law, sensor, sign=+1)``: the
      law's X_t falls when F rises, so the positive-feedback connection of these two blocks is the
      physical negative feedback), with input a force added to the law's input (N) and outputs
      [X_t, X_a, F, F_ctrl]; states [law states, plant states, filter states] (``state_names``).
    open_loop: L(z) = -law(z) sensor(z), for which the loop is 1 + L = 0 (negative feedback), or the
      law's internal loop when it does not feed the force back (``LawLinearization.internal_loop``).
    X_star (m), F_star (N): the equilibrium of the affine model at t = 0 (real surface X_e); NaN
      for a 'samples' surface (not read here), which changes nothing else. ``x_star``: the whole
      equilibrium state (absolute, SI units).
    k_lin (N/m), b_lin (N s/m): the contact linearised at F_d.
    """

    law: Any
    plant: Any
    filter: Any
    sensor: Any
    closed_loop: Any
    open_loop: Any
    state_names: tuple[str, ...]
    X_star: float
    F_star: float
    X_e: float
    k_lin: float
    b_lin: float
    Ts: float
    biquad: signal.Biquad | None = None
    biquads: tuple[signal.Biquad, ...] = ()
    law_linearization: LawLinearization | None = None
    x_star: np.ndarray | None = field(default=None, repr=False, compare=False)
    n_law: int = 2
    n_plant: int = 1

    def rest_state(self, X0: float) -> np.ndarray:
        """The closed-loop deviation state when the run starts at rest with the tool at X0 (m):
        what ``law.init`` (``LawLinearization.rest_state``), ``AxisPlant.reset`` (FIFO filled with
        X0) and ``signal.chain_init`` (every filter at rest on the linear force at X0) set up,
        minus the equilibrium."""
        X0 = float(X0)
        nl, npl = self.n_law, self.n_plant
        x = np.zeros(len(self.state_names))
        x[:nl] = self.law_linearization.rest_state(X0)
        x[nl:nl + npl] = X0
        F0 = self.F_star + self.k_lin * (X0 - self.X_star)  # the linear force at rest at X0
        i = nl + npl
        for c in self.biquads:
            x[i], x[i + 1] = signal.biquad_init(c, F0)
            i += 2
        return x - self.x_star


def linear_loop(scenario: Scenario, K_e: float | None = None, B_r: float | None = None, *,
                regime: int | None = None) -> LinearLoop:
    """Build the linearised discrete loop of ``scenario`` (see :class:`LinearLoop`), optionally with
    K_e (N/m, N/m^n for hunt-crossley) and B_r (N s/m, through the law's ``params``) replaced. For a
    law with several regimes (``LoopStability.regimes``), the least stable one, or ``regime`` (its
    index in the law's ``linearize`` order)."""
    sp = _spec(scenario, K_e, B_r)
    lins = _law_linearizations(sp)
    return _build(sp, lins[_worst(sp, lins)[0] if regime is None else regime])


def _equilibrium(cl: _Closed) -> np.ndarray:
    """x* = A x* + c of the affine closed loop (absolute; NaN for a 'samples' surface)."""
    M = np.eye(cl.A.shape[0]) - cl.A
    try:
        return np.linalg.solve(M, cl.c)
    except np.linalg.LinAlgError:  # a pole at z = 1: one equilibrium of many
        return np.linalg.lstsq(M, cl.c, rcond=None)[0]


def _build(sp: _Spec, lin: LawLinearization) -> LinearLoop:
    import control

    Ts = sp.Ts
    law = control.ss(lin.A, lin.B, lin.C, lin.D, dt=Ts, inputs=["F_ctrl"], outputs=["X_t"],
                     states=list(lin.states), name="law")
    Ap, Bp, Cp, _, pnames = _plant_mats(sp)
    plant = control.ss(Ap, Bp, Cp, np.zeros((1, 1)), dt=Ts, inputs=["X_cmd"], outputs=["F"], states=pnames,
                       name="plant")
    fm = _filter_mats(sp)
    filt = None if fm is None else control.ss(fm[0], fm[1], fm[2], fm[3], dt=Ts, inputs=["F"],
                                              outputs=["F_ctrl"], states=fm[4], name="filter")
    sensor = plant if filt is None else control.series(plant, filt)
    cl = _close(lin, sp)
    closed = control.ss(cl.A, cl.B, cl.C, cl.D, dt=Ts, inputs=["F_in"], outputs=["X_t", "X_a", "F", "F_ctrl"],
                        states=list(cl.names), name="closed_loop")
    if lin.internal_loop is not None:
        L = control.ss(*lin.internal_loop, dt=Ts)
    else:
        L = -control.series(law, sensor)
    x_star = _equilibrium(cl)
    y_star = cl.C @ x_star + cl.e
    k, b, _ = _contact_lin(sp)
    bqs = tuple(bq for _, bq in sp.filters)
    return LinearLoop(law, plant, filt, sensor, closed, L, cl.names, float(y_star[1]), float(y_star[2]), sp.X_e,
                      k, b, Ts, bqs[0] if bqs else None, bqs, lin, x_star, cl.n_law, cl.n_plant)


def _lin_radius(sp: _Spec, lin: LawLinearization) -> float:
    """Spectral radius (max |z|) of the closed loop with this law linearisation."""
    return float(np.max(np.abs(np.linalg.eigvals(_close(lin, sp).A))))


def _worst(sp: _Spec, lins: Sequence[LawLinearization]) -> tuple[int, list[float]]:
    """(index of the least stable regime, spectral radius of each)."""
    radii = [_lin_radius(sp, lin) for lin in lins]
    return int(np.argmax(radii)), radii


def _radius(sp: _Spec) -> float:
    """Spectral radius of the closed loop, the largest over the law's regimes; inf where the law
    has no linearisation at this spec (a refusal, a division by zero: counts as not stable in the
    K_e and B_r searches)."""
    try:
        with np.errstate(all="ignore"):
            return max(_worst(sp, _law_linearizations(sp))[1])
    except (ForcetrackError, ZeroDivisionError, FloatingPointError, np.linalg.LinAlgError):
        return math.inf


def _is_stable(sp: _Spec) -> bool:
    return _radius(sp) < 1.0 - STABILITY_TOL


def _bisect(f_stable: Any, lo: float, hi: float, log: bool, rel: float = 1e-9) -> float:
    """The boundary between lo (f_stable True) and hi (False): returns the last stable value."""
    for _ in range(200):
        if log:
            mid = math.sqrt(lo * hi)
        else:
            mid = 0.5 * (lo + hi)
        if f_stable(mid):
            lo = mid
        else:
            hi = mid
        if hi - lo <= rel * max(abs(hi), 1e-300):
            break
    return lo


def _grid(lo: float, hi: float) -> np.ndarray:
    n = int(round(_PER_DECADE * math.log10(hi / lo))) + 1
    return np.logspace(math.log10(lo), math.log10(hi), n)


def _K_e_max(sp: _Spec) -> tuple[float | None, bool]:
    """(K_e_max, single_interval): the largest stable K_e in K_E_SCAN; math.inf if stable at the
    top of the scan; None if stable nowhere in it. single_interval: the stable grid points are
    contiguous from the bottom of the scan."""
    from dataclasses import replace

    def stable(K: float) -> bool:
        return _is_stable(replace(sp, K_e=float(K)))

    grid = _grid(*K_E_SCAN)
    flags = np.array([stable(K) for K in grid])
    if not flags.any():
        return None, False
    last = int(np.nonzero(flags)[0][-1])
    single = bool(flags[:last + 1].all())
    if last == len(grid) - 1:
        return math.inf, single
    return _bisect(stable, float(grid[last]), float(grid[last + 1]), log=True), single


def _B_r_bounds(sp: _Spec) -> tuple[float | None, float | None, bool]:
    """(B_r_min, B_r_max, marginal_at_zero) at the spec's K_e: the smallest stable B_r >= 0 in
    [0] + B_R_SCAN and the largest B_r of the stable run that starts there (math.inf if it reaches
    the top); (None, None, _) if no B_r in the scan is stable. marginal_at_zero: the loop at B_r = 0
    has |z|max within 1e-9 of 1, so B_r_min is only the tolerance floor (any B_r > 0 is stable)."""
    from dataclasses import replace

    def stable(B: float) -> bool:
        return _is_stable(replace(sp, B_r=float(B)))

    marginal = abs(_radius(replace(sp, B_r=0.0)) - 1.0) <= 1e-9
    grid = np.concatenate([[0.0], _grid(*B_R_SCAN)])
    flags = np.array([stable(B) for B in grid])
    if not flags.any():
        return None, None, marginal
    first = int(np.nonzero(flags)[0][0])
    if first == 0:
        B_min = 0.0
    else:
        # bisect between grid[first-1] (unstable) and grid[first] (stable): the smallest stable B_r
        lo_u, hi_s = float(grid[first - 1]), float(grid[first])
        use_log = lo_u > 0.0
        for _ in range(200):
            mid = math.sqrt(lo_u * hi_s) if use_log else 0.5 * (lo_u + hi_s)
            if stable(mid):
                hi_s = mid
            else:
                lo_u = mid
            if hi_s - lo_u <= 1e-9 * hi_s:
                break
        B_min = hi_s
    run_end = first
    while run_end + 1 < len(grid) and flags[run_end + 1]:
        run_end += 1
    if run_end == len(grid) - 1:
        B_max = math.inf
    else:
        B_max = _bisect(stable, float(grid[run_end]), float(grid[run_end + 1]), log=grid[run_end] > 0)
    return B_min, B_max, marginal


def _margins(L: Any, Ts: float) -> dict[str, float | None]:
    """Gain margin (factor and dB), phase margin (deg), crossover frequencies (Hz) and stability
    margin (min |1 + L|) of the discrete loop L(z), negative-feedback convention.

    From ``control.stability_margins(L, returnall=True)``, plus the Nyquist frequency 1/(2 Ts):
    L(-1) is real, and when it is negative the Nyquist plot meets the negative real axis there, a
    phase crossover that python-control's crossing search misses (it is where the ideal-servo,
    no-delay loop loses stability, with a pole leaving through z = -1). Of several gain margins the
    one closest to 1 in log terms is reported (python-control's rule), of several phase margins the
    smallest in magnitude.
    """
    import control

    out: dict[str, float | None] = {"gain_margin": None, "gain_margin_db": None, "phase_margin_deg": None,
                                    "phase_crossover_hz": None, "gain_crossover_hz": None,
                                    "stability_margin": None}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            gms, pms, sms, wpcs, wgcs, _ = (np.atleast_1d(np.asarray(v, dtype=float)) for v in
                                            control.stability_margins(L, returnall=True))
            L_nyq = complex(np.asarray(L(-1.0)).ravel()[0])
    except Exception:  # noqa: BLE001 - margins are a convenience; the poles decide stability
        return out
    w_nyq = math.pi / Ts
    gms, wpcs, sms = list(gms), list(wpcs), list(sms)
    if math.isfinite(abs(L_nyq)):
        sms.append(abs(1.0 + L_nyq))
        if L_nyq.real < 0.0 and abs(L_nyq.imag) <= 1e-9 * abs(L_nyq) and \
                not any(abs(w - w_nyq) <= 1e-6 * w_nyq for w in wpcs):
            gms.append(1.0 / abs(L_nyq))
            wpcs.append(w_nyq)
    finite = [(g, w) for g, w in zip(gms, wpcs) if math.isfinite(g) and g > 0.0]
    if finite:
        gm, wpc = min(finite, key=lambda gw: abs(math.log(gw[0])))
        out["gain_margin"] = gm
        out["gain_margin_db"] = 20.0 * math.log10(gm)
        out["phase_crossover_hz"] = wpc / (2.0 * math.pi)
    else:
        out["gain_margin"] = math.inf  # no phase crossover: the gain can grow without bound
        out["gain_margin_db"] = math.inf
    if len(pms):
        i = int(np.argmin(np.abs(pms)))
        out["phase_margin_deg"] = float(pms[i])
        out["gain_crossover_hz"] = float(wgcs[i]) / (2.0 * math.pi)
    else:
        out["phase_margin_deg"] = math.inf  # |L| never crosses 1
    if sms:
        out["stability_margin"] = float(min(sms))
    return out




@dataclass(frozen=True)
class LoopStability:
    """The discrete loop that really runs, linearised in contact. See :func:`loop_analysis`.

    Units: K_e, k_lin, K_e_max N/m (N/m^n for hunt-crossley K_e); B_r, B_r_min, B_r_max N s/m;
    poles: discrete z (dimensionless), continuous s (1/s); omega_n rad/s; frequencies Hz; phase deg.
    ``K_e_max`` / ``B_r_max``: math.inf when stable to the top of the scan, None when nothing in
    the scan is stable. ``B_r_zero_marginal``: the loop at B_r = 0 has |z|max = 1 (within 1e-9),
    so every B_r > 0 is stable and ``B_r_min`` (~ 2 M_r STABILITY_TOL / Ts) is only the tolerance
    floor. ``regimes``: (note, spectral_radius, stable) of each regime of a law that has several
    (``duan``): the loop is stable only if it is in every one, and the fields above are the least
    stable regime's.
    """

    law: str
    variant: str
    force_source: str
    Ts: float
    M_r: float
    B_r: float
    K_r: float
    K_e: float
    k_lin: float
    b_lin: float
    alpha: float
    delay_steps: int
    filter_cutoff: float
    closed_loop_poles: tuple[complex, ...]
    spectral_radius: float
    stable: bool
    dominant_pole: complex | None
    dominant_omega_n: float | None
    dominant_zeta: float | None
    continuous_poles_with_environment: tuple[complex, complex]
    gain_margin: float | None
    gain_margin_db: float | None
    phase_margin_deg: float | None
    phase_crossover_hz: float | None
    gain_crossover_hz: float | None
    stability_margin: float | None
    margins_of: str
    K_e_max: float | None
    K_e_stable_interval: bool
    B_r_min: float | None
    B_r_max: float | None
    B_r_zero_marginal: bool
    X_star: float
    F_star: float
    note: str
    loop: LinearLoop = field(repr=False, compare=False)
    regimes: tuple[tuple[str, float, bool], ...] = ()

    def __repr__(self) -> str:
        def f(x: Any, unit: str = "") -> str:
            return "None" if x is None else f"{x:.6g}{unit}"

        return (f"LoopStability({self.law}/{self.variant}/{self.force_source}: stable={self.stable}, "
                f"spectral_radius={self.spectral_radius:.9g}, GM={f(self.gain_margin)} "
                f"({f(self.gain_margin_db, ' dB')}), PM={f(self.phase_margin_deg, ' deg')}, "
                f"K_e={self.K_e:g} N/m, K_e_max={f(self.K_e_max, ' N/m')}, B_r={self.B_r:g} N s/m, "
                f"B_r_min={f(self.B_r_min, ' N s/m')}, dominant zeta={f(self.dominant_zeta)}, "
                f"omega_n={f(self.dominant_omega_n, ' rad/s')})")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: complex numbers as [re, im], non-finite numbers as None."""
        return {
            "law": self.law, "variant": self.variant, "force_source": self.force_source,
            "Ts": self.Ts, "M_r": self.M_r, "B_r": self.B_r, "K_r": self.K_r, "K_e": self.K_e,
            "k_lin": self.k_lin, "b_lin": self.b_lin, "servo_alpha": self.alpha,
            "delay_steps": self.delay_steps, "filter_cutoff": self.filter_cutoff,
            "stable": self.stable,
            "closed_loop_poles": _json_poles(self.closed_loop_poles),
            "spectral_radius": self.spectral_radius,
            "dominant_pole": None if self.dominant_pole is None else _json_poles([self.dominant_pole])[0],
            "dominant_omega_n": _json_float(self.dominant_omega_n),
            "dominant_zeta": _json_float(self.dominant_zeta),
            "continuous_poles_with_environment": _json_poles(self.continuous_poles_with_environment),
            "gain_margin": _json_float(self.gain_margin),
            "gain_margin_db": _json_float(self.gain_margin_db),
            "phase_margin_deg": _json_float(self.phase_margin_deg),
            "phase_crossover_hz": _json_float(self.phase_crossover_hz),
            "gain_crossover_hz": _json_float(self.gain_crossover_hz),
            "stability_margin": _json_float(self.stability_margin),
            "margins_of": self.margins_of,
            "K_e_max": _json_float(self.K_e_max),
            "K_e_max_unbounded": self.K_e_max is not None and math.isinf(self.K_e_max),
            "K_e_stable_interval": self.K_e_stable_interval,
            "B_r_min": _json_float(self.B_r_min),
            "B_r_max": _json_float(self.B_r_max),
            "B_r_zero_marginal": self.B_r_zero_marginal,
            "B_r_max_unbounded": self.B_r_max is not None and math.isinf(self.B_r_max),
            "X_star": _json_float(self.X_star), "F_star": _json_float(self.F_star),
            "note": self.note,
            "regimes": [{"note": n, "spectral_radius": _json_float(r), "stable": st} for n, r, st in self.regimes],
        }


def _dominant(poles: Sequence[complex], Ts: float) -> tuple[complex | None, float | None, float | None]:
    """The largest-|z| pole (upper one of a pair) and its equivalent s = ln(z)/Ts: (z, omega_n = |s|
    in rad/s, zeta = -Re(s)/|s|). None where z = 0 (a pure delay has no continuous equivalent)."""
    if not poles:
        return None, None, None
    rmax = max(abs(p) for p in poles)
    if rmax == 0.0:
        return 0j, None, None
    cands = [p for p in poles if abs(p) >= rmax * (1 - 1e-9)]
    z = max(cands, key=lambda p: (p.imag >= 0, p.real))
    s = cmath.log(z) / Ts
    wn = abs(s)
    return z, wn, (-s.real / wn if wn > 0 else None)




def _continuous_poles(lin: LawLinearization, k: float, b: float) -> tuple[complex, complex]:
    """Roots of M s^2 + (B + g b) s + (K + g k) (ideal servo, no delay, continuous time), 1/s: the
    paper's Eq. 31 with the environment in the loop, (M, B, K) and g the law's inner impedance and
    force gain (``LawLinearization.impedance``, ``force_gain``; for a law that does not feed the
    force back, g = 0 and its own K)."""
    M, B, K = lin.impedance
    g = lin.force_gain
    return paper_poles(M, B + g * b, K + g * k)


def _note(sp: _Spec, lin: LawLinearization, k: float, b: float, K_e_max: float | None, single: bool,
          marginal0: bool, stable: bool, open_loop_unstable: bool,
          regimes: Sequence[tuple[str, float, bool]]) -> str:
    """One line: how the law is linearised (its own note), then what the plant model is, then what
    the numbers mean."""
    if len(regimes) > 1:
        i = max(range(len(regimes)), key=lambda j: regimes[j][1])
        others = "; ".join(f"{n} (|z|max = {r:.6g})" for j, (n, r, _) in enumerate(regimes) if j != i)
        parts = [f"the law has {len(regimes)} regimes and the loop is stable only if it is in each; shown is "
                 f"the least stable, {regimes[i][0]} (|z|max = {regimes[i][1]:.6g}); the other: {others}"]
    else:
        parts = [lin.note]
    if lin.feeds_force:
        parts.append(f"{sp.contact} contact linearised at F_d = {sp.F_d:g} N: k = {k:.6g} N/m, b = {b:.6g} N s/m")
        if sp.contact == "spring" and not lin.uses_contact:
            parts.append("K_e enters the loop as a gain, so K_e_max ~ gain_margin * K_e when the "
                         "stable K_e form one interval")
    for label, _ in sp.filters:
        parts.append(f"{label} in the loop")
    parts.append(f"servo alpha = {sp.alpha:.6g}, {sp.delay_steps} period(s) of delay, Ts = {sp.Ts:g} s")
    parts.append("linear in contact only: contact loss, sensor noise and quantisation are not modelled")
    if open_loop_unstable:
        parts.append("the open loop L(z) itself has poles outside the unit circle (the law alone is "
                     "unstable at this Ts): the margins do not measure a distance to instability")
    elif not stable:
        parts.append("closed loop unstable: the margins describe the Nyquist crossings nearest to -1, "
                     "not a distance to stability")
    if marginal0:
        parts.append("at B_r = 0 the loop is marginally stable (|z| = 1): every B_r > 0 is stable here and "
                     f"B_r_min is only the tolerance floor ~ 2 M_r {STABILITY_TOL:g} / Ts")
    if not single and K_e_max is not None:
        parts.append("the stable K_e do not form one interval from the bottom of the scan")
    return "; ".join(parts) + "."


def loop_analysis(scenario: Scenario, K_e: float | None = None, B_r: float | None = None,
                  *, search: bool = True) -> LoopStability:
    """Stability of the discrete closed loop exactly as ``run.simulate`` executes it, in contact,
    linearised (deviations from the equilibrium; the surface motion is an exogenous input and does
    not change the poles).

    Per period k (Ts, s): the plant's force F(k) = k (X_a(k) - X_e) [+ b (X_a(k) - X_a(k-1))/Ts for
    kelvin-voigt / hunt-crossley, linearised at F_d with ``plants.contact.linearised_stiffness``];
    the reading (noise, quantisation ignored); the force filters (``signal.force_filters``: the
    low-pass and the notches); the law's step, linearised by the law itself (``law.linearize``, see
    ``laws.base.LawLinearization``: exact for the affine laws, around converged estimates, a settled
    error or an equilibrium for the others, as its note says), with input the force it is given and
    output X_t(k). The command passes ``robot.delay_steps`` periods of FIFO delay, then the servo
    X_a(k+1) = X_a(k) + alpha (X_in - X_a(k)), alpha = ``servo_alpha(servo_lag, Ts)``. A law that
    cannot be linearised raises ``laws.base.NotLinearizable`` (a ForcetrackError, one line): no
    other law is analysed in its place. A law with several regimes (``duan``) is stable only if the
    loop is in each; the numbers reported are the least stable regime's.

    Law and plant (+ filters) are discrete state-space systems (python-control), closed in feedback;
    ``stable`` = every closed-loop |z| < 1 - STABILITY_TOL. Margins from
    ``control.stability_margins`` on L(z) = -law(z) sensor(z) (negative-feedback convention), or on
    the law's internal loop when it does not feed the force back, plus the phase crossover at the
    Nyquist frequency that it misses (see ``_margins``): gain margin as a factor and in dB, phase
    margin in deg, crossover frequencies in Hz. For the spring contact and a law whose
    linearisation does not depend on the contact, K_e is a loop gain, so K_e_max = gain_margin * K_e
    when the stable K_e form one interval.

    K_e (N/m; N/m^n for hunt-crossley) and B_r (N s/m, given to the law's ``params``) override the
    scenario's. With ``search`` (default) also K_e_max (log-grid scan of K_E_SCAN + bisection on the
    pole radius, the law re-linearised at each K_e) and B_r_min / B_r_max (scan of B_R_SCAN +
    bisection, at this K_e).

    With K_r = 0 the law alone is an integrator (a pole at z = 1) but with the environment in the
    loop det(I - A_cl) != 0: the closed loop has no pole at 1 as long as k > 0.
    """
    sp = _spec(scenario, K_e, B_r)
    lins = _law_linearizations(sp)
    i_worst, radii = _worst(sp, lins)
    lin = lins[i_worst]
    loop = _build(sp, lin)
    poles = _sorted_poles(np.linalg.eigvals(np.asarray(loop.closed_loop.A)))
    rho = max(abs(p) for p in poles)
    stable = rho < 1.0 - STABILITY_TOL
    regimes = tuple((l.note, float(r), bool(r < 1.0 - STABILITY_TOL)) for l, r in zip(lins, radii))
    z_dom, wn, zeta = _dominant(poles, sp.Ts)
    m = _margins(loop.open_loop, sp.Ts)
    ol_unstable = bool(np.max(np.abs(np.linalg.eigvals(np.asarray(loop.open_loop.A)))) > 1.0 + STABILITY_TOL)
    if search:
        K_max, single = _K_e_max(sp)
        B_min, B_max, marginal0 = _B_r_bounds(sp)
    else:
        K_max, single, B_min, B_max, marginal0 = None, True, None, None, False
    c = scenario.controller
    return LoopStability(
        law=sp.law.name, variant=lin.variant, force_source=lin.force_source, Ts=sp.Ts, M_r=c.M_r, B_r=sp.B_r,
        K_r=c.K_r, K_e=sp.K_e, k_lin=loop.k_lin, b_lin=loop.b_lin, alpha=sp.alpha,
        delay_steps=sp.delay_steps, filter_cutoff=sp.filter_cutoff, closed_loop_poles=poles,
        spectral_radius=float(rho), stable=bool(stable), dominant_pole=z_dom, dominant_omega_n=wn,
        dominant_zeta=zeta, continuous_poles_with_environment=_continuous_poles(lin, loop.k_lin, loop.b_lin),
        gain_margin=m["gain_margin"], gain_margin_db=m["gain_margin_db"],
        phase_margin_deg=m["phase_margin_deg"], phase_crossover_hz=m["phase_crossover_hz"],
        gain_crossover_hz=m["gain_crossover_hz"], stability_margin=m["stability_margin"],
        margins_of=lin.internal_loop_of if lin.internal_loop is not None else "force loop (law x plant)",
        K_e_max=K_max, K_e_stable_interval=single, B_r_min=B_min, B_r_max=B_max,
        B_r_zero_marginal=bool(marginal0),
        X_star=loop.X_star, F_star=loop.F_star,
        note=_note(sp, lin, loop.k_lin, loop.b_lin, K_max, single, marginal0 and B_min is not None, bool(stable),
                   ol_unstable, regimes),
        loop=loop, regimes=regimes)


# ----------------------------------------------------------------------------------------------
# 3. The report
# ----------------------------------------------------------------------------------------------
def stability_report(scenario: Scenario) -> dict[str, Any]:
    """Both analyses of ``scenario`` as one JSON-ready dict (floats, [re, im] pairs, None).

    ``stable`` is the verdict on the loop that really runs (``loop_analysis``); ``paper_stable``,
    ``paper_poles``, ``omega_n``, ``zeta``, ``phi_range`` are Sect. 3.3's (``paper_analysis``).
    ``K_e_max`` is None when unbounded (then ``K_e_max_unbounded`` is true) or when no K_e in the scan
    is stable; ``B_r_max`` likewise.
    """
    c = scenario.controller
    pa = paper_analysis(c.M_r, c.B_r, c.K_r)
    la = loop_analysis(scenario)
    pd, ld = pa.to_dict(), la.to_dict()
    out: dict[str, Any] = {
        "stable": la.stable,
        "paper_stable": pa.stable,
        "paper_poles": pd["poles"],
        "omega_n": pd["omega_n"],
        "zeta": pd["zeta"],
        "phi_range": pd["phi_range"],
        "phi_V_max": pd["phi_V_max"],
        "phi_Q_max": pd["phi_Q_max"],
    }
    for key in ("closed_loop_poles", "spectral_radius", "dominant_pole", "dominant_omega_n",
                "dominant_zeta", "continuous_poles_with_environment", "gain_margin", "gain_margin_db",
                "phase_margin_deg", "phase_crossover_hz", "gain_crossover_hz", "stability_margin",
                "margins_of", "K_e_max", "K_e_max_unbounded", "K_e_stable_interval", "B_r_min", "B_r_max",
                "B_r_max_unbounded", "B_r_zero_marginal", "K_e", "k_lin", "b_lin", "servo_alpha",
                "delay_steps", "Ts", "law", "variant", "force_source", "note"):
        out[key] = ld[key]
    return out
