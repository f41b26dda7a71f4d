"""Lean smoothed-aggregation set-up on 6 × 6 BSR blocks, and its reference.

:class:`~ffdem.solvers.amg.AMGSolver` builds its hierarchy here by default
(``setup="fast"``); pyamg's ``smoothed_aggregation_solver`` with the same
options is the reference path (``setup="pyamg"``). Both compute the same
operators (docs/theory.md §10, "Hierarchy set-up"):

- **aggregates** from the contact-stiffness graph ``w_ab = |tr K_ab[:3, :3]|``
  (:func:`contact_weights`, :func:`stiffness_aggregates`);
- the **tentative prolongator** ``T`` and coarse modes ``B_c`` with
  ``T B_c = B``, one QR per aggregate (pyamg's C++ ``fit_candidates``, or
  its numba twin :func:`tentative_prolongator`, which gives the same bits);
- the **smoothed prolongator** ``P = T − (ω/ρ) D⁻¹ S T``, ``S = A`` or ``A``
  filtered to the strong graph, in which case the update is projected so that
  it leaves ``B_c`` alone (pyamg's ``satisfy_constraints``); ``ρ`` is pyamg's
  Arnoldi estimate of the spectral radius of ``D⁻¹ S``;
- the **Galerkin operator** ``A_c = Pᵀ (A P)``.

The fast path never leaves BSR: the products are block Gustavson loops in
numba (:mod:`ffdem.solvers._amg_kernels`) or, without numba, scipy's
``bsr_matmat``; ``D⁻¹ S`` is never stored (``ρ`` is estimated through a
linear operator, the scaling is applied to ``S T`` in place), and each
product's temporary is released as soon as it is used. With numba, the
Galerkin product is one symmetric fused pass that stores neither ``A P``
nor R (:func:`galerkin`), and the V-cycle applies ``Pᵀ`` from P's blocks
(:class:`Restriction`) instead of a stored transpose. Each fast kernel has
its twin here (``use_numba=False``) and is tested against it and against
the pyamg path (tests/solvers/test_amg_setup.py).
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import LinearOperator

from ..assembly.lean import resolve_backend

BSR = sp.bsr_matrix


@functools.cache
def _kernels() -> Any:
    from . import _amg_kernels

    return _amg_kernels


def use_numba_default(use_numba: bool | None) -> bool:
    """``use_numba`` or, when None, whether numba is importable and ``FFDEM_NO_NUMBA`` unset.

    ``True`` without numba raises ImportError (as the assembly does).
    """
    return resolve_backend(use_numba)


def as_bsr6(A: sp.spmatrix) -> sp.bsr_matrix:
    """A as BSR with 6 × 6 blocks, sorted (no copy when it already is)."""
    if not (sp.issparse(A) and A.format == "bsr" and A.blocksize == (6, 6)):
        A = sp.bsr_matrix(A, blocksize=(6, 6))
    if not A.has_sorted_indices:
        A.sort_indices()
    return A


# ----------------------------------------------------------------- aggregation
def contact_weights(A: sp.spmatrix, use_numba: bool | None = False) -> sp.csr_matrix:
    """Block graph weighted by contact stiffness: ``w_ab = |tr K_ab[:3, :3]|``.

    The translational trace of an off-diagonal 6 × 6 block is the stiffness
    (N/m) of the springs joining two blocks, ``Σ (k_n + 2 k_s) w A`` over
    their face, whatever the units of the rotations; the diagonal is left out.

    Parameters
    ----------
    A : (6 nb, 6 nb) sparse
        The block lattice operator.
    use_numba : bool or None
        The numba kernel (None: when available) or the numpy reference.

    Returns
    -------
    (nb, nb) csr_matrix with sorted indices and no stored zeros.
    """
    A = as_bsr6(A)
    nb = A.shape[0] // 6
    if use_numba_default(use_numba):
        wp, wj, wx = _kernels().contact_weights(A.indptr, A.indices, A.data)
        return sp.csr_matrix((wx, wj, wp), shape=(nb, nb))
    return trace_weights(A)


def trace_weights(A: sp.bsr_matrix) -> sp.csr_matrix:
    """Block graph (nb, nb) weighted by ``|tr A_ab[:3, :3]|``, diagonal left out.

    The numpy reference of :func:`contact_weights`, for any square block size
    whose first three DOFs are the translations (6 for rigid blocks, 12 for
    deformable ones: :mod:`ffdem.solvers.amg_deformable`).
    """
    nb = A.indptr.size - 1
    w = np.abs(np.einsum("kii->k", A.data[:, :3, :3]))
    rows = np.repeat(np.arange(nb), np.diff(A.indptr))
    off = rows != A.indices
    W = sp.csr_matrix((w[off], (rows[off], A.indices[off])), shape=(nb, nb))
    W.eliminate_zeros()
    return W


def _strong(W: sp.csr_matrix, theta: float, use_numba: bool) -> sp.csr_matrix:
    """Strong graph ``w_ab ≥ θ √(w_a w_b)`` plus the identity (w_a: row sums)."""
    if use_numba:
        cp, cj, cx = _kernels().strong_graph(W.indptr, W.indices, W.data, theta)
        return sp.csr_matrix((cx, cj, cp), shape=W.shape)
    coo = W.tocoo()
    total = np.asarray(W.sum(axis=1)).ravel()
    strong = coo.data >= theta * np.sqrt(total[coo.row] * total[coo.col])
    C = sp.csr_matrix(
        (coo.data[strong], (coo.row[strong], coo.col[strong])), shape=W.shape
    ) + sp.identity(W.shape[0], format="csr")
    return C.tocsr()


def _coarse(W: sp.csr_matrix, agg: sp.csr_matrix, use_numba: bool) -> sp.csr_matrix:
    """``Aggᵀ W Agg`` without its diagonal: weights summed between aggregates."""
    n_agg = agg.shape[1]
    if use_numba:
        node_agg = np.full(W.shape[0], -1, dtype=np.int64)
        rows = np.repeat(np.arange(W.shape[0]), np.diff(agg.indptr))
        node_agg[rows] = agg.indices
        cp, cj, cx = _kernels().coarse_graph(W.indptr, W.indices, W.data, node_agg, n_agg)
        return sp.csr_matrix((cx, cj, cp), shape=(n_agg, n_agg))
    Wc = (agg.T @ W @ agg).tocsr()
    Wc.setdiag(0.0)
    Wc.eliminate_zeros()
    return Wc


def stiffness_aggregates(
    W: sp.csr_matrix,
    theta: float,
    max_coarse: int,
    max_levels: int,
    use_numba: bool | None = False,
) -> tuple[list[sp.csr_matrix], list[sp.csr_matrix]]:
    """Aggregation operators of every level from the contact-stiffness graph.

    A connection is strong when ``w_ab ≥ θ √(w_a w_b)``, where ``w_a`` is the
    total stiffness of a node's connections; the strong graph is aggregated
    by pyamg's standard aggregation (C++), and the next level's graph sums the
    weights between aggregates (``Aggᵀ W Agg``), so every level compares
    spring stiffnesses, never 6 × 6 blocks of mixed translation and rotation
    units (whose Frobenius norms made ``'symmetric'`` strength drop good
    connections on coarse levels; docs/performance.md, "AMG tuning").

    Parameters
    ----------
    W : (nb, nb) csr_matrix
        :func:`contact_weights` of the fine operator.
    theta : float
        Strength threshold θ.
    max_coarse, max_levels : int
        Stop when a level has at most ``max_coarse`` nodes or at
        ``max_levels`` levels.
    use_numba : bool or None
        numba kernels for the strong and coarse graphs (None: when
        available) or the scipy reference.

    Returns
    -------
    aggs : list of (n_l, n_{l+1}) csr_matrix
        Aggregation operators, finest first.
    strong : list of (n_l, n_l) csr_matrix
        The strong graph (with unit diagonal) that each level aggregated.
    """
    from pyamg.aggregation.aggregate import standard_aggregation

    fast = use_numba_default(use_numba)
    aggs: list[sp.csr_matrix] = []
    strong_graphs: list[sp.csr_matrix] = []
    while W.shape[0] > max_coarse and len(aggs) < max_levels - 1:
        C = _strong(W, theta, fast)
        agg, _ = standard_aggregation(C)
        if agg.shape[1] == 0 or agg.shape[1] >= W.shape[0]:
            break  # nothing to coarsen: stop here
        agg = sp.csr_matrix(agg, dtype=np.float64)
        aggs.append(agg)
        strong_graphs.append(C)
        W = _coarse(W, agg, fast)
    return aggs, strong_graphs


# ------------------------------------------------------------ block products
def tentative_prolongator(
    agg: sp.csr_matrix, B: np.ndarray, use_numba: bool, tol: float = 1e-10
) -> tuple[sp.bsr_matrix, np.ndarray]:
    """Tentative prolongator T and coarse modes ``B_c``, with ``T B_c = B`` per aggregate.

    Parameters
    ----------
    agg : (n_fine, n_coarse) csr_matrix
        Aggregation, one entry per aggregated node.
    B : (n_fine·K1, K2) array
        Near-nullspace of the level.
    use_numba : bool
        The numba kernel (float64 B) or pyamg's ``fit_candidates`` (the
        reference, any dtype).
    tol : float
        pyamg's drop tolerance for locally dependent modes.

    Returns
    -------
    T : (n_fine·K1, n_coarse·K2) bsr_matrix, K1 × K2 blocks, one per aggregated row
    B_c : (n_coarse·K2, K2) array

    The kernel (:func:`ffdem.solvers._amg_kernels.fit_candidates`) runs the
    same Gram–Schmidt in the same order of sums as pyamg's C++ loop and gives
    its bits, but writes T's blocks straight in row order: pyamg's wrapper
    fills them per aggregate, then makes two more copies of them (a block
    transpose and a BSR transpose), 0.3 GB each at 10⁶ blocks.
    """
    B = np.asarray(B)
    n_fine, n_coarse = agg.shape
    if not use_numba or B.dtype != np.float64 or B.ndim != 2 or B.shape[0] % n_fine:
        from pyamg.aggregation.tentative import fit_candidates

        return fit_candidates(agg, B, tol)
    k1, k2 = B.shape[0] // n_fine, B.shape[1]
    agg = agg if agg.format == "csr" else agg.tocsr()
    tx = np.empty((agg.nnz, k1, k2))
    Bc = np.empty((n_coarse * k2, k2))
    _kernels().fit_candidates(agg.indptr, agg.indices, np.ascontiguousarray(B), tol, tx, Bc)
    T = sp.bsr_matrix(
        (tx, agg.indices.copy(), agg.indptr.copy()), shape=(n_fine * k1, n_coarse * k2)
    )
    return T, Bc


def bsr_matmat(A: sp.bsr_matrix, B: sp.bsr_matrix, use_numba: bool) -> sp.bsr_matrix:
    """``A B`` on BSR blocks, sorted; numba Gustavson loops or scipy's ``bsr_matmat``."""
    if not use_numba:
        C = A @ B
        C = C if C.format == "bsr" else sp.bsr_matrix(C, blocksize=(A.blocksize[0], B.blocksize[1]))
        C.sort_indices()
        return C
    k = _kernels()
    n_cols = B.shape[1] // B.blocksize[1]
    cp, cj = k.bsr_spgemm_pattern(A.indptr, A.indices, B.indptr, B.indices, n_cols)
    cx = np.zeros((cj.shape[0], A.blocksize[0], B.blocksize[1]), dtype=A.dtype)
    k.bsr_spgemm_values(
        A.indptr, A.indices, A.data, B.indptr, B.indices, B.data, cp, cj, n_cols, cx
    )
    idx = np.int32 if cj.shape[0] < 2**31 - 1 and n_cols < 2**31 - 1 else np.int64
    return sp.bsr_matrix(
        (cx, cj.astype(idx), cp.astype(idx)), shape=(A.shape[0], B.shape[1]), copy=False
    )


