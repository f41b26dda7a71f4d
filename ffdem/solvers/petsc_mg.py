"""ffdem's own distributed smoothed-aggregation hierarchy, handed to PETSc's PCMG.

``petsc_solver="sa"`` on a distributed model (docs/petsc.md, "ffdem's own
distributed hierarchy"). Every rank holds only its block rows of each level
(owned rows, global block columns); the set-up runs ffdem's serial block
kernels (:mod:`ffdem.solvers.amg_setup`) on them and exchanges only the
rows of the halo, once per product:

1. **Aggregation** of the owned nodes by the contact-stiffness graph of the
   owned rows and columns (:func:`~ffdem.solvers.amg_setup.stiffness_aggregates`
   on that graph, every level at once). Aggregates never cross a rank
   boundary, as in GAMG; an isolated node (a fully fixed block, whose
   couplings are zeroed) is not aggregated.
2. **Tentative prolongator** ``T`` and the coarse rigid modes, per rank
   (:func:`~ffdem.solvers.amg_setup.tentative_prolongator`).
3. **Smoothing** ``P = T − (ω/ρ) D⁻¹ A T`` with ``ρ(D⁻¹ A)`` from a Lanczos
   run on the distributed operator; ``A T`` needs the rows of ``T`` of the
   halo blocks (one exchange).
4. **Galerkin product** ``A_c = Σ_r P_rᵀ (A P)_r`` over the owned rows r:
   ``A P`` needs the rows of ``P`` of the halo (one exchange); each rank forms
   its share ``P_rᵀ (A P)_r`` locally and sends the coarse rows that other
   ranks own to them, where they are summed.

Nothing of the whole model is held by any rank, and no product holds more
than the rank's own rows plus one halo layer: PETSc 3.18's parallel
``MatPtAP``, which GAMG calls, holds explicit transposes and its local
``A P`` at once and took 12 kB per owned block on two ranks
(docs/scaling.md). The coarsest level is solved by a redundant LU on every
rank. The levels go to PCMG as BAIJ matrices (block size 6) with their
interpolations; CG, the Chebyshev/Jacobi smoothers and the coarse solve are
PETSc's.

This module needs mpi4py and petsc4py; nothing of the serial install imports it.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..errors import InputError
from ..geometry.faces import FloatArray, IntArray
from .amg import ANISOTROPIC, FILTER_WEAK_FRACTION
from .amg_setup import (
    _kernels,
    bsr_matmat,
    stiffness_aggregates,
    tentative_prolongator,
)

log = logging.getLogger(__name__)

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

#: Why a model with deformable blocks (12 × 12 block rows) is refused.
RIGID_ONLY = (
    "petsc_solver='sa' takes rigid blocks only (6 DOFs); a model with deformable "
    "blocks is solved with petsc_solver='gamg'"
)

#: The set-up's parameters as options of PETSc's database (command line,
#: ``PETSC_OPTIONS`` or the solve's ``petsc_options``), with their defaults.
#: (None: the default of :func:`build_hierarchy`, which depends on the anisotropy.)
PARAMETERS: dict[str, tuple[type, float | None]] = {
    "ffdem_sa_theta": (float, None),
    "ffdem_sa_omega": (float, OMEGA),
    "ffdem_sa_max_coarse": (int, None),
    "ffdem_sa_max_levels": (int, MAX_LEVELS),
}


def parameters(PETSc: Any, given: dict[str, str]) -> dict[str, Any]:
    """``theta``, ``omega``, ``max_coarse``, ``max_levels`` from PETSc's options and ``given``.

    Raises
    ------
    InputError
        A value that is not a number of the option's type, or out of range.
    """
    from .petsc_options import options_scope

    out: dict[str, Any] = {}
    with options_scope(PETSc, {}, given):
        db = PETSc.Options()
        for name, (kind, default) in PARAMETERS.items():
            text = db.getString(name) if db.hasName(name) else None
            try:
                value = default if text is None else kind(text)
            except ValueError:
                what = "an integer" if kind is int else "a number"
                raise InputError(f"PETSc option -{name} must be {what}, got {text!r}") from None
            out[name.removeprefix("ffdem_sa_")] = value
    if not 0.0 <= (out["theta"] or 0.0) < 1.0 or not 0.0 < out["omega"] < 2.0:
        raise InputError(f"-ffdem_sa_theta must lie in [0, 1) and -ffdem_sa_omega in (0, 2): {out}")
    if (out["max_coarse"] or 1) < 1 or out["max_levels"] < 1:
        raise InputError(f"-ffdem_sa_max_coarse and -ffdem_sa_max_levels must be ≥ 1: {out}")
    return out


@dataclass
class Rows:
    """A rank's block rows of a distributed matrix with 6 × 6 blocks.

    Attributes
    ----------
    indptr : (k + 1,) int
        Block-row pointers of the k owned rows.
    cols : (nnzb,) int
        Global block column of each block.
    values : (nnzb, 6, 6) float
    offsets : (P + 1,) int
        Rank r owns block rows ``offsets[r] .. offsets[r + 1] - 1``.
    n_cols : int
        Global number of block columns.
    """

    indptr: IntArray
    cols: IntArray
    values: FloatArray
    offsets: IntArray
    n_cols: int

    def n_rows(self) -> int:
        return len(self.indptr) - 1


# ------------------------------------------------------------------ exchange
def _owners(offsets: IntArray, gids: IntArray) -> IntArray:
    return np.searchsorted(offsets, gids, side="right") - 1


def fetch_rows(
    mpi: Any, rows: Rows, lo: int, want: IntArray
) -> tuple[IntArray, IntArray, FloatArray]:
    """The block rows ``want`` (sorted global numbers) of a distributed matrix, from their owners.

    Collective: every rank serves the requests of the others from its own
    ``rows`` (the owned rows of the same matrix, first one ``lo``).

    Returns
    -------
    indptr : (len(want) + 1,) int
    cols : (nnzb,) int
        Global block columns.
    values : (nnzb, a, b) float
    """
    size = mpi.Get_size()
    owner = _owners(rows.offsets, want)
    bounds = np.searchsorted(owner, np.arange(size + 1))
    asked = mpi.alltoall([want[bounds[r] : bounds[r + 1]] for r in range(size)])
    replies = []
    for ids in asked:
        loc = np.asarray(ids, dtype=np.int64) - lo
        start, count = rows.indptr[loc], np.diff(rows.indptr)[loc]
        take = np.repeat(start - np.r_[0, np.cumsum(count)[:-1]], count) + np.arange(count.sum())
        replies.append((count, rows.cols[take], rows.values[take]))
    got = mpi.alltoall(replies)
    count = np.concatenate([g[0] for g in got]).astype(np.int64)
    indptr = np.zeros(len(want) + 1, dtype=np.int64)
    np.cumsum(count, out=indptr[1:])
    cols = np.concatenate([g[1] for g in got]).astype(np.int64)
    shape = rows.values.shape[1:]
    values = np.concatenate([np.asarray(g[2]).reshape((-1, *shape)) for g in got])
    return indptr, cols, values


def fetch_values(
    mpi: Any, offsets: IntArray, lo: int, x_own: FloatArray, want: IntArray
) -> FloatArray:
    """Rows ``want`` (sorted global numbers) of a distributed (n, c) array, from their owners."""
    size = mpi.Get_size()
    owner = _owners(offsets, want)
    bounds = np.searchsorted(owner, np.arange(size + 1))
    asked = mpi.alltoall([want[bounds[r] : bounds[r + 1]] for r in range(size)])
    got = mpi.alltoall([x_own[np.asarray(ids, dtype=np.int64) - lo] for ids in asked])
    return np.concatenate([np.asarray(g).reshape(-1, x_own.shape[1]) for g in got])


def _allsum(mpi: Any, value: Any) -> Any:
    from mpi4py import MPI

    return mpi.allreduce(value, op=MPI.SUM)


# --------------------------------------------------------------- local forms
@dataclass
class LocalMatrix:
    """Owned rows with the columns renumbered: owned first (0 .. k−1), then the halo.

    ``A`` is a (6k, 6(k + h)) BSR matrix; ``halo`` the (h,) sorted global
    numbers of the halo columns.
    """

    A: sp.bsr_matrix
    halo: IntArray

    @classmethod
    def of(cls, rows: Rows, lo: int) -> LocalMatrix:
        k = rows.n_rows()
        own = (rows.cols >= lo) & (rows.cols < lo + k)
        halo = np.unique(rows.cols[~own])
        local = np.where(own, rows.cols - lo, k + np.searchsorted(halo, rows.cols))
        idx = np.int32 if k + len(halo) < 2**31 - 1 else np.int64
        A = sp.bsr_matrix(
            (rows.values, local.astype(idx), rows.indptr.astype(idx)),
            shape=(6 * k, 6 * (k + len(halo))),
            copy=False,
        )
        return cls(A, halo)

    def owned_weights(self) -> sp.csr_matrix:
        """The contact-stiffness graph (k, k) of the owned rows and columns.

        :func:`~ffdem.solvers.amg_setup.contact_weights` of the owned block,
        read from the rows in place (the halo columns are dropped from the
        small graph, not from a copy of the blocks).
        """
        A = self.A
        k = A.shape[0] // 6
        wp, wj, wx = _kernels().contact_weights(A.indptr, A.indices, A.data)
        W = sp.csr_matrix((wx, wj, wp), shape=(k, A.shape[1] // 6))
        return W[:, :k].tocsr()


def _stack(
    indptr: IntArray, data: FloatArray, own_cols: IntArray, halo_rows: tuple
) -> tuple[sp.bsr_matrix, IntArray]:
    """Owned rows (``indptr``, ``data``, global columns ``own_cols``) over the fetched halo rows.

    Returns the (6(k + h), 6m) BSR matrix with its columns compressed, and
    the (m,) sorted global numbers of those columns.
    """
    hp, hj, hx = halo_rows
    gcols = np.concatenate([own_cols, hj])
    used = np.unique(gcols)
    local = np.searchsorted(used, gcols)
    ptr = np.concatenate([indptr, indptr[-1] + hp[1:]])
    values = np.concatenate([data, hx.reshape((-1, *data.shape[1:]))])
    shape = ((len(ptr) - 1) * data.shape[1], data.shape[2] * len(used))
    return sp.bsr_matrix((values, local, ptr), shape=shape), used


# ------------------------------------------------------------------ one level
def _start_vector(lo: int, n: int) -> FloatArray:
    """A start vector in (0.5, 1.5) from the global DOF numbers: the same for any P."""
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


def local_galerkin(A: sp.bsr_matrix, P: sp.bsr_matrix, R: sp.bsr_matrix) -> sp.bsr_matrix:
    """``Rᵀ A P`` on 6 × 6 blocks, by the fused kernel (no stored ``A P`` nor ``Rᵀ``).

    ``A`` (6k, 6n): a rank's rows with its halo columns; ``P`` (6n, 6m): the
    prolongator's rows at A's columns; ``R`` (6k, 6m): its rows at A's rows.
    The scipy product ``R.T @ (A @ P)`` is the reference (``tests/test_petsc_mg.py``).
    """
    k = _kernels()
    nc = P.shape[1] // 6
    qp, qj = k.bsr_spgemm_pattern(A.indptr, A.indices, P.indptr, P.indices, nc)
    tp, ti = k.transpose_pattern(R.indptr, R.indices, nc)
    cp, cj = k.bsr_spgemm_pattern(tp, ti, qp, qj, nc)
    del qp, qj, tp, ti
    cx = np.zeros((cj.shape[0], 6, 6))
    k.galerkin_values(A.indptr, A.indices, A.data, P.indptr, P.indices, P.data,
                      R.indptr, R.indices, R.data, cp, cj, nc, cx)  # fmt: skip
    return sp.bsr_matrix((cx, cj, cp), shape=(6 * nc, 6 * nc), copy=False)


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


def _distribute(mpi: Any, C: sp.bsr_matrix, gids: IntArray, offsets: IntArray, n_cols: int) -> Rows:
    """Sum the coarse rows ``C`` (rows and columns numbered ``gids``) on the ranks that own them.

    The rows of this rank's own aggregates stay where they are; only the
    rows of the neighbours' aggregates (the boundary's share) travel, and
    they are added to the owner's rows as one small sparse sum.
    """
    size, rank = mpi.Get_size(), mpi.Get_rank()
    owner = _owners(offsets, gids)
    first = np.searchsorted(owner, np.arange(size + 1))  # gids sorted: owners contiguous
    send = []
    for r in range(size):
        a, b = first[r], first[r + 1]
        s, e = C.indptr[a], C.indptr[b]
        rows = np.repeat(gids[a:b], np.diff(C.indptr[a : b + 1]))
        send.append((rows, gids[C.indices[s:e]], C.data[s:e]) if r != rank else None)
    got = [g for g in mpi.alltoall(send) if g is not None]
    lo, hi = int(offsets[rank]), int(offsets[rank + 1])
    a, b = first[rank], first[rank + 1]
    if b - a != hi - lo:  # every own aggregate holds a node, so P has its column
        raise RuntimeError("petsc_mg: a coarse row of this rank is missing from its product")
    s, e = C.indptr[a], C.indptr[b]
    shape = (6 * (hi - lo), 6 * n_cols)
    own = sp.bsr_matrix((C.data[s:e], gids[C.indices[s:e]], C.indptr[a : b + 1] - s), shape=shape)
    if got:
        own = own + _summed(got, lo, hi, n_cols)
    indptr, cols = own.indptr.astype(np.int64), own.indices.astype(np.int64)
    return Rows(indptr, cols, own.data, offsets, n_cols)


def _summed(parts: list, lo: int, hi: int, n_cols: int) -> sp.bsr_matrix:
    """The received coarse blocks ``(rows, cols, values)`` summed, as BSR rows ``lo .. hi − 1``."""
    r_all = np.concatenate([np.asarray(g[0], dtype=np.int64) for g in parts]) - lo
    c_all = np.concatenate([np.asarray(g[1], dtype=np.int64) for g in parts])
    v_all = np.concatenate([np.asarray(g[2]).reshape(-1, 6, 6) for g in parts])
    key = r_all * n_cols + c_all
    order = np.argsort(key, kind="stable")
    key = key[order]
    start = np.flatnonzero(np.r_[True, key[1:] != key[:-1]]) if len(key) else np.zeros(0, int)
    values = np.add.reduceat(v_all[order], start, axis=0) if len(key) else v_all
    uniq = key[start]
    indptr = np.zeros(hi - lo + 1, dtype=np.int64)
    np.cumsum(np.bincount(uniq // n_cols, minlength=hi - lo), out=indptr[1:])
    return sp.bsr_matrix((values, uniq % n_cols, indptr), shape=(6 * (hi - lo), 6 * n_cols))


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
    T, Bc = tentative_prolongator(agg, B, True)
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
    coarse = _distribute(mpi, C, pcols, coffsets, n_coarse)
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
    for level in range(depth):
        if n_global <= max_coarse:
            break
        pad = level >= len(aggs)
        agg = _identity_aggregation(n_local) if pad else aggs[level]
        n_next = int(_allsum(mpi, int(agg.shape[1])))
        if n_next >= n_global:
            break  # no rank coarsened
        out[0].append(agg)
        out[1].append(_identity_aggregation(n_local) if pad else strong[level])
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


@dataclass
class Hierarchy:
    """The PETSc matrices of a distributed hierarchy, finest first.

    ``interpolations[l]`` maps level l + 1 to level l (``P_l``);
    ``operators[l]`` is level l + 1's ``P_lᵀ A_l P_l``; level 0 is the
    caller's matrix. ``info``: sizes and set-up figures per level.
    """

    interpolations: list[Any]
    operators: list[Any]
    info: dict[str, Any]

    def destroy(self) -> None:
        for m in self.interpolations + self.operators:
            m.destroy()


def _baij(PETSc: Any, comm: Any, rows: Rows, n_cols_local: int) -> Any:
    """A distributed BAIJ (6 × 6) matrix from this rank's rows with global block columns."""
    k = rows.n_rows()
    M = PETSc.Mat().createBAIJ(
        size=((6 * k, 6 * int(rows.offsets[-1])), (6 * n_cols_local, 6 * rows.n_cols)),
        bsize=6,
        csr=(
            np.asarray(rows.indptr, dtype=PETSc.IntType),
            np.asarray(rows.cols, dtype=PETSc.IntType),
            np.ascontiguousarray(rows.values, dtype=PETSc.ScalarType).reshape(-1),
        ),
        comm=comm,
    )
    M.assemble()
    return M


