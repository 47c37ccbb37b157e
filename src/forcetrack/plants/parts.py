"""Workpieces for the arm simulation: their surface geometry, in the part's own frame.

Part frame: origin at the centre of the part's top surface, z up (out of the part), x and y across.
The top surface is z = f(x, y) over |x| <= Lx/2, |y| <= Ly/2. The part is placed in the world by a
position (m) and a yaw about world z (rad).

- ``curved``: a convex cylinder section of radius R (m), axis along y: f = sqrt(R^2 - x^2) - R
  (aluminium in the paper's Sect. 5.1). Simulated with MuJoCo's soft contact on a cylinder geom.
- ``flat``: f = 0, for a surface the controller is told flat.
- ``complex``: a freeform surface (nickel, Sect. 5.2) from the analytic function ``FREEFORM`` (or
  the terms :func:`freeform_terms` draws for a numbered part) scaled by ``amplitude``, or from a
  height-map grid file (CSV or NPY, rows along y from -Ly/2 to +Ly/2,
  columns along x from -Lx/2 to +Lx/2, heights in m). Simulated with a contact force computed from the
  surface itself (``penalty_contact``), because MuJoCo's heightfield contacts cannot be tuned to a
  stiffness (simulation-facts.md).

All functions take and return plain floats on the control path (no small numpy arrays: they cost
~1 us each).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ScenarioError

#: (relative amplitude, wavelength x [m], wavelength y [m], phase [rad]) of the analytic freeform:
#: f = A sum_i a_i sin(2 pi x / lx_i + phase_i) cos(2 pi y / ly_i)
FREEFORM = ((1.0, 0.24, 0.30, 0.0), (0.35, 0.11, 0.16, 1.0), (0.15, 0.07, 0.5, 2.0))


def freeform_terms(seed: int) -> tuple[tuple[float, float, float, float], ...]:
    """The terms of freeform part number ``seed`` (>= 1): three of ``FREEFORM``'s form, drawn from
    ``numpy.random.default_rng([0xF4EE, seed])`` at its scales (relative amplitudes 1, 0.2-0.5 and
    0.1-0.25; wavelengths along x 0.08-0.3 m, the longest first, and along y 0.12-0.5 m; phases
    0-2 pi), so that a benchmark can hold out surfaces its tuning never saw. Scaled by
    ``amplitude`` like the analytic part's."""
    if int(seed) < 1:
        raise ValueError(f"freeform seed {seed!r}: must be a whole number >= 1 (0 is FREEFORM itself)")
    rng = np.random.default_rng([0xF4EE, int(seed)])
    a = (1.0, float(rng.uniform(0.2, 0.5)), float(rng.uniform(0.1, 0.25)))
    lx = sorted((float(v) for v in rng.uniform(0.08, 0.3, 3)), reverse=True)
    ly = [float(v) for v in rng.uniform(0.12, 0.5, 3)]
    ph = [float(v) for v in rng.uniform(0.0, 2.0 * math.pi, 3)]
    return tuple((a[i], lx[i], ly[i], ph[i]) for i in range(3))


