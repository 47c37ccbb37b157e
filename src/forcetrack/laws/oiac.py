"""``oiac``: the online identification admittance controller (Sect. 3, Eqs. 19-25).

Stiffness identification, evaluated every period T_s from the reference the controller is given
(its X_e is the surface it is told, its X_d = X_e + F_d / K_e_nominal):

    e_ss^p = K_e (X_e - X_d) / (K_r + K_e)                                     (Eq. 19)
    Khat_e = F_d K_r / (K_r D - F_d),            D = X_e - X_d                  (Eq. 21)
    K*_e   = (K_e / K_r) Khat_e = K_e F_d / (K_r D - F_d)                       (Eq. 22)

with K_e = K_e_nominal. The closed form on the right of Eq. 22 is used so that K_r = 0 is defined.
At K_r D = F_d both are singular: there the previous estimates are held (``State.singular`` says so).
The paper reports the stiffness "as an absolute value": ``stiffness_estimate`` is |K*_e|.
Note: with D = -F_d / K_e_nominal (what X_d gives), K*_e = -K_e_nominal^2 / (K_e_nominal + K_r) for
every force and every surface; the identification returns its own assumption (REPRODUCTION.md).

Damping compensation (Eqs. 23-25):

    dF' = F_d - F*_e + c B_r Xdot_d                                             (Eqs. 23, 24)

with c = 1 if ``compensation`` else 0 (c = 0 is the paper's "before compensation"), and F*_e either
the sensor reading (``force_source = "measured"``) or the model force (``"model"``)
F*_e = |K*_e| (X_t - X_e), which on this axis (positive into the part) is Eq. 24's K*_e (X_e - X_t)
with the negative K*_e that Eq. 22 gives, i.e. the contact force the spring of Eq. 15 predicts.

Two readings of the discrete update (Eq. 25):

``as-printed`` (Eq. 25 exactly):
    Xddot_t(t) = Xddot_d(t) + (1/M_r) [ dF'(t) - B_r (Xdot_t(t-1) - 2 Xdot_d(t)) - K_r X_d(t) ]
  which counts B_r Xdot_d three times (once in dF', twice in the bracket) and uses -K_r X_d where
  Eq. 14 has -K_r (X_t - X_d). In steady tracking of a surface moving at v along the normal this
  leaves a force error of +(1 + c) B_r v (N) plus -K_r X_d.

``consistent`` (our reading): the damping feed-forward B_r Xdot_d is carried once, by dF', and
  the stiffness acts on the position error, as in Eq. 14:
    Xddot_t(t) = Xddot_d(t) + (1/M_r) [ dF'(t) - B_r Xdot_t(t-1) - K_r (X_t(t-1) - X_d(t)) ]
  With c = 1 this is Eq. 14 with dF = F_d - F*_e (for the measured force, exactly ``admittance``);
  with c = 0 the damping acts on the absolute velocity and a steady error -B_r v remains, which is
  what the compensation removes.

Both integrate with semi-implicit Euler (Eq. 25's last two lines). Units: M_r N s^2/m, B_r N s/m,
K_r N/m, F_d N, K_e_nominal N/m, positions m, Ts s.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, Mapping, NamedTuple

import numpy as np

from .. import _num
from .base import Affine, LawLinearization, OperatingPoint, Reference, semi_implicit_euler

name = "oiac"
VARIANTS = ("as-printed", "consistent")
FORCE_SOURCES = ("measured", "model")
#: |K_r D - F_d| at or below SINGULAR_GUARD * F_d counts as the singularity of Eqs. 21-22.
SINGULAR_GUARD = 1e-9


class Params(NamedTuple):
    M_r: Any  # N s^2/m
    B_r: Any  # N s/m
    K_r: Any  # N/m
    F_d: Any  # N
    K_e_nominal: Any  # N/m, the K_e of Eq. 22
    c: Any  # 1.0 with damping compensation (Eqs. 23-25), 0.0 without
    Ts: float  # s
    variant: str = "consistent"
    force_source: str = "measured"


class State(NamedTuple):
    X_t: Any  # m, the corrected trajectory (position command)
    Xdot_t: Any  # m/s
    K_star: Any  # N/m, K*_e of Eq. 22 (signed, as computed)
    K_hat: Any  # N/m, Khat_e of Eq. 21 (unscaled, signed)
    dF: Any  # N, dF' of Eq. 24 in the last period
    singular: Any  # True where K_r D = F_d held the previous estimate this period


def params(values: Mapping[str, Any], Ts: float) -> Params:
    variant = values.get("variant", "consistent")
    source = values.get("force_source", "measured")
    if variant not in VARIANTS:
        raise ValueError(f"oiac variant {variant!r}: allowed {VARIANTS}")
    if source not in FORCE_SOURCES:
        raise ValueError(f"oiac force_source {source!r}: allowed {FORCE_SOURCES}")
    c = values.get("compensation", True)
    return Params(values["M_r"], values["B_r"], values["K_r"], values["F_d"], values["K_e_nominal"],
                  c * 1.0, Ts, variant, source)


def steady_position_error(K_e: Any, K_r: Any, X_e: Any, X_d: Any) -> Any:
    """Eq. 19: e_ss^p = K_e (X_e - X_d) / (K_r + K_e), m."""
    return K_e * (X_e - X_d) / (K_r + K_e)


def K_hat(F_d: Any, K_r: Any, D: Any) -> Any:
    """Eq. 21: Khat_e = F_d K_r / (K_r D - F_d), N/m, with D = X_e - X_d in m. Singular at K_r D = F_d."""
    return F_d * K_r / (K_r * D - F_d)


def K_star(K_e: Any, F_d: Any, K_r: Any, D: Any) -> Any:
    """Eq. 22: K*_e = (K_e / K_r) Khat_e = K_e F_d / (K_r D - F_d), N/m."""
    return K_e * F_d / (K_r * D - F_d)


def identify(p: Params, ref: Reference, K_star_prev: Any, K_hat_prev: Any) -> tuple[Any, Any, Any]:
    """Eqs. 21-22 with the singularity guarded: (K*_e, Khat_e, singular)."""
    D = ref.X_e - ref.X_d
    den = p.K_r * D - p.F_d
    singular = abs(den) <= SINGULAR_GUARD * p.F_d
    den_safe = _num.where(singular, 1.0, den)
    Ks = _num.where(singular, K_star_prev, p.K_e_nominal * p.F_d / den_safe)
    Kh = _num.where(singular, K_hat_prev, p.F_d * p.K_r / den_safe)
    return Ks, Kh, singular


def init(p: Params, X0: Any, ref: Reference) -> State:
    zero = X0 * 0.0
    Ks, Kh, singular = identify(p, ref, -p.K_e_nominal + zero, -p.K_r + zero)
    return State(X0 + zero, zero, Ks, Kh, zero, singular)


def step(p: Params, s: State, F: Any, ref: Reference, X_a: Any = None) -> tuple[Any, State]:
    """One period T_s of Eqs. 21-25. F: the sensor's force (N), used when force_source = "measured";
    X_a: the measured position (m), unused (Eq. 24 uses X_t).

    Returns (X_t [m], state).
    """
    Ks, Kh, singular = identify(p, ref, s.K_star, s.K_hat)
    F_star = F if p.force_source == "measured" else abs(Ks) * (s.X_t - ref.X_e)
    dF = p.F_d - F_star + p.c * p.B_r * ref.Xdot_d  # Eqs. 23-24
    if p.variant == "as-printed":
        Xddot = ref.Xddot_d + (dF - p.B_r * (s.Xdot_t - 2.0 * ref.Xdot_d) - p.K_r * ref.X_d) / p.M_r
    else:
        Xddot = ref.Xddot_d + (dF - p.B_r * s.Xdot_t - p.K_r * (s.X_t - ref.X_d)) / p.M_r
    X_t, Xdot_t = semi_implicit_euler(s.X_t, s.Xdot_t, Xddot, p.Ts)
    return X_t, State(X_t, Xdot_t, Ks, Kh, dF, singular)


_new_tuple = tuple.__new__


def step_scalar(p: Params, s: State, F: Any, ref: Reference, X_a: Any = None) -> tuple[Any, State]:
    """:func:`step` for one robot (every number of p, s, ref and F a scalar): the same operations in
    the same order on Python floats, bit for bit (tests/test_loop_fast.py). :func:`step` is the
    reference, and the path of a batch. Returns (X_t [m], state)."""
    M_r, B_r, K_r, F_d, K_e, c, Ts, variant, source = p
    X_e, X_d, Xdot_d, Xddot_d = ref
    X_t, Xdot_t, Ks, Kh = s[0], s[1], s[2], s[3]
    # identify(): Eqs. 21-22, the previous estimates held at the singularity
    den = K_r * (X_e - X_d) - F_d
    singular = abs(den) <= SINGULAR_GUARD * F_d
    if not singular:
        Ks, Kh = K_e * F_d / den, F_d * K_r / den
    F_star = F if source == "measured" else abs(Ks) * (X_t - X_e)
    dF = F_d - F_star + c * B_r * Xdot_d  # Eqs. 23-24
    if variant == "as-printed":
        Xddot = Xddot_d + (dF - B_r * (Xdot_t - 2.0 * Xdot_d) - K_r * X_d) / M_r
    else:
        Xddot = Xddot_d + (dF - B_r * Xdot_t - K_r * (X_t - X_d)) / M_r
    Xdot_t = Xdot_t + Xddot * Ts  # semi_implicit_euler()
    X_t = X_t + Xdot_t * Ts
    return X_t, _new_tuple(State, (X_t, Xdot_t, Ks, Kh, dF, singular))


#: the step step_scalar gives to the bit (a loop takes step_scalar only while law.step is still it)
step_scalar.of = step  # type: ignore[attr-defined]


def scalar(p: Params, ref: Reference) -> bool:
    """Whether :func:`step_scalar` applies: every number of p and ref a scalar (one robot)."""
    return all(isinstance(v, str) or np.ndim(v) == 0 for v in (*p, *ref))


def stiffness_estimate(s: State) -> Any:
    """|K*_e| in N/m: the paper's "absolute value" online stiffness."""
    return abs(s.K_star)


