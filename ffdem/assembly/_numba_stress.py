"""numba kernels of the post-processing after a solve (imported only when numba is installed).

Fused twins of the numpy functions in :mod:`ffdem.assembly.stress` and
:func:`ffdem.assembly.kinematics.elastic_tractions`: one loop over the contact
points (or contacts) each, with no (Q, 3) or (Q, 9) temporary. Every sum is
taken in the order of its numpy reference, so the results agree with it to
the last bits or to rounding (tests/assembly/test_post_kernels.py):

- ``np.bincount`` adds its weights to each bin in index order; the loops
  below add in the same point order, into separate accumulators for the
  contributions on block a and on block b, which are then subtracted, as the
  reference does, chunk by chunk of
  :func:`~ffdem.assembly.kinematics.point_chunks`;
- the block forces and moments follow the order of the existing
  ``gather_point_forces`` kernel in :mod:`._numba_kernels`, which the solve
  already used.

They live at module level so that numba's on-disk cache (``cache=True``) is
used: only the first call after an install or an edit compiles them.
"""

# mypy: ignore-errors

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, boundscheck=False)
def elastic_tractions(pairs, qp_face, qp, cent, q, D):
    """τ = D_f δ(p) at every point p of face f, δ as in ``relative_displacement``."""
    n = qp.shape[0]
    out = np.empty((n, 3))
    for p in range(n):
        f = qp_face[p]
        a = pairs[f, 0]
        b = pairs[f, 1]
        ra0 = qp[p, 0] - cent[a, 0]
        ra1 = qp[p, 1] - cent[a, 1]
        ra2 = qp[p, 2] - cent[a, 2]
        rb0 = qp[p, 0] - cent[b, 0]
        rb1 = qp[p, 1] - cent[b, 1]
        rb2 = qp[p, 2] - cent[b, 2]
        # θ × r, component by component as np.cross writes it.
        d0 = (q[b, 0] + (q[b, 4] * rb2 - q[b, 5] * rb1)) - (
            q[a, 0] + (q[a, 4] * ra2 - q[a, 5] * ra1)
        )
        d1 = (q[b, 1] + (q[b, 5] * rb0 - q[b, 3] * rb2)) - (
            q[a, 1] + (q[a, 5] * ra0 - q[a, 3] * ra2)
        )
        d2 = (q[b, 2] + (q[b, 3] * rb1 - q[b, 4] * rb0)) - (
            q[a, 2] + (q[a, 3] * ra1 - q[a, 4] * ra0)
        )
        for i in range(3):
            out[p, i] = D[f, i, 0] * d0 + D[f, i, 1] * d1 + D[f, i, 2] * d2
    return out


@njit(cache=True, nogil=True, boundscheck=False)
def face_resultants(qp_face, w, tau, n_contacts):
    """Σ_p w_p τ(p) per face, (M, 3)."""
    out = np.zeros((n_contacts, 3))
    for p in range(qp_face.shape[0]):
        f = qp_face[p]
        wp = w[p]
        out[f, 0] += wp * tau[p, 0]
        out[f, 1] += wp * tau[p, 1]
        out[f, 2] += wp * tau[p, 2]
    return out


