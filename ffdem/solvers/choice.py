"""``method="auto"``: direct where the factor is cheap and fits, AMG otherwise.

The cost of a sparse Cholesky factor is estimated, not guessed: the block
graph of K (one node per active block, one edge per contact) is factored
numerically by CHOLMOD with the same nested-dissection ordering, on a
stand-in SPD matrix of that pattern. Each block column of that factor with c
entries stands for 6 scalar columns of about 6c entries in the real factor,
so

    nnz(L) ≈ 36 · nnz(L_blocks) − 15 · k,      flops ≈ 216 · Σ_j c_j²,

at 1/216 of the real factor's flops and 1/36 of its memory. A test checks the
estimate against the real factor. Above :data:`MAX_ESTIMATE_BLOCKS` the
estimate itself would cost seconds, and the factor is then far outside what
a direct solve can do (nnz(L) passes 2³¹ from 125k–216k blocks, docs/theory.md
§12.4),
so AMG is chosen without it.

The estimate depends on the pattern alone, and a model is often solved more
than once (an elastic solve, then a nonlinear one; the trials of a strength
reduction): the last few estimates are kept by a digest of the pattern
(:func:`cached_estimate`), and the choice against the memory available now is
made afresh each time.

The thresholds compare the factor with what AMG costs for the same system:
AMG-CG is linear in the DOFs, a factor grows as n² in flops. The crossover
in :data:`FLOPS_PER_DOF_LIMIT` was measured on the seed geometry (2 cores,
quiet; docs/performance.md, "Solver benchmark suite"): direct was faster at
15³ blocks (2.7·10⁵ flops per DOF; 0.28 s against 0.35 s) and AMG at 21³ (1.1·10⁶;
1.53 s against 0.65 s), so the limit sits between them.
"""

from __future__ import annotations

import hashlib
import logging
import os
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .direct import HAVE_CHOLMOD, NO_CHOLMOD, _warn_once

log = logging.getLogger(__name__)

#: Largest block count whose factor cost is estimated (above it, AMG).
MAX_ESTIMATE_BLOCKS = 150_000
#: Factor flops per DOF above which AMG is faster than a direct solve.
FLOPS_PER_DOF_LIMIT = 5.0e5
#: Fraction of the available memory a factor may use.
MEMORY_FRACTION = 0.5
#: Factor estimates kept by :func:`cached_estimate` (the latest patterns).
ESTIMATES_KEPT = 4


@dataclass(frozen=True)
class FactorEstimate:
    """Estimated size of the Cholesky factor of K.

    Attributes
    ----------
    n_dofs : int
    nnz_L : float
        Entries of the factor.
    flops : float
        Floating-point operations of the numeric factorisation.
    memory : float, bytes
        Storage of the factor's values and row indices.
    """

    n_dofs: int
    nnz_L: float
    flops: float
    memory: float


@dataclass(frozen=True)
class Choice:
    """The method ``auto`` picked, and why."""

    method: str
    reason: str
    estimate: FactorEstimate | None = None