def build_hierarchy(
    PETSc: Any,
    comm: Any,
    fine: Rows,
    B: FloatArray,
    theta: float | None = None,
    omega: float = OMEGA,
    max_coarse: int | None = None,
    max_levels: int = MAX_LEVELS,
) -> Hierarchy:
    """ffdem's smoothed-aggregation levels below the distributed operator ``fine`` (collective).

    Parameters
    ----------
    PETSc : module
    comm : petsc4py.PETSc.Comm
    fine : Rows
        This rank's rows of the fine operator (6 × 6 blocks, constraints as
        identity rows), as given to PETSc.
    B : (6k, 6) float
        This rank's rows of the near-null space (the rigid-body modes).
    theta, omega, max_coarse, max_levels
        Strength threshold, Jacobi weight, coarsest size (block rows over all
        ranks) and level cap, as ffdem's serial AMG. ``theta`` and
        ``max_coarse`` None: the serial defaults, or, where at least
        :data:`~ffdem.solvers.amg.FILTER_WEAK_FRACTION` of the fine
        connections are weak (an anisotropic lattice), the serial AMG's
        anisotropic ones with the smoothing filtered to the strong graph.

    Returns
    -------
    Hierarchy
        Its matrices are this rank's parts of PETSc BAIJ matrices.
    """
    mpi = comm.tompi4py()
    try:
        import numba  # noqa: F401 - the levels are built by ffdem's numba block kernels
    except ImportError:
        raise InputError("petsc_solver='sa' needs numba (pip install 'ffdem[petsc]')") from None
    if fine.values.shape[1:] != (6, 6) or B.shape != (6 * fine.n_rows(), 6):
        raise InputError("petsc_solver='sa' needs 6 × 6 blocks and 6 near-null modes per block")
    weak = weak_fraction(mpi, fine, THETA if theta is None else theta)
    anisotropic = weak >= FILTER_WEAK_FRACTION
    # The serial AMG's anisotropic defaults (solvers/amg.py), where the user set none.
    theta = (ANISOTROPIC_THETA if anisotropic else THETA) if theta is None else theta
    if max_coarse is None:
        max_coarse = ANISOTROPIC_MAX_COARSE if anisotropic else MAX_COARSE
    aggs, strong = aggregations(mpi, fine, theta, max_coarse, max_levels)
    interp, ops = [], []
    sizes, rhos = [int(fine.offsets[-1])], []
    rows = fine
    for agg, graph in zip(aggs, strong, strict=True):
        level = coarsen(mpi, rows, B, agg, omega, graph if anisotropic else None)
        interp.append(_baij(PETSc, comm, level.P, int(agg.shape[1])))
        ops.append(_baij(PETSc, comm, level.coarse, int(agg.shape[1])))
        ops[-1].setOption(PETSc.Mat.Option.SYMMETRIC, True)
        rows, B = level.coarse, level.B
        sizes.append(int(rows.offsets[-1]))
        rhos.append(level.rho)
        log.debug("sa level %d: %d block rows, rho %.4g", len(sizes) - 1, sizes[-1], level.rho)
        del level  # PETSc holds the prolongator's copy: the next level's set-up runs without it
    info = {"levels": len(sizes), "block_rows": sizes, "rho": rhos, "weak_fraction": weak,
            "filtered": anisotropic, "theta": theta, "max_coarse": max_coarse}  # fmt: skip
    return Hierarchy(interp, ops, info)


