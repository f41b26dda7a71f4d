"""Can CHOLMOD factor the seed scene faster? Orderings, block ordering, BLAS threads.

The seed scene (35³ blocks, 257,244 free DOFs) is assembled once as
``ffdem.solve(method="direct")`` does, and factored by scikit-sparse's
CHOLMOD (supernodal) in these ways, each timed as analysis (ordering and
symbolic factorisation) plus numeric factorisation:

- ``nesdis`` and ``metis`` orderings of the scalar matrix (CHOLMOD's own);
- *block ordering*: nested dissection of the block graph (one node per
  block, 6× fewer nodes), expanded to the block's 6 DOFs, then a ``natural``
  analysis of the permuted matrix, so that supernodes align with blocks and
  the ordering works on a graph of 42,875 instead of 257,244 nodes;
- the numeric factorisation with the system OpenBLAS limited to 1 thread
  (threadpoolctl), to see how much the second core gives.

The flop count of each factor is ``Σ_j c_j²`` over the column counts of L
(estimated from the block graph, see :func:`factor_flops`), and the
achieved rate is flops / numeric time. scikit-sparse 0.4.16 exposes
no CHOLMOD ``Common`` parameters (supernodal relaxation ``nrelax``/``zrelax``,
``supernodal_switch``), so those cannot be tried from Python.

Run ``python -m experiments.tune_direct [--n 35] [--repeat 3]``; prints a
markdown table and writes ``out/tune_direct.json``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp

from ffdem.analyses.common import prepare
from ffdem.assembly import contact_stiffness, face_frame_D, stiffness_pattern
from ffdem.validation.boussinesq import Case, build_model


def direct_system(n: int) -> tuple[sp.csc_matrix, np.ndarray, sp.csr_matrix]:
    """``(K_ff, free_blocks_of_rows, block_graph)`` of the seed scene at n³ blocks."""
    model = build_model(Case(n=n, nu=0.3))
    setup = prepare(model)
    system = model.system
    pattern = stiffness_pattern(system)
    reduced = pattern.reduced(setup.free_mask)
    kn, ks = model.spring_stiffness()
    K = pattern.to_csr(
        pattern.fill(contact_stiffness(system, face_frame_D(system.contacts.normals, kn, ks)))
    )
    K_ff = reduced.matrix(K).tocsc()
    k = system.n_blocks
    pairs = system.contacts.pairs
    G = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(k, k))
    G = (G + G.T).tocsr()
    return K_ff, setup.free_mask, G


def block_permutation(G: sp.csr_matrix, free_mask: np.ndarray) -> np.ndarray:
    """DOF permutation of the free DOFs from a nested-dissection order of the block graph."""
    from sksparse import cholmod

    k = G.shape[0]
    L = sp.csr_matrix(G, copy=True)
    L.data[:] = -1.0
    deg = -np.asarray(L.sum(axis=1)).ravel()
    S = (L + sp.diags(deg + 1.0)).tocsc()  # SPD stand-in with the block pattern
    order = cholmod.analyze(S, ordering_method="nesdis", mode="supernodal").P()
    dofs = (6 * order[:, None] + np.arange(6)).ravel()
    position = np.cumsum(free_mask) - 1  # global DOF -> row of K_ff
    dofs = dofs[free_mask[dofs]]
    assert len(dofs) == int(free_mask.sum()) and k * 6 == len(free_mask)
    return np.asarray(position[dofs])


def factor_flops(G: sp.csr_matrix, ordering: str) -> tuple[float, float]:
    """``(nnz(L), Σ c_j²)`` of the block-ordered factor, from the block graph.

    Exact for the block ordering up to the 6 × 6 diagonal blocks, an estimate
    for CHOLMOD's scalar orderings (:func:`ffdem.solvers.choice.estimate_factor`;
    converting the real L to SciPy would double the memory at 35³).
    """
    from ffdem.solvers.choice import estimate_factor

    est = estimate_factor(G + sp.eye(G.shape[0], format="csr"), ordering)
    return est.nnz_L, est.flops


def time_variant(name: str, K: sp.csc_matrix, perm: np.ndarray | None, threads: int | None):
    """Seconds of analysis and numeric factorisation of one variant."""
    from sksparse import cholmod
    from threadpoolctl import threadpool_limits

    t = time.perf_counter()
    if perm is not None:
        A = K[perm][:, perm].tocsc()
        t_perm = time.perf_counter() - t
        t = time.perf_counter()
        f = cholmod.analyze(A, mode="supernodal", ordering_method="natural")
    else:
        A = K
        t_perm = 0.0
        t = time.perf_counter()
        f = cholmod.analyze(A, mode="supernodal", ordering_method=name)
    t_analyze = time.perf_counter() - t
    with threadpool_limits(limits=threads, user_api="blas"):
        t = time.perf_counter()
        f.cholesky_inplace(A)
        t_numeric = time.perf_counter() - t
    return f, {"permute": t_perm, "analyze": t_analyze, "numeric": t_numeric}


def main(argv: list[str] | None = None) -> int:
    """Command line: see the module docstring."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--n", type=int, default=35)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--out", type=Path, default=Path("out"))
    args = parser.parse_args(argv)
    from threadpoolctl import threadpool_info

    K, free, G = direct_system(args.n)
    t = time.perf_counter()
    perm = block_permutation(G, free)
    t_block_order = time.perf_counter() - t
    variants: list[tuple[str, str, np.ndarray | None, int | None]] = [
        ("nesdis (current)", "nesdis", None, None),
        ("metis", "metis", None, None),
        ("block nesdis", "natural", perm, None),
        ("nesdis, 1 BLAS thread", "nesdis", None, 1),
    ]
    runs: dict[str, list[dict[str, float]]] = {v[0]: [] for v in variants}
    sizes: dict[str, tuple[float, float]] = {}
    for _ in range(args.repeat):
        for label, method, p, threads in variants:
            f, times = time_variant(method, K, p, threads)
            if label == "block nesdis":
                times["analyze"] += t_block_order
            runs[label].append(times)
            if label not in sizes:
                sizes[label] = factor_flops(G, "metis" if method == "metis" else "nesdis")
            del f
            print(label, times, flush=True)
    rows: list[dict[str, Any]] = []
    for label, _, _, _ in variants:
        med = {k: statistics.median(r[k] for r in runs[label]) for k in runs[label][0]}
        nnz, flops = sizes[label]
        rows.append(
            {
                "variant": label,
                **med,
                "total": med["permute"] + med["analyze"] + med["numeric"],
                "nnz_L": nnz,
                "flops": flops,
                "gflops_per_s": flops / med["numeric"] / 1e9,
            }
        )
    blas = [
        f"{i.get('internal_api')} {i.get('version')}: {i.get('num_threads')} threads"
        for i in threadpool_info()
    ]
    print()
    print(f"Seed scene {args.n}³, {K.shape[0]:,} DOFs, medians of {args.repeat}; {blas}")
    print()
    print("| variant | analysis (s) | numeric (s) | total (s) | nnz(L) | flops | GFlop/s |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['variant']} | {r['permute'] + r['analyze']:.2f} | {r['numeric']:.2f} | "
            f"{r['total']:.2f} | {r['nnz_L']:.3g} | {r['flops']:.3g} | {r['gflops_per_s']:.0f} |"
        )
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "tune_direct.json").write_text(json.dumps({"rows": rows, "blas": blas}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
