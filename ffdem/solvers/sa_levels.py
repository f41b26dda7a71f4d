"""One level of ffdem's distributed smoothed aggregation, and the aggregates of every level.

Each rank aggregates its own blocks (:func:`aggregations`); :func:`coarsen`
builds a level's smoothed prolongator and its Galerkin operator from the
rank's rows, exchanging the halo's rows of ``T`` and ``P`` once each
(:mod:`ffdem.solvers.sa_rows`). The rules and defaults are those of the
serial AMG (:mod:`ffdem.solvers.amg`, docs/theory.md §10); docs/petsc.md,
"ffdem's own distributed hierarchy", describes the whole set-up.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..geometry.faces import FloatArray, IntArray
from .amg import ANISOTROPIC
from .amg_setup import _kernels, bsr_matmat, stiffness_aggregates, tentative_prolongator
from .sa_rows import (
    LocalMatrix,
    Rows,
    _allsum,
    _stack,
    distribute,
    fetch_rows,
    fetch_values,
    local_galerkin,
)

#: Set-up parameters, as ffdem's serial AMG defaults (docs/theory.md §10):
#: strength threshold θ, Jacobi weight ω, and the coarsest size (block rows
#: over all ranks) below which the redundant LU takes over.
THETA = 0.05
OMEGA = 4.0 / 3.0
MAX_COARSE = 500
MAX_LEVELS = 10
#: The serial AMG's values on an anisotropic lattice (solvers/amg.py ``ANISOTROPIC``).
ANISOTROPIC_THETA = float(ANISOTROPIC["strength"][1]["theta"])
ANISOTROPIC_MAX_COARSE = int(ANISOTROPIC["max_coarse"])


# ------------------------------------------------------------------ one level
def _start_vector(lo: int, n: int) -> FloatArray:
    """A start vector in (0.5, 1.5) from the global DOF numbers: each rank draws its part alone."""
    g = np.arange(6 * lo, 6 * lo + n, dtype=np.int64)
    return 0.5 + ((g * 2654435761) % 4294967296) / 4294967296.0


def spectral_radius(mpi: Any, local: LocalMatrix, dinv: FloatArray, rows: Rows, lo: int,
                    steps: int = 15, tol: float = 0.01) -> float:  # fmt: skip
    """``ρ(D⁻¹ A)`` of the distributed operator by symmetric Lanczos on ``G A G``, ``G = D^{-1/2}``.

    :func:`ffdem.solvers.amg_setup.spectral_radius_lanczos` with global dot
    products and one halo exchange per product (collective). The start
    vector depends on the global DOF numbers only.
    """
    from scipy.linalg import eigh_tridiagonal

    A = local.A
    n = A.shape[0]
    g = np.sqrt(np.maximum(dinv.reshape(-1), 0.0))

    def apply(v: FloatArray) -> FloatArray:
        x = g * v
        halo = fetch_values(mpi, rows.offsets, lo, x.reshape(-1, 6), local.halo)
        return g * (A @ np.concatenate([x, halo.reshape(-1)]))

    def dot(a: FloatArray, b: FloatArray) -> float:
        return float(_allsum(mpi, float(a @ b)))

    v = _start_vector(lo, n)
    v /= np.sqrt(dot(v, v))
    v_prev = np.zeros(n)
    alphas: list[float] = []
    betas: list[float] = []
    beta = theta = 0.0
    n_global = int(_allsum(mpi, n))
    for _ in range(min(steps, n_global)):
        w = apply(v)
        alpha = dot(v, w)
        w -= alpha * v
        if beta:
            w -= beta * v_prev
        alphas.append(alpha)
        beta = np.sqrt(dot(w, w))
        ev, vec = eigh_tridiagonal(np.array(alphas), np.array(betas))
        theta = float(ev[-1])
        if beta <= 1e-14 * max(abs(theta), 1e-300) or beta * abs(vec[-1, -1]) <= tol * theta:
            break  # every rank decides alike: the scalars are global
        betas.append(beta)
        v_prev, v = v, w / beta
    return abs(theta)


def _filtered(local: LocalMatrix, strong: sp.csr_matrix) -> LocalMatrix:
    """A's owned blocks on the strong graph (diagonal included) and all its halo blocks."""
    A = local.A
    k = A.shape[0] // 6
    row = np.repeat(np.arange(k), np.diff(A.indptr)).astype(np.int64)
    col = A.indices.astype(np.int64)
    C = strong.tocoo()
    graph = np.sort(C.row.astype(np.int64) * k + C.col)
    own = col < k
    key = row * k + np.where(own, col, 0)
    pos = np.minimum(np.searchsorted(graph, key), max(len(graph) - 1, 0))
    keep = ~own | ((graph[pos] == key) if len(graph) else np.zeros(len(key), bool))
    indptr = np.zeros(k + 1, dtype=np.int64)
    np.cumsum(np.bincount(row[keep], minlength=k), out=indptr[1:])
    S = sp.bsr_matrix((A.data[keep], A.indices[keep], indptr), shape=A.shape)
    return LocalMatrix(S, local.halo)