def block_diagonal_inverse(S: sp.bsr_matrix, weighting: str) -> np.ndarray:
    """``D⁻¹`` per block row, (nb, 6, 6): the point diagonal or the 6 × 6 blocks inverted.

    Zero diagonal entries (or singular blocks) give zero rows, as pyamg's
    ``get_diagonal(inv=True)`` does, so decoupled rows stay untouched.
    """
    nb = S.shape[0] // 6
    rows = np.repeat(np.arange(nb), np.diff(S.indptr))
    at = np.flatnonzero(rows == S.indices)
    blocks = np.zeros((nb, 6, 6), dtype=S.dtype)
    blocks[rows[at]] = S.data[at]
    if weighting == "block":
        return np.linalg.pinv(blocks)
    d = np.einsum("kii->ki", blocks)
    dinv = np.zeros_like(d)
    nz = d != 0
    dinv[nz] = 1.0 / d[nz]
    out = np.zeros_like(blocks)
    np.einsum("kii->ki", out)[...] = dinv
    return out


def _diagonal(dinv: np.ndarray) -> np.ndarray:
    """The (nb, 6) diagonal of ``D⁻¹``, given as (nb, 6, 6) blocks or as that diagonal."""
    return dinv if dinv.ndim == 2 else np.einsum("kii->ki", dinv)