def hierarchy_for(
    PETSc: Any,
    comm: Any,
    rows: tuple[IntArray, IntArray, FloatArray],
    offsets: IntArray,
    near: FloatArray,
    petsc_options: Any = None,
) -> Hierarchy:
    """:func:`build_hierarchy` of a rank's assembled rows, its parameters from PETSc's options.

    Parameters
    ----------
    rows : (indptr, indices, values)
        This rank's block rows of the fine operator (global block columns,
        constraints applied), as given to PETSc.
    offsets : (P + 1,) int
        Rank r owns block rows ``offsets[r] .. offsets[r + 1] − 1``.
    near : (6k, 6) float
        The rigid-body mode rows of the owned blocks.
    petsc_options : dict or str, optional
        The solve's ``petsc_options``; ``-ffdem_sa_*`` set the parameters
        (:data:`PARAMETERS`).

    Raises
    ------
    InputError
        Rows that are not 6 × 6 blocks (deformable blocks), or bad parameters.
    """
    from .petsc_options import parse_options

    indptr, indices, values = rows
    if values.shape[1:] != (6, 6):
        raise InputError(RIGID_ONLY)
    offsets = np.asarray(offsets, dtype=np.int64)
    fine = Rows(np.asarray(indptr, dtype=np.int64), np.asarray(indices, dtype=np.int64),
                values, offsets, int(offsets[-1]))  # fmt: skip
    par = parameters(PETSc, parse_options(petsc_options))
    return build_hierarchy(PETSc, comm, fine, near, **par)


