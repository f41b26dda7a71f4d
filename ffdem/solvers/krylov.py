"""Inexact Newton linear solves: the forcing term, recycled initial guesses, AMG tangents.

Three pieces that make the linear solves of an incremental Newton solve cheap
on large models (docs/nonlinear.md, "Linear solves inside Newton"):

- :func:`forcing_term`, the Eisenstat–Walker (1996, choice 2) relative
  tolerance of each linear solve: loose while Newton is far from the
  solution, tight near it, never tighter than what the Newton tolerance needs;
- :class:`SolutionSpace`, a K-orthonormal basis of earlier solutions that
  gives each solve the Galerkin initial guess ``x₀ = V (Vᵀ K V)⁻¹ Vᵀ b``
  (Fischer 1998): the load steps of a Newton solve ask for nearly parallel
  increments, so the guess of a step is close to its answer;
- :class:`AMGTangent`, GMRES on the nonsymmetric Newton tangent preconditioned
  by one V-cycle of an AMG hierarchy that is kept across tangents (that of the
  elastic K, whose tangent differs only at sliding and opening points) and
  rebuilt from the current tangent when the iterations grow.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import ConvergenceError, SolverError
from .base import LinearSolver

log = logging.getLogger(__name__)

#: Loosest relative tolerance of a Newton linear solve (Eisenstat–Walker η_max).
ETA_MAX = 1e-2
#: Eisenstat–Walker choice 2: η_k = γ (‖r_k‖ / ‖r_{k-1}‖)^α.
EW_GAMMA = 0.9
EW_ALPHA = 2.0
#: A linear solve is taken to at least this fraction of the Newton tolerance,
#: so that a step on which the joints stay as they are converges in one iteration.
OVERSOLVE = 0.1


def forcing_term(ratios: list[float], previous: float | None, tol: float, floor: float) -> float:
    """Relative tolerance of the next Newton linear solve (Eisenstat–Walker, choice 2).

    Parameters
    ----------
    ratios : list of float
        Residual ratios ``‖r_j‖ / ref`` of the step so far, the last one
        being that of the right-hand side about to be solved.
    previous : float or None
        The forcing term of the previous iteration of this step (None at the first).
    tol : float
        Newton's tolerance on the residual ratio.
    floor : float
        The tightest tolerance allowed (``krylov_tol``).

    Returns
    -------
    float
        ``η`` in ``[floor, ETA_MAX]``: ``γ (ρ_k / ρ_{k-1})^α`` (with the
        safeguard ``γ η_{k-1}^α`` when that is above 0.1), but no tighter
        than ``OVERSOLVE · tol / ρ_k``, the accuracy at which the linear
        residual is a tenth of what Newton accepts. At the first iteration of
        a step only that bound applies: a step on which no joint changes
        state is linear and then converges in one iteration.
    """
    rho = ratios[-1]
    need = OVERSOLVE * tol / rho if rho > 0 else 1.0
    if previous is None or len(ratios) < 2 or ratios[-2] <= 0:
        eta = need
    else:
        eta = EW_GAMMA * (rho / ratios[-2]) ** EW_ALPHA
        safeguard = EW_GAMMA * previous**EW_ALPHA
        if safeguard > 0.1:
            eta = max(eta, safeguard)
        eta = max(eta, need)
    return float(min(max(eta, floor), ETA_MAX))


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

    def add(self, x: np.ndarray) -> None:
        """K-orthogonalise ``x`` against the basis (twice, for round-off) and keep it.

        One product with K: since ``wᵀ K v = (K w)ᵀ v``, the coefficients come
        from the stored ``K w`` and ``K v`` is updated along with v.
        """
        if self.size < 1 or not np.all(np.isfinite(x)):
            return
        v = np.array(x, dtype=float)
        Kv = np.asarray(self.K @ v)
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


#: A tangent solve whose GMRES iterations per decade of residual exceed this
#: multiple of those of the first solve on the current hierarchy rebuilds it.
REBUILD_GROWTH = 2.0
#: ... and only when the solve took at least this many iterations.
REBUILD_MIN_ITERATIONS = 15


class AMGTangent(LinearSolver):
    """GMRES on the Newton tangent, preconditioned by a kept AMG hierarchy.

    The hierarchy is first that of the elastic stiffness (the tangent equals
    K_e where joints stick, so on a model with few sliding or opening points
    the V-cycle of K_e preconditions the tangent about as well as K_e); when
    a solve needs more than :data:`REBUILD_GROWTH` times the iterations per
    decade of the first one on the current hierarchy (and at least
    :data:`REBUILD_MIN_ITERATIONS`), the next solve rebuilds it from the
    symmetric part of the current tangent, with the aggregates of K_e.
    Initial guesses come from the elastic solver's :class:`SolutionSpace`.

    Parameters
    ----------
    elastic : AMGSolver
        The factorised elastic solver (its hierarchy, rigid modes and solution
        space are shared).
    tol : float
        Default relative residual (``solve``; ``solve_to`` takes its own).
    maxiter, restart : int
        GMRES iteration cap and restart length.
    """

    name = "amg"
    block_rows = True
    #: Newton falls back to an LU of the tangent for the rest of a step when
    #: this solver fails (``tangent="auto"``), and uses that LU outright with
    #: ``tangent="full"``, as it does for the SciPy GMRES it replaces.
    lu_fallback = True

    def __init__(self, elastic: Any, tol: float, maxiter: int = 200, restart: int = 50) -> None:
        super().__init__()
        self.elastic = elastic
        self.tol = float(tol)
        self.maxiter = int(maxiter)
        self.restart = int(restart)
        self._K: sp.spmatrix | None = None
        self._own: Any = None  # an AMGSolver built from a tangent, once rebuilt
        self._per_decade: float | None = None
        self._rebuild = False
        self.info = {"rebuilds": 0, "iterations": 0}

    def factorize(self, A: sp.spmatrix, near_nullspace: np.ndarray | None = None) -> None:
        """Take the tangent A; the hierarchy is kept (or rebuilt when flagged)."""
        self._K = A
        if self._rebuild:
            from .amg import AMGSolver

            own = self._own or AMGSolver(
                tol=self.tol,
                maxiter=self.elastic.maxiter,
                reuse_aggregates=True,
                setup=self.elastic.setup,
                hierarchy_dtype=str(self.elastic.hierarchy_dtype),
                use_numba=self.elastic.use_numba,
                rho_estimate=self.elastic.rho_estimate,
                **{k: v for k, v in self.elastic.options.items()},
            )
            if own._aggs is None:  # the elastic aggregates: same pattern
                own._aggs, own._strong = self.elastic._aggs, self.elastic._strong
                own._pattern = self.elastic._pattern
            sym = sp.bsr_matrix(0.5 * (A + A.T), blocksize=(6, 6))
            sym.sort_indices()
            B = self.elastic._ml.levels[0].B
            own.factorize(sym, near_nullspace=B)
            self._own, self._rebuild, self._per_decade = own, False, None
            self.info["rebuilds"] = int(self.info["rebuilds"]) + 1
            log.info("AMG tangent: hierarchy rebuilt from the current tangent")

    def _preconditioner(self) -> spla.LinearOperator:
        src = self._own if self._own is not None else self.elastic
        return src.preconditioner(self._K.shape[0] if self._K is not None else 0)

    def solve(self, b: np.ndarray) -> np.ndarray:
        """``K_t⁻¹ b`` to the default tolerance."""
        return self.solve_to(b, self.tol)

    def solve_to(self, b: np.ndarray, rtol: float) -> np.ndarray:
        """GMRES to ``‖b − K_t x‖ ≤ rtol ‖b‖`` from the recycled initial guess."""
        K = self._K
        if K is None:
            raise SolverError("factorize() must be called before solve()")
        normb = float(np.linalg.norm(b))
        if normb == 0.0:
            self.info.update(iterations=0, residual=0.0)
            return np.zeros_like(b)
        space = getattr(self.elastic, "space", None)
        x0 = space.guess(b) if space is not None else None
        if x0 is not None and not np.linalg.norm(b - K @ x0) < normb:
            x0 = None  # a guess that raises the residual is no help
        r0 = normb if x0 is None else float(np.linalg.norm(b - K @ x0))
        count = [0]

        def cb(_: Any) -> None:
            count[0] += 1

        with np.errstate(all="ignore"):
            x, flag = spla.gmres(
                K,
                b,
                x0=x0,
                rtol=rtol,
                atol=0.0,
                restart=self.restart,
                maxiter=-(-self.maxiter // self.restart),
                M=self._preconditioner(),
                callback=cb,
                callback_type="pr_norm",
            )
        res = float(np.linalg.norm(b - K @ x)) / normb if np.all(np.isfinite(x)) else np.inf
        self.info.update(iterations=count[0], residual=res, rtol=rtol)
        if flag != 0 or not res <= 10.0 * rtol:
            raise ConvergenceError(
                f"GMRES on the tangent did not reach {rtol:.1e} in {count[0]} iterations "
                f"(relative residual {res:.2e})"
            )
        self._watch(count[0], r0 / normb, res)
        if space is not None:
            space.add(x)
        return np.asarray(x)

    def _watch(self, iterations: int, start: float, end: float) -> None:
        """Flag a rebuild when the iterations per decade grew past the first solve's."""
        decades = np.log10(max(start, 1e-300) / max(end, 1e-300))
        if iterations == 0 or not decades > 0.5:
            return
        per = iterations / decades
        if self._per_decade is None:
            self._per_decade = per
        elif iterations >= REBUILD_MIN_ITERATIONS and per > REBUILD_GROWTH * self._per_decade:
            self._rebuild = True


__all__ = ["ETA_MAX", "AMGTangent", "SolutionSpace", "forcing_term"]