def _satisfy_constraints(
    mpi: Any, U: sp.bsr_matrix, tcols: IntArray, Bc: FloatArray, coffsets: IntArray, c0: int
) -> None:
    """Project U's block rows in place so that ``U B_c = 0`` (pyamg's ``satisfy_constraints``).

    U's columns are the global aggregates ``tcols``; the coarse modes of those
    that other ranks own are fetched from them.
    """
    from pyamg.aggregation.smooth import satisfy_constraints
    from pyamg.util.utils import compute_BtBinv

    m = Bc.shape[0] // 6
    own = (tcols >= c0) & (tcols < c0 + m)
    Bt = np.empty((len(tcols), 6, 6))
    Bt[own] = Bc.reshape(m, 6, 6)[tcols[own] - c0]
    halo = fetch_values(mpi, coffsets, c0, Bc.reshape(m, 36), tcols[~own])
    Bt[~own] = halo.reshape(-1, 6, 6)
    flat = Bt.reshape(-1, 6)
    satisfy_constraints(U, flat, compute_BtBinv(flat, U))


@dataclass
class Level:
    """One coarsening: the prolongator's owned rows and the next level's operator and modes."""

    P: Rows  # (k fine rows, global coarse columns); P.offsets: the fine rows' owners
    coarse: Rows
    B: FloatArray  # (6 m, 6) coarse near-null rows of the owned aggregates
    rho: float


def coarsen(
    mpi: Any,
    rows: Rows,
    B: FloatArray,
    agg: sp.csr_matrix,
    omega: float = OMEGA,
    strong: sp.csr_matrix | None = None,
) -> Level:
    """Smoothed prolongator and Galerkin operator of one level (collective).

    Parameters
    ----------
    rows : Rows
        The level's operator, this rank's rows.
    B : (6k, 6) float
        Near-null rows of the owned nodes.
    agg : (k, m) csr_matrix
        Aggregation of the owned nodes into this rank's m aggregates.
    omega : float
        Jacobi weight ω.
    strong : (k, k) csr_matrix, optional
        The strong graph the level aggregated. Given, the smoothing is
        filtered as the serial AMG's ``filter_entries``: ``S`` keeps A's
        owned blocks on the graph (and every halo block: the graph does not
        reach across ranks), and the update is projected so that
        ``U B_c = 0`` (pyamg's ``satisfy_constraints``, with the halo
        aggregates' coarse modes fetched).
    """
    k = _kernels()
    rank = mpi.Get_rank()
    lo = int(rows.offsets[rank])
    local = LocalMatrix.of(rows, lo)
    A = local.A
    if agg.shape[0]:
        T, Bc = tentative_prolongator(agg, B, True)
    else:  # a rank without rows on this level (all its blocks fixed, say)
        T = sp.bsr_matrix((np.zeros((0, 6, 6)), np.zeros(0, np.int32), np.zeros(1, np.int32)),
                          shape=(0, 6 * agg.shape[1]))  # fmt: skip
        Bc = np.zeros((6 * agg.shape[1], 6))
    counts = mpi.allgather(int(agg.shape[1]))
    coffsets = np.r_[0, np.cumsum(counts)].astype(np.int64)
    c0, n_coarse = int(coffsets[rank]), int(coffsets[-1])
    t_cols = T.indices.astype(np.int64) + c0
    T_rows = Rows(T.indptr.astype(np.int64), t_cols, T.data, rows.offsets, n_coarse)
    halo_t = fetch_rows(mpi, T_rows, lo, local.halo)
    T_ext, tcols = _stack(T_rows.indptr, T.data, t_cols, halo_t)
    S = local if strong is None else _filtered(local, strong)
    dinv = k.diagonal_inverse(S.A.indptr, S.A.indices, S.A.data)
    rho = spectral_radius(mpi, S, dinv, rows, lo)
    U = bsr_matmat(S.A, T_ext, True)  # (6k, 6 |tcols|): S T, then P = T − (ω/ρ) D⁻¹ S T
    del T_ext, S
    k.scale_block_rows_diagonal(U.indptr, U.data, dinv, omega / rho)
    if strong is not None:
        _satisfy_constraints(mpi, U, tcols, Bc, coffsets, c0)
    k.subtract_from(T.indptr, np.searchsorted(tcols, t_cols), T.data, U.indptr, U.indices, U.data)
    P = Rows(U.indptr.astype(np.int64), tcols[U.indices], U.data, rows.offsets, n_coarse)
    del T, T_rows, U
    P_ext, pcols = _stack(P.indptr, P.values, P.cols, fetch_rows(mpi, P, lo, local.halo))
    # P's own blocks are the first ones of P_ext: keep those, not a second copy of them.
    P.values = P_ext.data[: len(P.cols)]
    R = sp.bsr_matrix((P.values, np.searchsorted(pcols, P.cols), P.indptr),
                      shape=(6 * rows.n_rows(), 6 * len(pcols)))  # fmt: skip
    C = local_galerkin(A, P_ext, R)
    del P_ext, R
    coarse = distribute(mpi, C, pcols, coffsets, n_coarse)
    del C
    return Level(P, coarse, Bc, rho)


