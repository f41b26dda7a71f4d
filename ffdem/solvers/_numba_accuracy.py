"""numba kernel of :func:`ffdem.solvers.accuracy.abs_matvec` (imported only with numba).

``|A| y`` read in place from the CSR or BSR arrays: no copy of A's values,
no slices. Each row is summed in scipy's own order (``csr_matvec``: the
entries of the row in storage order; ``bsr_matvec``: block by block, the
columns of a block in order), so the result equals ``abs(A) @ y`` bit for
bit (tests/assembly/test_post_kernels.py). At module level for numba's on-disk cache.
"""

# mypy: ignore-errors

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, boundscheck=False)
def abs_bsr6_matvec(indptr, indices, data, y, n_out):
    """:func:`abs_bsr_matvec` for 6 × 6 blocks (block DOFs), with the row sums in locals."""
    out = np.zeros(n_out)
    for i in range(indptr.shape[0] - 1):
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        s3 = 0.0
        s4 = 0.0
        s5 = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            j0 = indices[k] * 6
            for c in range(6):
                yc = y[j0 + c]
                s0 += abs(data[k, 0, c]) * yc
                s1 += abs(data[k, 1, c]) * yc
                s2 += abs(data[k, 2, c]) * yc
                s3 += abs(data[k, 3, c]) * yc
                s4 += abs(data[k, 4, c]) * yc
                s5 += abs(data[k, 5, c]) * yc
        r = 6 * i
        out[r] = s0
        out[r + 1] = s1
        out[r + 2] = s2
        out[r + 3] = s3
        out[r + 4] = s4
        out[r + 5] = s5
    return out


@njit(cache=True, nogil=True, boundscheck=False)
def abs_bsr_matvec(indptr, indices, data, y, n_out):
    """``|A| y`` for BSR arrays ``data`` (nnzb, R, C) (CSR: R = C = 1)."""
    R = data.shape[1]
    C = data.shape[2]
    out = np.zeros(n_out)
    acc = np.empty(R)
    for i in range(indptr.shape[0] - 1):
        for r in range(R):
            acc[r] = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            j0 = indices[k] * C
            for r in range(R):
                s = acc[r]
                for c in range(C):
                    s += abs(data[k, r, c]) * y[j0 + c]
                acc[r] = s
        for r in range(R):
            out[i * R + r] = acc[r]
    return out
