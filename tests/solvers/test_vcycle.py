"""ffdem's V-cycle against pyamg's: the same operator, bit for bit.

Why these must hold: the V-cycle is the preconditioner of every AMG solve
and of Newton's tangent solves. ffdem runs it itself
(:mod:`ffdem.solvers.vcycle`) with numba kernels for the symmetric block
Gauss–Seidel smoother, the residual and ``x += P e``, only to make it
faster; pyamg's ``MultilevelSolver`` cycle is the gold reference. The
kernels keep pyamg's and scipy's order of arithmetic, so the result must be
identical, not merely close: any difference would change CG's iterates.
Each kernel is also checked against its own twin (pyamg's
``block_gauss_seidel``, scipy's BSR products), including the zero-start
sweep that skips the blocks right of the diagonal.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from ffdem.benchmarks.scenes import build_scene, linear_system
from ffdem.solvers import amg_setup
from ffdem.solvers.amg import AMGSolver
from ffdem.solvers.vcycle import v_cycle

numba_or_skip = pytest.mark.skipif(
    not amg_setup.use_numba_default(None), reason="numba is not installed"
)


@pytest.fixture(scope="module", params=["seed", "layered", "elongated", "column"])
def system(request):
    A, B, b = linear_system(build_scene(request.param, 300))
    return amg_setup.as_bsr6(A), B, b


def _pyamg_cycle(ml, b: np.ndarray) -> np.ndarray:
    """pyamg's own V-cycle from a zero guess (what ``ml.aspreconditioner`` runs)."""
    x = np.zeros(b.shape, dtype=np.result_type(b.dtype, ml.levels[0].A.dtype))
    ml._MultilevelSolver__solve(0, x, b, "V", 1)
    return x


@numba_or_skip
@pytest.mark.parametrize("setup", ["fast", "pyamg"])
@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_cycle_equals_pyamg_bit_for_bit(system, setup: str, dtype: str) -> None:
    A, B, b = system
    s = AMGSolver(tol=1e-8, max_coarse=10, setup=setup, hierarchy_dtype=dtype)
    s.factorize(A, B)
    op = v_cycle(s._ml, True)
    levels = s._ml.levels[:-1]
    assert len(levels) >= 2
    # The fast path runs on every level with sorted block columns: all of
    # ffdem's set-up, and the fine level at least of pyamg's (its coarse
    # operators may be unsorted, and those keep pyamg's own code).
    assert op.cycle.fast_levels == sum(lvl.A.has_sorted_indices for lvl in levels) >= 1
    if setup == "fast":
        assert op.cycle.fast_levels == len(levels)
    rng = np.random.default_rng(1)
    for v in (b, rng.standard_normal(b.shape[0])):
        assert np.array_equal(op @ v, _pyamg_cycle(s._ml, v))
    slow = v_cycle(s._ml, False)
    assert slow.cycle.fast_levels == 0
    assert np.array_equal(slow @ b, _pyamg_cycle(s._ml, b))


def test_other_smoothers_run_pyamgs_own(system) -> None:
    """Smoothers the kernels do not cover keep pyamg's code, with the same result."""
    A, B, b = system
    opts = {"presmoother": ("jacobi", {"omega": 0.6}), "postsmoother": "gauss_seidel"}
    s = AMGSolver(tol=1e-8, max_coarse=10, **opts)
    s.factorize(A, B)
    op = v_cycle(s._ml, None)
    assert op.cycle.fast_levels == 0
    assert np.array_equal(op @ b, _pyamg_cycle(s._ml, b))


@numba_or_skip
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_kernels_equal_their_twins(system, dtype) -> None:
    from pyamg.relaxation.relaxation import block_gauss_seidel
    from pyamg.util.utils import get_block_diag

    from ffdem.solvers import _vcycle_kernels as k

    A = system[0].astype(dtype)
    A.sort_indices()
    Dinv = get_block_diag(A, blocksize=6, inv_flag=True)
    rng = np.random.default_rng(2)
    b = rng.standard_normal(A.shape[0]).astype(dtype)
    x0 = rng.standard_normal(A.shape[0]).astype(dtype)
    for iterations in (1, 2):
        ref, out = x0.copy(), x0.copy()
        block_gauss_seidel(
            A, ref, b, iterations=iterations, sweep="symmetric", blocksize=6, Dinv=Dinv
        )
        k.symmetric_sweeps(A.indptr, A.indices, A.data, out, b, Dinv, iterations, False)
        assert np.array_equal(out, ref)
        # From zero, the first forward sweep may stop at the diagonal: the same bits.
        ref, out = np.zeros_like(x0), np.zeros_like(x0)
        block_gauss_seidel(
            A, ref, b, iterations=iterations, sweep="symmetric", blocksize=6, Dinv=Dinv
        )
        k.symmetric_sweeps(A.indptr, A.indices, A.data, out, b, Dinv, iterations, True)
        assert np.array_equal(out, ref)
    r = np.empty_like(b)
    k.residual(A.indptr, A.indices, A.data, x0, b, r)
    assert np.array_equal(r, b - A @ x0)
    P = sp.bsr_matrix(sp.random(A.shape[0], 60, density=0.2, random_state=3, dtype=dtype))
    P = sp.bsr_matrix(P, blocksize=(6, 6))
    P.sort_indices()
    e = rng.standard_normal(60).astype(dtype)
    x = x0.astype(np.float64)
    ref = x + P @ e
    k.add_prolonged(P.indptr, P.indices, P.data, e, x)
    assert np.array_equal(x, ref)


@numba_or_skip
def test_unsorted_levels_fall_back(system) -> None:
    """The zero-start sweep needs sorted block columns; an unsorted level runs pyamg's code."""
    A, B, b = system
    s = AMGSolver(tol=1e-8, max_coarse=10)
    s.factorize(A, B)
    lvl = s._ml.levels[1]
    perm = np.random.default_rng(4).permutation
    A1 = lvl.A.copy()
    for i in range(A1.indptr.shape[0] - 1):  # shuffle each block row's storage order
        lo, hi = A1.indptr[i], A1.indptr[i + 1]
        order = lo + perm(hi - lo)
        A1.indices[lo:hi], A1.data[lo:hi] = A1.indices[order], A1.data[order]
    A1.has_sorted_indices = False
    lvl.A = A1
    op = v_cycle(s._ml, True)
    assert op.cycle.fast_levels == len(s._ml.levels) - 2
    assert np.array_equal(op @ b, _pyamg_cycle(s._ml, b))


@numba_or_skip
def test_matvec_kernel_gives_scipys_bits() -> None:
    """``matvec`` (the ρ estimate's product) equals scipy's BSR product bit for bit."""
    from ffdem.solvers import _vcycle_kernels as vk

    A, _, _ = linear_system(build_scene("seed", 300))
    A = amg_setup.as_bsr6(A)
    x = np.random.default_rng(1).standard_normal(A.shape[0])
    y = np.empty_like(x)
    vk.matvec(A.indptr, A.indices, A.data, x, y)
    assert np.array_equal(y, A @ x)