def available_memory() -> float:
    """Bytes of memory available now (MemAvailable), or 8 GiB if unreadable."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except OSError:  # pragma: no cover - non-Linux
        pass
    return 8.0 * 2**30  # pragma: no cover


def estimate_factor(
    block_graph: sp.csr_matrix, ordering: str = "nesdis", block_size: int = 6
) -> FactorEstimate:
    """Estimate the scalar factor of a ``block_size``-DOF-per-node matrix from its node graph.

    Parameters
    ----------
    block_graph : (k, k) sparse
        Symmetric pattern of the block matrix (values ignored).
    block_size : int
        DOFs per node b (6 for rigid blocks, 12 for constant-strain ones): each
        node column of c entries stands for b scalar columns of about b c
        entries, so nnz(L) ≈ b² nnz(L_blocks) − b(b − 1)/2 k and flops ≈ b³ Σ c².
    """
    from sksparse import cholmod

    k = block_graph.shape[0]
    G = sp.csr_matrix(block_graph, copy=True)
    G.data = np.full(G.nnz, -1.0)
    G.setdiag(0.0)
    G.eliminate_zeros()
    deg = -np.asarray(G.sum(axis=1)).ravel()
    S = (G + sp.diags(deg + 1.0)).tocsc()
    f = cholmod.cholesky(S, ordering_method=ordering, mode="supernodal")
    L = f.L().tocsc()
    counts = np.diff(L.indptr).astype(float)
    b = int(block_size)
    nnz = float(b * b) * counts.sum() - float(b * (b - 1) // 2) * k
    flops = float(b**3) * float(np.sum(counts**2))
    return FactorEstimate(n_dofs=b * k, nnz_L=nnz, flops=flops, memory=12.0 * nnz)


_ESTIMATES: dict[tuple[str, int], FactorEstimate] = {}


def cached_estimate(block_graph: sp.csr_matrix, block_size: int = 6) -> FactorEstimate:
    """:func:`estimate_factor`, kept for the last :data:`ESTIMATES_KEPT` patterns.

    The key is a digest of the pattern (its CSR structure, values ignored), so
    the same blocks and supports give the same estimate without a second
    symbolic factorisation (0.2 s at 25³ blocks, 0.9 s at 35³; the seed cube's
    nonlinear solve came after an elastic one on the same model).
    """
    G = sp.csr_matrix(block_graph)
    if not G.has_sorted_indices:
        G = G.sorted_indices()  # a copy: the caller's pattern is left as it is
    h = hashlib.blake2b(digest_size=20)
    h.update(np.asarray(G.shape, dtype=np.int64).tobytes())
    h.update(np.ascontiguousarray(G.indptr, dtype=np.int64).tobytes())
    h.update(np.ascontiguousarray(G.indices, dtype=np.int64).tobytes())
    key = (h.hexdigest(), int(block_size))
    est = _ESTIMATES.get(key)
    if est is None:
        est = estimate_factor(G, block_size=block_size)
        _ESTIMATES[key] = est
        while len(_ESTIMATES) > ESTIMATES_KEPT:
            _ESTIMATES.pop(next(iter(_ESTIMATES)))
    return est


def choose_method(
    block_graph: sp.csr_matrix | None,
    n_blocks: int,
    memory: float | None = None,
    block_size: int = 6,
) -> Choice:
    """Pick ``"direct"`` or ``"amg"`` for an elastic solve.

    Parameters
    ----------
    block_graph : (k, k) sparse or None
        Pattern of the active blocks (None when only the count is known).
    n_blocks : int
        Active blocks.
    memory : float, bytes, optional
        Memory the factor may use (default: half of what is available).
    block_size : int
        DOFs per block (the model's layout, :mod:`ffdem.kinds`).
    """
    if os.environ.get("FFDEM_AUTO_METHOD") in ("direct", "amg"):
        m = os.environ["FFDEM_AUTO_METHOD"]
        return Choice(m, f"FFDEM_AUTO_METHOD={m} in the environment")
    if not HAVE_CHOLMOD:
        _warn_once("nocholmod", NO_CHOLMOD, category=UserWarning)
        return Choice("amg", "CHOLMOD is not installed (SuperLU is 20-40x slower than AMG)")
    if n_blocks > MAX_ESTIMATE_BLOCKS or block_graph is None:
        return Choice(
            "amg",
            f"{n_blocks} blocks > {MAX_ESTIMATE_BLOCKS}: a direct factor would need "
            "well over 2^31 entries (docs/theory.md §12.4)",
        )
    est = cached_estimate(block_graph, block_size=block_size)
    budget = MEMORY_FRACTION * (available_memory() if memory is None else memory)
    per_dof = est.flops / max(est.n_dofs, 1)
    tail = (
        f"estimated factor {est.nnz_L:.3g} entries ({est.memory / 2**30:.2f} GiB), "
        f"{est.flops:.3g} flops ({per_dof:.3g} per DOF)"
    )
    if est.memory > budget:
        return Choice("amg", f"{tail}: exceeds {budget / 2**30:.1f} GiB of memory", est)
    if per_dof > FLOPS_PER_DOF_LIMIT:
        return Choice("amg", f"{tail}: above {FLOPS_PER_DOF_LIMIT:.3g} per DOF", est)
    return Choice("direct", f"{tail}: cheap enough to factor", est)
