"""numba kernels of the lean assembly (imported only when numba is installed).

See :mod:`ffdem.assembly.lean` for the formulas; these loops are the fused
twins of its numpy functions. They live at module level so that numba's
on-disk cache (``cache=True``) is used: only the first call after an install
or an edit compiles them.
"""

# mypy: ignore-errors

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, boundscheck=False)
def add_matrices(data, slots, K, idx):
    for n in range(idx.shape[0]):
        c = idx[n]
        for x in range(2):
            for y in range(2):
                t = slots[c, 2 * x + y]
                for i in range(6):
                    for j in range(6):
                        data[t, i, j] += K[n, 6 * x + i, 6 * y + j]


@njit(cache=True, nogil=True, boundscheck=False, inline="always")
def _face(c, areas, D, fcent, bcent, pairs, qp_off, qp_pts, qp_w, G, J, DJ, H, S, GS):
    """G = A D, H and, for both blocks x of contact c, S_x = [d_x]× and G S_x."""
    A = areas[c]
    for i in range(3):
        for j in range(3):
            G[i, j] = A * D[c, i, j]
            J[i, j] = 0.0
    for p in range(qp_off[c], qp_off[c + 1]):
        r0 = qp_pts[p, 0] - fcent[c, 0]
        r1 = qp_pts[p, 1] - fcent[c, 1]
        r2 = qp_pts[p, 2] - fcent[c, 2]
        w = qp_w[p]
        J[0, 0] += w * r0 * r0
        J[0, 1] += w * r0 * r1
        J[0, 2] += w * r0 * r2
        J[1, 1] += w * r1 * r1
        J[1, 2] += w * r1 * r2
        J[2, 2] += w * r2 * r2
    J[1, 0] = J[0, 1]
    J[2, 0] = J[0, 2]
    J[2, 1] = J[1, 2]
    # H = Σ_mn J_mn [e_m]×ᵀ D [e_n]×, term by term (see lean.rotation_block): the
    # trace identity cancels k_n-sized terms and loses a k_s below ε·k_n.
    for i in range(3):
        ai = (i + 1) % 3
        bi = (i + 2) % 3
        for j in range(3):
            aj = (j + 1) % 3
            bj = (j + 2) % 3
            H[i, j] = (
                D[c, ai, aj] * J[bi, bj]
                - D[c, ai, bj] * J[bi, aj]
                - D[c, bi, aj] * J[ai, bj]
                + D[c, bi, bj] * J[ai, aj]
            )
    for x in range(2):
        blk = pairs[c, x]
        d0 = fcent[c, 0] - bcent[blk, 0]
        d1 = fcent[c, 1] - bcent[blk, 1]
        d2 = fcent[c, 2] - bcent[blk, 2]
        S[x, 0, 0] = 0.0
        S[x, 0, 1] = -d2
        S[x, 0, 2] = d1
        S[x, 1, 0] = d2
        S[x, 1, 1] = 0.0
        S[x, 1, 2] = -d0
        S[x, 2, 0] = -d1
        S[x, 2, 1] = d0
        S[x, 2, 2] = 0.0
        for i in range(3):
            for j in range(3):
                s = 0.0
                for k in range(3):
                    s += G[i, k] * S[x, k, j]
                GS[x, i, j] = s


@njit(cache=True, nogil=True, boundscheck=False)
def add_elastic(
    data, slots, inc_ptr, inc, skip, areas, D, fcent, bcent, pairs, qp_off, qp_pts, qp_w
):
    """Row by row: block i's diagonal and off-diagonal blocks from its incident contacts.

    ``inc[inc_ptr[i]:inc_ptr[i + 1]]`` holds ``2 c + x`` for every contact c in
    which block i is side x. Every BSR row is finished before the next one, so
    the matrix is written once, front to back (the contact-by-contact loop
    revisits rows far apart and is bound by memory latency).
    """
    G = np.empty((3, 3))
    J = np.empty((3, 3))
    DJ = np.empty((3, 3))
    H = np.empty((3, 3))
    S = np.empty((2, 3, 3))
    GS = np.empty((2, 3, 3))
    acc = np.empty((6, 6))
    for i_blk in range(inc_ptr.shape[0] - 1):
        acc[:, :] = 0.0
        diag = -1
        for e in range(inc_ptr[i_blk], inc_ptr[i_blk + 1]):
            c = inc[e] >> 1
            x = inc[e] & 1
            if skip[c]:
                continue
            y = 1 - x
            diag = slots[c, 3 * x]
            _face(c, areas, D, fcent, bcent, pairs, qp_off, qp_pts, qp_w, G, J, DJ, H, S, GS)
            out = data[slots[c, 2 * x + y]]
            # K_xx = [[G, −G S_x], [S_x G, H − S_x G S_x]], S_x G = −(G S_x)ᵀ; K_xy = −(…S_y).
            for i in range(3):
                for j in range(3):
                    sxx = 0.0
                    sxy = 0.0
                    for k in range(3):
                        sxx += S[x, i, k] * GS[x, k, j]
                        sxy += S[x, i, k] * GS[y, k, j]
                    acc[i, j] += G[i, j]
                    acc[i, 3 + j] -= GS[x, i, j]
                    acc[3 + i, j] -= GS[x, j, i]
                    acc[3 + i, 3 + j] += H[i, j] - sxx
                    out[i, j] -= G[i, j]
                    out[i, 3 + j] += GS[y, i, j]
                    out[3 + i, j] += GS[x, j, i]
                    out[3 + i, 3 + j] -= H[i, j] - sxy
        if diag >= 0:
            out = data[diag]
            for i in range(6):
                for j in range(6):
                    out[i, j] += acc[i, j]


