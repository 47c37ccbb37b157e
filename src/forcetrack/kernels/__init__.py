"""Compiled kernels: the same computations as the numpy reference paths, compiled with numba.

The numpy code (``run.simulate_batch(kernel="numpy")``, the default) stays the reference; a kernel
here computes the same numbers on the same inputs (checked equal in ``tests/test_kernel.py``) and
raises :class:`KernelUnsupported` for anything it does not cover, so that the caller chooses
(``simulate_batch(kernel="auto")`` falls back to numpy). numba is optional:
``pip install 'forcetrack[fast]'``.
"""

from __future__ import annotations

from ..errors import ForcetrackError

__all__ = ["KernelUnsupported", "numba_available", "INSTALL_HINT"]

INSTALL_HINT = "pip install 'forcetrack[fast]'"


class KernelUnsupported(ForcetrackError):
    """A batch the compiled kernel does not compute (the message, one line, says why)."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


def numba_available() -> bool:
    """Whether numba can be imported (the ``fast`` extra is installed)."""
    import importlib

    try:
        importlib.import_module("numba")
    except Exception:  # noqa: BLE001 - any failure to import means: not available
        return False
    return True
