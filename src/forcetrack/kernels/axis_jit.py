"""A numba kernel for batches of the 1-D axis: what ``run.simulate_batch`` computes on numpy, compiled.

The numpy path (``run._execute``: ``runtime.loop.run_task`` with ``backends.axis``, ``task.axis``,
``plants.axis``, the force filters of ``signal``, the law, ``safety.batch.BatchSupervisor`` and
``analysis.metrics.MetricsAccumulator``) is the reference. This module computes the same numbers, per
member, in the same floating-point operations and order, so that its results equal the reference's
(tests/test_kernel.py checks them to 1e-12 relative; on this code's machine they agree to the bit).

How it stays equal:

- everything the numpy path computes once (the plant, its servo gain 1 - exp(-Ts / tau), the
  sensor's gain error, the first observation, the law's Params and initial state, the filters'
  coefficients and initial state, the supervisor's limits) is computed by that very numpy code
  here, and handed to the kernel;
- what depends on time only (the told surface's reference X_e, X_d, Xdot_d, Xddot_d of Fig. 2, the
  true surface and its rate, K_e(t) of a "sine" or "steps" profile, the vibration term
  A_v sin(2 pi f_v t)) is computed per period by the same numpy expressions (``task.reference``,
  ``Profile.along_path``, ``AxisPlant.stiffness``), in time blocks: no sin, cos, exp or tan is
  evaluated in compiled code, whose libm could round differently from numpy's SIMD loops (the one
  exception is hunt-crossley's d^n: numpy's fast paths for a scalar n of 1, 2, 0.5, 0 and -1 are
  mirrored, any other n calls libm's pow, as numpy's power does on a CPU without AVX-512: where
  numpy dispatches an AVX-512 (SVML) power, d^n may differ in its last bit);
- the sensor noise is drawn by numpy from the same generators in the same order as the numpy path
  draws it (``np.random.default_rng(run.seed)`` for the batch, ``plants.axis.MemberStreams`` for
  per-member seeds, one shared draw for ``common_noise``), in time blocks, and passed in;
- the kernel then runs, per member, the plant (transport delay, servo lag, contact: spring,
  kelvin-voigt, hunt-crossley), the sensor (gain, bias, noise, vibration, resolution), the filters,
  the law (``oiac`` both variants and force sources, Eqs. 21-25; ``oiac-plus``; ``admittance``,
  Eq. 14; ``oracle``), the axis supervisor's rules and the metrics, with numpy's NaN semantics
  (``np.maximum`` propagates NaN, ``np.fmin`` ignores it, ``np.round`` rounds half to even). The
  supervisor's ``sensor_stale`` is not checked: without ``[faults]`` the axis's time always
  advances, so it cannot trip.

Memory: per-member state and parameters (a few hundred bytes a member) and the time blocks (at most
a fixed budget: block x members floats for what varies per member), never n_steps x members. The
kernel runs on one thread (no ``parallel``); members are the outer loop and steps the inner one
inside a block, so a member's state stays in local variables for the block (the time blocks are
member-major, a member's block contiguous). The state is double-buffered
across blocks: when every member has tripped and stopped (the run ends early) within a block, the
block is run again from its start up to that period, as the numpy loop stops there.

Unsupported (:class:`~forcetrack.kernels.KernelUnsupported`): laws without a kernel here (the
baselines ``rls``, ``ekf``, ``jung``, ...), a law whose functions were replaced, ``[faults]`` that act
on the link or the servos, a trace or a run log, a non-axis plant. Units: SI throughout.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Mapping

import numpy as np

from ..laws import admittance as _admittance
from ..laws import oiac as _oiac
from ..laws import oiac_plus as _oiac_plus
from ..laws import oracle as _oracle
from . import INSTALL_HINT, KernelUnsupported, numba_available

__all__ = ["SUPPORTED_LAWS", "check_supported", "run_axis_batch", "compile_kernel"]

#: the laws with a kernel (oracle is ``admittance`` told the true surface: the same step)
SUPPORTED_LAWS = ("oiac", "oiac-plus", "admittance", "oracle")

# ---------------------------------------------------------------------------------------------
# layout: per-member parameters (columns of ``par``) and state (columns of ``st``)
# ---------------------------------------------------------------------------------------------
(P_ALPHA, P_GAIN, P_BIAS, P_STD, P_RES, P_KE, P_BE, P_EXPN,
 P_MR, P_BR, P_KR, P_FD, P_KN, P_C, P_ZETA, P_BMIN, P_BMAX, P_LAG, P_QJR, P_QK, P_RF, P_FMIN, P_SIGMA,
 P_FMAX, P_CLAMPF, P_CONTF, P_DMAX, P_DDMAX, P_STEPB, P_RDIST, P_CLMAX, P_SPIKE, P_SPER, P_RANGE,
 P_BAND, P_FC) = range(36)
NPAR = P_FC + 15  # 3 biquads x (b0, b1, b2, a1, a2)

(S_XA, S_FR, S_FT,
 S_TRIP, S_CODE, S_TT, S_TV, S_TL, S_CLAMPS, S_ACTION, S_XFROM, S_X1, S_X2, S_SENT, S_SENTB,
 S_TOUCH, S_LOSTS, S_FGOOD, S_SPIKES, S_SREJ, S_DONEK, S_NFK,
 S_SUMSQ, S_ABSMAX, S_NLOSS, S_TC, S_OVS, S_TLO, S_FROZ,
 S_FZ_RMS, S_FZ_MAX, S_FZ_OVS, S_FZ_SET, S_FZ_LOSS, S_FZ_K, S_FZ_TC, S_FMAX, S_Z) = range(38)
S_L = S_Z + 6  # the law's state: up to 30 slots
NST = S_L + 30

# the law state's slots: oiac (X_t, Xdot_t, K_star, K_hat, dF), admittance (X_t, Xdot_t, dF),
# oiac-plus (X_t, Xdot_t, dF, d, v, a, k, P[10], k_hat, xe_hat, B, seen, phi, nf, f_mean, f_m2, r_f)
LAW_IDS = {"oiac": 0, "oiac-plus": 1, "admittance": 2, "oracle": 2}
# cfg (int64): the structure of the computation
(C_LAW, C_VARIANT, C_SOURCE, C_CONTACT, C_EXPMODE, C_NOISE, C_VIB, C_RES, C_KEMODE, C_NST, C_DELAY,
 C_RANGE) = range(12)
NCFG = 12
CONTACT_IDS = {"spring": 0, "kelvin-voigt": 1, "hunt-crossley": 2}
# numpy's ``d ** n`` with a scalar exponent takes fast paths (n = 2: square, 0.5: sqrt, ...)
EXP_POW, EXP_ONE, EXP_SQUARE, EXP_SQRT, EXP_ZERO, EXP_RECIP = range(6)

#: the rules' codes, as ``safety.batch.AXIS_RULES`` orders them
R_NAN, R_STALE, R_SAT, R_SPIKES, R_FMAX, R_LOST, R_FINITE = range(7)
#: bytes the per-member time blocks (and noise) may take; the block length follows from it
BLOCK_BYTES = 16 * 2**20
MAX_BLOCK = 1024
MIN_BLOCK = 32

#: (step, init, stiffness_estimate) of each supported law as the kernel computes them: a law whose
#: functions were replaced since (a test, a user's patch) is not the kernel's any more
_LAW_FUNCS = {m.name: (m.step, m.init, m.stiffness_estimate) for m in (_oiac, _oiac_plus, _admittance, _oracle)}


# ---------------------------------------------------------------------------------------------
# the kernel (pure Python, compiled by numba on first use)
# ---------------------------------------------------------------------------------------------
def _npmax(a: float, b: float) -> float:
    """np.maximum of two floats: NaN wins."""
    if a != a:
        return a
    if b != b:
        return b
    return a if a >= b else b


def _npmin(a: float, b: float) -> float:
    """np.minimum of two floats: NaN wins."""
    if a != a:
        return a
    if b != b:
        return b
    return a if a <= b else b


def _block(k0, k1, Ts, cfg, rule_retreat, par, sin, sout, dbin, dbout,
           r_xe, r_xd, r_v, r_a, p_xe, p_v, p_ke, p_vib, p_z, steady, nss):  # pragma: no cover - compiled
    """Periods k0 .. k1-1 of every member: state from ``sin`` (and the delay line ``dbin``) into
    ``sout`` (``dbout``). ``r_*``: the reference at t_k (X_e, X_d, Xdot_d, Xddot_d), ``p_*``: the true
    surface X_e and its rate, K_e, the vibration term and the standard normal draws at t_(k+1), for
    the plant's step; each member-major (row: a member, or one row for the whole batch; column
    k - k0), so that a member's block is contiguous.
    ``steady``: the period is in the steady-state window; ``nss``: steady samples so far."""
    n = par.shape[0]
    law = cfg[C_LAW]
    as_printed = cfg[C_VARIANT] == 1
    model_force = cfg[C_SOURCE] == 1
    contact = cfg[C_CONTACT]
    expmode = cfg[C_EXPMODE]
    noise_on = cfg[C_NOISE] == 1
    vib_on = cfg[C_VIB] == 1
    res_on = cfg[C_RES] == 1
    ke_col = cfg[C_KEMODE] == 1
    nst = cfg[C_NST]
    D = cfg[C_DELAY]
    has_range = cfg[C_RANGE] == 1
    delay_on = D > 0
    nan = np.nan
    for i in range(n):
        pr = par[i]
        s = sin[i]
        cx = min(i, r_xe.shape[0] - 1)
        cd = min(i, r_xd.shape[0] - 1)
        cv = min(i, r_v.shape[0] - 1)
        ca = min(i, r_a.shape[0] - 1)
        cpx = min(i, p_xe.shape[0] - 1)
        cpv = min(i, p_v.shape[0] - 1)
        cke = min(i, p_ke.shape[0] - 1)
        cvb = min(i, p_vib.shape[0] - 1)
        cz = min(i, p_z.shape[0] - 1)
        # parameters
        alpha = pr[P_ALPHA]
        gain = pr[P_GAIN]
        bias = pr[P_BIAS]
        std = pr[P_STD]
        res = pr[P_RES]
        K_e0 = pr[P_KE]
        B_e = pr[P_BE]
        expn = pr[P_EXPN]
        M_r = pr[P_MR]
        B_r = pr[P_BR]
        K_r = pr[P_KR]
        F_d = pr[P_FD]
        Kn = pr[P_KN]
        cc = pr[P_C]
        zeta = pr[P_ZETA]
        B_min = pr[P_BMIN]
        B_max = pr[P_BMAX]
        lag = pr[P_LAG]
        q_jr = pr[P_QJR]
        q_k = pr[P_QK]
        r_fp = pr[P_RF]
        f_min = pr[P_FMIN]
        sigma = pr[P_SIGMA]
        force_max = pr[P_FMAX]
        clamp_F = pr[P_CLAMPF]
        contact_F = pr[P_CONTF]
        dmax = pr[P_DMAX]
        ddmax = pr[P_DDMAX]
        step_back = pr[P_STEPB]
        rdist = pr[P_RDIST]
        clmax = pr[P_CLMAX]
        spike = pr[P_SPIKE]
        sper = pr[P_SPER]
        rng_lim = pr[P_RANGE]
        band = pr[P_BAND]
        # state
        X_a = s[S_XA]
        F_obs = s[S_FR]
        F_true = s[S_FT]
        tripped = s[S_TRIP] != 0.0
        code = s[S_CODE]
        t_trip = s[S_TT]
        v_trip = s[S_TV]
        l_trip = s[S_TL]
        clamps = s[S_CLAMPS]
        action = s[S_ACTION]
        X_from = s[S_XFROM]
        X1 = s[S_X1]
        X2 = s[S_X2]
        sent = s[S_SENT]
        sent_b = s[S_SENTB]
        touched = s[S_TOUCH] != 0.0
        lost_since = s[S_LOSTS]
        F_good = s[S_FGOOD]
        spikes = s[S_SPIKES]
        srej = s[S_SREJ]
        done_k = s[S_DONEK]
        nf_k = s[S_NFK]
        sumsq = s[S_SUMSQ]
        absmax = s[S_ABSMAX]
        nloss = s[S_NLOSS]
        tc = s[S_TC]
        ovs = s[S_OVS]
        tlo = s[S_TLO]
        frozen = s[S_FROZ] != 0.0
        fz_rms = s[S_FZ_RMS]
        fz_max = s[S_FZ_MAX]
        fz_ovs = s[S_FZ_OVS]
        fz_set = s[S_FZ_SET]
        fz_loss = s[S_FZ_LOSS]
        fz_k = s[S_FZ_K]
        fz_tc = s[S_FZ_TC]
        fmax = s[S_FMAX]
        z10 = s[S_Z]
        z20 = s[S_Z + 1]
        z11 = s[S_Z + 2]
        z21 = s[S_Z + 3]
        z12 = s[S_Z + 4]
        z22 = s[S_Z + 5]
        L = S_L
        X_t = s[L]
        Xdot_t = s[L + 1]
        K_star = s[L + 2]
        K_hat = s[L + 3]
        dF = s[L + 4] if law == 0 else s[L + 2]
        # oiac-plus
        od = s[L + 3]
        ov = s[L + 4]
        oa = s[L + 5]
        ok = s[L + 6]
        P0 = s[L + 7]
        P1 = s[L + 8]
        P2 = s[L + 9]
        P3 = s[L + 10]
        P4 = s[L + 11]
        P5 = s[L + 12]
        P6 = s[L + 13]
        P7 = s[L + 14]
        P8 = s[L + 15]
        P9 = s[L + 16]
        k_hat = s[L + 17]
        xe_hat = s[L + 18]
        oB = s[L + 19]
        seen = s[L + 20] != 0.0
        phi = s[L + 21]
        onf = s[L + 22]
        f_mean = s[L + 23]
        f_m2 = s[L + 24]
        r_f = s[L + 25]
        fb0 = pr[P_FC]
        fb1 = pr[P_FC + 1]
        fb2 = pr[P_FC + 2]
        fa1 = pr[P_FC + 3]
        fa2 = pr[P_FC + 4]
        gb0 = pr[P_FC + 5]
        gb1 = pr[P_FC + 6]
        gb2 = pr[P_FC + 7]
        ga1 = pr[P_FC + 8]
        ga2 = pr[P_FC + 9]
        hb0 = pr[P_FC + 10]
        hb1 = pr[P_FC + 11]
        hb2 = pr[P_FC + 12]
        ha1 = pr[P_FC + 13]
        ha2 = pr[P_FC + 14]
        for d_ in range(D):
            dbout[i, d_] = dbin[i, d_]
        for k in range(k0, k1):
            j = k - k0
            t = k * Ts
            # --- the supervisor's reading checks (BatchSupervisor.reading) ---
            new = False
            F = F_obs
            if not math.isfinite(F):
                if not tripped:
                    tripped = True
                    new = True
                    code = R_NAN
                    t_trip = t
                    v_trip = F
                    l_trip = nan
                    action = rule_retreat[R_NAN]
            if has_range:
                if rng_lim > 0.0 and abs(F) >= rng_lim:
                    if not tripped:
                        tripped = True
                        new = True
                        code = R_SAT
                        t_trip = t
                        v_trip = abs(F)
                        l_trip = rng_lim
                        action = rule_retreat[R_SAT]
            out = F
            if abs(F - F_good) > spike:
                if not tripped:
                    srej += 1.0
                spikes += 1.0
                if spikes >= sper and not tripped:
                    tripped = True
                    new = True
                    code = R_SPIKES
                    t_trip = t
                    v_trip = spikes
                    l_trip = sper
                    action = rule_retreat[R_SPIKES]
                out = F_good
            else:
                spikes = 0.0
            if math.isfinite(F):
                F_good = out
            F_read = out
            # --- the force filters (signal.chain_step) ---
            x = F_read
            if nst > 0:
                y = fb0 * x + z10
                z10 = fb1 * x - fa1 * y + z20
                z20 = fb2 * x - fa2 * y
                x = y
                if nst > 1:
                    y = gb0 * x + z11
                    z11 = gb1 * x - ga1 * y + z21
                    z21 = gb2 * x - ga2 * y
                    x = y
                    if nst > 2:
                        y = hb0 * x + z12
                        z12 = hb1 * x - ha1 * y + z22
                        z22 = hb2 * x - ha2 * y
                        x = y
            F_ctrl = x
            X_e = r_xe[cx, j]
            X_d = r_xd[cd, j]
            Xdot_d = r_v[cv, j]
            Xddot_d = r_a[ca, j]
            # --- the law ---
            if law == 0:
                # oiac (laws.oiac.step): Eqs. 21-22 guarded, 23-25
                den = K_r * (X_e - X_d) - F_d
                if not (abs(den) <= 1e-9 * F_d):
                    K_star = Kn * F_d / den
                    K_hat = F_d * K_r / den
                if model_force:
                    F_star = abs(K_star) * (X_t - X_e)
                else:
                    F_star = F_ctrl
                dF = F_d - F_star + cc * B_r * Xdot_d
                if as_printed:
                    Xddot = Xddot_d + (dF - B_r * (Xdot_t - 2.0 * Xdot_d) - K_r * X_d) / M_r
                else:
                    Xddot = Xddot_d + (dF - B_r * Xdot_t - K_r * (X_t - X_d)) / M_r
                Xdot_t = Xdot_t + Xddot * Ts
                X_t = X_t + Xdot_t * Ts
                est = abs(K_star)
            elif law == 2:
                # admittance (laws.admittance.step): Eq. 14, semi-implicit Euler (Eq. 25)
                dF = F_d - F_ctrl
                Xddot = Xddot_d + (dF - B_r * (Xdot_t - Xdot_d) - K_r * (X_t - X_d)) / M_r
                Xdot_t = Xdot_t + Xddot * Ts
                X_t = X_t + Xdot_t * Ts
                est = nan
            else:
                # oiac-plus (laws.oiac_plus.step)
                Fl = F_ctrl
                pre = 0.0 if (seen or Fl > f_min) else 1.0
                onf = onf + pre
                dm = Fl - f_mean
                f_mean = f_mean + pre * dm / _npmax(onf, 1.0)
                f_m2 = f_m2 + pre * dm * (Fl - f_mean)
                if onf >= 2.0:
                    r_f = _npmax(r_fp, f_m2 / _npmax(onf - 1.0, 1.0))
                else:
                    r_f = r_fp + 0.0 * Fl
                q = q_jr * r_f
                T = Ts
                h = 0.5 * T * T
                pd = od + T * ov + h * oa
                pv = ov + T * oa
                # m = the full symmetric P; r = Phi P (rows); n = r Phi^T
                m00 = P0
                m01 = P1
                m02 = P2
                m03 = P3
                m11 = P4
                m12 = P5
                m13 = P6
                m22 = P7
                m23 = P8
                m33 = P9
                r00 = m00 + T * m01 + h * m02
                r01 = m01 + T * m11 + h * m12
                r02 = m02 + T * m12 + h * m22
                r03 = m03 + T * m13 + h * m23
                r10 = m01 + T * m02
                r11 = m11 + T * m12
                r12 = m12 + T * m22
                r13 = m13 + T * m23
                r20 = m02
                r21 = m12
                r22 = m22
                r23 = m23
                r30 = m03
                r31 = m13
                r32 = m23
                r33 = m33
                n00 = r00 + T * r01 + h * r02
                n01 = r01 + T * r02
                n02 = r02
                n03 = r03
                n10 = r10 + T * r11 + h * r12
                n11 = r11 + T * r12
                n12 = r12
                n13 = r13
                n20 = r20 + T * r21 + h * r22
                n22 = r22
                n23 = r23
                n30 = r30 + T * r31 + h * r32
                n33 = r33
                T2 = T * T
                T3 = T * T * T
                n00 = n00 + q * T3 * T2 / 20.0
                n01 = n01 + q * T2 * T2 / 8.0
                n02 = n02 + q * T3 / 6.0
                n11 = n11 + q * T3 / 3.0
                n12 = n12 + q * T2 / 2.0
                n22 = n22 + q * T
                n33 = n33 + q_k * T
                kk_ = ok
                c_on = Fl > f_min
                first = (not seen) and c_on
                if first:
                    pd = X_a - X_e - Fl / kk_
                delta = X_a - X_e - pd
                u0 = -kk_ * n00 + delta * n03
                u1 = -kk_ * n10 + delta * n13
                u2 = -kk_ * n20 + delta * n23
                u3 = -kk_ * n30 + delta * n33
                S = -kk_ * u0 + delta * u3 + r_f
                innov = Fl - kk_ * delta
                w = 1.0 / S if c_on else 0.0 * S
                g = innov * w
                if c_on:
                    od = pd + u0 * g
                    ov = pv + u1 * g
                    oa = oa + u2 * g
                    kk_ = kk_ + u3 * g
                else:
                    kk_ = ok
                P0 = n00 - u0 * u0 * w
                P1 = n01 - u0 * u1 * w
                P2 = n02 - u0 * u2 * w
                P3 = n03 - u0 * u3 * w
                P4 = n11 - u1 * u1 * w
                P5 = n12 - u1 * u2 * w
                P6 = n13 - u1 * u3 * w
                P7 = n22 - u2 * u2 * w
                P8 = n23 - u2 * u3 * w
                P9 = n33 - u3 * u3 * w
                kk_ = _npmin(_npmax(kk_, Kn / 20.0), Kn * 20.0)
                ok = kk_
                k_hat = kk_
                xe_hat = X_e + od
                X_dp = xe_hat + F_d / k_hat
                seen = seen or c_on
                cf = 1.0 if c_on else 0.0
                a_ff = Xddot_d + cf * oa
                v_ff = Xdot_d + cf * (ov + lag * a_ff)
                if c_on:
                    Bs = _npmax(2.0 * zeta * math.sqrt(M_r * (K_r + k_hat)), k_hat * lag / 0.5)
                    oB = _npmin(_npmax(Bs, B_min), B_max)
                else:
                    oB = B_r
                ci = cf * (1.0 if abs(dF) <= 0.1 * abs(F_d) else 0.0)
                phi = phi - ci * sigma * dF / oB
                vd = v_ff - phi
                dF = F_d - Fl
                Xddot = a_ff + (dF - oB * (Xdot_t - vd) - K_r * (X_t - X_dp)) / M_r
                Xdot_t = Xdot_t + Xddot * Ts
                X_t = X_t + Xdot_t * Ts
                est = k_hat
            X_cmd = X_t
            # --- force_true_max, the metrics (MetricsAccumulator.update) ---
            fmax = _npmax(fmax, F_true)
            if not frozen:
                err = F_true - F_d
                if tc != tc and F_true > 0.0:
                    tc = t
                if t >= tc and t <= tc + 1.0:
                    ovs = _npmax(ovs, err)
                if abs(err) > band and t >= tc:
                    tlo = t
                if steady[j]:
                    sumsq += err * err
                    absmax = _npmax(absmax, abs(err))
                    if F_true <= 0.0:
                        nloss += 1.0
            # --- the supervisor's check (BatchSupervisor.check) ---
            if F_read > force_max and not tripped:
                tripped = True
                new = True
                code = R_FMAX
                t_trip = t
                v_trip = F_read
                l_trip = force_max
                action = rule_retreat[R_FMAX]
            in_contact = F_read >= contact_F
            touched = touched or in_contact
            lost = touched and not in_contact
            if lost:
                if lost_since != lost_since:
                    lost_since = t
                elif t < lost_since:
                    lost_since = t
                if t - lost_since > clmax and not tripped:
                    tripped = True
                    new = True
                    code = R_LOST
                    t_trip = t
                    v_trip = t - lost_since
                    l_trip = clmax
                    action = rule_retreat[R_LOST]
            else:
                lost_since = nan
            if not math.isfinite(X_cmd) and not tripped:
                tripped = True
                new = True
                code = R_FINITE
                t_trip = t
                v_trip = X_cmd
                l_trip = nan
                action = rule_retreat[R_FINITE]
            Xr = X_cmd - X_e
            clamped = False
            if k == 0:  # the first command: nothing to bound it by
                if tripped:
                    X1 = X_a - X_e
                else:
                    X1 = Xr
                X2 = X1
                if new:
                    X_from = X1
                if tripped:
                    o = X1 + X_e
                else:
                    o = X_cmd
                sent = o
                sent_b = o
            else:
                o = Xr
                dlt = o - X1
                if abs(dlt) > dmax:
                    o = X1 + math.copysign(dmax, dlt)
                v1 = X1 - X2
                dd = (o - X1) - v1
                if abs(dd) > ddmax:
                    o = X1 + v1 + math.copysign(ddmax, dd)
                if F_read > clamp_F and o > X1:
                    o = X1
                changed = o != Xr
                clamped = changed and not tripped
                if clamped:
                    clamps += 1.0
                if tripped:
                    Xa_r = X_a - X_e
                    if math.isfinite(Xa_r):
                        here = _npmin(X1, Xa_r)
                    else:
                        here = X1
                    if new:
                        X_from = here
                    back = _npmax(X1 - step_back, X_from - rdist)
                    if action == 1.0:
                        o = here if new else back
                    else:
                        o = X1
                    changed = True
                X2 = X1
                X1 = o if changed else Xr
                sent_b = sent
                sent = o + X_e if changed else X_cmd
            if clamped:  # anti-windup: the law goes on from the command sent
                X_t = sent
                Xdot_t = (sent - sent_b) / Ts
            if new and not frozen:  # MetricsAccumulator.freeze at the trip
                frozen = True
                ns = nss[j]
                nd = float(ns if ns > 1 else 1)
                if ns == 0:
                    fz_rms = nan
                    fz_max = nan
                    fz_loss = nan
                else:
                    fz_rms = math.sqrt(sumsq / nd)
                    fz_max = absmax
                    fz_loss = nloss / nd
                contacted = tc == tc
                st_ = 0.0 if tlo != tlo else tlo + Ts - tc
                never = tlo >= t - 1e-12
                fz_set = st_ if (contacted and not never) else nan
                fz_ovs = _npmax(ovs, 0.0) if contacted else nan
                fz_k = est
                fz_tc = tc
            if done_k < 0.0 and tripped:
                if action != 1.0 or X_from - X1 >= rdist - 1e-12:
                    done_k = float(k)
            if nf_k < 0.0 and not math.isfinite(sent):
                nf_k = float(k)
            # --- the plant's step (AxisPlant.step) and its observation at t_(k+1) ---
            if delay_on:
                slot = k % D
                X_in = dbout[i, slot]
                dbout[i, slot] = sent
            else:
                X_in = sent
            X_prev = X_a
            X_a = X_prev + alpha * (X_in - X_prev)
            Xe1 = p_xe[cpx, j]
            delta = X_a - Xe1
            delta_dot = (X_a - X_prev) / Ts - p_v[cpv, j]
            K_e = p_ke[cke, j] if ke_col else K_e0
            dpos = _npmax(delta, 0.0)
            if contact == 0:
                F_true = K_e * dpos
            else:
                if contact == 1:
                    Fc = K_e * dpos + B_e * delta_dot
                else:
                    if expmode == EXP_POW:
                        dn = dpos ** expn
                    elif expmode == EXP_ONE:
                        dn = dpos
                    elif expmode == EXP_SQUARE:
                        dn = dpos * dpos
                    elif expmode == EXP_SQRT:
                        dn = math.sqrt(dpos)
                    elif expmode == EXP_ZERO:
                        dn = 1.0
                    else:
                        dn = 1.0 / dpos
                    Fc = K_e * dn + B_e * dn * delta_dot
                F_true = _npmax(Fc, 0.0) if delta > 0.0 else 0.0
            yv = gain * F_true + bias
            if noise_on:
                yv = yv + std * p_z[cz, j]
            if vib_on:
                yv = yv + p_vib[cvb, j]
            if res_on and res > 0.0:
                yv = np.rint(yv / res) * res
            F_obs = yv
        # store
        o_ = sout[i]
        o_[S_XA] = X_a
        o_[S_FR] = F_obs
        o_[S_FT] = F_true
        o_[S_TRIP] = 1.0 if tripped else 0.0
        o_[S_CODE] = code
        o_[S_TT] = t_trip
        o_[S_TV] = v_trip
        o_[S_TL] = l_trip
        o_[S_CLAMPS] = clamps
        o_[S_ACTION] = action
        o_[S_XFROM] = X_from
        o_[S_X1] = X1
        o_[S_X2] = X2
        o_[S_SENT] = sent
        o_[S_SENTB] = sent_b
        o_[S_TOUCH] = 1.0 if touched else 0.0
        o_[S_LOSTS] = lost_since
        o_[S_FGOOD] = F_good
        o_[S_SPIKES] = spikes
        o_[S_SREJ] = srej
        o_[S_DONEK] = done_k
        o_[S_NFK] = nf_k
        o_[S_SUMSQ] = sumsq
        o_[S_ABSMAX] = absmax
        o_[S_NLOSS] = nloss
        o_[S_TC] = tc
        o_[S_OVS] = ovs
        o_[S_TLO] = tlo
        o_[S_FROZ] = 1.0 if frozen else 0.0
        o_[S_FZ_RMS] = fz_rms
        o_[S_FZ_MAX] = fz_max
        o_[S_FZ_OVS] = fz_ovs
        o_[S_FZ_SET] = fz_set
        o_[S_FZ_LOSS] = fz_loss
        o_[S_FZ_K] = fz_k
        o_[S_FZ_TC] = fz_tc
        o_[S_FMAX] = fmax
        o_[S_Z] = z10
        o_[S_Z + 1] = z20
        o_[S_Z + 2] = z11
        o_[S_Z + 3] = z21
        o_[S_Z + 4] = z12
        o_[S_Z + 5] = z22
        o_[L] = X_t
        o_[L + 1] = Xdot_t
        if law == 0:
            o_[L + 2] = K_star
            o_[L + 3] = K_hat
            o_[L + 4] = dF
        else:
            o_[L + 2] = dF
        if law == 1:
            o_[L + 3] = od
            o_[L + 4] = ov
            o_[L + 5] = oa
            o_[L + 6] = ok
            o_[L + 7] = P0
            o_[L + 8] = P1
            o_[L + 9] = P2
            o_[L + 10] = P3
            o_[L + 11] = P4
            o_[L + 12] = P5
            o_[L + 13] = P6
            o_[L + 14] = P7
            o_[L + 15] = P8
            o_[L + 16] = P9
            o_[L + 17] = k_hat
            o_[L + 18] = xe_hat
            o_[L + 19] = oB
            o_[L + 20] = 1.0 if seen else 0.0
            o_[L + 21] = phi
            o_[L + 22] = onf
            o_[L + 23] = f_mean
            o_[L + 24] = f_m2
            o_[L + 25] = r_f


# ---------------------------------------------------------------------------------------------
# compilation
# ---------------------------------------------------------------------------------------------
_KERNEL: Any = None
#: seconds the compilation took (0 before it)
compile_seconds = 0.0


def compile_kernel() -> Any:
    """The compiled kernel (numba's ``njit``: one thread, no ``parallel``, no cache files written),
    compiled on the first call (about 10 s); later calls return it."""
    global _KERNEL, compile_seconds
    if _KERNEL is None:
        if not numba_available():
            raise KernelUnsupported(f"numba is not installed: {INSTALL_HINT}")
        import time
        import types

        import numba

        t0 = time.perf_counter()
        glb = dict(globals())
        glb.update(_npmax=numba.njit(inline="always")(_npmax), _npmin=numba.njit(inline="always")(_npmin))
        kern = numba.njit(nogil=True, error_model="numpy")(types.FunctionType(_block.__code__, glb, "_block"))
        # compile for the argument types a run passes (float64 2-D C arrays, bool steady flags)
        f2 = np.zeros((1, 1))
        kern(0, 0, 0.002, np.zeros(NCFG, np.int64), np.zeros(7), np.zeros((0, NPAR)), np.zeros((0, NST)),
             np.zeros((0, NST)), np.zeros((0, 1)), np.zeros((0, 1)), f2, f2, f2, f2, f2, f2, f2, f2, f2,
             np.zeros(1, np.bool_), np.zeros(1, np.int64))
        _KERNEL = kern
        compile_seconds = time.perf_counter() - t0
    return _KERNEL


# ---------------------------------------------------------------------------------------------
# the driver: the numpy path's set-up, the time blocks, the results as the numpy path gives them
# ---------------------------------------------------------------------------------------------
def check_supported(base: Any, ov: Mapping[str, np.ndarray], *, trace: bool = False, log: Any = None) -> None:
    """Raise :class:`KernelUnsupported` (one line: why) if the kernel does not compute this batch."""
    from ..laws import get_law
    from ..runtime.build import fault_config

    if base.robot.plant != "axis":
        raise KernelUnsupported(f"robot.plant = {base.robot.plant!r}: the kernel runs the 'axis' plant only")
    if trace:
        raise KernelUnsupported("a trace (the time series) is not kept by the kernel: use kernel='numpy'")
    if log is not None:
        raise KernelUnsupported("a run log is not written by the kernel: use kernel='numpy'")
    name = base.controller.law
    if name not in SUPPORTED_LAWS:
        raise KernelUnsupported(f"controller.law = {name!r} has no kernel (supported: {', '.join(SUPPORTED_LAWS)})")
    law = get_law(name)
    if (law.step, law.init, law.stiffness_estimate) != _LAW_FUNCS[name]:
        raise KernelUnsupported(f"controller.law = {name!r}: its step, init or stiffness_estimate was replaced")
    fc = fault_config(base)
    if fc.on_link or fc.servo_saturation < 1.0:
        raise KernelUnsupported("[faults] are injected by the numpy path only (faults.* keys)")
    if base.environment.contact not in CONTACT_IDS:
        raise KernelUnsupported(f"environment.contact = {base.environment.contact!r} has no kernel")


def _col(value: Any, n: int) -> np.ndarray:
    return np.ascontiguousarray(np.broadcast_to(np.asarray(value, dtype=float), (n,)))


def _width(value: Any) -> int:
    return 1 if np.ndim(value) == 0 else int(np.size(value))


def _exp_mode(contact: str, exponent: Any) -> int:
    """numpy's ``d ** n`` on an array d: a scalar n of 1, 2, 0.5, 0, -1 takes a fast path (copy,
    square, sqrt, ones, reciprocal), any other (or an array of n) is pow()."""
    if contact != "hunt-crossley" or np.ndim(exponent) != 0:
        return EXP_POW
    return {1.0: EXP_ONE, 2.0: EXP_SQUARE, 0.5: EXP_SQRT, 0.0: EXP_ZERO, -1.0: EXP_RECIP}.get(float(exponent),
                                                                                          EXP_POW)


def run_axis_batch(base: Any, ov: Mapping[str, np.ndarray], shape: tuple[int, ...],
                   progress: Callable[[float], None] | None = None, common_noise: bool = False,
                   member_seeds: np.ndarray | None = None, *, block: int | None = None,
                   ) -> tuple[dict[str, np.ndarray], None, dict[str, Any] | None, dict[str, Any], float]:
    """What ``run._execute`` returns (metrics, trace None, the stop of the whole batch or None, the
    supervisor's verdicts, the end time in s), computed by the kernel. ``block``: periods per time
    block (default: from the memory budget ``BLOCK_BYTES``, at most ``MAX_BLOCK``)."""
    from .. import signal
    from ..analysis.metrics import MetricsAccumulator
    from ..laws import get_law, law_params
    from ..run import _values, axis_task, make_plant
    from ..runtime.build import safety_limits
    from ..safety.batch import AXIS_RULES, BatchSupervisor
    from ..safety.supervisor import RULES

    check_supported(base, ov)
    (n,) = shape
    Ts = base.run.Ts
    c = _values(base, ov, "controller")
    name = c["law"]
    law = get_law(name)
    lid = LAW_IDS[name]
    p = law_params(law, c, Ts)
    plant = make_plant(base, ov, shape, common_noise, member_seeds)
    task = axis_task(base, ov, plant)
    z = _values(base, ov, "sensor")
    limits = safety_limits(base, values={"controller": c, "sensor": z, "safety": _values(base, ov, "safety")})
    filt = signal.force_filters(c["filter_cutoff"], c["notch_q"], z["vibration_frequency"], Ts)
    if len(filt.stages) > 3:  # pragma: no cover - force_filters makes at most three
        raise KernelUnsupported("more than three filter stages")
    band = _values(base, ov, "run")["settling_band"]
    F_d = c["F_d"]
    duration = base.n_steps * Ts
    max_steps = int(round(duration / Ts))
    steady_from = base.steady_state_start

    # --- the start, by the numpy code itself ---
    obs = plant.reset()  # draws the gain error and the first noise sample
    sen = plant._sensor
    rng = plant._rng
    ref0 = task.reference(obs.t)
    X0 = obs.X_a
    state0 = law.init(p, X0, ref0)
    fst0 = signal.chain_init(filt, obs.F)
    bs = BatchSupervisor(limits, shape)
    acc = MetricsAccumulator(shape, F_d, Ts, 0.0, band)

    # --- the parameters ---
    par = np.zeros((n, NPAR))
    pcol = {P_ALPHA: plant._alpha, P_GAIN: sen.gain, P_BIAS: sen.bias, P_STD: sen.noise_std,
            P_RES: sen.resolution, P_KE: plant.K_e, P_BE: plant.B_e, P_EXPN: plant.exponent,
            P_MR: p.M_r, P_BR: p.B_r, P_KR: p.K_r, P_FD: p.F_d, P_FMAX: limits.force_max,
            P_CLAMPF: bs._clamp_F, P_CONTF: bs._contact_F, P_DMAX: bs._dmax, P_DDMAX: bs._ddmax,
            P_STEPB: bs._step_back, P_RDIST: limits.retreat_distance, P_CLMAX: limits.contact_lost_max,
            P_SPIKE: bs._spike, P_SPER: limits.spike_periods,
            P_RANGE: bs._range if bs._range is not None else 0.0, P_BAND: band}
    if lid == 0:
        pcol.update({P_KN: p.K_e_nominal, P_C: p.c})
    elif lid == 1:
        pcol.update({P_KN: p.K_e_nominal, P_ZETA: p.zeta, P_BMIN: p.B_min, P_BMAX: p.B_max, P_LAG: p.lag,
                     P_QJR: p.q_jr, P_QK: p.q_k, P_RF: p.r_f, P_FMIN: p.f_min, P_SIGMA: p.sigma})
    for key, value in pcol.items():
        par[:, key] = _col(value, n)
    for si, stage in enumerate(filt.stages):
        for ci, coef in enumerate(stage):
            par[:, P_FC + 5 * si + ci] = _col(coef, n)
    if not np.all(np.asarray(F_d) == np.asarray(p.F_d)):  # pragma: no cover - the same [controller] value
        raise KernelUnsupported("the metrics' F_d differs from the law's")

    # --- the state ---
    st = np.zeros((n, NST))
    st[:, S_XA] = _col(obs.X_a, n)
    st[:, S_FR] = _col(obs.F, n)
    st[:, S_FT] = _col(obs.F_true, n)
    for key in (S_CODE,):
        st[:, key] = -1.0
    for key in (S_TT, S_TV, S_TL, S_XFROM, S_X1, S_X2, S_SENT, S_SENTB, S_LOSTS, S_FGOOD, S_TC, S_TLO,
                S_FZ_RMS, S_FZ_MAX, S_FZ_OVS, S_FZ_SET, S_FZ_LOSS, S_FZ_K, S_FZ_TC):
        st[:, key] = np.nan
    st[:, S_DONEK] = -1.0
    st[:, S_NFK] = -1.0
    st[:, S_OVS] = -np.inf
    st[:, S_FMAX] = -np.inf
    for si, fs in enumerate(fst0):
        st[:, S_Z + 2 * si] = _col(fs.z1, n)
        st[:, S_Z + 2 * si + 1] = _col(fs.z2, n)
    L = S_L
    st[:, L] = _col(state0.X_t, n)
    st[:, L + 1] = _col(state0.Xdot_t, n)
    if lid == 0:
        st[:, L + 2] = _col(state0.K_star, n)
        st[:, L + 3] = _col(state0.K_hat, n)
        st[:, L + 4] = _col(state0.dF, n)
    else:
        st[:, L + 2] = _col(state0.dF, n)
    if lid == 1:
        s0 = state0
        for off, v in enumerate((s0.d, s0.v, s0.a, s0.k, *s0.P, s0.k_hat, s0.xe_hat, s0.B,
                                 np.asarray(s0.seen, float), s0.phi, s0.nf, s0.f_mean, s0.f_m2, s0.r_f)):
            st[:, L + 3 + off] = _col(v, n)
    D = int(plant.delay_steps)
    dbuf = np.ascontiguousarray(np.broadcast_to(np.asarray(obs.X_a, float)[:, None], (n, max(D, 1))))
    dbuf = dbuf[:, :D].copy() if D else np.zeros((n, 0))

    # --- the structure ---
    rule_retreat = np.array([1.0 if {r.name: r for r in RULES}[name].action == "retreat" else 0.0
                             for name in AXIS_RULES])
    ke_col = plant.K_e_profile != "constant"
    cfg = np.zeros(NCFG, np.int64)
    cfg[C_LAW] = lid
    cfg[C_VARIANT] = 1 if getattr(p, "variant", "consistent") == "as-printed" else 0
    cfg[C_SOURCE] = 1 if getattr(p, "force_source", "measured") == "model" else 0
    cfg[C_CONTACT] = CONTACT_IDS[plant.contact]
    cfg[C_EXPMODE] = _exp_mode(plant.contact, plant.exponent)
    noise_on = bool(sen._noise_on) and rng is not None
    cfg[C_NOISE] = int(noise_on)
    cfg[C_VIB] = int(bool(sen._vib_on))
    cfg[C_RES] = int(bool(sen._res_all) or bool(sen._res_any))
    cfg[C_KEMODE] = int(ke_col)
    cfg[C_NST] = len(filt.stages)
    cfg[C_DELAY] = D
    cfg[C_RANGE] = int(bs._range is not None)
    kern = compile_kernel()

    # --- the time blocks: widths (1: one value for the batch) and the block length ---
    r0 = ref0
    xe0, xv0, _ = plant.surface.along_path(Ts, plant.feed)
    widths = {"r_xe": _width(r0.X_e), "r_xd": _width(r0.X_d), "r_v": _width(r0.Xdot_d), "r_a": _width(r0.Xddot_d),
              "p_xe": _width(xe0), "p_v": _width(xv0),
              "p_ke": _width(plant.stiffness(Ts)) if ke_col else 1,
              "p_vib": _width(sen.vibration_amplitude * np.sin(2.0 * math.pi * sen.vibration_frequency * Ts))
              if sen._vib_on else 1,
              "p_z": (1 if common_noise else n) if noise_on else 1}
    wide = sum(w for w in widths.values() if w > 1)
    if block is None:
        block = MAX_BLOCK if wide == 0 else int(BLOCK_BYTES // (16 * wide))  # staged, then member-major
        block = max(MIN_BLOCK, min(MAX_BLOCK, block))
    block = max(1, min(int(block), max(max_steps, 1)))
    stage = {key: np.zeros((block, w)) for key, w in widths.items()}  # filled period by period
    cols: dict[str, np.ndarray] = {}  # the kernel's: member-major
    steady = np.zeros(block, np.bool_)
    nss = np.zeros(block, np.int64)
    member_rng = type(rng).__name__ == "MemberStreams"

    def fill(k0: int, k1: int, nss_before: int) -> int:
        count = nss_before
        r_xe, r_xd, r_v, r_a = stage["r_xe"], stage["r_xd"], stage["r_v"], stage["r_a"]
        p_xe, p_v, p_ke, p_vib = stage["p_xe"], stage["p_v"], stage["p_ke"], stage["p_vib"]
        for j, k in enumerate(range(k0, k1)):
            t = k * Ts if k else obs.t
            ref = task.reference(t)
            r_xe[j], r_xd[j], r_v[j], r_a[j] = ref.X_e, ref.X_d, ref.Xdot_d, ref.Xddot_d
            t1 = (k + 1) * Ts
            X_e, Xdot_e, _ = plant.surface.along_path(t1, plant.feed)
            p_xe[j], p_v[j] = X_e, Xdot_e
            if ke_col:
                p_ke[j] = plant.stiffness(t1)
            if sen._vib_on:
                p_vib[j] = sen.vibration_amplitude * np.sin(2.0 * math.pi * sen.vibration_frequency * t1)
            on = steady_from is None or t >= steady_from - 1e-12
            steady[j] = on
            count += int(on)
            nss[j] = count
        m = k1 - k0
        if noise_on:
            pz = stage["p_z"]
            if common_noise:
                pz[:m, 0] = rng.standard_normal(m)
            elif member_rng:
                for j in range(m):
                    pz[j] = rng.standard_normal(shape)
            else:  # one generator for the batch: (m, n) draws, row after row, as m draws of n
                rng.standard_normal(out=pz[:m])
        for key, a in stage.items():
            cols[key] = np.ascontiguousarray(a[:m].T)
        return count

    # --- the run, block by block ---
    s_in, s_out = st, np.empty_like(st)
    d_in, d_out = dbuf, np.empty_like(dbuf)
    k0 = 0
    count = 0
    k_last = max_steps - 1  # the last period run
    stop_k = -1
    broke = False
    planned = max(duration, Ts)
    while k0 < max_steps:
        k1 = min(k0 + block, max_steps)
        count_after = fill(k0, k1, count)
        kern(k0, k1, Ts, cfg, rule_retreat, par, s_in, s_out, d_in, d_out, cols["r_xe"], cols["r_xd"],
             cols["r_v"], cols["r_a"], cols["p_xe"], cols["p_v"], cols["p_ke"], cols["p_vib"], cols["p_z"],
             steady, nss)
        done = s_out[:, S_DONEK]
        nfk = s_out[:, S_NFK]
        end = -1
        if np.all(done >= 0.0):  # every member stopped and still: the run ends at the last of them
            end = int(done.max())
        if np.any(nfk >= 0.0):  # a command the supervisor did not see is not finite: the batch stops
            first_bad = int(nfk[nfk >= 0.0].min())
            if end < 0 or first_bad < end:
                end, stop_k = first_bad, first_bad
        if end >= 0:
            if end < k1 - 1:  # run the block again from its start, up to that period
                kern(k0, end + 1, Ts, cfg, rule_retreat, par, s_in, s_out, d_in, d_out, cols["r_xe"],
                     cols["r_xd"], cols["r_v"], cols["r_a"], cols["p_xe"], cols["p_v"], cols["p_ke"],
                     cols["p_vib"], cols["p_z"], steady, nss)
                count_after = int(nss[end - k0])
            k_last, broke = end, True
            s_in = s_out
            count = count_after
            break
        s_in, s_out = s_out, s_in
        d_in, d_out = d_out, d_in
        count = count_after
        k0 = k1
        if progress is not None:
            progress(min(k1 * Ts / planned, 1.0))
    final = s_in
    # the loop broke at k_last (before the plant's step) or ran to the end
    t_end = (k_last * Ts if k_last else obs.t) if broke else (max_steps * Ts if max_steps else obs.t)

    # --- the results, through the numpy objects that give them ---
    frozen = final[:, S_FROZ] != 0.0
    acc._sumsq = final[:, S_SUMSQ].copy()
    acc._absmax = final[:, S_ABSMAX].copy()
    acc._nloss = final[:, S_NLOSS].astype(np.int64)
    acc._nss = count
    acc._t_contact = final[:, S_TC].copy()
    acc._overshoot = final[:, S_OVS].copy()
    acc._t_last_out = final[:, S_TLO].copy()
    acc._t_last = k_last * Ts if k_last > 0 else 0.0
    if frozen.any():
        acc._frozen = (frozen.copy(), {
            "force_error_rms": final[:, S_FZ_RMS].copy(), "force_error_max": final[:, S_FZ_MAX].copy(),
            "force_overshoot": final[:, S_FZ_OVS].copy(), "settling_time": final[:, S_FZ_SET].copy(),
            "contact_loss_fraction": final[:, S_FZ_LOSS].copy(), "stiffness_estimate": final[:, S_FZ_K].copy(),
            "first_contact_time": final[:, S_FZ_TC].copy()})
    if lid == 0:
        est: Any = np.abs(final[:, L + 2])
    elif lid == 1:
        est = final[:, L + 3 + 14].copy()
    else:
        est = None
    raw = acc.result(est)
    fmax = final[:, S_FMAX]
    raw["force_true_max"] = np.where(np.isfinite(fmax), fmax, np.nan)

    tripped = final[:, S_TRIP] != 0.0
    bs.tripped = tripped.copy()
    bs.all_tripped = bool(tripped.all())
    bs.code = final[:, S_CODE].astype(np.int64)
    bs.t = np.where(tripped, final[:, S_TT], np.nan)
    bs.value = np.where(tripped, final[:, S_TV], np.nan)
    bs.limit = np.where(tripped, final[:, S_TL], np.nan)
    bs.clamps = final[:, S_CLAMPS].astype(np.int64)
    bs.spikes_rejected = final[:, S_SREJ].astype(np.int64)
    verdicts = bs.verdicts()
    stop = None
    if stop_k >= 0:
        from ..runtime.loop import _show

        sent = final[:, S_SENT].copy()
        reason = f"command: the law's command X_t = {_show(sent)} at t = {k_last * Ts:.4f} s is not finite"
        verdicts["reason"] = reason
        stop = {"stopped": True, "reason": reason, "t": t_end}
    return raw, None, stop, verdicts, t_end
