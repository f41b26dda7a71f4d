"""numba kernels of the lean AMG set-up (imported only when numba is installed).

See :mod:`ffdem.solvers.amg_setup` for what each loop computes and for the
numpy/scipy twins they are tested against. Block sparse matrices are passed
as their BSR arrays ``(indptr, indices, data)``; ``data`` is
``(nnzb, r, c)``. Every output has sorted column indices within each row
(the canonical form scipy and pyamg produce), so that order-dependent steps
(standard aggregation) see the same graph as the reference path.
"""

# mypy: ignore-errors

from __future__ import annotations

import numpy as np
from numba import njit

from ._slp import njit_slp


@njit_slp(cache=True, nogil=True, boundscheck=False)
def contact_weights(indptr, indices, data):
    """CSR arrays of ``w_ab = |tr A_ab[:3, :3]|`` over off-diagonal, nonzero blocks."""
    nb = indptr.shape[0] - 1
    wp = np.zeros(nb + 1, dtype=indptr.dtype)
    for i in range(nb):
        n = 0
        for p in range(indptr[i], indptr[i + 1]):
            w = abs(data[p, 0, 0] + data[p, 1, 1] + data[p, 2, 2])
            if indices[p] != i and w != 0.0:
                n += 1
        wp[i + 1] = wp[i] + n
    wj = np.empty(wp[nb], dtype=indices.dtype)
    wx = np.empty(wp[nb], dtype=data.dtype)
    for i in range(nb):
        q = wp[i]
        for p in range(indptr[i], indptr[i + 1]):
            w = abs(data[p, 0, 0] + data[p, 1, 1] + data[p, 2, 2])
            if indices[p] != i and w != 0.0:
                wj[q] = indices[p]
                wx[q] = w
                q += 1
        order = np.argsort(wj[wp[i] : q], kind="mergesort")
        wj[wp[i] : q] = wj[wp[i] : q][order]
        wx[wp[i] : q] = wx[wp[i] : q][order]
    return wp, wj, wx


@njit_slp(cache=True, nogil=True, boundscheck=False)
def strong_graph(wp, wj, wx, theta):
    """Strong connections ``w_ab ≥ θ √(w_a w_b)`` plus a unit diagonal, sorted CSR."""
    n = wp.shape[0] - 1
    total = np.zeros(n)
    for i in range(n):
        for p in range(wp[i], wp[i + 1]):
            total[i] += wx[p]
    cp = np.zeros(n + 1, dtype=wp.dtype)
    keep = np.zeros(wj.shape[0], dtype=np.bool_)
    for i in range(n):
        m = 1  # the diagonal
        for p in range(wp[i], wp[i + 1]):
            if wx[p] >= theta * np.sqrt(total[i] * total[wj[p]]):
                keep[p] = True
                m += 1
        cp[i + 1] = cp[i] + m
    cj = np.empty(cp[n], dtype=wj.dtype)
    cx = np.empty(cp[n])
    for i in range(n):
        q = cp[i]
        diag_done = False
        for p in range(wp[i], wp[i + 1]):
            if not diag_done and wj[p] > i:
                cj[q] = i
                cx[q] = 1.0
                q += 1
                diag_done = True
            if keep[p]:
                cj[q] = wj[p]
                cx[q] = wx[p]
                q += 1
        if not diag_done:
            cj[q] = i
            cx[q] = 1.0
    return cp, cj, cx


