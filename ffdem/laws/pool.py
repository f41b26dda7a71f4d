"""Point-sized arrays handed out again once nothing else holds them.

Every Newton trial evaluates the joints at every contact point: the relative
displacements in the face frame, the tractions (local and global), the new
plastic displacements, the states and openings, some 100 MB a trial on the
seed cube at 35³ (1.1·10⁶ points). Fresh arrays of that size come from the
operating system as new pages, and the page faults (the kernel zeroing each
page) cost as much as the arithmetic: 30 of 74 ms a trial there, measured
with ``getrusage`` (docs/nonlinear.md, "Linear solves inside Newton"). A
Newton step keeps only a few responses at a time (the iterate, the trial, the
step's start, the converged state), so the same few arrays can serve every
trial.

:class:`ArrayPool` keeps the arrays it handed out and gives one out again
only when the pool's own reference is the only one left (CPython's reference
count, :func:`sys.getrefcount`). Any holder keeps an array out of reuse: a
response, a history, a view of it (a view refers to the array that owns the
memory). So an array is never changed under anyone who can still read it.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

__all__ = ["ArrayPool", "empty"]

#: References to a pooled array that no one else holds, as :meth:`ArrayPool.empty`
#: counts them: the pool's list, the loop variable and getrefcount's argument.
_FREE_REFERENCES = 3


class ArrayPool:
    """Arrays of a few shapes, reused once only the pool refers to them.

    Parameters
    ----------
    size : int
        Arrays kept per (shape, dtype); beyond it, fresh arrays are handed out
        and not kept (the memory then goes back when they are dropped).
    """

    def __init__(self, size: int = 16) -> None:
        self.size = int(size)
        self._arrays: dict[tuple[tuple[int, ...], str], list[np.ndarray]] = {}
        #: Arrays handed out again (for tests and counts).
        self.reused = 0

    def empty(self, shape: tuple[int, ...], dtype: Any = float) -> np.ndarray:
        """An uninitialised array of ``shape`` and ``dtype`` that no one else holds."""
        shape = tuple(int(s) for s in shape)
        dt = np.dtype(dtype)
        kept = self._arrays.setdefault((shape, dt.str), [])
        for a in kept:
            if sys.getrefcount(a) <= _FREE_REFERENCES:
                self.reused += 1
                return a
        a = np.empty(shape, dt)
        if len(kept) < self.size:
            kept.append(a)
        return a


def empty(pool: ArrayPool | None, shape: tuple[int, ...], dtype: Any = float) -> np.ndarray:
    """``pool.empty(shape, dtype)``, or a fresh ``np.empty`` without a pool."""
    return np.empty(shape, dtype) if pool is None else pool.empty(shape, dtype)
