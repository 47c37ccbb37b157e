"""Sensing: from the robot's wrench to the force the law is given.

- :func:`axial_force`: the force along the tool axis (N, positive when the part pushes the tool
  back), from the wrench (base frame) and the TCP's orientation;
- :class:`Tare`: the sensor's zero, averaged over a window in free space;
- the filters on the measured force (low-pass, notches) are ``forcetrack.signal``'s;
- :mod:`forcetrack.sensing.surface`: the surface normal estimated from the contact force and the
  path so far (``workpiece.estimate_normal``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["axial_force", "tool_axis", "Tare"]

_F64 = np.dtype(np.float64)
#: numpy's names the per-period code uses, bound once (numpy's module has a __getattr__, so
#: Python does not specialise ``np.<name>`` lookups: each costs a module lookup)
_ndarray = np.ndarray


def _floats(v: Any, n: int) -> Any:
    """The first n entries of v as Python floats (a float64 array at once, as float(v[i]) gives)."""
    if type(v) is _ndarray and v.dtype is _F64:
        return v.tolist()
    return [float(v[i]) for i in range(n)]


def tool_axis(quat: Any) -> tuple[float, float, float]:
    """The TCP's z axis (the tool axis, pointing into the part) in the base frame, from its unit
    quaternion (w, x, y, z)."""
    w, x, y, z = _floats(quat, 4)[:4]
    return (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))


def axial_force(wrench: Any, quat: Any) -> float:
    """F (N): minus the wrench's force along the tool axis, i.e. how hard the part pushes the tool
    back (the normal force when the tool stands on the normal)."""
    if type(quat) is _ndarray and type(wrench) is _ndarray and quat.dtype is _F64 and wrench.dtype is _F64:
        # tool_axis() and the product written out on Python floats (the same arithmetic)
        w, x, y, z = quat.tolist()[:4]
        f = wrench.tolist()
        return -((2.0 * (x * z + w * y)) * f[0] + (2.0 * (y * z - w * x)) * f[1]
                 + (1.0 - 2.0 * (x * x + y * y)) * f[2])
    a = tool_axis(quat)
    f = _floats(wrench, 3)
    return -(a[0] * f[0] + a[1] * f[1] + a[2] * f[2])


class Tare:
    """The sensor's zero (N): the mean of the readings added while the tool is in free space."""

    def __init__(self) -> None:
        self._sum, self._n = 0.0, 0

    def add(self, F: float) -> None:
        self._sum += float(F)
        self._n += 1

    @property
    def samples(self) -> int:
        return self._n

    @property
    def zero(self) -> float:
        return self._sum / self._n if self._n else 0.0