def seed_spectral_estimate(seed: int) -> None:
    """Seed the start vector of the ρ estimate on both paths (reproducible hierarchies).

    pyamg draws it from numpy's legacy global generator, so that is what is
    seeded; :func:`spectral_radius` draws from the same one.
    """
    np.random.seed(seed)  # noqa: NPY002 - pyamg reads the legacy global state


def spectral_radius_arnoldi(S: sp.bsr_matrix, dinv: np.ndarray, diagonal: bool) -> float:
    """pyamg's Arnoldi estimate of ``ρ(D⁻¹ S)``, without storing ``D⁻¹ S`` (the reference).

    ``diagonal``: ``dinv`` holds only its diagonal (point Jacobi), applied as a
    vector. The initial vector is drawn from numpy's global generator as in
    pyamg's own call, so a seeded reference run draws the same one.
    """
    from pyamg.util.linalg import approximate_spectral_radius

    nb = dinv.shape[0]
    d = _diagonal(dinv).reshape(-1).copy()

    def matvec(x: np.ndarray) -> np.ndarray:
        y = S @ x.reshape(-1)
        if diagonal:
            return (d * y).reshape(x.shape)
        return np.einsum("kij,kj->ki", dinv, y.reshape(nb, 6)).reshape(x.shape)

    op = LinearOperator(S.shape, matvec=matvec, dtype=S.dtype)
    return float(approximate_spectral_radius(op))


