"""Smoothed-aggregation AMG under CG, with the rigid-body modes as near-nullspace.

The operator is a block lattice: 6 × 6 blocks, one block row per rigid block,
whose near-nullspace is the 6 rigid-body modes (docs/theory.md §12.3). pyamg's smoothed
aggregation is given the matrix in BSR form with blocksize 6 and those modes
as ``B``, so aggregates are whole blocks and the tentative prolongator
reproduces rigid motions exactly. The choices below were measured with
``python -m ffdem.benchmarks.tune_amg`` on the seed scene (35³ blocks) and on the
hard scenes of ``ffdem.benchmarks.bench_solvers`` (layered 10⁶ stiffness
contrast, 10:1 flat blocks, slender column) at 10³ and 10⁴ blocks; the
tables are in docs/performance.md:

- ``strength=('stiffness', {'theta': 0.05})`` (ffdem's own): aggregates are
  built by ffdem on the block graph weighted by contact stiffness
  ``|tr K_ab[:3, :3]|``, a connection being strong when
  ``w_ab ≥ θ √(w_a w_b)``, and passed to pyamg as predefined aggregates; each
  coarser level sums the weights between aggregates. pyamg's ``'symmetric'``
  strength compares Frobenius norms of 6 × 6 blocks that mix translation and
  rotation units: with θ = 0 (all strong) the layered scene did not converge
  in 150 iterations at 10⁴ blocks and the flat-block scene took 35–44; with
  θ = 0.1 the seed scene took 46–75 iterations and the column 79–83 (coarse
  levels dropped good connections), and ``'evolution'`` did not help the
  contrast (92, as θ = 0). The stiffness graph gave 8–11 iterations on all
  four scenes at 10⁴ blocks and on the seed scene at 35³; θ = 0.2 failed
  (150) on the contrast, the column and the seed scene in exploratory runs,
  θ = 0.1 raised the operator complexity (seed 1.87 against 1.61, layered
  1.88 against 1.67) for at most one iteration fewer.
- Prolongation smoothing: Jacobi, ω = 4/3, filtered to the strong graph
  (``filter_entries``) when at least :data:`FILTER_WEAK_FRACTION` of the fine
  connections are weak. On the 10:1 scene (2/3 weak) the unfiltered operator
  complexity was 8.2 (setup 18–25 s at 10⁴ blocks), filtered 2.0 with the
  same 9 iterations; on the others filtering cost 1–3 iterations. ``'local'``
  weighting (no spectral-radius estimate) cut setup 2–8 times, but took 16
  iterations on the column and 14 on the seed scene, so it is not the default.
- ``improve_candidates=None``: the rigid modes are exact for the lattice, so
  smoothing them did not change the iterations and only added setup.
- ``max_coarse=500`` (pyamg counts block rows: up to 3000 DOFs) with a
  ``'splu'`` coarse solve: ``'pinv'`` made solves 30–300 times slower at 10³
  blocks (and 57 s per solve in docs/theory.md §12.4), dense ``'cholesky'`` 1.3–6 times;
  ``max_coarse`` 200 or 1000 gave the same iterations, 50 added a level and
  1–5 iterations.
- symmetric block Gauss–Seidel, one sweep before and after: forward/backward
  sweeps took 20–33 % more iterations, two sweeps saved 0–2 iterations at
  twice the smoothing cost, point Gauss–Seidel was no better, and (block)
  Jacobi needed about twice the iterations.

``tol`` is a relative residual ``‖b − A x‖₂ / ‖b‖₂``; it is checked on the
true residual after CG stops, not only on CG's recurrence.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import ConvergenceError, InputError, SolverError
from .base import LinearSolver

log = logging.getLogger(__name__)

#: Fraction of weak fine-level connections from which prolongation smoothing is
#: filtered to the strong graph (``filter_entries``): an anisotropic lattice
#: (10:1 blocks: 2/3 weak) otherwise gets operator complexity 8 instead of 2;
#: on isotropic or layered lattices (0 to a few % weak) filtering only cost
#: iterations (ffdem.benchmarks.tune_amg).
FILTER_WEAK_FRACTION = 1.0 / 3.0


DEFAULTS: dict[str, Any] = {
    "strength": ("stiffness", {"theta": 0.05}),
    "aggregate": "standard",
    "smooth": ("jacobi", {"omega": 4.0 / 3.0}),
    "presmoother": ("block_gauss_seidel", {"sweep": "symmetric", "iterations": 1}),
    "postsmoother": ("block_gauss_seidel", {"sweep": "symmetric", "iterations": 1}),
    "improve_candidates": None,
    "max_coarse": 500,
    "max_levels": 12,
    "coarse_solver": "splu",
    # ffdem's own (not pyamg's): with "stiffness" strength, filter prolongation
    # smoothing when at least this fraction of fine connections is weak.
    "filter_weak_fraction": FILTER_WEAK_FRACTION,
}


def contact_weights(A: sp.bsr_matrix) -> sp.csr_matrix:
    """Block graph weighted by contact stiffness: ``w_ab = |tr K_ab[:3, :3]|``.

    The translational trace of an off-diagonal 6 × 6 block is the stiffness
    (N/m) of the springs joining two blocks, ``Σ (k_n + 2 k_s) w A`` over
    their face, whatever the units of the rotations; the diagonal is left out.
    """
    A = A if sp.isspmatrix_bsr(A) and A.blocksize == (6, 6) else A.tobsr(blocksize=(6, 6))
    nb = A.shape[0] // 6
    w = np.abs(np.einsum("kii->k", A.data[:, :3, :3]))
    rows = np.repeat(np.arange(nb), np.diff(A.indptr))
    off = rows != A.indices
    W = sp.csr_matrix((w[off], (rows[off], A.indices[off])), shape=(nb, nb))
    W.eliminate_zeros()
    return W


def stiffness_aggregates(
    W: sp.csr_matrix, theta: float, max_coarse: int, max_levels: int
) -> tuple[list[sp.csr_matrix], list[sp.csr_matrix]]:
    """Aggregation operators of every level from the contact-stiffness graph.

    A connection is strong when ``w_ab ≥ θ √(w_a w_b)``, where ``w_a`` is the
    total stiffness of a node's connections; the strong graph is aggregated
    by pyamg's standard aggregation, and the next level's graph sums the
    weights between aggregates (``Aggᵀ W Agg``), so every level compares
    spring stiffnesses, never 6 × 6 blocks of mixed translation and rotation
    units (whose Frobenius norms made ``'symmetric'`` strength drop good
    connections on coarse levels; ffdem.benchmarks.tune_amg).
    """
    from pyamg.aggregation.aggregate import standard_aggregation

    aggs: list[sp.csr_matrix] = []
    strong_graphs: list[sp.csr_matrix] = []
    while W.shape[0] > max_coarse and len(aggs) < max_levels - 1:
        coo = W.tocoo()
        total = np.asarray(W.sum(axis=1)).ravel()
        strong = coo.data >= theta * np.sqrt(total[coo.row] * total[coo.col])
        C = sp.csr_matrix(
            (coo.data[strong], (coo.row[strong], coo.col[strong])), shape=W.shape
        ) + sp.identity(W.shape[0], format="csr")
        agg, _ = standard_aggregation(C.tocsr())
        if agg.shape[1] == 0 or agg.shape[1] >= W.shape[0]:
            break  # nothing to coarsen: stop here
        agg = sp.csr_matrix(agg, dtype=np.float64)
        aggs.append(agg)
        strong_graphs.append(C.tocsr())
        W = (agg.T @ W @ agg).tocsr()
        W.setdiag(0.0)
        W.eliminate_zeros()
    return aggs, strong_graphs


class AMGSolver(LinearSolver):
    """pyamg smoothed aggregation (BSR, rigid-mode ``B``) as a CG preconditioner.

    Parameters
    ----------
    tol : float
        Relative residual ``‖b − A x‖ / ‖b‖`` to reach.
    maxiter : int
        CG iteration cap.
    reuse_aggregates : bool
        Keep the aggregates of the first hierarchy and reuse them when a
        matrix of the same shape and pattern arrives (new values only, as in a
        Newton loop): only the Galerkin products are recomputed.
    **amg_options
        Overrides of :data:`DEFAULTS`, passed to
        ``pyamg.smoothed_aggregation_solver``.
    """

    name = "amg"
    block_rows = True

    def __init__(
        self,
        tol: float = 1e-8,
        maxiter: int = 500,
        reuse_aggregates: bool = True,
        **amg_options: Any,
    ) -> None:
        super().__init__()
        unknown = set(amg_options) - set(DEFAULTS)
        if unknown:
            raise InputError(f"unknown AMG options {sorted(unknown)}; use {sorted(DEFAULTS)}")
        if not (tol > 0 and np.isfinite(tol)):
            raise InputError(f"AMG tol must be positive, got {tol!r}")
        self.tol = float(tol)
        self.maxiter = int(maxiter)
        self.reuse_aggregates = reuse_aggregates
        self.options = {**DEFAULTS, **amg_options}
        self._ml: Any = None
        self._A: sp.spmatrix | None = None
        self._aggs: list[Any] | None = None
        self._strong: list[sp.csr_matrix] | None = None
        self._pattern: tuple[tuple[int, int], np.ndarray, np.ndarray] | None = None

    def _same_pattern(self, A: sp.spmatrix) -> bool:
        if self._pattern is None:
            return False
        shape, indptr, indices = self._pattern
        return bool(
            A.shape == shape
            and np.array_equal(A.indptr, indptr)
            and np.array_equal(A.indices, indices)
        )

    def _weak_fraction(self, A: sp.bsr_matrix) -> float:
        """Fraction of the fine level's block connections that are not strong."""
        if not self._strong:
            return 0.0
        nb = A.shape[0] // 6
        n_off = max(A.nnz // 36 - nb, 1)
        return 1.0 - (self._strong[0].nnz - nb) / n_off

    def factorize(self, A: sp.spmatrix, near_nullspace: np.ndarray | None = None) -> None:
        """Build (or rebuild with reused aggregates) the hierarchy for A.

        Parameters
        ----------
        A : (n, n) sparse, symmetric positive definite
            BSR with 6 × 6 blocks is used as is; other formats are converted
            with blocksize 6 when n is a multiple of 6.
        near_nullspace : (n, k) float, optional
            Near-nullspace candidates (the rigid-body modes of the rows).
        """
        import pyamg

        if not sp.isspmatrix_bsr(A):
            A = A.tobsr(blocksize=(6, 6)) if A.shape[0] % 6 == 0 else A.tocsr()
        B = near_nullspace
        if B is None:
            B = np.ones((A.shape[0], 1))
        opts = dict(self.options)
        reused = self.reuse_aggregates and bool(self._aggs) and self._same_pattern(A)
        aggs = self._aggs if reused else None
        strength = opts["strength"]
        if isinstance(strength, tuple) and strength[0] == "stiffness" and A.shape[0] % 6:
            strength = opts["strength"] = ("symmetric", {"theta": 0.0})  # not a block lattice
        if isinstance(strength, tuple) and strength[0] == "stiffness":
            if aggs is None or self._strong is None:
                theta = float(strength[1].get("theta", 0.05))
                aggs, self._strong = stiffness_aggregates(
                    contact_weights(A), theta, int(opts["max_coarse"]), int(opts["max_levels"])
                )
            # The strong graphs are what prolongation smoothing may filter by.
            opts["strength"] = [("predefined", {"C": C}) for C in self._strong] or "symmetric"
            weak = self._weak_fraction(A)
            smooth = opts["smooth"]
            if (
                weak >= float(opts["filter_weak_fraction"])
                and isinstance(smooth, tuple)
                and smooth[0] == "jacobi"
            ):
                opts["smooth"] = ("jacobi", {**smooth[1], "filter_entries": True})
        if aggs is not None and not aggs:  # small enough for the coarse solver alone
            opts["max_levels"] = 1
        elif aggs is not None:
            opts["aggregate"] = [("predefined", {"AggOp": agg}) for agg in aggs]
            opts["max_levels"] = len(aggs) + 1
            opts["max_coarse"] = 1
        opts.pop("filter_weak_fraction")
        ml = pyamg.smoothed_aggregation_solver(A, B=B, keep=self.reuse_aggregates, **opts)
        if self.reuse_aggregates and not reused:
            self._aggs = [lvl.AggOp for lvl in ml.levels[:-1]]
            self._pattern = (A.shape, A.indptr.copy(), A.indices.copy())
            for lvl in ml.levels:  # keep only what reuse needs
                for attr in ("C", "T", "Cnodes"):
                    if hasattr(lvl, attr):
                        delattr(lvl, attr)
        self._ml = ml
        self._A = A
        self.info = {
            "levels": len(ml.levels),
            "operator_complexity": float(ml.operator_complexity()),
            "grid_complexity": float(ml.grid_complexity()),
            "coarse_size": int(ml.levels[-1].A.shape[0]),
            "aggregates_reused": bool(reused),
            "filtered_smoothing": bool(
                isinstance(opts["smooth"], tuple) and opts["smooth"][1].get("filter_entries")
            ),
        }

    def preconditioner(self, n: int) -> spla.LinearOperator:
        """One V-cycle of the hierarchy (the preconditioner of the CG in :meth:`solve`)."""
        if self._ml is None:
            raise SolverError("factorize() must be called before preconditioner()")
        return self._ml.aspreconditioner(cycle="V")

    def solve(self, b: np.ndarray, x0: np.ndarray | None = None) -> np.ndarray:
        """CG preconditioned by one V-cycle, to ``tol``; records iterations and history."""
        if self._ml is None or self._A is None:
            raise SolverError("factorize() must be called before solve()")
        if b.ndim == 2:
            return np.column_stack([self.solve(b[:, j]) for j in range(b.shape[1])])
        normb = float(np.linalg.norm(b))
        if normb == 0:
            self.info.update(iterations=0, residuals=[0.0], residual=0.0)
            return np.zeros_like(b)
        residuals: list[float] = []
        x = np.zeros_like(b) if x0 is None else x0
        iterations = 0
        # CG's recurrence residual can drift below the true one; restart from
        # the iterate until the true residual meets tol (a few restarts at most).
        true_res = 1.0
        for _ in range(4):
            res_k: list[float] = []
            x = self._ml.solve(
                b,
                x0=x,
                tol=self.tol,
                maxiter=self.maxiter - iterations,
                accel="cg",
                residuals=res_k,
            )
            residuals.extend(res_k if not residuals else res_k[1:])
            iterations += max(len(res_k) - 1, 0)
            true_res = float(np.linalg.norm(b - self._A @ x)) / normb
            if true_res <= self.tol or iterations >= self.maxiter or not np.all(np.isfinite(x)):
                break
        history = [r / normb for r in residuals]
        self.info.update(iterations=iterations, residuals=history, residual=true_res)
        log.debug("AMG-CG: %d iterations, residual %.2e", iterations, true_res)
        if not np.all(np.isfinite(x)) or true_res > self.tol:
            raise ConvergenceError(
                f"AMG-CG did not reach tol {self.tol:g} in {iterations} iterations "
                f"(relative residual {true_res:.2e}); the matrix may be singular or indefinite"
            )
        return np.asarray(x)
