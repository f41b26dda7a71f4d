"""numba kernels of the post-processing after a solve (imported only when numba is installed).

Fused twins of the numpy functions in :mod:`ffdem.assembly.stress` and
:func:`ffdem.assembly.kinematics.elastic_tractions`: one loop over the contact
points (or contacts) each, with no (Q, 3) or (Q, 9) temporary. Every sum is
taken in the order of its numpy reference, so the results agree with it to
the last bits or to rounding (tests/test_post_kernels.py):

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


@njit(cache=True, nogil=True, boundscheck=False, inline="always")
def _dyad(S, blk, r0, r1, r2, f0, f1, f2):
    """``S[blk] += r ⊗ f`` (row-major 3 × 3 in 9 columns)."""
    S[blk, 0] += r0 * f0
    S[blk, 1] += r0 * f1
    S[blk, 2] += r0 * f2
    S[blk, 3] += r1 * f0
    S[blk, 4] += r1 * f1
    S[blk, 5] += r1 * f2
    S[blk, 6] += r2 * f0
    S[blk, 7] += r2 * f1
    S[blk, 8] += r2 * f2


@njit(cache=True, nogil=True, boundscheck=False)
def point_sums(pairs, qp_face, qp, cent, w, tau, cuts, n_blocks, n_contacts):
    """One pass over the points: dyad sums (N, 9), block forces (N, 6), face resultants (M, 3).

    ``S_b = Σ (p − x_a) ⊗ f`` on a minus ``Σ (p − x_b) ⊗ f`` on b with
    ``f = w τ`` (stress.block_stress), summed chunk by chunk of ``cuts``;
    forces ``+(f, r_b × f)`` on b and ``−(f, r_a × f)`` on a
    (kinematics.gather_point_forces).
    """
    S = np.zeros((n_blocks, 9))
    Sa = np.zeros((n_blocks, 9))
    Sb = np.zeros((n_blocks, 9))
    out = np.zeros((n_blocks, 6))
    F = np.zeros((n_contacts, 3))
    for k in range(cuts.shape[0] - 1):
        Sa[:, :] = 0.0
        Sb[:, :] = 0.0
        for p in range(cuts[k], cuts[k + 1]):
            fc = qp_face[p]
            a = pairs[fc, 0]
            b = pairs[fc, 1]
            f0 = w[p] * tau[p, 0]
            f1 = w[p] * tau[p, 1]
            f2 = w[p] * tau[p, 2]
            F[fc, 0] += f0
            F[fc, 1] += f1
            F[fc, 2] += f2
            ra0 = qp[p, 0] - cent[a, 0]
            ra1 = qp[p, 1] - cent[a, 1]
            ra2 = qp[p, 2] - cent[a, 2]
            rb0 = qp[p, 0] - cent[b, 0]
            rb1 = qp[p, 1] - cent[b, 1]
            rb2 = qp[p, 2] - cent[b, 2]
            _dyad(Sa, a, ra0, ra1, ra2, f0, f1, f2)
            _dyad(Sb, b, rb0, rb1, rb2, f0, f1, f2)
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