@njit(cache=True, nogil=True, boundscheck=False)
def point_sums(pairs, qp_off, qp, cent, w, tau, fcuts, n_blocks):
    """One pass over the points: dyad sums (N, 9), block forces (N, 6), face resultants (M, 3).

    ``S_b = Σ (p − x_a) ⊗ f`` on a minus ``Σ (p − x_b) ⊗ f`` on b with
    ``f = w τ`` (stress.block_stress), summed chunk by chunk of the contact
    ranges ``fcuts``; forces ``+(f, r_b × f)`` on b and ``−(f, r_a × f)`` on a
    (kinematics.gather_point_forces). The points of a face are contiguous and
    share their blocks: the running sums of blocks a and b are held in
    locals over the face and written back once (the same additions, in the
    same order, as adding point by point into the arrays).
    """
    m = pairs.shape[0]
    S = np.zeros((n_blocks, 9))
    Sa = np.zeros((n_blocks, 9))
    Sb = np.zeros((n_blocks, 9))
    out = np.zeros((n_blocks, 6))
    F = np.zeros((m, 3))
    for k in range(fcuts.shape[0] - 1):
        Sa[:, :] = 0.0
        Sb[:, :] = 0.0
        for fc in range(fcuts[k], fcuts[k + 1]):
            a = pairs[fc, 0]
            b = pairs[fc, 1]
            a0 = Sa[a, 0]
            a1 = Sa[a, 1]
            a2 = Sa[a, 2]
            a3 = Sa[a, 3]
            a4 = Sa[a, 4]
            a5 = Sa[a, 5]
            a6 = Sa[a, 6]
            a7 = Sa[a, 7]
            a8 = Sa[a, 8]
            b0 = Sb[b, 0]
            b1 = Sb[b, 1]
            b2 = Sb[b, 2]
            b3 = Sb[b, 3]
            b4 = Sb[b, 4]
            b5 = Sb[b, 5]
            b6 = Sb[b, 6]
            b7 = Sb[b, 7]
            b8 = Sb[b, 8]
            oa0 = out[a, 0]
            oa1 = out[a, 1]
            oa2 = out[a, 2]
            oa3 = out[a, 3]
            oa4 = out[a, 4]
            oa5 = out[a, 5]
            ob0 = out[b, 0]
            ob1 = out[b, 1]
            ob2 = out[b, 2]
            ob3 = out[b, 3]
            ob4 = out[b, 4]
            ob5 = out[b, 5]
            F0 = 0.0
            F1 = 0.0
            F2 = 0.0
            for p in range(qp_off[fc], qp_off[fc + 1]):
                f0 = w[p] * tau[p, 0]
                f1 = w[p] * tau[p, 1]
                f2 = w[p] * tau[p, 2]
                F0 += f0
                F1 += f1
                F2 += f2
                ra0 = qp[p, 0] - cent[a, 0]
                ra1 = qp[p, 1] - cent[a, 1]
                ra2 = qp[p, 2] - cent[a, 2]
                rb0 = qp[p, 0] - cent[b, 0]
                rb1 = qp[p, 1] - cent[b, 1]
                rb2 = qp[p, 2] - cent[b, 2]
                a0 += ra0 * f0
                a1 += ra0 * f1
                a2 += ra0 * f2
                a3 += ra1 * f0
                a4 += ra1 * f1
                a5 += ra1 * f2
                a6 += ra2 * f0
                a7 += ra2 * f1
                a8 += ra2 * f2
                b0 += rb0 * f0
                b1 += rb0 * f1
                b2 += rb0 * f2
                b3 += rb1 * f0
                b4 += rb1 * f1
                b5 += rb1 * f2
                b6 += rb2 * f0
                b7 += rb2 * f1
                b8 += rb2 * f2
                ob0 += f0
                ob1 += f1
                ob2 += f2
                oa0 -= f0
                oa1 -= f1
                oa2 -= f2
                ob3 += rb1 * f2 - rb2 * f1
                ob4 += rb2 * f0 - rb0 * f2
                ob5 += rb0 * f1 - rb1 * f0
                oa3 -= ra1 * f2 - ra2 * f1
                oa4 -= ra2 * f0 - ra0 * f2
                oa5 -= ra0 * f1 - ra1 * f0
            F[fc, 0] = F0
            F[fc, 1] = F1
            F[fc, 2] = F2
            Sa[a, 0] = a0
            Sa[a, 1] = a1
            Sa[a, 2] = a2
            Sa[a, 3] = a3
            Sa[a, 4] = a4
            Sa[a, 5] = a5
            Sa[a, 6] = a6
            Sa[a, 7] = a7
            Sa[a, 8] = a8
            Sb[b, 0] = b0
            Sb[b, 1] = b1
            Sb[b, 2] = b2
            Sb[b, 3] = b3
            Sb[b, 4] = b4
            Sb[b, 5] = b5
            Sb[b, 6] = b6
            Sb[b, 7] = b7
            Sb[b, 8] = b8
            out[a, 0] = oa0
            out[a, 1] = oa1
            out[a, 2] = oa2
            out[a, 3] = oa3
            out[a, 4] = oa4
            out[a, 5] = oa5
            out[b, 0] = ob0
            out[b, 1] = ob1
            out[b, 2] = ob2
            out[b, 3] = ob3
            out[b, 4] = ob4
            out[b, 5] = ob5
        for blk in range(n_blocks):
            for i in range(9):
                S[blk, i] += Sa[blk, i] - Sb[blk, i]
    return S, out, F


@njit(cache=True, nogil=True, boundscheck=False)
def pair_dyads(pairs, x, f, cent):
    """``Σ (x − x_a) ⊗ f`` on a minus ``Σ (x − x_b) ⊗ f`` on b over the contacts, (N, 9)."""
    n = cent.shape[0]
    Sa = np.zeros((n, 9))
    Sb = np.zeros((n, 9))
    for c in range(pairs.shape[0]):
        a = pairs[c, 0]
        b = pairs[c, 1]
        for i in range(3):
            ra = x[c, i] - cent[a, i]
            rb = x[c, i] - cent[b, i]
            for j in range(3):
                Sa[a, 3 * i + j] += ra * f[c, j]
                Sb[b, 3 * i + j] += rb * f[c, j]
    return Sa - Sb