@njit_slp(cache=True, nogil=True, boundscheck=False)
def coarse_graph(wp, wj, wx, agg, n_agg):
    """``Aggᵀ W Agg`` without its diagonal: weights summed between aggregates, sorted CSR."""
    n = wp.shape[0] - 1
    # nodes of each aggregate (counting sort)
    start = np.zeros(n_agg + 1, dtype=np.int64)
    for i in range(n):
        if agg[i] >= 0:
            start[agg[i] + 1] += 1
    for a in range(n_agg):
        start[a + 1] += start[a]
    members = np.empty(n, dtype=np.int64)
    fill = start[:-1].copy()
    for i in range(n):
        if agg[i] >= 0:
            members[fill[agg[i]]] = i
            fill[agg[i]] += 1
    marker = np.full(n_agg, -1, dtype=np.int64)
    acc = np.zeros(n_agg)
    cp = np.zeros(n_agg + 1, dtype=wp.dtype)
    cols = np.empty(wj.shape[0], dtype=wj.dtype)
    vals = np.empty(wj.shape[0])
    q = 0
    for a in range(n_agg):
        row0 = q
        for m in range(start[a], start[a + 1]):
            i = members[m]
            for p in range(wp[i], wp[i + 1]):
                b = agg[wj[p]]
                if b < 0 or b == a:
                    continue
                if marker[b] != a:
                    marker[b] = a
                    acc[b] = 0.0
                    cols[q] = b
                    q += 1
                acc[b] += wx[p]
        row = cols[row0:q]
        row.sort()
        for k in range(row0, q):
            vals[k] = acc[cols[k]]
        cp[a + 1] = q
    return cp, cols[:q].copy(), vals[:q].copy()


@njit_slp(cache=True, nogil=True, boundscheck=False)
def bsr_spgemm_pattern(ap, aj, bp, bj, n_cols):
    """Block pattern of ``A B`` (sorted within rows)."""
    n = ap.shape[0] - 1
    marker = np.full(n_cols, -1, dtype=np.int64)
    cp = np.zeros(n + 1, dtype=np.int64)
    for i in range(n):
        m = 0
        for a in range(ap[i], ap[i + 1]):
            k = aj[a]
            for b in range(bp[k], bp[k + 1]):
                j = bj[b]
                if marker[j] != i:
                    marker[j] = i
                    m += 1
        cp[i + 1] = cp[i] + m
    cj = np.empty(cp[n], dtype=bj.dtype)  # B's index type (int32 while it fits)
    marker[:] = -1
    for i in range(n):
        q = cp[i]
        for a in range(ap[i], ap[i + 1]):
            k = aj[a]
            for b in range(bp[k], bp[k + 1]):
                j = bj[b]
                if marker[j] != i:
                    marker[j] = i
                    cj[q] = j
                    q += 1
        cj[cp[i] : cp[i + 1]].sort()
    return cp, cj


@njit(cache=True, nogil=True, boundscheck=False, inline="always")
def _block_madd(cx, q, ax, a, bx, b):
    """``C[q] += A[a] B[b]`` for 6 × 6 blocks.

    Each row of ``C[q]`` is held in six scalars over the inner sum: numba
    cannot prove that C, A and B do not overlap, so a plain ``cx[q, x, y] +=``
    would load and store C on every multiply-add.
    """
    for x in range(6):
        c0 = cx[q, x, 0]
        c1 = cx[q, x, 1]
        c2 = cx[q, x, 2]
        c3 = cx[q, x, 3]
        c4 = cx[q, x, 4]
        c5 = cx[q, x, 5]
        for z in range(6):
            v = ax[a, x, z]
            c0 += v * bx[b, z, 0]
            c1 += v * bx[b, z, 1]
            c2 += v * bx[b, z, 2]
            c3 += v * bx[b, z, 3]
            c4 += v * bx[b, z, 4]
            c5 += v * bx[b, z, 5]
        cx[q, x, 0] = c0
        cx[q, x, 1] = c1
        cx[q, x, 2] = c2
        cx[q, x, 3] = c3
        cx[q, x, 4] = c4
        cx[q, x, 5] = c5