def configure_pc(PETSc: Any, pc: Any, hierarchy: Hierarchy) -> None:
    """Make ``pc`` a PCMG V-cycle over ``hierarchy`` (before ``setFromOptions``).

    PETSc numbers the levels from the coarsest (0); ffdem's level l is PETSc's
    ``n − 1 − l``. The finest level's operator is the KSP's own. The
    smoothers and the coarse solve take their options (``mg_levels_*``,
    ``mg_coarse_*``) at ``setFromOptions``. Without levels (a model of at
    most ``max_coarse`` block rows) the PC is the redundant LU itself.
    """
    n = len(hierarchy.operators) + 1
    if n == 1:  # the whole model is at most max_coarse block rows: the coarse LU alone
        pc.setType("redundant")  # PETSc's default inside: preonly + LU, on every rank
        return
    pc.setType("mg")
    pc.setMGLevels(n)
    pc.setMGType(PETSc.PC.MGType.MULTIPLICATIVE)
    pc.setMGCycleType(PETSc.PC.MGCycleType.V)
    for level, P in enumerate(hierarchy.interpolations):
        pc.setMGInterpolation(n - 1 - level, P)
    for level, A in enumerate(hierarchy.operators, start=1):
        j = n - 1 - level
        ksp = pc.getMGCoarseSolve() if j == 0 else pc.getMGSmoother(j)
        ksp.setOperators(A, A)