def linearize(p: Params, op: OperatingPoint) -> LawLinearization:
    """Eqs. 22-25 as ``step`` computes them, exact: on a still reference K*_e of Eq. 22 is a constant
    (it depends on D = X_e - X_d only), so the step is affine in (X_t, Xdot_t, F).

    ``consistent``:  Xddot = Xddot_d + [dF' - B_r Xdot_t,{k-1} - K_r (X_t,{k-1} - X_d)] / M_r
    ``as-printed``:  Xddot = Xddot_d + [dF' - B_r (Xdot_t,{k-1} - 2 Xdot_d) - K_r X_d] / M_r
    with dF' = F_d - F*_e + c B_r Xdot_d (Eqs. 23-24), F*_e = F (``measured``) or the model force
    |K*_e| (X_t,{k-1} - X_e) (``model``: the force the law is given does not enter, the law closes
    its own loop, whose margins are reported); semi-implicit Euler (Eq. 25).

    States [X_t (m), Xdot_t (m/s)]; input F (N); output X_t (m). Rest at X0: [X0, 0].
    """
    ref, M, B, K = op.ref, float(p.M_r), float(p.B_r), float(p.K_r)
    Ks, _, _ = identify(p, ref, -p.K_e_nominal, -p.K_r)
    K_abs = abs(float(Ks))
    model = p.force_source == "model"

    def law(force_input: bool) -> LawLinearization:
        e = Affine(("X_t", "Xdot_t"))
        F_star = e.F if force_input else K_abs * (e.x("X_t") - e.const(ref.X_e))
        dF = e.const(p.F_d) - F_star + float(p.c) * B * e.const(ref.Xdot_d)  # Eqs. 23-24
        if p.variant == "as-printed":
            Xddot = e.const(ref.Xddot_d) + (dF - B * (e.x("Xdot_t") - 2.0 * e.const(ref.Xdot_d))
                                            - K * e.const(ref.X_d)) / M
        else:
            Xddot = e.const(ref.Xddot_d) + (dF - B * e.x("Xdot_t") - K * (e.x("X_t") - e.const(ref.X_d))) / M
        X, Xd = e.euler(Xddot, p.Ts)
        K_fb = 0.0 if p.variant == "as-printed" else K
        parts = [f"law '{name}' ({p.variant}, force_source = '{p.force_source}'; exact: with a still "
                 "reference K*_e of Eq. 22 is a constant and Eq. 25 is affine in X_t, Xdot_t and F)"]
        if p.variant == "as-printed":
            parts.append("as-printed Eq. 25 has no K_r X_t feedback (K_r acts on X_d only, a constant "
                         "force offset that depends on where x = 0 is): the law integrates like K_r = 0")
        if not force_input:
            parts.append(f"the law feeds back its own model force |K*_e| (X_t - X_e) with |K*_e| = "
                         f"K_e_nominal^2/(K_e_nominal + K_r) = {K_abs:.6g} N/m (Eq. 22 with "
                         "D = -F_d/K_e_nominal); the plant force is not fed back, so the loop is the "
                         "law's internal loop in series with the plant: the real K_e cannot destabilise "
                         "it (K_e_max unbounded when stable) and the margins are those of the internal loop")
        return e.build({"X_t": X, "Xdot_t": Xd}, X, note="; ".join(parts),
                       impedance=(M, B, K_fb + (0.0 if force_input else K_abs)),
                       force_gain=1.0 if force_input else 0.0, rest={"X_t": (0.0, 1.0)},
                       variant=p.variant, force_source=p.force_source)

    lin = law(not model)
    if not model:
        return lin
    # the internal loop L(z) = -|K*_e| (X_t,{k-1} / F*_e)(z): the measured-force law's response to
    # F*_e, read at its state X_t (the position the model force is computed from)
    inner = law(True)
    L = (inner.A, inner.B, -K_abs * np.array([[1.0, 0.0]]), np.zeros((1, 1)))
    return replace(lin, internal_loop=L, internal_loop_of="internal model-force loop")