@njit(cache=True, nogil=True, boundscheck=False, inline="always")
def _block_madd_tn(cx, q, px, p, bx, b):
    """``C[q] += P[p]ᵀ B[b]`` for 6 × 6 blocks (rows of C in scalars, as :func:`_block_madd`)."""
    for x in range(6):
        c0 = cx[q, x, 0]
        c1 = cx[q, x, 1]
        c2 = cx[q, x, 2]
        c3 = cx[q, x, 3]
        c4 = cx[q, x, 4]
        c5 = cx[q, x, 5]
        for z in range(6):
            v = px[p, z, x]
            c0 += v * bx[b, z, 0]
            c1 += v * bx[b, z, 1]
            c2 += v * bx[b, z, 2]
            c3 += v * bx[b, z, 3]
            c4 += v * bx[b, z, 4]
            c5 += v * bx[b, z, 5]
        cx[q, x, 0] = c0
        cx[q, x, 1] = c1
        cx[q, x, 2] = c2
        cx[q, x, 3] = c3
        cx[q, x, 4] = c4
        cx[q, x, 5] = c5


@njit_slp(cache=True, nogil=True, boundscheck=False)
def bsr_spgemm_values(ap, aj, ax, bp, bj, bx, cp, cj, n_cols, cx):
    """Blocks of ``C = A B`` on the pattern ``(cp, cj)``: ``C_ij = Σ_k A_ik B_kj``.

    ``cx`` (nnzb, r, c), zeros on entry, is the caller's (numpy owns it, so
    that a float32 hierarchy can narrow it in place).
    """
    n = ap.shape[0] - 1
    r = ax.shape[1]
    kk = ax.shape[2]
    c = bx.shape[2]
    six = r == 6 and kk == 6 and c == 6
    pos = np.full(n_cols, -1, dtype=np.int64)
    for i in range(n):
        for q in range(cp[i], cp[i + 1]):
            pos[cj[q]] = q
        for a in range(ap[i], ap[i + 1]):
            k = aj[a]
            for b in range(bp[k], bp[k + 1]):
                q = pos[bj[b]]
                if six:
                    _block_madd(cx, q, ax, a, bx, b)
                else:
                    for x in range(r):
                        for z in range(kk):
                            v = ax[a, x, z]
                            for y in range(c):
                                cx[q, x, y] += v * bx[b, z, y]


@njit_slp(cache=True, nogil=True, boundscheck=False)
def scale_block_rows(cp, cx, dinv, scale):
    """``C_ij ← scale · Dinv_i C_ij`` in place (``dinv`` is (n, r, r))."""
    n = cp.shape[0] - 1
    r = cx.shape[1]
    c = cx.shape[2]
    tmp = np.empty((r, c), dtype=cx.dtype)
    for i in range(n):
        for q in range(cp[i], cp[i + 1]):
            for x in range(r):
                for y in range(c):
                    s = 0.0
                    for z in range(r):
                        s += dinv[i, x, z] * cx[q, z, y]
                    tmp[x, y] = scale * s
            for x in range(r):
                for y in range(c):
                    cx[q, x, y] = tmp[x, y]


@njit_slp(cache=True, nogil=True, boundscheck=False)
def subtract_from(tp, tj, tx, up, uj, ux):
    """``U ← T − U`` in place, where the pattern of T lies inside that of U."""
    n = tp.shape[0] - 1
    for i in range(n):
        for q in range(up[i], up[i + 1]):
            ux[q] = -ux[q]
        for t in range(tp[i], tp[i + 1]):
            for q in range(up[i], up[i + 1]):
                if uj[q] == tj[t]:
                    ux[q] += tx[t]
                    break


@njit_slp(cache=True, nogil=True, boundscheck=False)
def filter_blocks(ap, aj, ax, cp, cj):
    """Blocks of A whose block position is in the (sorted) graph C; A sorted too."""
    n = ap.shape[0] - 1
    keep = np.zeros(aj.shape[0], dtype=np.bool_)
    fp = np.zeros(n + 1, dtype=ap.dtype)
    for i in range(n):
        q = cp[i]
        m = 0
        for a in range(ap[i], ap[i + 1]):
            while q < cp[i + 1] and cj[q] < aj[a]:
                q += 1
            if q < cp[i + 1] and cj[q] == aj[a]:
                keep[a] = True
                m += 1
        fp[i + 1] = fp[i] + m
    idx = np.nonzero(keep)[0]
    return fp, aj[idx], ax[idx]