#: Lanczos steps and relative tolerance of the ρ estimate (pyamg's Arnoldi uses
#: 15 steps per restart and the same 1 % on its error estimate).
LANCZOS_STEPS = 15
LANCZOS_TOL = 0.01


def _inverse_sqrt(dinv: np.ndarray, diagonal: bool) -> np.ndarray:
    """``D^{-1/2}`` from ``D⁻¹`` (nb, 6, 6): per entry, or per block by eigh (pinv-sqrt)."""
    if diagonal:
        return np.sqrt(np.maximum(_diagonal(dinv).reshape(-1), 0.0))
    w, V = np.linalg.eigh(0.5 * (dinv + dinv.transpose(0, 2, 1)))
    return np.einsum("kij,kj,klj->kil", V, np.sqrt(np.maximum(w, 0.0)), V)


def _product(S: sp.bsr_matrix, use_numba: bool) -> Any:
    """``x ↦ S x``: scipy's, or the numba kernel with scipy's bits into one reused vector."""
    if not (use_numba and S.blocksize == (6, 6) and S.dtype == np.float64):
        return lambda x: S @ x
    from ._vcycle_kernels import matvec

    y = np.empty(S.shape[0])

    def apply(x: np.ndarray) -> np.ndarray:
        matvec(S.indptr, S.indices, S.data, x, y)
        return y

    return apply


def spectral_radius_lanczos(
    S: sp.bsr_matrix,
    dinv: np.ndarray,
    diagonal: bool,
    steps: int = LANCZOS_STEPS,
    tol: float = LANCZOS_TOL,
    use_numba: bool = False,
) -> float:
    """``ρ(D⁻¹ S)`` by symmetric Lanczos on ``G S G``, ``G = D^{-1/2}`` (docs/theory.md §10).

    S and D are symmetric positive (semi)definite, so ``D⁻¹ S`` is similar to
    the symmetric ``G S G`` and its eigenvalues are real and non-negative.
    Lanczos keeps three vectors (pyamg's Arnoldi keeps the whole basis, does
    a full orthogonalisation and restarts, about twice the products); the
    largest Ritz value θ is a lower bound of ρ that converges from below. It
    stops when the residual bound ``β_k |s_k|`` of θ's Ritz pair is below
    ``tol θ``, or after ``steps`` products. The start vector is fixed (numpy
    generator seeded with 0), so hierarchies are reproducible without
    touching the global generator. ``use_numba``: the products ``S x`` by
    the V-cycle's numba kernel into one reused vector (float64 6 × 6 BSR;
    scipy's bits, so the same ρ).
    """
    from scipy.linalg import eigh_tridiagonal

    n = S.shape[0]
    nb = n // 6
    G = _inverse_sqrt(dinv, diagonal)

    def apply_g(x: np.ndarray) -> np.ndarray:
        if diagonal:
            return G * x
        return np.einsum("kij,kj->ki", G, x.reshape(nb, 6)).reshape(-1)

    product = _product(S, use_numba)
    v = np.random.default_rng(0).random(n)
    v /= np.linalg.norm(v)
    v_prev = np.zeros(n)
    alphas: list[float] = []
    betas: list[float] = []
    beta = 0.0
    theta = 0.0
    for _ in range(min(steps, n)):
        w = apply_g(product(apply_g(v)))
        alpha = float(v @ w)
        w -= alpha * v
        if beta:
            w -= beta * v_prev
        alphas.append(alpha)
        beta = float(np.linalg.norm(w))
        ev, vec = eigh_tridiagonal(np.array(alphas), np.array(betas))
        theta = float(ev[-1])
        if beta <= 1e-14 * max(abs(theta), 1e-300) or beta * abs(vec[-1, -1]) <= tol * theta:
            break  # invariant subspace, or the Ritz value is converged
        betas.append(beta)
        v_prev, v = v, w / beta
    return abs(theta)