# ----------------------------------------------------------------- hierarchy
def _identity_aggregation(n: int) -> sp.csr_matrix:
    return sp.csr_matrix((np.ones(n), np.arange(n), np.arange(n + 1)), shape=(n, n))


def aggregations(
    mpi: Any, fine: Rows, theta: float, max_coarse: int, max_levels: int
) -> tuple[list[sp.csr_matrix], list[sp.csr_matrix]]:
    """Every level's aggregation of the owned nodes, the same number of levels on all ranks.

    Each rank aggregates its own nodes on the contact-stiffness graph of its
    owned rows and columns, every level at once
    (:func:`~ffdem.solvers.amg_setup.stiffness_aggregates`: the next graph
    sums the weights between aggregates, which never leave the rank). The
    levels stop where the coarse level has at most ``max_coarse`` nodes over
    all ranks, at ``max_levels``, or where no rank coarsens any more; a rank
    whose own graph stops coarsening earlier keeps its nodes as one-node
    aggregates on the remaining levels.

    Returns
    -------
    aggs : list of (k_l, k_{l+1}) csr_matrix
    strong : list of (k_l, k_l) csr_matrix
        The strong graph (owned nodes, unit diagonal) each level aggregated;
        the identity on the levels a rank only pads.
    """
    lo = int(fine.offsets[mpi.Get_rank()])
    W = LocalMatrix.of(fine, lo).owned_weights()
    aggs, strong = stiffness_aggregates(W, theta, 0, max_levels, use_numba=True)
    depth = int(mpi.allreduce(len(aggs), op=_max()))
    out: tuple[list[sp.csr_matrix], list[sp.csr_matrix]] = ([], [])
    n_local, n_global = fine.n_rows(), int(fine.offsets[-1])
    kept: np.ndarray | None = None  # the previous level's aggregates that were kept
    for level in range(depth):
        if n_global <= max_coarse:
            break
        pad = level >= len(aggs)
        agg = _identity_aggregation(n_local) if pad else aggs[level]
        graph = _identity_aggregation(n_local) if pad else strong[level]
        if kept is not None and not pad:  # this level's nodes are the kept aggregates
            agg, graph = agg[kept], graph[kept][:, kept]
        # pyamg gives one empty aggregate when none forms (every node of the rank
        # isolated: all its blocks fixed); an aggregate without nodes would be a
        # zero coarse row, so empty columns are dropped.
        kept = np.diff(agg.tocsc().indptr) > 0
        agg = agg[:, kept].tocsr()
        n_next = int(_allsum(mpi, int(agg.shape[1])))
        if n_next >= n_global:
            break  # no rank coarsened
        out[0].append(agg)
        out[1].append(graph.tocsr())
        n_local, n_global = int(agg.shape[1]), n_next
    return out


def weak_fraction(mpi: Any, fine: Rows, theta: float) -> float:
    """Fraction of the fine level's owned off-diagonal blocks (all ranks) that are not strong.

    The strength rule of the aggregation (``w_ab ≥ θ √(w_a w_b)`` on the
    contact weights of the owned rows and columns); the serial AMG's
    measure (:data:`ffdem.solvers.amg.FILTER_WEAK_FRACTION` decides from it).
    """
    from .amg_setup import _strong

    lo = int(fine.offsets[mpi.Get_rank()])
    local = LocalMatrix.of(fine, lo)
    k = fine.n_rows()
    row = np.repeat(np.arange(k), np.diff(local.A.indptr))
    n_off = int(((local.A.indices != row) & (local.A.indices < k)).sum())  # owned columns
    n_strong = int(_strong(local.owned_weights(), theta, True).nnz - k)
    n_off, n_strong = _allsum(mpi, n_off), _allsum(mpi, n_strong)
    return 1.0 - n_strong / max(n_off, 1)


def _max() -> Any:
    from mpi4py import MPI

    return MPI.MAX
