"""A K-orthonormal basis of earlier solutions, for Galerkin initial guesses (Fischer 1998).

Its own module because both the AMG solver (:mod:`.amg`, which keeps one per
factorised matrix) and the Newton tangent solves (:mod:`.krylov`, which share
the elastic solver's) use it, and :mod:`.krylov` builds on :mod:`.amg`: with the
class in :mod:`.krylov`, the two modules imported each other.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = ["SolutionSpace"]


class SolutionSpace:
    """Earlier solutions of ``K x = b``, K-orthonormalised, for a Galerkin initial guess.

    For a symmetric positive definite K, ``x₀ = V Vᵀ b`` with ``Vᵀ K V = I``
    minimises the K-norm error over the span of the earlier solutions. The
    basis keeps the ``size`` latest vectors (the oldest is dropped first);
    each added vector costs one product with K.

    Parameters
    ----------
    K : (n, n) sparse, symmetric positive definite
    size : int
        Vectors kept.
    """

    def __init__(self, K: sp.spmatrix, size: int) -> None:
        self.K = K
        self.size = int(size)
        self.V: list[np.ndarray] = []
        self.KV: list[np.ndarray] = []  # K v for each v in V: no product to orthogonalise

    def guess(self, b: np.ndarray) -> np.ndarray | None:
        """``V Vᵀ b``, or None while the space is empty."""
        if not self.V:
            return None
        V = np.column_stack(self.V)
        return np.asarray(V @ (V.T @ b))

    def add(self, x: np.ndarray, Kx: np.ndarray | None = None) -> None:
        """K-orthogonalise ``x`` against the basis (twice, for round-off) and keep it.

        One product with K, none where the caller gives ``Kx`` = K x (a Newton
        tangent solve has it from its final residual): since ``wᵀ K v = (K w)ᵀ
        v``, the coefficients come from the stored ``K w`` and ``K v`` is updated
        along with v.
        """
        if self.size < 1 or not np.all(np.isfinite(x)):
            return
        v = np.array(x, dtype=float)
        Kv = np.asarray(self.K @ v) if Kx is None else np.array(Kx, dtype=float)
        norm0 = np.sqrt(max(float(v @ Kv), 0.0))
        if norm0 == 0.0:
            return
        for _ in range(2):  # classical Gram–Schmidt, repeated once
            for w, Kw in zip(self.V, self.KV, strict=True):
                c = float(Kw @ v)
                v -= c * w
                Kv -= c * Kw
        norm = np.sqrt(max(float(v @ Kv), 0.0))
        if not norm > 1e-6 * norm0:
            return  # already (numerically) in the span
        self.V.append(v / norm)
        self.KV.append(Kv / norm)
        if len(self.V) > self.size:
            self.V.pop(0)
            self.KV.pop(0)