# ------------------------------------------------------------ point kinematics
@njit(cache=True, nogil=True, inline="always")
def _delta_at(p, pairs, qp_face, qp, cent, q):
    """(face, δ_x, δ_y, δ_z) of point p: (u_b + θ_b × (p − x_b)) − (u_a + θ_a × (p − x_a))."""
    f = qp_face[p]
    a = pairs[f, 0]
    b = pairs[f, 1]
    ra0 = qp[p, 0] - cent[a, 0]
    ra1 = qp[p, 1] - cent[a, 1]
    ra2 = qp[p, 2] - cent[a, 2]
    rb0 = qp[p, 0] - cent[b, 0]
    rb1 = qp[p, 1] - cent[b, 1]
    rb2 = qp[p, 2] - cent[b, 2]
    d0 = (q[b, 0] + q[b, 4] * rb2 - q[b, 5] * rb1) - (q[a, 0] + q[a, 4] * ra2 - q[a, 5] * ra1)
    d1 = (q[b, 1] + q[b, 5] * rb0 - q[b, 3] * rb2) - (q[a, 1] + q[a, 5] * ra0 - q[a, 3] * ra2)
    d2 = (q[b, 2] + q[b, 3] * rb1 - q[b, 4] * rb0) - (q[a, 2] + q[a, 3] * ra1 - q[a, 4] * ra0)
    return f, d0, d1, d2


@njit(cache=True, nogil=True, boundscheck=False)
def relative_displacement(pairs, qp_face, qp, cent, q):
    """δ = (u_b + θ_b × (p − x_b)) − (u_a + θ_a × (p − x_a)) per point (kinematics.py)."""
    n = qp.shape[0]
    out = np.empty((n, 3))
    for p in range(n):
        _, out[p, 0], out[p, 1], out[p, 2] = _delta_at(p, pairs, qp_face, qp, cent, q)
    return out


@njit(cache=True, nogil=True, boundscheck=False)
def local_relative_displacement(pairs, qp_face, qp, cent, q, R, out):
    """``R_f δ`` per point into ``out`` (Q, 3): :func:`relative_displacement` in each
    point's face frame.

    The rotation is that of ``laws._frame_kernels.rotate`` (the same sums in the
    same order, so the same bits), without the (Q, 3) global δ in between.
    """
    n = qp.shape[0]
    for p in range(n):
        f, d0, d1, d2 = _delta_at(p, pairs, qp_face, qp, cent, q)
        for i in range(3):
            s = 0.0
            s += R[f, i, 0] * d0
            s += R[f, i, 1] * d1
            s += R[f, i, 2] * d2
            out[p, i] = s


@njit(cache=True, nogil=True, boundscheck=False)
def gather_point_forces(pairs, qp_face, qp, cent, w, tau, n_blocks):
    """Σ_p w_p Bᵀ τ(p): +(f, r_b × f) on b, −(f, r_a × f) on a (kinematics.py)."""
    out = np.zeros((n_blocks, 6))
    for p in range(qp.shape[0]):
        fc = qp_face[p]
        a = pairs[fc, 0]
        b = pairs[fc, 1]
        f0 = w[p] * tau[p, 0]
        f1 = w[p] * tau[p, 1]
        f2 = w[p] * tau[p, 2]
        ra0 = qp[p, 0] - cent[a, 0]
        ra1 = qp[p, 1] - cent[a, 1]
        ra2 = qp[p, 2] - cent[a, 2]
        rb0 = qp[p, 0] - cent[b, 0]
        rb1 = qp[p, 1] - cent[b, 1]
        rb2 = qp[p, 2] - cent[b, 2]
        out[b, 0] += f0
        out[b, 1] += f1
        out[b, 2] += f2
        out[a, 0] -= f0
        out[a, 1] -= f1
        out[a, 2] -= f2
        out[b, 3] += rb1 * f2 - rb2 * f1
        out[b, 4] += rb2 * f0 - rb0 * f2
        out[b, 5] += rb0 * f1 - rb1 * f0
        out[a, 3] -= ra1 * f2 - ra2 * f1
        out[a, 4] -= ra2 * f0 - ra0 * f2
        out[a, 5] -= ra0 * f1 - ra1 * f0
    return out