#: ρ estimators of :func:`smoothed_prolongator`: ffdem's Lanczos (default) or
#: pyamg's Arnoldi (the reference; with the same seed, the fast path then
#: builds pyamg's operators to round-off).
RHO_ESTIMATES = ("lanczos", "arnoldi")


def spectral_radius(
    S: sp.bsr_matrix,
    dinv: np.ndarray,
    diagonal: bool,
    method: str = "lanczos",
    use_numba: bool = False,
) -> float:
    """``ρ(D⁻¹ S)``: :func:`spectral_radius_lanczos` or :func:`spectral_radius_arnoldi`."""
    if method == "arnoldi":
        return spectral_radius_arnoldi(S, dinv, diagonal)
    return spectral_radius_lanczos(S, dinv, diagonal, use_numba=use_numba)


def smoothed_prolongator(
    A: sp.bsr_matrix,
    T: sp.bsr_matrix,
    C: sp.csr_matrix,
    Bc: np.ndarray,
    omega: float,
    filter_entries: bool,
    weighting: str,
    use_numba: bool,
    rho_estimate: str = "lanczos",
) -> sp.bsr_matrix:
    """Jacobi-smoothed prolongator ``P = T − (ω/ρ) D⁻¹ S T`` on BSR blocks.

    Parameters
    ----------
    A : (n, n) bsr_matrix, 6 × 6 blocks, sorted
    T : (n, m) bsr_matrix, 6 × k blocks
        Tentative prolongator.
    C : (nb, nb) csr_matrix
        Strong graph (with diagonal); with ``filter_entries`` ``S`` keeps only
        A's blocks on it and the update ``U`` is projected so that ``U B_c = 0``.
    Bc : (m, k) array
        Coarse near-nullspace.
    omega : float
        Jacobi weight ω.
    weighting : {'diagonal', 'block'}
        ``D``: the point diagonal (pyamg's default) or the 6 × 6 diagonal blocks.
    use_numba : bool
        Block loops in numba or scipy's BSR kernels.
    rho_estimate : {'lanczos', 'arnoldi'}
        :func:`spectral_radius` method for ``ρ(D⁻¹ S)``.
    """
    S = A
    if filter_entries:
        C = C.copy()
        C.sort_indices()
        if use_numba:
            fp, fj, fx = _kernels().filter_blocks(A.indptr, A.indices, A.data, C.indptr, C.indices)
            S = sp.bsr_matrix((fx, fj, fp), shape=A.shape)
        else:
            ones = sp.bsr_matrix((np.ones((C.nnz, 6, 6)), C.indices, C.indptr), shape=A.shape)
            S = sp.bsr_matrix(A.multiply(ones), blocksize=(6, 6))
            S.sort_indices()
    if use_numba and weighting != "block":  # D⁻¹ as its (nb, 6) diagonal only
        dinv = _kernels().diagonal_inverse(S.indptr, S.indices, S.data)
    else:
        dinv = block_diagonal_inverse(S, weighting)
    scale = omega / spectral_radius(S, dinv, weighting != "block", rho_estimate, use_numba)
    U = bsr_matmat(S, T, use_numba)
    del S
    if use_numba and dinv.ndim == 2:
        _kernels().scale_block_rows_diagonal(U.indptr, U.data, dinv, scale)
    elif use_numba:
        _kernels().scale_block_rows(U.indptr, U.data, dinv, scale)
    else:
        U.data[...] = scale * np.einsum(
            "kij,kjl->kil", dinv[np.repeat(np.arange(dinv.shape[0]), np.diff(U.indptr))], U.data
        )
    if filter_entries:
        from pyamg.aggregation.smooth import satisfy_constraints
        from pyamg.util.utils import compute_BtBinv

        satisfy_constraints(U, Bc, compute_BtBinv(Bc, U))
    if use_numba:
        if not T.has_sorted_indices:  # a copy: the caller's T is left as it was
            T = T.copy()
            T.sort_indices()
        _kernels().subtract_from(T.indptr, T.indices, T.data, U.indptr, U.indices, U.data)
        return U
    P = T - U
    return P if P.format == "bsr" else sp.bsr_matrix(P, blocksize=T.blocksize)