@dataclass(frozen=True)
class Part:
    """A workpiece: kind, size (m), placement, and its surface f(x, y) in the part frame."""

    kind: str = "curved"
    length: float = 0.20  # m, along x
    width: float = 0.15  # m, along y
    position: tuple[float, float, float] = (-0.50, -0.13, 0.20)  # m, world position of the part origin
    yaw: float = 0.0  # rad, about world z
    radius: float = 0.30  # m, curved: the cylinder's radius
    amplitude: float = 0.008  # m, complex (analytic): scale of FREEFORM
    height_map: np.ndarray | None = field(default=None, repr=False)  # (ny, nx) m, complex from a file
    #: complex (analytic): the terms (a, lx, ly, phase) of its sum, ``FREEFORM`` when None
    #: (:func:`freeform_terms` draws others: parts nobody has tuned on)
    terms: tuple[tuple[float, float, float, float], ...] | None = None

    def __post_init__(self) -> None:
        if self.kind not in ("curved", "complex", "flat"):
            raise ValueError(f"unknown part {self.kind!r}; allowed: curved, complex, flat")
        if self.kind == "curved" and self.radius <= 0.5 * self.length:
            raise ScenarioError(f"workpiece.radius = {self.radius}: must exceed half the length "
                                f"{0.5 * self.length:g} m (m)")
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        object.__setattr__(self, "_cs", (c, s))
        # the analytic freeform's terms with their constant factors (the same products as in
        # surface(): A wx and A wy are formed first there too)
        terms = []
        for a, lx, ly, ph in (self.terms or FREEFORM):
            wx, wy = 2 * math.pi / lx, 2 * math.pi / ly
            A = a * self.amplitude
            terms.append((A, wx, wy, ph, A * wx, A * wy))
        object.__setattr__(self, "_freeform", tuple(terms))
        if self.height_map is not None:
            hm = np.asarray(self.height_map, float)
            ny, nx = hm.shape
            xs = np.linspace(-self.length / 2, self.length / 2, nx)
            ys = np.linspace(-self.width / 2, self.width / 2, ny)
            gy, gx = np.gradient(hm, ys, xs)
            object.__setattr__(self, "_grid", (xs[0], ys[0], xs[1] - xs[0], ys[1] - ys[0], nx, ny,
                                               hm.tolist(), gx.tolist(), gy.tolist()))

    # -- frames -------------------------------------------------------------------------------
    def to_local(self, p: Any) -> tuple[float, float, float]:
        """World point (m) -> part frame (m)."""
        c, s = self._cs  # type: ignore[attr-defined]
        dx, dy, dz = p[0] - self.position[0], p[1] - self.position[1], p[2] - self.position[2]
        return c * dx + s * dy, -s * dx + c * dy, dz

    def to_world(self, q: Any) -> tuple[float, float, float]:
        """Part-frame point (m) -> world (m)."""
        c, s = self._cs  # type: ignore[attr-defined]
        return (self.position[0] + c * q[0] - s * q[1], self.position[1] + s * q[0] + c * q[1],
                self.position[2] + q[2])

    def dir_to_world(self, v: Any) -> tuple[float, float, float]:
        c, s = self._cs  # type: ignore[attr-defined]
        return c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]

    # -- the surface --------------------------------------------------------------------------
    def surface(self, x: float, y: float) -> tuple[float, float, float]:
        """(f, df/dx, df/dy) of the top surface at part-frame (x, y), m and m/m."""
        kind = self.kind
        if kind == "curved":
            R = self.radius
            lo = -0.999 * R
            xc = lo if lo > x else x  # min(max(x, -0.999 R), 0.999 R)
            hi = 0.999 * R
            if hi < xc:
                xc = hi
            r = math.sqrt(R * R - xc * xc)
            return r - R, -xc / r, 0.0
        if kind == "flat":
            return 0.0, 0.0, 0.0
        if self.height_map is not None:
            return self._bilinear(x, y)
        f = fx = fy = 0.0
        sin, cos = math.sin, math.cos
        for A, wx, wy, ph, Awx, Awy in self._freeform:  # type: ignore[attr-defined]
            sx, cx = sin(wx * x + ph), cos(wx * x + ph)
            sy, cy = sin(wy * y), cos(wy * y)
            f += A * sx * cy
            fx += Awx * cx * cy
            fy -= Awy * sx * sy
        return f, fx, fy

    def _bilinear(self, x: float, y: float) -> tuple[float, float, float]:
        x0, y0, dx, dy, nx, ny, hm, gx, gy = self._grid  # type: ignore[attr-defined]
        u = min(max((x - x0) / dx, 0.0), nx - 1.000001)
        v = min(max((y - y0) / dy, 0.0), ny - 1.000001)
        i, j = int(u), int(v)
        fu, fv = u - i, v - j
        out = []
        for g in (hm, gx, gy):
            a = g[j][i] + fu * (g[j][i + 1] - g[j][i])
            b = g[j + 1][i] + fu * (g[j + 1][i + 1] - g[j + 1][i])
            out.append(a + fv * (b - a))
        return out[0], out[1], out[2]

    def normal(self, x: float, y: float) -> tuple[float, float, float]:
        """Unit outward normal (part frame) at (x, y)."""
        return self.height_normal(x, y)[1]

    def height_normal(self, x: float, y: float) -> tuple[float, tuple[float, float, float]]:
        """(f [m], unit outward normal (part frame)) at (x, y)."""
        if self.kind == "curved":  # surface() written out (the same arithmetic)
            R = self.radius
            lo = -0.999 * R
            xc = lo if lo > x else x
            hi = 0.999 * R
            if hi < xc:
                xc = hi
            r = math.sqrt(R * R - xc * xc)
            fx = -xc / r
            k = 1.0 / math.sqrt(1.0 + fx * fx + 0.0 * 0.0)
            return r - R, (-fx * k, -0.0 * k, k)
        f, fx, fy = self.surface(x, y)
        k = 1.0 / math.sqrt(1.0 + fx * fx + fy * fy)
        return f, (-fx * k, -fy * k, k)

    def point(self, x: float, y: float) -> tuple[float, float, float]:
        """The surface point (part frame, m) above (x, y)."""
        return x, y, self.surface(x, y)[0]

    def curvature_radius(self, x: float, y: float, direction: str = "x") -> float:
        """Radius of curvature (m, inf if flat) of the surface at (x, y) along x or y (convex > 0)."""
        e = 1e-4
        if direction == "x":
            f2 = (self.surface(x + e, y)[0] - 2 * self.surface(x, y)[0] + self.surface(x - e, y)[0]) / e**2
            f1 = self.surface(x, y)[1]
        else:
            f2 = (self.surface(x, y + e)[0] - 2 * self.surface(x, y)[0] + self.surface(x, y - e)[0]) / e**2
            f1 = self.surface(x, y)[2]
        k = -f2 / (1 + f1 * f1) ** 1.5
        return math.inf if abs(k) < 1e-9 else 1.0 / k


