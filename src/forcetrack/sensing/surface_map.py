"""The surface the contact found along a path, kept as a height map the next pass can be told.

Each period in contact (the dwell and the track, a force along the tool axis of at least ``F_min``)
the map keeps the pad's centre C (one pad radius ``r`` up the tool axis from the TCP: the centre of
the pad's sphere), the force f the part exerts on the tool (tared, base frame) and the normal the
tool stands on (the estimated one where the task estimates it, else the told one). When asked for
the heights it rebuilds the contact points:

- the normal n at each point: the kept normal with its component along the centre's path replaced
  by the path's own. Unloaded (moved out by the normal force's penetration, averaged over
  ``SMOOTH`` points), the centres run on the surface offset by r, whose tangent along the path is
  the surface's at the contact: the chord of the unloaded centres over ``baseline`` m of travel
  around the point gives it, not the estimate, which lags the surface by its rate limit. Across
  the path, the estimate's. With too little travel around it (the dwell, a pass's ends), the
  normal of the nearest point of the pass that has a chord, within a baseline of it; else the kept
  normal. (Not the force's direction at rest: static friction turns it towards the push, by up to
  atan(mu), 17 deg at mu = 0.3; measured 11 deg at the dwell of a part told flat);
- the distance from the centre to the real surface rho = r - (f . n) / K_e: the radius less the
  penetration of the normal force f . n (friction is across n and drops out) at the stiffness K_e
  identified at the dwell (:meth:`SurfaceMap.stiffness`: the centre's height against the force
  while the pad rests on the part), else the nominal one;
- the contact point c = C - rho n, and the slope (df/dx, df/dy) = (-n_x / n_z, -n_y / n_z) in the
  part's frame.

The map is a grid over the part's footprint (``length`` x ``width``, nodes every ``cell`` m, rows along
y: the layout of ``workpiece.height_map`` and ``plants.parts.load_height_map``), heights in m in the
part's frame (0 at the part's origin, the centre of its top). A point goes to its nearest node,
moved there along its slope (f + df/dx dx + df/dy dy); a node's height is the mean of its points. A
node the tool never came near takes the plane of the nearest node it did (its height and slope,
extended): across a path line the map carries the slope the tool measured there, not a flat step.

Assumptions, stated: the pad is a sphere touching the part at one point (the model's pad); the
contact is a linear spring at the dwell's stiffness (a wrong K_e shifts the heights by
F (1/K_e_used - 1/K_e): 0.9 mm on the nickel part, K_e 9000 N/m, at the nominal 5000); the normal
across the path is what the estimator or the told surface says it is (told flat with no estimator,
a slope of theta across the path biases the height by about rho (1/cos theta - 1): 0.76 mm at
14 deg on a 2-inch pad); the part holds still. Uncertainty: the scatter of each node's heights
(``sigma``, m) and the number of points (``count``). Pure: no I/O but :meth:`save`, no clock; the
points are kept as they come (72 bytes a period).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["SurfaceMap", "SMOOTH", "DWELL_MIN"]

#: points the penetration is averaged over for the chord of the unloaded centres (50 ms at 500 Hz)
SMOOTH = 25
#: the fewest points at rest the stiffness is identified from
DWELL_MIN = 50


class SurfaceMap:
    """Heights (m) of the real surface learned from the contact, on a grid over a part's footprint.

    ``part`` gives the frame (``plants.parts.Part``: its position, yaw, length and width); ``cell``:
    m between nodes; ``K_e``: the nominal stiffness (N/m); ``pad_radius``: m; ``F_min``: N, the least
    force a point is taken at."""

    def __init__(self, part: Any, cell: float, K_e: float, pad_radius: float, F_min: float,
                 baseline: float = 0.004) -> None:
        if not cell > 0.0:
            raise ValueError(f"cell = {cell!r}: must be > 0 (m)")
        self.part, self.cell, self.K_e = part, float(cell), float(K_e)
        self.pad_radius, self.F_min, self.baseline = float(pad_radius), float(F_min), float(baseline)
        L, W = float(part.length), float(part.width)
        self.nx = max(int(round(L / self.cell)) + 1, 3)
        self.ny = max(int(round(W / self.cell)) + 1, 3)
        self._x0, self._y0 = -0.5 * L, -0.5 * W
        self._dx, self._dy = L / (self.nx - 1), W / (self.ny - 1)
        self._pts: list[tuple[float, ...]] = []  # (C, f, n) of each point, base frame
        self._built: Any = None  # the nodes' sums, from the points as they were when last built
        self._K_set: float | None = None  # set_stiffness()
        self._K_id: tuple[float | None, str] | None = None  # identified (None: not yet tried)
        self.breaks: list[int] = []  # indices of points that start a new pass (a lift in between)
        self.outside = 0  # points off the footprint (not in the map), when last built

    # -- learning -------------------------------------------------------------------------------
    def add(self, tcp: Any, up: Any, n: Any, F: float, f: Any) -> bool:
        """One period in contact: the TCP (m, base frame), the tool's "up" (unit, out of the part
        along the tool axis), the outward normal n the tool stands on (unit, base frame), the force
        along the tool axis F (N, tared: a point is kept from F_min) and the force the part exerts on
        the tool f (N, base frame, tared; its component along the rebuilt normal is the normal
        force, friction left out). Returns whether a point was kept (False: the force below F_min
        or not finite, or the normal not out of the part)."""
        if not (F >= self.F_min and math.isfinite(F)):
            return False
        r = self.pad_radius
        C = (float(tcp[0]) + r * up[0], float(tcp[1]) + r * up[1], float(tcp[2]) + r * up[2])
        n0, n1, n2 = float(n[0]), float(n[1]), float(n[2])
        f0, f1, f2 = float(f[0]), float(f[1]), float(f[2])
        # finite: a finite sum has no inf or NaN in it (one that overflows is checked entry by entry)
        isf = math.isfinite
        if not (n2 > 1e-6 and (isf(C[0] + C[1] + C[2] + n0 + n1 + f0 + f1 + f2)
                               or all(isf(v) for v in (*C, n0, n1, f0, f1, f2)))):
            return False
        self._pts.append((C[0], C[1], C[2], f0, f1, f2, n0, n1, n2))
        self._built = None
        if not self.breaks:
            self._K_id = None
        return True

    def set_stiffness(self, K_e: float) -> None:
        """The environment's stiffness (N/m) the penetration is taken at from now on, instead of the
        one identified at the dwell (the points are kept with their force: the map is rebuilt)."""
        if not (K_e > 0.0 and math.isfinite(K_e)):
            raise ValueError(f"K_e = {K_e!r}: must be a finite stiffness > 0 (N/m)")
        self._K_set = float(K_e)
        self._built = None

    def stiffness(self) -> tuple[float, str]:
        """(K_e in N/m, where it comes from): the one :meth:`set_stiffness` gave ("set"); else the
        one identified at the first pass's dwell ("identified"); else the nominal one ("nominal",
        with why). Identified: at rest on the part (the pad's centre under ``baseline`` / 8 off its
        first point across the normal), the centre's height along the normal against the normal
        force, least squares: 1 / K_e is the slope. Taken where the force spans at least 1 N over at
        least ``DWELL_MIN`` points, the fit explains 90 % of the height's variance, and K_e is
        within 0.1-10x the nominal. Along the normal rebuilt there (at the nominal K_e), not the
        one the tool stood on: told flat on a slope, the push's direction is not the normal's."""
        if self._K_set is not None:
            return self._K_set, "set"
        if self._K_id is None:
            self._K_id = self._identify()
        K, why = self._K_id
        return (K, "identified") if K is not None else (self.K_e, f"nominal ({why})")

    def _identify(self) -> tuple[float | None, str]:
        end = self.breaks[0] if self.breaks else len(self._pts)
        if end < DWELL_MIN:
            return None, f"fewer than {DWELL_MIN} points in contact"
        C, f, N = (a[:end] for a in self._normals(self.K_e))  # the normals rebuilt at the nominal K_e
        if len(C) < DWELL_MIN:
            return None, f"fewer than {DWELL_MIN} points in contact"
        n = N[0]
        off = C - C[0]
        lateral = np.linalg.norm(off - (off @ n)[:, None] * n[None, :], axis=1)
        moved = np.flatnonzero(lateral > self.baseline / 8.0)
        k = int(moved[0]) if moved.size else len(C)
        if k < DWELL_MIN:
            return None, f"fewer than {DWELL_MIN} points at rest before the path moved"
        n = N[:k].mean(axis=0)
        n = n / np.linalg.norm(n)
        z, F = C[:k] @ n, f[:k] @ n
        if not F.max() - F.min() >= 1.0:
            return None, f"the force at rest spans {F.max() - F.min():.2g} N < 1 N"
        A = np.stack([np.ones_like(F), F], axis=1)
        coef = np.linalg.lstsq(A, z, rcond=None)[0]
        var = float(np.var(z))
        r2 = 1.0 - float(np.var(z - A @ coef)) / var if var > 0.0 else 0.0
        K = -1.0 / coef[1] if coef[1] < 0.0 else math.inf
        if not (r2 >= 0.9 and 0.1 * self.K_e <= K <= 10.0 * self.K_e):
            return None, f"the fit at rest gives K_e = {K:.4g} N/m with R^2 = {r2:.2f}"
        return float(K), ""

    def new_pass(self) -> None:
        """The tool lifted: the next point starts a new pass (no chord across the gap)."""
        if self._pts and (not self.breaks or self.breaks[-1] != len(self._pts)):
            self.breaks.append(len(self._pts))

    @property
    def points(self) -> int:
        """Contact points kept."""
        return len(self._pts)

    def contact_points(self) -> tuple[np.ndarray, np.ndarray]:
        """(c (N, 3), n (N, 3)): the contact points (m) and the normals there, base frame (see the
        module doc)."""
        K = self.stiffness()[0]
        C, f, N = self._normals(K)
        rho = self.pad_radius - np.sum(f * N, axis=1) / K  # the normal force's penetration
        return C - rho[:, None] * N, N

    def _normals(self, K: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(C, f, n): the centres, the forces and the rebuilt normals, at the stiffness K."""
        P = np.asarray(self._pts, float).reshape(-1, 9)
        C, f, N = P[:, :3], P[:, 3:6], P[:, 6:].copy()
        if len(P) > 2:
            # the centres unloaded (moved out by the normal force's penetration along the kept
            # normal): on the surface offset by r, whatever the force did
            d = np.linalg.norm(np.diff(C, axis=0), axis=1)
            jump = d > max(4.0 * self.cell, 0.5 * self.baseline)  # a gap: a new pass
            if self.breaks:
                jump[np.asarray([b - 1 for b in self.breaks if 0 < b < len(P)], dtype=np.intp)] = True
            seg = np.concatenate(([0], np.cumsum(jump)))
            first = np.searchsorted(seg, seg, side="left")  # each point's pass: its first and last point
            last = np.searchsorted(seg, seg, side="right") - 1
            i = np.arange(len(P))
            # the penetration averaged over the SMOOTH points around (the polisher's vibration and
            # the sensor's noise are in the force, not in the surface)
            pen = np.sum(f * N, axis=1) / K
            cum = np.concatenate(([0.0], np.cumsum(pen)))
            a0, a1 = np.maximum(i - SMOOTH // 2, first), np.minimum(i + SMOOTH // 2, last) + 1
            C0 = C + ((cum[a1] - cum[a0]) / (a1 - a0))[:, None] * N
            d = np.linalg.norm(np.diff(C0, axis=0), axis=1)
            s = np.concatenate(([0.0], np.cumsum(np.where(jump, 0.0, d))))
            h = 0.5 * self.baseline
            lo = np.maximum(np.searchsorted(s, s - h, side="left"), first)
            hi = np.minimum(np.searchsorted(s, s + h, side="right") - 1, last)
            chord = C0[hi] - C0[lo]
            k = np.linalg.norm(chord, axis=1)
            ok = (k >= 0.75 * self.baseline) & (hi > i) & (lo < i)
            t = chord[ok] / k[ok, None]
            m = N[ok] - np.sum(N[ok] * t, axis=1)[:, None] * t
            km = np.linalg.norm(m, axis=1)
            good = km > 0.5  # the kept normal not along the path
            sel = np.flatnonzero(ok)[good]
            N[sel] = m[good] / km[good, None]
            # a point with no chord around it (the dwell, a pass's ends) takes the normal of the
            # nearest point of its pass that has one, within a baseline of it; else its kept normal
            if sel.size and sel.size < len(P):
                pos = np.searchsorted(sel, i)
                a, b = sel[np.maximum(pos - 1, 0)], sel[np.minimum(pos, sel.size - 1)]
                near = np.where(np.abs(s[a] - s) <= np.abs(s[b] - s), a, b)
                use = (seg[near] == seg) & (np.linalg.norm(C0[near] - C0, axis=1) <= self.baseline)
                use[sel] = False
                N[use] = N[near[use]]
        return C, f, N

    def _sums(self) -> tuple[np.ndarray, ...]:
        if self._built is not None:
            return self._built
        shape = (self.ny, self.nx)
        cnt, hs, h2, gxs, gys = (np.zeros(shape) for _ in range(5))
        self.outside = 0
        if self._pts:
            c, N = self.contact_points()
            part = self.part
            cs, sn = part._cs
            P = part.position
            dx, dy = c[:, 0] - P[0], c[:, 1] - P[1]
            x, y, z = cs * dx + sn * dy, -sn * dx + cs * dy, c[:, 2] - P[2]
            nlx, nly, nlz = cs * N[:, 0] + sn * N[:, 1], -sn * N[:, 0] + cs * N[:, 1], N[:, 2]
            fx, fy = -nlx / nlz, -nly / nlz
            i = np.rint((x - self._x0) / self._dx).astype(np.intp)
            j = np.rint((y - self._y0) / self._dy).astype(np.intp)
            inside = (i >= 0) & (i < self.nx) & (j >= 0) & (j < self.ny)
            self.outside = int((~inside).sum())
            i, j, x, y, z, fx, fy = (a[inside] for a in (i, j, x, y, z, fx, fy))
            h = z + fx * (self._x0 + i * self._dx - x) + fy * (self._y0 + j * self._dy - y)
            for acc, v in ((cnt, 1.0), (hs, h), (h2, h * h), (gxs, fx), (gys, fy)):
                np.add.at(acc, (j, i), v)
        self._built = (cnt, hs, h2, gxs, gys)
        return self._built

    # -- what was learned -----------------------------------------------------------------------
    @property
    def count(self) -> np.ndarray:
        """Points per node, (ny, nx)."""
        return self._sums()[0].copy()

    @property
    def visited(self) -> np.ndarray:
        """Nodes with at least one point, (ny, nx) bool."""
        return self._sums()[0] > 0

    @property
    def sigma(self) -> np.ndarray:
        """The scatter (m, standard deviation) of each node's heights; NaN where it has none."""
        cnt, hs, h2, _, _ = self._sums()
        with np.errstate(invalid="ignore", divide="ignore"):
            m = hs / cnt
            return np.sqrt(np.maximum(h2 / cnt - m * m, 0.0))

    def grid(self) -> tuple[np.ndarray, np.ndarray]:
        """(xs (nx,), ys (ny,)): the nodes' coordinates in the part's frame (m)."""
        return (self._x0 + self._dx * np.arange(self.nx), self._y0 + self._dy * np.arange(self.ny))

    def heights(self) -> np.ndarray:
        """The learned heights (m, (ny, nx), rows along y): each visited node's mean, every other
        node on the plane of its nearest visited node. Raises ValueError with no point yet."""
        n, hs, _, gxs, gys = self._sums()
        seen = n > 0
        if not seen.any():
            raise ValueError("no surface learned: no contact point was taken (the force never reached "
                             f"F_min = {self.F_min:.3g} N on the part)")
        cnt = np.where(seen, n, 1.0)
        h, gx, gy = hs / cnt, gxs / cnt, gys / cnt
        xs, ys = self.grid()
        X, Y = np.meshgrid(xs, ys)
        vj, vi = np.nonzero(seen)
        out = h.copy()
        uj, ui = np.nonzero(~seen)
        if uj.size:
            vx, vy = xs[vi], ys[vj]
            near = np.empty(uj.size, dtype=np.intp)
            for a in range(0, uj.size, 4096):  # nearest visited node, in blocks (bounded memory)
                b = slice(a, a + 4096)
                d2 = (X[uj[b], ui[b]][:, None] - vx[None, :]) ** 2 + (Y[uj[b], ui[b]][:, None] - vy[None, :]) ** 2
                near[b] = np.argmin(d2, axis=1)
            nj, ni = vj[near], vi[near]
            out[uj, ui] = (h[nj, ni] + gx[nj, ni] * (X[uj, ui] - xs[ni]) + gy[nj, ni] * (Y[uj, ui] - ys[nj]))
        return out

    def save(self, path: str | Path) -> Path:
        """Write :meth:`heights` as a CSV (comma separated, '#' comments: what it is) or, for a
        ``.npy`` name, NPY: the format ``workpiece.height_map`` and ``workpiece.reference_map`` read."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        hm = self.heights()
        if p.suffix.lower() == ".npy":
            np.save(p, hm)
            return p
        part = self.part
        head = (f"forcetrack: the surface learned from the contact (m, the part's frame, rows along y); "
                f"{self.ny} x {self.nx} nodes every {self.cell:g} m over {part.length:g} x {part.width:g} m; "
                f"{int(self.visited.sum())} nodes from {self.points} contact points, the rest on the plane of the "
                "nearest; tell it with workpiece.reference = 'map', workpiece.reference_map = this file")
        np.savetxt(p, hm, delimiter=",", header=head, fmt="%.9g")
        return p

    def summary(self) -> dict[str, Any]:
        """Points taken, nodes visited of all, the nodes' median scatter (m)."""
        seen = self.visited
        sig = self.sigma[seen & (self._sums()[0] > 1)]
        K, src = self.stiffness()
        return {"points": self.points, "nodes_visited": int(seen.sum()), "nodes": int(seen.size),
                "cell": self.cell, "sigma_median": float(np.median(sig)) if sig.size else None,
                "K_e": K, "K_e_source": src}