@njit(inline="always")
def _column_starts(pj, nnz, n_cols):
    """Where each column's entries start in a column-by-column order (a counting sort's prefix)."""
    tp = np.zeros(n_cols + 1, dtype=np.int64)
    for q in range(nnz):
        tp[pj[q] + 1] += 1
    for c in range(n_cols):
        tp[c + 1] += tp[c]
    return tp


@njit_slp(cache=True, nogil=True, boundscheck=False)
def transpose_pattern(pp, pj, n_cols):
    """CSR pattern ``(indptr, indices)`` of Pᵀ, rows sorted (as a counting sort leaves them)."""
    n = pp.shape[0] - 1
    tp = _column_starts(pj, pp[n], n_cols)
    fill = tp[:-1].copy()
    ti = np.empty(pp[n], dtype=pj.dtype)
    for i in range(n):
        for q in range(pp[i], pp[i + 1]):
            c = pj[q]
            ti[fill[c]] = i
            fill[c] += 1
    return tp, ti


@njit_slp(cache=True, nogil=True, boundscheck=False)
def bsr_rmatvec(pp, pj, px, x, n_cols):
    """``y = Pᵀ x`` from P's own 6 × 6 blocks (no stored transpose): ``y_c += P_icᵀ x_i``.

    ``x`` is (n_rows · 6,), ``px`` (nnzb, 6, 6); ``y`` (n_cols · 6,) in x's
    dtype (the caller casts x to P's precision first). P's blocks are read in
    storage order; ``x_i`` is held in six scalars over row i and each
    ``P_icᵀ x_i`` is summed in six more before it is added to y.
    """
    n = pp.shape[0] - 1
    y = np.zeros(n_cols * 6, dtype=x.dtype)
    for i in range(n):
        x0 = x[6 * i]
        x1 = x[6 * i + 1]
        x2 = x[6 * i + 2]
        x3 = x[6 * i + 3]
        x4 = x[6 * i + 4]
        x5 = x[6 * i + 5]
        for q in range(pp[i], pp[i + 1]):
            c = 6 * pj[q]
            for z in range(6):
                y[c + z] += (
                    px[q, 0, z] * x0
                    + px[q, 1, z] * x1
                    + px[q, 2, z] * x2
                    + px[q, 3, z] * x3
                    + px[q, 4, z] * x4
                    + px[q, 5, z] * x5
                )
    return y


@njit(cache=True, nogil=True, boundscheck=False, inline="always")
def _ap_row(i, ap, aj, ax, pp, pj, px, acc, mark, touched):
    """Row i of ``A P`` into ``acc`` (coarse-sized): its columns, sorted, in ``touched[:nt]``.

    ``mark[j] == i`` flags the columns already started in this row (the
    buffers are reused from row to row, never cleared whole). Returns ``nt``.
    """
    nt = 0
    for a in range(ap[i], ap[i + 1]):
        k = aj[a]
        for b in range(pp[k], pp[k + 1]):
            j = pj[b]
            if mark[j] != i:
                mark[j] = i
                acc[j] = 0.0
                touched[nt] = j
                nt += 1
            _block_madd(acc, j, ax, a, px, b)
    touched[:nt].sort()
    return nt


