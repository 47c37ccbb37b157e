"""Contact force along the normal (N, >= 0: the part pushes the tool out).

delta = X_a - X_e is the penetration (m, > 0 in contact; X positive into the part) and delta_dot
its rate (m/s). Out of contact (delta <= 0) the force is zero, so contact can be lost and regained;
a damped model never pulls (the force is clipped at zero).

- ``spring``        F = K_e delta                       (Eq. 15, in this axis' sign)
- ``kelvin-voigt``  F = K_e delta + B_e delta_dot
- ``hunt-crossley`` F = K_e delta^n + lambda delta^n delta_dot,  lambda = B_e (N s/m^(n+1))
"""

from __future__ import annotations

from typing import Any

import numpy as np

CONTACTS = ("spring", "kelvin-voigt", "hunt-crossley")


def contact_force(model: str, delta: Any, delta_dot: Any, K_e: Any, B_e: Any = 0.0, n: Any = 1.0) -> Any:
    """Contact force in N for penetration delta (m) and its rate delta_dot (m/s)."""
    d = np.maximum(delta, 0.0)
    if model == "spring":
        return K_e * d
    if model == "kelvin-voigt":
        F = K_e * d + B_e * delta_dot
    elif model == "hunt-crossley":
        dn = d**n
        F = K_e * dn + B_e * dn * delta_dot
    else:
        raise ValueError(f"unknown contact {model!r}; allowed: {', '.join(CONTACTS)}")
    return np.where(delta > 0.0, np.maximum(F, 0.0), 0.0)


def linearised_stiffness(model: str, F_0: Any, K_e: Any, B_e: Any = 0.0, n: Any = 1.0) -> tuple[Any, Any]:
    """(k [N/m], b [N s/m]) of the contact linearised at static force F_0 (N), for LTI analysis."""
    if model == "hunt-crossley":
        d0 = (F_0 / K_e) ** (1.0 / n)
        return n * K_e * d0 ** (n - 1.0), B_e * d0**n
    if model == "kelvin-voigt":
        return K_e, B_e
    return K_e, 0.0


def static_penetration(model: str, F: Any, K_e: Any, n: Any = 1.0) -> Any:
    """Penetration (m) at which the contact holds the static force F (N): F / K_e, or (F / K_e)^(1/n)
    for hunt-crossley."""
    return (F / K_e) ** (1.0 / n) if model == "hunt-crossley" else F / K_e


def told_penetration(truth: bool, model: str, F_d: Any, K_e: Any, n: Any, K_e_nominal: Any) -> Any:
    """X_d - X_e (m) of the reference a law is given: the true contact's static penetration at F_d
    for a law told the truth (``truth``: the oracle), else F_d / K_e_nominal (what a user knows)."""
    return static_penetration(model, F_d, K_e, n) if truth else F_d / K_e_nominal
