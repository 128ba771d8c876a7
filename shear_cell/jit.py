"""How the simulation kernels are compiled: numba nopython, cached, without reference counting.

:func:`kernel` is ``numba.njit`` with the options every compiled function of
the simulator uses (``plate``: landscape, kernels, friction; ``motor.drive``:
the drive profile's helpers the loop calls for every sample):

- ``cache=True``: compiled once per machine, loaded from the cache after;
- ``error_model="numpy"``: a division by zero gives inf/nan (which the
  kernels test for, reporting a non-finite state) instead of raising, and
  no zero-division check sits in front of every division;
- no reference counting (numba's private ``_nrt=False`` switch): none of
  these functions allocates an array, and the atomic incref/decref pairs
  numba otherwise emits on entry to and exit from every call that takes the
  landscape state's arrays cost more than a whole landscape query at the
  integrator's spacing (its reference-count pruning pass does not remove
  them across calls, numba/numba#2345). ``bench/bench_kernels.py`` measures
  the compiled loop against the same loop in C.
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

from numba import njit

__all__ = ["kernel"]

F = TypeVar("F", bound=Callable[..., Any])


def kernel(*, inline: bool = False) -> Callable[[F], F]:
    """``numba.njit`` with the simulator's compile options (see the module docstring).

    Parameters
    ----------
    inline : bool
        Inline the function into its compiled callers at numba's IR level
        (``inline="always"``), for small helpers called in the inner loops.

    Examples
    --------
    At a module's top level (numba keys its cache by the source file, so
    a function typed at the interpreter prompt cannot be cached)::

        @kernel(inline=True)
        def twice(x: float) -> float:
            return 2.0 * x
    """
    deco: Callable[[F], F] = njit(  # type: ignore[call-overload]  # _nrt is not in numba's stubs
        cache=True, inline="always" if inline else "never", error_model="numpy", _nrt=False)
    return deco