@njit_slp(cache=True, nogil=True, boundscheck=False)
def galerkin_values_sym(ap, aj, ax, pp, pj, px, cp, cj, n_coarse, cx):
    """Blocks of the symmetric ``A_c = Pᵀ A P`` with only the upper blocks ``J ≥ I`` summed.

    As :func:`galerkin_values` (one fine row of ``A P`` at a time, in a
    coarse-sized buffer), but ``P_iIᵀ (A P)_iJ`` is added only for ``J ≥ I``;
    the lower blocks are then the transposes of their mirrors, ``(A_c)_JI =
    (A_c)_IJᵀ``. A is symmetric, so this is ``Pᵀ A P`` up to the rounding of
    summation order, for about 3/4 of the multiply-adds. The products
    accumulate in A's precision (P may be float32) into ``cx`` (nnzb_c, 6, 6),
    zeros on entry, of the caller's allocation (so that numpy owns it).
    """
    n = ap.shape[0] - 1
    dt = ax.dtype
    acc = np.zeros((n_coarse, 6, 6), dtype=dt)
    mark = np.full(n_coarse, -1, dtype=np.int64)
    touched = np.empty(n_coarse, dtype=np.int64)
    for i in range(n):
        nt = _ap_row(i, ap, aj, ax, pp, pj, px, acc, mark, touched)
        tj = touched[:nt]
        for p in range(pp[i], pp[i + 1]):
            c = pj[p]
            q = cp[c]
            t0 = np.searchsorted(tj, c)  # only J ≥ I
            for t in range(t0, nt):
                j = tj[t]
                while cj[q] != j:  # both sorted, and row c of A_c holds every j
                    q += 1
                _block_madd_tn(cx, q, px, p, acc, j)
    # the lower blocks from their mirrors, in place (they were never summed into)
    for c in range(n_coarse):
        for q in range(cp[c], cp[c + 1]):
            j = cj[q]
            if j > c:  # block (c, j) is upper; its mirror (j, c) lies in row j
                m = cp[j] + np.searchsorted(cj[cp[j] : cp[j + 1]], c)
                if m >= cp[j + 1] or cj[m] != c:
                    raise ValueError("galerkin_values_sym: the pattern of Pᵀ A P is not symmetric")
                for x in range(6):
                    for y in range(6):
                        cx[m, y, x] = cx[q, x, y]
    return cx


@njit_slp(cache=True, nogil=True, boundscheck=False)
def galerkin_values(ap, aj, ax, pp, pj, px, rp, rj, rx, cp, cj, n_coarse, cx):
    """Blocks of ``C = Rᵀ A P`` on the pattern ``(cp, cj)``, without storing ``A P``.

    One fine row of ``A P`` at a time in a coarse-sized buffer, then
    ``C_IJ += R_iIᵀ (A P)_iJ`` for every block of row i of R. A may be
    rectangular (a rank's owned rows with its halo columns: the rows of P
    follow A's columns, those of R A's rows), so no symmetry is used
    (:func:`galerkin_values_sym` is the square, symmetric case). ``cx``
    (nnzb_c, 6, 6), zeros on entry, is the caller's.
    """
    n = ap.shape[0] - 1
    acc = np.zeros((n_coarse, 6, 6), dtype=ax.dtype)
    mark = np.full(n_coarse, -1, dtype=np.int64)
    touched = np.empty(n_coarse, dtype=np.int64)
    for i in range(n):
        nt = _ap_row(i, ap, aj, ax, pp, pj, px, acc, mark, touched)
        tj = touched[:nt]
        for p in range(rp[i], rp[i + 1]):
            c = rj[p]
            q = cp[c]
            for t in range(nt):
                j = tj[t]
                while cj[q] != j:  # both sorted, and row c of C holds every j
                    q += 1
                _block_madd_tn(cx, q, rx, p, acc, j)
    return cx


