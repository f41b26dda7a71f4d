"""numba twins of the face-frame rotations of :mod:`ffdem.laws.constitutive`.

Each Newton trial rotates every contact point's relative displacement into
its face frame and the tractions (and tangents) back; the numpy versions
index the face rotations per point first, a (Q, 3, 3) temporary. These
loops read the face's rotation in place. Imported only when numba is
installed; ``cache=True`` keeps the compiled code on disk.
"""

# mypy: ignore-errors

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, boundscheck=False)
def rotate(R, face, v, transpose):
    """``R_f v`` (or ``R_fᵀ v`` with ``transpose``) per point, f = face[p]."""
    out = np.empty((v.shape[0], 3))
    rotate_into(R, face, v, transpose, out)
    return out


@njit(cache=True, nogil=True, boundscheck=False)
def rotate_into(R, face, v, transpose, out):
    """:func:`rotate` written into ``out`` (n, 3), which must not be ``v``."""
    n = v.shape[0]
    for p in range(n):
        f = face[p]
        for i in range(3):
            s = 0.0
            for j in range(3):
                s += (R[f, j, i] if transpose else R[f, i, j]) * v[p, j]
            out[p, i] = s


@njit(cache=True, nogil=True, boundscheck=False)
def congruence(R, face, C):
    """``R_fᵀ C_p R_f`` per point."""
    n = C.shape[0]
    out = np.empty((n, 3, 3))
    tmp = np.empty((3, 3))
    for p in range(n):
        f = face[p]
        for i in range(3):
            for j in range(3):
                s = 0.0
                for k in range(3):
                    s += C[p, i, k] * R[f, k, j]
                tmp[i, j] = s
        for i in range(3):
            for j in range(3):
                s = 0.0
                for k in range(3):
                    s += R[f, k, i] * tmp[k, j]
                out[p, i, j] = s
    return out