# ----------------------------------------------------------------- hierarchy
def galerkin_pattern(A: sp.bsr_matrix, P: sp.bsr_matrix) -> tuple[np.ndarray, np.ndarray]:
    """Block pattern ``(indptr, indices)`` of ``Pᵀ A P``, sorted, as ``Pᵀ · pattern(A P)``.

    The pattern of ``A P`` (indices only, no values) is formed once and the
    transposed pattern of P multiplies it: ``nnz(A) |P_i| + nnz(P) |(A P)_i|``
    index visits, where a coarse-row walk through R, A and P costs
    ``nnz(P) |A_i| |P_i|``, 10–20 times more on the dense coarse levels.
    """
    k = _kernels()
    nc = P.shape[1] // P.blocksize[1]
    qp, qj = k.bsr_spgemm_pattern(A.indptr, A.indices, P.indptr, P.indices, nc)
    tp, ti = k.transpose_pattern(P.indptr, P.indices, nc)
    cp, cj = k.bsr_spgemm_pattern(tp, ti, qp, qj, nc)
    return cp, cj


def galerkin(
    A: sp.bsr_matrix, P: sp.bsr_matrix, R: sp.bsr_matrix | None, use_numba: bool
) -> sp.bsr_matrix:
    """``A_c = Pᵀ A P`` on BSR blocks, in A's precision (A symmetric).

    numba (6 × 6 blocks of P): the symmetric fused triple product
    (:func:`ffdem.solvers._amg_kernels.galerkin_values_sym`), which never
    stores ``A P`` (the largest temporary of the set-up) nor R, and sums only
    the blocks on and above the diagonal, the others being their mirrors'
    transposes; scipy (the reference): ``R (A P)`` with ``R = Pᵀ`` (formed
    here when not given), the ``A P`` temporary dropped on return.
    """
    if not use_numba or P.blocksize != (6, 6):
        if R is None:
            R = _transpose(P)
        return bsr_matmat(R, bsr_matmat(A, P, use_numba), use_numba)
    k = _kernels()
    nc = P.shape[1] // 6
    cp, cj = galerkin_pattern(A, P)
    cx = np.zeros((cj.shape[0], 6, 6), dtype=A.dtype)  # numpy's: narrow_in_place may shrink it
    k.galerkin_values_sym(A.indptr, A.indices, A.data, P.indptr, P.indices, P.data, cp, cj, nc, cx)
    idx = np.int32 if cj.shape[0] < 2**31 - 1 else np.int64
    return sp.bsr_matrix(
        (cx, cj.astype(idx, copy=False), cp.astype(idx)), shape=(nc * 6, nc * 6), copy=False
    )


def _transpose(P: sp.bsr_matrix) -> sp.bsr_matrix:
    R = P.T.tobsr()
    R.sort_indices()
    return R


class Restriction:
    """``R = Pᵀ`` applied from P's own blocks: the V-cycle's restriction without a stored R.

    pyamg's cycle needs only ``R @ residual``; this object gives it
    ``y_c = Σ_i P_icᵀ r_i`` by one numba pass over P
    (:func:`ffdem.solvers._amg_kernels.bsr_rmatvec`), so the hierarchy holds
    no transposed copy of P (a quarter of its bytes). The residual is first
    cast to P's precision: with a float32 hierarchy this is the float64 →
    float32 step of the cycle, and ``x += P e`` upcasts the correction back.

    Parameters
    ----------
    P : (n, m) bsr_matrix
        The level's prolongator, sorted.
    """

    def __init__(self, P: sp.bsr_matrix) -> None:
        self.P = P
        self.shape = (P.shape[1], P.shape[0])
        self.dtype = P.dtype
        self.blocksize = (P.blocksize[1], P.blocksize[0])

    def __matmul__(self, v: np.ndarray) -> np.ndarray:
        v = np.asarray(v, dtype=self.dtype)
        if v.ndim == 2:
            return np.column_stack([self @ v[:, j] for j in range(v.shape[1])])
        P = self.P
        nc = P.shape[1] // P.blocksize[1]
        return np.asarray(
            _kernels().bsr_rmatvec(P.indptr, P.indices, P.data, np.ascontiguousarray(v), nc)
        )

    def tobsr(self) -> sp.bsr_matrix:
        """The stored transpose (for tests and for callers that want a matrix)."""
        return _transpose(self.P)


class DisposableModes:
    """Near-nullspace candidates that the hierarchy may drop once the fine level is built.

    ``AMGSolver.factorize(A, near_nullspace=DisposableModes(B))`` takes the
    array out of this holder (the caller keeps no reference of its own) and
    :func:`build_hierarchy` lets it go after the fine level's tentative
    prolongator, instead of keeping it as ``levels[0].B``. ``ffdem.solve``
    hands over the rigid-body modes of an elastic solve this way: at 10⁶
    blocks they are 0.28 GiB (6 float64 per DOF) that would otherwise stay
    through the coarse levels' set-up, where the peak is, and the CG. A
    Newton solve passes the plain array: its tangent hierarchy is rebuilt
    from ``levels[0].B``.
    """

    def __init__(self, B: np.ndarray) -> None:
        self._B: np.ndarray | None = B
        self.shape = B.shape

    def take(self) -> np.ndarray:
        """The array, once (the holder keeps no reference)."""
        if self._B is None:
            raise ValueError("DisposableModes.take(): the modes were already taken")
        B, self._B = self._B, None
        return B