@njit_slp(cache=True, nogil=True, boundscheck=False)
def fit_candidates(ap, aj, B, tol, tx, R):
    """Tentative prolongator blocks and coarse modes, in pyamg's order of arithmetic.

    ``(ap, aj)``: the aggregation (n_fine × n_coarse CSR, one entry per
    aggregated node); ``B``: (n_fine·K1, K2) near-nullspace; ``tx``: (nnz, K1,
    K2) output, the block of CSR entry p (fine row i, aggregate aj[p]) in CSR
    order, so that ``(tx, aj, ap)`` is T in BSR; ``R``: (n_coarse·K2, K2)
    output. Per aggregate, its members' B blocks stacked in increasing fine
    order (pyamg's CSC order) get a modified Gram–Schmidt, column by column,
    each sum taken in the same order as pyamg's C++ ``fit_candidates``
    (so the bits agree); a column whose norm after orthogonalisation is at
    most ``tol`` times its norm before is zeroed, with a zero on R's diagonal.
    """
    n_fine = ap.shape[0] - 1
    k1 = B.shape[0] // n_fine
    k2 = B.shape[1]
    n_coarse = R.shape[0] // k2
    start = _column_starts(aj, ap[n_fine], n_coarse)
    fill = start[:-1].copy()
    pos = np.empty(ap[n_fine], dtype=np.int64)  # CSR positions, aggregate by aggregate
    for i in range(n_fine):
        for p in range(ap[i], ap[i + 1]):
            j = aj[p]
            pos[fill[j]] = p
            fill[j] += 1
            for r in range(k1):
                for c in range(k2):
                    tx[p, r, c] = B[i * k1 + r, c]
    R[...] = 0.0
    for j in range(n_coarse):
        for bj in range(k2):
            norm = 0.0
            for m in range(start[j], start[j + 1]):
                for r in range(k1):
                    v = tx[pos[m], r, bj]
                    norm += v * v
            threshold = tol * np.sqrt(norm)
            for bi in range(bj):
                dot = 0.0
                for m in range(start[j], start[j + 1]):
                    for r in range(k1):
                        dot += tx[pos[m], r, bi] * tx[pos[m], r, bj]
                for m in range(start[j], start[j + 1]):
                    for r in range(k1):
                        tx[pos[m], r, bj] -= dot * tx[pos[m], r, bi]
                R[j * k2 + bi, bj] = dot
            norm = 0.0
            for m in range(start[j], start[j + 1]):
                for r in range(k1):
                    v = tx[pos[m], r, bj]
                    norm += v * v
            norm = np.sqrt(norm)
            scale = 0.0
            if norm > threshold:
                scale = 1.0 / norm
                R[j * k2 + bj, bj] = norm
            for m in range(start[j], start[j + 1]):
                for r in range(k1):
                    tx[pos[m], r, bj] *= scale


@njit_slp(cache=True, nogil=True, boundscheck=False)
def diagonal_inverse(ap, aj, ax):
    """``1 / A_ii`` of each point (nb, r), zero where ``A_ii`` is zero (pyamg's rule)."""
    n = ap.shape[0] - 1
    r = ax.shape[1]
    d = np.zeros((n, r), dtype=ax.dtype)
    for i in range(n):
        for p in range(ap[i], ap[i + 1]):
            if aj[p] == i:
                for x in range(r):
                    if ax[p, x, x] != 0.0:
                        d[i, x] = 1.0 / ax[p, x, x]
                break
    return d


@njit_slp(cache=True, nogil=True, boundscheck=False)
def scale_block_rows_diagonal(cp, cx, d, scale):
    """``C_ij ← scale · diag(d_i) C_ij`` in place: :func:`scale_block_rows` for a diagonal D⁻¹.

    Same values as the full 6 × 6 product with zeros off the diagonal (the
    zero terms add nothing), in a sixth of the multiplications.
    """
    n = cp.shape[0] - 1
    r = cx.shape[1]
    c = cx.shape[2]
    for i in range(n):
        for q in range(cp[i], cp[i + 1]):
            for x in range(r):
                for y in range(c):
                    cx[q, x, y] = scale * (d[i, x] * cx[q, x, y])
