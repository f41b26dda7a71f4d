"""Inexact Newton linear solves: the forcing term, recycled initial guesses, AMG tangents.

The pieces that make the linear solves of an incremental Newton solve cheap
on large models (docs/nonlinear.md, "Linear solves inside Newton"):

- :func:`forcing_term`, the Eisenstat–Walker (1996, choice 2) relative
  tolerance of each linear solve: loose while Newton is far from the
  solution, tight near it, never tighter than what the Newton tolerance needs;
- :class:`SolutionSpace`, a K-orthonormal basis of earlier solutions that
  gives each solve the Galerkin initial guess ``x₀ = V (Vᵀ K V)⁻¹ Vᵀ b``
  (Fischer 1998): the load steps of a Newton solve ask for nearly parallel
  increments, so the guess of a step is close to its answer (the AMG tangent
  fits the right-hand side by the tangent's own products over that space
  instead, a minimum-residual guess);
- :class:`AMGTangent`, GMRES on the nonsymmetric Newton tangent preconditioned
  by one V-cycle of an AMG hierarchy that is kept across tangents (that of the
  elastic K, whose tangent differs only at sliding and opening points) and
  rebuilt from the current tangent when the iterations grow; around the
  V-cycle, an exact solve on the blocks where the tangent differs
  (:class:`LocalPatch`), and the GMRES in its right-preconditioned form
  (:func:`right_gmres`), one V-cycle per iteration and none besides.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import ConvergenceError, SolverError
from .amg import AMGSolver
from .base import LinearSolver

# In .space since .amg needs it too; re-exported here, where it was first defined.
from .space import SolutionSpace

log = logging.getLogger(__name__)

#: Loosest relative tolerance of a Newton linear solve (Eisenstat–Walker η_max).
ETA_MAX = 1e-2
#: Eisenstat–Walker choice 2: η_k = γ (‖r_k‖ / ‖r_{k-1}‖)^α.
EW_GAMMA = 0.9
EW_ALPHA = 2.0
#: A linear solve is taken to at least this fraction of the Newton tolerance,
#: so that a step on which the joints stay as they are converges in one iteration.
OVERSOLVE = 0.1


def forcing_term(
    ratios: list[float],
    previous: float | None,
    tol: float,
    floor: float,
    adaptive: bool = True,
) -> float:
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
    adaptive : bool
        False: the bound ``OVERSOLVE · tol / ρ_k`` at every iteration (the
        accuracy that ends the step where the joints keep their states), for
        a solver whose tight solves are cheap (:attr:`AMGTangent.tight_forcing`).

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
    if not adaptive or previous is None or len(ratios) < 2 or ratios[-2] <= 0:
        eta = need
    else:
        eta = EW_GAMMA * (rho / ratios[-2]) ** EW_ALPHA
        safeguard = EW_GAMMA * previous**EW_ALPHA
        if safeguard > 0.1:
            eta = max(eta, safeguard)
        eta = max(eta, need)
    return float(min(max(eta, floor), ETA_MAX))


#: Largest share of the rows, and largest number of 6-DOF blocks, that the
#: local correction of :class:`LocalPatch` covers; beyond either the AMG tangent
#: is preconditioned by the V-cycle alone.
PATCH_SHARE = 0.1
PATCH_MAX_BLOCKS = 2000


class LocalPatch:
    """Exact solve of a tangent on the blocks where it differs from the hierarchy's matrix.

    The Newton tangent equals the elastic stiffness except at the blocks of
    sliding and opening contacts, where a sliding point has no stiffness along
    its slip: a few near-singular local modes that a V-cycle of K_e barely
    sees, and that GMRES otherwise resolves one Krylov iteration each (measured
    on the Mohr–Coulomb seed cube at 25³: 11–14 iterations for 7 decades, one
    per decade with this correction). The preconditioner is the symmetric
    multiplicative Schwarz sweep ``x = K_PP⁻¹ b_P``, ``x += V(b − K x)``,
    ``x += K_PP⁻¹ (b − K x)_P`` on the patch P (the blocks of the differing
    6 × 6 blocks, factored by sparse LU) around the V-cycle V, so that the
    preconditioned tangent is close to that of K_e under V alone. Only the
    rows of P and of their neighbours are touched outside the V-cycle.

    Parameters
    ----------
    A : (n, n) BSR, 6 × 6 blocks
        The tangent.
    blocks : (p,) int
        Block rows of the patch.
    """

    def __init__(self, A: sp.bsr_matrix, blocks: np.ndarray) -> None:
        nb = A.shape[0] // 6
        brow = np.repeat(np.arange(nb), np.diff(A.indptr))
        in_patch = np.zeros(nb, dtype=bool)
        in_patch[blocks] = True
        # Rows that a vector supported on P reaches through A (P and its neighbours).
        near = np.union1d(blocks, brow[in_patch[A.indices]])
        self.P = _dofs(blocks)
        self.R = _dofs(near)
        A_R = _block_rows(A, near)  # (6 |near|, n) CSR
        self.A_RP = A_R[:, self.P].tocsr()
        self.A_P = _block_rows(A, blocks)
        self.lu = spla.splu(self.A_P[:, self.P].tocsc(), permc_spec="MMD_AT_PLUS_A")

    @classmethod
    def build(cls, A: sp.spmatrix, ref: sp.spmatrix) -> LocalPatch | None:
        """The patch of ``A`` against ``ref`` (same BSR pattern), or None.

        None when the patterns differ, nothing differs, the patch is too large
        (:data:`PATCH_SHARE`, :data:`PATCH_MAX_BLOCKS`) or its matrix is singular.
        """
        differ = differing_blocks(A, ref)
        return None if differ is None else cls.of_blocks(A, differ)

    @classmethod
    def of_blocks(cls, A: sp.bsr_matrix, differ: np.ndarray) -> LocalPatch | None:
        """The patch of the 6 × 6 blocks ``differ`` (bool over ``A.data``) of ``A``, or None."""
        if not differ.any():
            return None
        nb = A.shape[0] // 6
        brow = np.repeat(np.arange(nb), np.diff(A.indptr))
        blocks = np.union1d(brow[differ], A.indices[differ])
        if len(blocks) > min(PATCH_MAX_BLOCKS, PATCH_SHARE * nb):
            return None
        try:
            patch = cls(A, blocks)
        except RuntimeError:  # a singular patch (a block with no stiffness left)
            return None
        return patch

    def solve(self, r: np.ndarray) -> np.ndarray:
        """``K_PP⁻¹ r_P`` (the patch rows only)."""
        with np.errstate(all="ignore"):
            return np.asarray(self.lu.solve(r))

    def wrap(self, V: spla.LinearOperator) -> spla.LinearOperator:
        """The Schwarz sweep patch – V-cycle – patch around the V-cycle ``V``."""
        P, R, A_RP, A_P = self.P, self.R, self.A_RP, self.A_P

        def matvec(b: np.ndarray) -> np.ndarray:
            b = np.ravel(b)
            xP = self.solve(b[P])
            res = np.array(b, dtype=float)
            res[R] -= A_RP @ xP
            x = np.asarray(V @ res, dtype=float)
            x[P] += xP
            x[P] += self.solve(b[P] - A_P @ x)
            return x

        return spla.LinearOperator(V.shape, matvec, dtype=float)


#: Attribute of a BSR matrix that :func:`mark_changed` sets: (base, blocks).
_CHANGED = "_ffdem_changed_blocks"


def mark_changed(A: sp.bsr_matrix, base: sp.bsr_matrix, blocks: np.ndarray) -> sp.bsr_matrix:
    """Record on ``A`` that it equals ``base`` (same pattern) but for the 6 × 6 blocks
    ``blocks`` (int positions in ``A.data``); returns ``A``.

    A Newton tangent formed from K_e (:meth:`ffdem.analyses.step._Problem._updated`)
    changes the few blocks of its sliding and open contacts: :func:`differing_blocks`
    then compares those alone with K_e instead of all of its values.
    """
    setattr(A, _CHANGED, (base, np.asarray(blocks, dtype=np.int64)))
    return A


def differing_blocks(A: sp.spmatrix, ref: Any) -> np.ndarray | None:
    """Which 6 × 6 blocks of ``A`` differ from those of ``ref`` (bool over ``A.data``).

    None when the two are not BSR matrices of 6 × 6 blocks on the same pattern.
    Where ``A`` was marked as ``ref`` but for some blocks (:func:`mark_changed`),
    only those are compared.
    """
    if not (sp.isspmatrix_bsr(A) and sp.isspmatrix_bsr(ref)) or A.blocksize != (6, 6):
        return None
    if ref.blocksize != (6, 6) or A.shape != ref.shape or A.data.shape != ref.data.shape:
        return None
    changed = getattr(A, _CHANGED, None)
    if changed is not None and changed[0] is ref:
        blocks = changed[1]
        differ = np.zeros(len(A.data), dtype=bool)
        differ[blocks] = np.any(A.data[blocks] != ref.data[blocks], axis=(1, 2))
        return differ
    if not (np.array_equal(A.indptr, ref.indptr) and np.array_equal(A.indices, ref.indices)):
        return None
    return np.asarray(np.any(A.data != ref.data, axis=(1, 2)))


def _difference(A: sp.bsr_matrix, ref: sp.bsr_matrix, differ: np.ndarray) -> sp.csr_matrix:
    """``A − ref`` on the blocks ``differ`` (bool over ``A.data``), as CSR."""
    nb = A.shape[0] // 6
    brow = np.repeat(np.arange(nb), np.diff(A.indptr))[differ]
    d = A.data[differ] - ref.data[differ]
    indptr = np.concatenate([[0], np.cumsum(np.bincount(brow, minlength=nb))])
    return sp.bsr_matrix((d, A.indices[differ], indptr), shape=A.shape).tocsr()


def _dofs(blocks: np.ndarray) -> np.ndarray:
    return (6 * np.asarray(blocks)[:, None] + np.arange(6)).ravel()


def _block_rows(A: sp.bsr_matrix, blocks: np.ndarray) -> sp.csr_matrix:
    """The rows of the 6-DOF ``blocks`` of a BSR matrix, as CSR (6 len(blocks), n)."""
    starts, stops = A.indptr[blocks], A.indptr[np.asarray(blocks) + 1]
    counts = stops - starts
    take = np.repeat(stops - np.cumsum(counts), counts) + np.arange(int(counts.sum()))
    indptr = np.concatenate([[0], np.cumsum(counts)])
    sub = sp.bsr_matrix(
        (A.data[take], A.indices[take], indptr), shape=(6 * len(blocks), A.shape[1])
    )
    return sub.tocsr()


def right_gmres(
    A: Any,
    b: np.ndarray,
    M: Any,
    x0: np.ndarray | None,
    rtol: float,
    restart: int,
    maxiter: int,
    r0: np.ndarray | None = None,
    residual_out: np.ndarray | None = None,
    workspace: GMRESWorkspace | None = None,
) -> tuple[np.ndarray, int, float]:
    """Restarted right-preconditioned (flexible) GMRES on ``A x = b``.

    Minimises the true residual ``‖b − A x‖`` over ``x₀ + M K_k``, keeping the
    preconditioned vectors ``z_j = M v_j`` so that the iterate costs no
    further application of M: one V-cycle per iteration and none besides
    (SciPy's GMRES applies M to the initial residual and once more to form
    its solution, two V-cycles per call on top of its iterations). Each
    restart, and the end, recomputes the true residual.

    Parameters
    ----------
    A, M : operators with ``@`` (the matrix, the preconditioner)
    b : (n,) float
    x0 : (n,) float or None
    rtol : float
        Stop once ``‖b − A x‖ ≤ rtol ‖b‖``.
    restart, maxiter : int
        Krylov vectors per cycle; total iterations.
    r0 : (n,) float, optional
        ``b − A x₀`` where the caller has it already (one product fewer).
    residual_out : (n,) float, optional
        Receives ``b − A x`` of the returned x (the true residual of the last
        restart, or r0 where no iteration ran), for a caller that needs ``A x``.
    workspace : GMRESWorkspace, optional
        Where the Krylov vectors are kept, across calls (a fresh (restart + 1, n)
        pair of arrays per call faults in new pages for every vector it uses).

    Returns
    -------
    x : (n,) float
    iterations : int
        Applications of M.
    residual : float
        ``‖b − A x‖`` (absolute; inf when not finite). A restart cycle that
        does not lower it is discarded and ends the solve, so the residual
        is never above that of ``x₀``.
    """
    n = len(b)
    target = rtol * float(np.linalg.norm(b))
    x = np.zeros(n) if x0 is None else np.array(x0, dtype=float)
    if r0 is not None:
        r = np.array(r0, dtype=float)
    else:
        r = np.array(b, dtype=float) if x0 is None else b - A @ x
    beta = float(np.linalg.norm(r))
    its = 0
    while beta > target and its < maxiter and np.isfinite(beta):
        m = min(restart, maxiter - its)
        V, Z = (workspace or GMRESWorkspace()).take(m, n)
        H = np.zeros((m + 1, m))
        cs, sn = np.zeros(m), np.zeros(m)
        g = np.zeros(m + 1)
        g[0] = beta
        V[0] = r / beta
        k = 0
        for j in range(m):
            Z[j] = np.ravel(M @ V[j])
            w = np.ravel(A @ Z[j])
            h = V[: j + 1] @ w  # classical Gram–Schmidt, twice (round-off)
            w -= h @ V[: j + 1]
            h2 = V[: j + 1] @ w
            w -= h2 @ V[: j + 1]
            col = np.append(h + h2, np.linalg.norm(w))
            for i in range(j):  # the earlier Givens rotations
                col[i], col[i + 1] = (
                    cs[i] * col[i] + sn[i] * col[i + 1],
                    (-sn[i] * col[i] + cs[i] * col[i + 1]),
                )
            its, k = its + 1, j + 1
            d = float(np.hypot(col[j], col[j + 1]))
            if not d > 0 or not np.isfinite(d):
                k = j  # breakdown on a singular operator: keep what came before
                break
            cs[j], sn[j] = col[j] / d, col[j + 1] / d
            H[: j + 1, j] = col[: j + 1]
            H[j, j] = d
            g[j], g[j + 1] = cs[j] * g[j], -sn[j] * g[j]
            if abs(g[j + 1]) <= target or col[j + 1] == 0:
                break
            V[j + 1] = w / col[j + 1]
        if k == 0:
            break
        y = np.linalg.solve(np.triu(H[:k, :k]), g[:k])
        x_new = x + y @ Z[:k]
        r_new = b - A @ x_new
        beta_new = float(np.linalg.norm(r_new))
        if not beta_new < beta:
            # A cycle that did not lower the true residual (a near-breakdown on a
            # singular or indefinite operator: the triangular solve amplifies
            # round-off): keep the better iterate, and stop.
            break
        x, r, beta = x_new, r_new, beta_new
    res = beta if np.all(np.isfinite(x)) else np.inf
    if residual_out is not None:
        residual_out[:] = r
    return x, its, res


class GMRESWorkspace:
    """The Krylov vectors V (m + 1, n) and Z (m, n) of :func:`right_gmres`, kept.

    Every entry :func:`right_gmres` reads it writes first, so the arrays are
    handed over as they are; they grow to the largest (m, n) asked for.
    """

    def __init__(self) -> None:
        self._V = np.empty((0, 0))
        self._Z = np.empty((0, 0))

    def take(self, m: int, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Views (m + 1, n) and (m, n) of the kept arrays."""
        if self._V.shape[0] < m + 1 or self._V.shape[1] != n:
            self._V, self._Z = np.empty((m + 1, n)), np.empty((m, n))
        return self._V[: m + 1], self._Z[:m]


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
    Initial guesses are the least-squares fit of the right-hand side by K_t V
    over the elastic solver's :class:`SolutionSpace` V (:meth:`_guess`).
    Around the V-cycle, the blocks where the tangent differs from the
    hierarchy's matrix are solved exactly (:class:`LocalPatch`).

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
    #: Newton asks this solver for the accuracy that would end the load step at
    #: every iteration, not for the Eisenstat–Walker term (``forcing_term(...,
    #: adaptive=False)``): its solves start from the minimum-residual fit over the
    #: recycled space, so the last decades cost few V-cycles, while a loose solve
    #: on an iteration where the joints keep their states costs a whole further
    #: Newton iteration (a law evaluation, a tangent). Seed cube at 35³: 20 → 16
    #: Newton iterations, 66 → 59 V-cycles (docs/nonlinear.md).
    tight_forcing = True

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
        self._patch: LocalPatch | None = None
        self._dK: sp.csr_matrix | None = None  # K_t − K_e on the blocks that differ
        self._work = GMRESWorkspace()  # the Krylov vectors, kept across solves
        self.info = {"rebuilds": 0, "iterations": 0, "patch_blocks": 0}

    def factorize(self, A: sp.spmatrix, near_nullspace: np.ndarray | None = None) -> None:
        """Take the tangent A; the hierarchy is kept (or rebuilt when flagged)."""
        self._K = A
        if self._rebuild:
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
        src = self._own if self._own is not None else self.elastic
        ref = getattr(src, "_A", None)
        differ = differing_blocks(A, ref)
        self._patch = None if differ is None else LocalPatch.of_blocks(A, differ)
        self.info["patch_blocks"] = 0 if self._patch is None else len(self._patch.P) // 6
        # K_t − K_e, for the products K_t V of the recycled space (whose K V are kept).
        space = getattr(self.elastic, "space", None)
        self._dK = None
        if space is not None:  # (after a rebuild the space's K is still K_e, not ref)
            base = space.K
            d = differ if base is ref else differing_blocks(A, base)
            self._dK = None if d is None else _difference(A, base, d)

    def _preconditioner(self) -> spla.LinearOperator:
        src = self._own if self._own is not None else self.elastic
        V = src.preconditioner(self._K.shape[0] if self._K is not None else 0)
        return V if self._patch is None else self._patch.wrap(V)

    def solve(self, b: np.ndarray) -> np.ndarray:
        """``K_t⁻¹ b`` to the default tolerance."""
        return self.solve_to(b, self.tol)

    def solve_to(self, b: np.ndarray, rtol: float) -> np.ndarray:
        """GMRES to ``‖b − K_t x‖ ≤ rtol ‖b‖`` from the recycled space's best guess."""
        K = self._K
        if K is None:
            raise SolverError("factorize() must be called before solve()")
        normb = float(np.linalg.norm(b))
        if normb == 0.0:
            self.info.update(iterations=0, residual=0.0)
            return np.zeros_like(b)
        space = getattr(self.elastic, "space", None)
        x0, res0 = self._guess(space, b)
        r0 = normb if res0 is None else float(np.linalg.norm(res0))
        r_end = np.empty_like(b)
        with np.errstate(all="ignore"):
            x, its, res = right_gmres(K, b, self._preconditioner(), x0, rtol, self.restart,
                                      self.maxiter, r0=res0, residual_out=r_end,
                                      workspace=self._work)  # fmt: skip
        res /= normb
        self.info.update(iterations=its, residual=res, rtol=rtol)
        if not res <= rtol:
            raise ConvergenceError(
                f"GMRES on the tangent did not reach {rtol:.1e} in {its} iterations "
                f"(relative residual {res:.2e})"
            )
        self._watch(its, r0 / normb, res)
        if space is not None:
            # K_e x for the space without a product: K_t x = b − r, less (K_t − K_e) x.
            Kx = None if self._dK is None else (b - r_end) - self._dK @ x
            space.add(x, Kx)
        return np.asarray(x)

    def _guess(
        self, space: SolutionSpace | None, b: np.ndarray
    ) -> tuple[np.ndarray | None, np.ndarray | None]:
        """(x₀, b − K_t x₀): the least-squares fit of b by K_t V over the recycled space V.

        The space's Galerkin guess is the best in the energy norm of K_e; the
        tangent's own minimum-residual guess ``x₀ = V y``, ``y = argmin ‖b −
        K_t V y‖``, is better where joints slide: the residual of a load
        step's predicted start lies almost in the span of K_t times the
        previous steps' corrections (on the seed cube at 25³ the fit leaves
        10⁻⁷–10⁻⁸ of it where the Galerkin guess leaves 10⁻¹–10⁰). The
        products K_t V cost nothing: K_e V is kept with the space and K_t −
        K_e lives on the few blocks of the sliding contacts. (None, None)
        while the space is empty, or where the fit does not lower the residual.
        """
        if space is None or not space.V or self._K is None:
            return None, None
        V = np.column_stack(space.V)
        if self._dK is not None:
            KV = np.column_stack(space.KV) + self._dK @ V
        else:  # a tangent on another pattern: the products in full
            KV = np.asarray(self._K @ V)
        with np.errstate(all="ignore"):
            y, *_ = np.linalg.lstsq(KV, b, rcond=1e-10)
            r = b - KV @ y
        if not (np.all(np.isfinite(y)) and np.linalg.norm(r) < np.linalg.norm(b)):
            return None, None
        return V @ y, r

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


__all__ = [
    "ETA_MAX",
    "AMGTangent",
    "GMRESWorkspace",
    "LocalPatch",
    "SolutionSpace",
    "forcing_term",
    "mark_changed",
    "right_gmres",
]
