"""One V-cycle of a pyamg hierarchy as a preconditioner, with numba kernels where they apply.

The cycle is pyamg's own (``MultilevelSolver.__solve`` with ``cycle="V"``):
on each level, presmooth from a zero guess, restrict the residual
``b − A x``, solve the coarser level for the correction (the coarsest with
the hierarchy's coarse solver), add ``P e`` to x and postsmooth. pyamg's
``ml.aspreconditioner()`` wraps this in ``ml.solve(b, maxiter=1)``, which
forms ``‖b − A x‖`` before and after for its stopping test: two more
products with the fine matrix per application (about a fifth of a V-cycle
on the seed cube) whose results a preconditioner never uses. This module
runs the cycle itself.

Where a level is a 6 × 6 BSR matrix with sorted indices smoothed by
pyamg's symmetric block Gauss–Seidel (ffdem's default), its smoothing, its
residual and its ``x += P e`` run in the numba kernels of
:mod:`ffdem.solvers._vcycle_kernels`, which reproduce pyamg's and scipy's
arithmetic order and so give the same bits as pyamg's cycle
(tests/solvers/test_vcycle.py). What they save (docs/performance.md, "The V-cycle"):

- the 6 × 6 products are unrolled, with the six entries of ``x_j`` in
  registers, where pyamg's C++ loop is blocksize-generic;
- the first forward sweep of each presmoother starts from the zero guess,
  so it needs only the blocks left of the diagonal: the products with the
  zero entries right of it are exact zeros that pyamg computes anyway;
- ``P e`` is added into x without a temporary.

Any other level (other smoothers, other block sizes, numba missing) runs
pyamg's own smoother and scipy's products, as pyamg would.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

__all__ = ["v_cycle"]


def _kernels() -> Any:
    from . import _vcycle_kernels

    return _vcycle_kernels


@dataclass(frozen=True)
class _Level:
    """What the cycle needs of one level: A, its smoothers or fast-path data, P and R."""

    A: Any
    P: Any
    R: Any
    presmoother: Any
    postsmoother: Any
    # Fast path (None: pyamg's smoothers and scipy's products).
    dinv: np.ndarray | None = None  # the presmoother's D⁻¹ blocks (nb, 6, 6)
    post_dinv: np.ndarray | None = None
    pre_iterations: int = 0
    post_iterations: int = 0


def _symmetric_gs(smoother: Any) -> tuple[np.ndarray, int] | None:
    """(D⁻¹ blocks, iterations) of a pyamg symmetric 6 × 6 block Gauss–Seidel smoother.

    pyamg's ``change_smoothers`` makes it a ``functools.partial`` of
    ``relaxation.block_gauss_seidel`` with its keywords; anything else is None.
    """
    from pyamg.relaxation import relaxation

    if getattr(smoother, "func", None) is not relaxation.block_gauss_seidel:
        return None
    kw = getattr(smoother, "keywords", {})
    dinv = kw.get("Dinv")
    if kw.get("sweep") != "symmetric" or kw.get("blocksize") != 6 or dinv is None:
        return None
    return np.ascontiguousarray(dinv), int(kw.get("iterations", 1))


def _fast_matrix(M: Any, sorted_rows: bool) -> bool:
    """A 6 × 6 BSR matrix the kernels take (with sorted block columns if asked).

    The smoother's zero-start sweep stops at the diagonal block, so A must be
    sorted; ``x += P e`` follows P's storage order as scipy does, sorted or not.
    """
    return (
        sp.issparse(M)
        and M.format == "bsr"
        and M.blocksize == (6, 6)
        and M.dtype in (np.float64, np.float32)
        and (M.has_sorted_indices or not sorted_rows)
        and M.data.flags.c_contiguous
    )


def _level(lvl: Any, use_numba: bool) -> _Level:
    A, P = lvl.A, lvl.P
    plain = _Level(A, P, lvl.R, lvl.presmoother, lvl.postsmoother)
    if not use_numba or not _fast_matrix(A, True) or not _fast_matrix(P, False):
        return plain
    pre, post = _symmetric_gs(lvl.presmoother), _symmetric_gs(lvl.postsmoother)
    if pre is None or post is None or pre[0].dtype != A.dtype or post[0].dtype != A.dtype:
        return plain
    return _Level(A, P, lvl.R, lvl.presmoother, lvl.postsmoother, pre[0], post[0], pre[1], post[1])


class VCycle:
    """``x = M b``: one V-cycle from a zero guess (see the module docstring).

    Parameters
    ----------
    ml : pyamg.multilevel.MultilevelSolver
        At least two levels (a one-level hierarchy is the coarse solve alone).
    use_numba : bool
        Use the numba kernels on the levels where they apply.
    """

    def __init__(self, ml: Any, use_numba: bool) -> None:
        self.ml = ml
        self.levels = [_level(lvl, use_numba) for lvl in ml.levels[:-1]]
        self.coarse = ml.levels[-1].A
        self.fast_levels = sum(lvl.dinv is not None for lvl in self.levels)
        # One residual array per level, reused by every cycle: at 10⁶ blocks the
        # fine one is 49 MB, which a fresh allocation gets as new pages each time.
        self._r: list[np.ndarray | None] = [None] * len(self.levels)

    def _buffer(self, i: int, b: np.ndarray) -> np.ndarray:
        r = self._r[i]
        if r is None or r.shape != b.shape or r.dtype != b.dtype:
            r = self._r[i] = np.empty_like(b)
        return r

    def __call__(self, b: np.ndarray) -> np.ndarray:
        x = np.zeros(b.shape, dtype=np.result_type(b.dtype, self.levels[0].A.dtype))
        self._cycle(0, x, b)
        return x

    def _cycle(self, i: int, x: np.ndarray, b: np.ndarray) -> None:
        L = self.levels[i]
        k = _kernels() if L.dinv is not None else None
        A = L.A
        if k is not None and x.dtype == A.dtype and b.dtype == A.dtype:
            k.symmetric_sweeps(A.indptr, A.indices, A.data, x, b, L.dinv, L.pre_iterations, True)
            r = self._buffer(i, b)
            k.residual(A.indptr, A.indices, A.data, x, b, r)
        else:
            k = None
            L.presmoother(A, x, b)
            r = b - A @ x
        cb = L.R @ r
        del r
        e = np.zeros_like(cb)
        if i == len(self.levels) - 1:
            e[:] = self.ml.coarse_solver(self.coarse, cb)
        else:
            self._cycle(i + 1, e, cb)
        P = L.P
        if k is not None and e.dtype == P.dtype:
            k.add_prolonged(P.indptr, P.indices, P.data, e, x)
            k.symmetric_sweeps(
                A.indptr, A.indices, A.data, x, b, L.post_dinv, L.post_iterations, False
            )
        else:
            x += P @ e
            L.postsmoother(A, x, b)


def v_cycle(ml: Any, use_numba: bool | None = None) -> spla.LinearOperator:
    """One V-cycle of a pyamg hierarchy from a zero guess, as a linear operator.

    The same operator as ``ml.aspreconditioner(cycle="V")`` (bit for bit: the
    module docstring says how), without the two residual norms that
    ``ml.solve`` adds around the cycle.

    Parameters
    ----------
    ml : pyamg.multilevel.MultilevelSolver
    use_numba : bool or None
        numba kernels on the levels where they apply (None: when numba is
        installed); False runs pyamg's smoothers and scipy's products.
    """
    from .amg_setup import use_numba_default

    A = ml.levels[0].A
    if len(ml.levels) == 1:

        def coarse(b: np.ndarray) -> np.ndarray:
            return np.asarray(ml.solve(np.ravel(b), maxiter=1, cycle="V", tol=1e-12))

        return spla.LinearOperator(A.shape, coarse, dtype=A.dtype)
    cycle = VCycle(ml, use_numba_default(use_numba))

    def matvec(b: np.ndarray) -> np.ndarray:
        return cycle(np.ravel(b))

    op = spla.LinearOperator(A.shape, matvec, dtype=A.dtype)
    op.cycle = cycle
    return op
