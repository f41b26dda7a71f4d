"""numba kernels of the V-cycle (imported only when numba is installed).

:mod:`ffdem.solvers.vcycle` describes the cycle; each kernel here reproduces
its pyamg or scipy twin bit for bit (tests/solvers/test_vcycle.py).

Smoother: one sweep of :func:`pyamg.relaxation.relaxation.block_gauss_seidel` on a BSR
matrix with 6 × 6 blocks, in the same arithmetic order as pyamg's C++
``amg_core.block_gauss_seidel`` (each off-diagonal block product summed from
zero over the columns in order, added to the row sum block by block, then
``x_i = D_i⁻¹ (b_i − Σ)`` summed the same way), so that the two agree bit for
bit (tests/solvers/test_vcycle.py). What differs is only the code: the 6 × 6
products are unrolled with the six entries of ``x_j`` held in registers,
where the generic C++ loop re-reads them through a blocksize-generic
``gemm`` (docs/performance.md, "The V-cycle").
"""

# mypy: ignore-errors

from __future__ import annotations

from numba import njit

from ._slp import njit_slp


@njit(inline="always")
def _dot(a, k, x0, x1, x2, x3, x4, x5):
    """Row k of a 6 × 6 block times (x0 … x5), summed left to right from the first product."""
    return a[k, 0] * x0 + a[k, 1] * x1 + a[k, 2] * x2 + a[k, 3] * x3 + a[k, 4] * x4 + a[k, 5] * x5


@njit(inline="always")
def _chain(y, a, k, x0, x1, x2, x3, x4, x5):
    """``y`` plus row k of a block times (x0 … x5), each product added to y in turn."""
    y = y + a[k, 0] * x0 + a[k, 1] * x1 + a[k, 2] * x2
    return y + a[k, 3] * x3 + a[k, 4] * x4 + a[k, 5] * x5


@njit_slp(cache=True, nogil=True, boundscheck=False)
def _row(ap, aj, ax, x, b, dinv, i, lower):
    """Relax block row ``i`` in place (one step of the sweep).

    ``lower``: the entries of x after block i are zero (the first forward
    sweep from a zero start), so the row stops at its diagonal block (the
    columns are sorted); the skipped products are exact zeros.
    """
    r0 = r1 = r2 = r3 = r4 = r5 = x.dtype.type(0.0)
    for p in range(ap[i], ap[i + 1]):
        j = aj[p]
        if j == i:
            if lower:
                break
            continue
        a = ax[p]
        q = 6 * j
        x0, x1, x2, x3, x4, x5 = x[q], x[q + 1], x[q + 2], x[q + 3], x[q + 4], x[q + 5]
        r0 += _dot(a, 0, x0, x1, x2, x3, x4, x5)
        r1 += _dot(a, 1, x0, x1, x2, x3, x4, x5)
        r2 += _dot(a, 2, x0, x1, x2, x3, x4, x5)
        r3 += _dot(a, 3, x0, x1, x2, x3, x4, x5)
        r4 += _dot(a, 4, x0, x1, x2, x3, x4, x5)
        r5 += _dot(a, 5, x0, x1, x2, x3, x4, x5)
    q = 6 * i
    v0, v1, v2 = b[q] - r0, b[q + 1] - r1, b[q + 2] - r2
    v3, v4, v5 = b[q + 3] - r3, b[q + 4] - r4, b[q + 5] - r5
    d = dinv[i]
    for k in range(6):
        x[q + k] = _dot(d, k, v0, v1, v2, v3, v4, v5)


@njit_slp(cache=True, nogil=True, boundscheck=False)
def symmetric_sweeps(ap, aj, ax, x, b, dinv, iterations, zero_start):
    """``iterations`` × (forward sweep, backward sweep) over the block rows, in place.

    ``zero_start``: x is zero on entry (the presmoother of a V-cycle level), so
    the first forward sweep needs only the blocks left of the diagonal.
    """
    nb = ap.shape[0] - 1
    for it in range(iterations):
        lower = zero_start and it == 0
        for i in range(nb):
            _row(ap, aj, ax, x, b, dinv, i, lower)
        for i in range(nb - 1, -1, -1):
            _row(ap, aj, ax, x, b, dinv, i, False)


@njit(inline="always")
def _row_product(ap, aj, ax, x, i):
    """Block row i of ``A x`` (six values, in A's precision) as scipy's ``bsr_matvec`` sums it.

    scipy adds every product of a block row into one running sum per entry,
    from zero, blocks in storage order; the same chain here gives its bits.
    """
    y0 = y1 = y2 = y3 = y4 = y5 = ax.dtype.type(0.0)
    for p in range(ap[i], ap[i + 1]):
        a = ax[p]
        q = 6 * aj[p]
        x0, x1, x2, x3, x4, x5 = x[q], x[q + 1], x[q + 2], x[q + 3], x[q + 4], x[q + 5]
        y0 = _chain(y0, a, 0, x0, x1, x2, x3, x4, x5)
        y1 = _chain(y1, a, 1, x0, x1, x2, x3, x4, x5)
        y2 = _chain(y2, a, 2, x0, x1, x2, x3, x4, x5)
        y3 = _chain(y3, a, 3, x0, x1, x2, x3, x4, x5)
        y4 = _chain(y4, a, 4, x0, x1, x2, x3, x4, x5)
        y5 = _chain(y5, a, 5, x0, x1, x2, x3, x4, x5)
    return y0, y1, y2, y3, y4, y5


@njit_slp(cache=True, nogil=True, boundscheck=False)
def residual(ap, aj, ax, x, b, r):
    """``r = b − A x`` on 6 × 6 blocks, ``A x`` summed as scipy's ``bsr_matvec`` does.

    ``r`` is the caller's (the V-cycle keeps one per level: a fresh array of
    the fine size each cycle is a fresh mmap, paid in page faults).
    """
    for i in range(ap.shape[0] - 1):
        y = _row_product(ap, aj, ax, x, i)
        for k in range(6):
            r[6 * i + k] = b[6 * i + k] - y[k]


@njit_slp(cache=True, nogil=True, boundscheck=False)
def add_prolonged(pp, pj, px, e, x):
    """``x += P e`` in place, ``P e`` formed in P's precision as scipy's matvec does."""
    for i in range(pp.shape[0] - 1):
        y = _row_product(pp, pj, px, e, i)
        for k in range(6):
            x[6 * i + k] += y[k]


@njit_slp(cache=True, nogil=True, boundscheck=False)
def matvec(ap, aj, ax, x, y):
    """``y = A x`` on 6 × 6 blocks, with the bits of scipy's ``bsr_matvec``."""
    for i in range(ap.shape[0] - 1):
        v = _row_product(ap, aj, ax, x, i)
        for k in range(6):
            y[6 * i + k] = v[k]