def load_height_map(path: str | Path, key: str = "workpiece.height_map") -> np.ndarray:
    """A height map (m) from a CSV (comma separated, '#' comments) or NPY file: rows along y
    (``key``: the scenario key named in an error)."""
    p = Path(path)
    if not p.is_file():
        raise ScenarioError(f"scenario error: {key} = {str(path)!r}: file not found")
    try:
        hm = np.load(p) if p.suffix.lower() == ".npy" else np.loadtxt(p, delimiter=",", comments="#", ndmin=2)
    except (OSError, ValueError) as exc:
        raise ScenarioError(f"scenario error: {key} = {str(path)!r}: unreadable: {exc}") from None
    hm = np.asarray(hm, float)
    if hm.ndim != 2 or min(hm.shape) < 3 or not np.all(np.isfinite(hm)):
        raise ScenarioError(f"scenario error: {key} = {str(path)!r}: needs a finite 2-D grid "
                            f"of at least 3 x 3 heights in m, got shape {hm.shape}")
    return hm


@dataclass
class PenaltyContact:
    """A contact force computed from the surface itself, for freeform parts.

    The pad is a sphere of radius r centred at c. Penetration delta = r - (c - p).n, with p the
    surface point beneath c and n its normal (one refinement of the foot point). Normal force
    F = K delta^n + B delta^n delta_dot (n = 1: spring + damper), clipped at 0, plus Coulomb friction
    mu F against the sliding velocity (regularised below v_eps). K in N/m (N/m^n), B in N s/m.
    """

    part: Part
    K: float  # N/m
    B: float  # N s/m
    exponent: float = 1.0
    mu: float = 0.3
    v_eps: float = 1e-3  # m/s

    def force(self, c: Any, v: Any, r: float) -> tuple[float, tuple[float, float, float], tuple[float, float, float], float]:
        """(F_n [N], force on the pad (world, N), contact point (world, m), delta [m]) for the pad
        centre c (world, m) moving at v (world, m/s)."""
        part = self.part
        lx, ly, lz = part.to_local(c)
        f, n = part.height_normal(lx, ly)
        d = (lz - f) * n[2]  # distance to the tangent plane at (lx, ly)
        lx2, ly2 = lx - d * n[0], ly - d * n[1]
        f, n = part.height_normal(lx2, ly2)
        dist = (lx - lx2) * n[0] + (ly - ly2) * n[1] + (lz - f) * n[2]
        delta = r - dist
        cp = part.to_world((lx - r * n[0], ly - r * n[1], lz - r * n[2]))
        if delta <= 0.0:
            return 0.0, (0.0, 0.0, 0.0), cp, delta
        nw = part.dir_to_world(n)
        vn = v[0] * nw[0] + v[1] * nw[1] + v[2] * nw[2]
        dn = delta ** self.exponent if self.exponent != 1.0 else delta
        Fn = self.K * dn - self.B * dn * vn if self.exponent != 1.0 else self.K * delta - self.B * vn
        if Fn <= 0.0:
            return 0.0, (0.0, 0.0, 0.0), cp, delta
        vt = (v[0] - vn * nw[0], v[1] - vn * nw[1], v[2] - vn * nw[2])
        speed = math.sqrt(vt[0] ** 2 + vt[1] ** 2 + vt[2] ** 2)
        scale = self.mu * Fn / max(speed, self.v_eps)
        F = (Fn * nw[0] - scale * vt[0], Fn * nw[1] - scale * vt[1], Fn * nw[2] - scale * vt[2])
        return Fn, F, cp, delta