def round_to_float32(values: np.ndarray, chunk: int = 1 << 20) -> None:
    """Round float64 ``values`` to the nearest float32, in place, a chunk at a time."""
    if not values.flags.c_contiguous:  # reshape would copy: round the whole array
        values[...] = values.astype(np.float32)
        return
    flat = values.reshape(-1)
    for lo in range(0, flat.shape[0], chunk):
        flat[lo : lo + chunk] = flat[lo : lo + chunk].astype(np.float32)


def narrow_in_place(M: sp.bsr_matrix) -> sp.bsr_matrix:
    """M in float32, in the memory of its float64 values: never both copies at once.

    Float32 value k is written at byte 4k of the buffer while float64 value k
    is read from byte 8k; in chunks no longer than the offset already done,
    no write reaches a value not yet read. The buffer is then shrunk to its
    first half (``ndarray.resize``: a ``realloc``, which returns the tail of
    a large allocation to the system). Values equal ``M.astype(np.float32)``
    bit for bit. M itself is converted and returned (its old values are gone);
    a matrix whose values numpy does not own is copied by ``astype`` instead.
    """
    data = M.data
    owner = data if data.flags.owndata else data.base  # scipy may hold a reshaped view
    if (
        data.dtype != np.float64
        or not isinstance(owner, np.ndarray)
        or not owner.flags.owndata
        or not (owner.flags.c_contiguous and data.flags.c_contiguous)
        or owner.nbytes != data.nbytes
    ):
        out = M.astype(np.float32)
        out.symmetry = getattr(M, "symmetry", None)
        return out
    shape, flat = data.shape, owner.reshape(-1)
    n = flat.shape[0]
    half = flat.view(np.float32)  # 2n float32 slots over the same bytes
    head = min(n, 1 << 16)
    half[:head] = flat[:head].copy()  # the first chunk overlaps its own source
    done = head
    while done < n:
        step = min(done, n - done)  # target [4·done, 4·(done+step)) lies below 8·done
        np.copyto(half[done : done + step], flat[done : done + step], casting="same_kind")
        done += step
    del flat, half, data  # views of the old buffer: realloc may move it
    owner.resize(((n + 1) // 2,), refcheck=False)  # realloc: keep the float32 half only
    # M itself takes the float32 values, so that no view of the old buffer survives.
    M.data = owner.view(np.float32)[:n].reshape(shape)
    return M


def build_hierarchy(
    A: sp.bsr_matrix,
    B: np.ndarray | DisposableModes,
    aggs: list[sp.csr_matrix],
    strong: list[sp.csr_matrix],
    options: dict[str, Any],
    filter_entries: bool,
    use_numba: bool | None = None,
    dtype: Any = np.float64,
    rho_estimate: str = "lanczos",
) -> Any:
    """A pyamg ``MultilevelSolver`` from predefined aggregates, built on BSR blocks.

    Parameters
    ----------
    A : (n, n) bsr_matrix, 6 × 6 blocks
        Fine operator (kept as level 0, in its own precision).
    B : (n, k) array or DisposableModes
        Near-nullspace (rigid-body modes); kept as ``levels[0].B``, unless
        handed over as :class:`DisposableModes` (then dropped once the fine
        level's tentative prolongator is formed).
    aggs, strong : lists of csr_matrix
        :func:`stiffness_aggregates` output (may be empty: one level).
    options : dict
        ``smooth`` (``('jacobi', {'omega', 'weighting'})``), ``presmoother``,
        ``postsmoother``, ``coarse_solver`` as for pyamg.
    filter_entries : bool
        Filter prolongation smoothing to the strong graph.
    use_numba : bool or None
        numba block loops (None: when available) or scipy's BSR kernels.
    dtype : numpy dtype
        Precision of the coarse operators and P (and R where it is stored);
        float32 halves their memory; the fine operator and the CG vectors
        stay float64, and every product runs in float64 before it is rounded.
    rho_estimate : {'lanczos', 'arnoldi'}
        Spectral-radius estimate of the prolongation smoother
        (:func:`spectral_radius`).
    """
    from pyamg.multilevel import MultilevelSolver
    from pyamg.relaxation.smoothing import change_smoothers

    fast = use_numba_default(use_numba)
    smooth = options["smooth"]
    name, kw = smooth if isinstance(smooth, tuple) else (smooth, {})
    if name != "jacobi":
        raise ValueError(f"the lean set-up smooths with 'jacobi' only, not {smooth!r}")
    omega = float(kw.get("omega", 4.0 / 3.0))
    weighting = str(kw.get("weighting", "diagonal"))
    A.symmetry = "hermitian"
    levels = [MultilevelSolver.Level()]
    keep_modes = not isinstance(B, DisposableModes)
    levels[0].A, levels[0].B = A, (B.take() if isinstance(B, DisposableModes) else B)
    del B
    if np.dtype(dtype) not in (np.float64, np.float32):
        raise ValueError(f"build_hierarchy: dtype must be float64 or float32, got {dtype!r}")
    narrow = np.dtype(dtype) == np.float32
    for agg, C in zip(aggs, strong, strict=True):
        Al = levels[-1].A  # float64 until the level below it is built
        T, Bc = tentative_prolongator(agg, levels[-1].B, fast)
        if not keep_modes and len(levels) == 1:
            levels[0].B = None  # the fine modes' last use (DisposableModes)
        P = smoothed_prolongator(Al, T, C, Bc, omega, filter_entries, weighting, fast, rho_estimate)
        del T
        if narrow:
            # P is stored rounded, so A_c = P̃ᵀ A P̃ is formed from that P̃: its
            # values are rounded to float32 in place first, and the product
            # runs in float64 (P̃ is exact there; a float32 P in the kernel made
            # the product slower, in a session timing: docs/performance.md),
            # then P is narrowed in its own buffer.
            round_to_float32(P.data)
        R = None if fast else _transpose(P)
        Ac = galerkin(Al, P, R, fast)  # in Al's precision: float64 from the fine level
        if narrow:
            P = narrow_in_place(P)
        if fast and P.blocksize[0] == 6:
            R = Restriction(P)  # Pᵀ from P's blocks: no stored transpose
        elif R is None or R.dtype != dtype:
            R = _transpose(P)
        levels[-1].P, levels[-1].R = P, R
        # The next level's products run on the float64 Ac; only what is stored
        # is rounded, and only once the level below is built. Products in
        # float32 from the rounded Ac took 16 CG iterations against 14 on the
        # 10⁶-contrast scene (its coarse entries cancel by several digits;
        # docs/performance.md).
        if narrow and len(levels) > 1:
            levels[-1].A = narrow_in_place(Al)
        del Al
        Ac.symmetry = "hermitian"
        levels.append(MultilevelSolver.Level())
        levels[-1].A, levels[-1].B = Ac, Bc
    if narrow and len(levels) > 1:
        levels[-1].A = narrow_in_place(levels[-1].A)
    if (
        len(levels) > 1
        and levels[0].R.dtype != A.dtype
        and not isinstance(levels[0].R, Restriction)
    ):
        levels[0].R = CastingRestriction(levels[0].R)
    ml = MultilevelSolver(levels, coarse_solver=options["coarse_solver"])
    change_smoothers(ml, options["presmoother"], options["postsmoother"])
    return ml


class CastingRestriction:
    """``R v`` with v first cast to R's precision: the float64 → float32 step of the V-cycle.

    pyamg's smoothers need a level's matrix and vectors in one dtype; with the
    fine residual cast once here, every coarser level runs in float32, and
    ``x += P e`` upcasts the correction back into the float64 iterate.
    """

    def __init__(self, R: sp.bsr_matrix) -> None:
        self.R = R
        self.shape = R.shape
        self.dtype = R.dtype

    def __matmul__(self, v: np.ndarray) -> np.ndarray:
        return np.asarray(self.R @ np.asarray(v, dtype=self.dtype))


def _nbytes(x: Any) -> int:
    if isinstance(x, CastingRestriction):
        x = x.R
    if isinstance(x, np.ndarray):
        return int(x.nbytes)
    if sp.issparse(x):
        return sum(
            int(getattr(x, a).nbytes) for a in ("data", "indices", "indptr") if hasattr(x, a)
        )
    return 0


def hierarchy_bytes(ml: Any) -> int:
    """Bytes the hierarchy holds beyond the fine operator: coarse A, P, R, B and smoother data.

    The fine matrix is the caller's and is not counted; block inverses that
    the smoothers cache on each level's matrix (``block_D_inv``) are.
    """
    total = 0
    for i, lvl in enumerate(ml.levels):
        for attr in ("P", "R", "B"):
            total += _nbytes(getattr(lvl, attr, None))
        A = lvl.A
        if i > 0:
            total += _nbytes(A)
        for attr in ("block_D_inv", "block_D", "D_inv", "diag"):
            total += _nbytes(getattr(A, attr, None))
    return total
