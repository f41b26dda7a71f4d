"""AMG set-up per level: operator sizes and where the set-up time goes.

Builds one scene's ``K_ff u = F`` (as ``ffdem.solve(method="amg")`` does),
sets up :class:`~ffdem.solvers.amg.AMGSolver` (fast path, default options)
once with the set-up stages timed per level, solves once to 1e-8 and prints,
per level: block rows, blocks per row of A and of P, and the seconds of the
spectral-radius estimate (ρ), of the smoothing product ``S T`` and of the
Galerkin product ``Pᵀ A P``. It also times the V-cycle's restriction both
ways: ``Pᵀ r`` from P's blocks (what the hierarchy uses,
:class:`~ffdem.solvers.amg_setup.Restriction`) against a stored transpose
``R = Pᵀ`` (best of 9, interleaved), and the Galerkin product by the fused
numba pass against scipy's ``R (A P)`` (best of ``--rounds``, interleaved,
with their relative difference).

This is the profile behind the superlinear set-up of issue 17: the coarse
levels get denser as the lattice grows (blocks per row of A and P), and the
Galerkin cost of a level grows as ``n |A_i| |P_i| + n |P_i| |(A P)_i|``.
Times from a loaded machine are only comparable within one run.

Run ``python -m experiments.bench_amg_levels --scene seed --blocks 1e5``
(``--rounds 1``; ``--no-compare`` skips the per-level comparisons). Prints a
markdown table.
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np


def _timed(store: dict[str, list[float]], name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        t = time.perf_counter()
        out = fn(*args, **kwargs)
        store[name].append(time.perf_counter() - t)
        return out

    return wrapper


def _best(rounds: int, fn: Callable[..., Any], *args: Any) -> tuple[float, Any]:
    best, out = np.inf, None
    for _ in range(rounds):
        t = time.perf_counter()
        out = fn(*args)
        best = min(best, time.perf_counter() - t)
    return best, out


def _compare(lvl: Any, rounds: int) -> dict[str, float]:
    """One level: restriction from P against a stored R, fused Galerkin against scipy's."""
    import scipy.sparse as sp

    from ffdem.solvers import amg_setup

    P, Al = lvl.P, lvl.A
    R = amg_setup._transpose(P)
    v = np.random.default_rng(0).random(P.shape[0]).astype(P.dtype)
    out = {
        "restrict_from_P_ms": 1e3 * _best(9, lvl.R.__matmul__, v)[0],
        "restrict_stored_ms": 1e3 * _best(9, R.__matmul__, v)[0],
    }
    t_fast, G = _best(rounds, amg_setup.galerkin, Al, P, None, True)
    t_ref, G_ref = _best(rounds, amg_setup.galerkin, Al, P, R, False)
    out["galerkin_fused_s"], out["galerkin_scipy_s"] = t_fast, t_ref
    diff = sp.linalg.norm((G - G_ref).tocsr()) / sp.linalg.norm(G_ref.tocsr())
    out["galerkin_rel_diff"] = float(diff)
    return out


def profile(scene: str, blocks: int, rounds: int = 1, compare: bool = True) -> list[dict[str, Any]]:
    """Per-level rows of the table (see the module docstring)."""
    from ffdem.benchmarks.scenes import build_scene, linear_system
    from ffdem.solvers import amg_setup
    from ffdem.solvers.amg import AMGSolver

    A0, B0, _ = linear_system(build_scene("seed", 1000))  # numba's cache, pyamg's imports
    AMGSolver(reuse_aggregates=False, max_coarse=10).factorize(A0, near_nullspace=B0)
    A, B, b = linear_system(build_scene(scene, blocks))
    times: dict[str, list[float]] = defaultdict(list)
    saved = {n: getattr(amg_setup, n) for n in ("spectral_radius", "bsr_matmat", "galerkin")}
    try:
        for n, fn in saved.items():
            setattr(amg_setup, n, _timed(times, n, fn))
        solver = AMGSolver(tol=1e-8, reuse_aggregates=False)
        t = time.perf_counter()
        solver.factorize(A, near_nullspace=B)
        t_setup = time.perf_counter() - t
    finally:
        for n, fn in saved.items():
            setattr(amg_setup, n, fn)
    t = time.perf_counter()
    solver.solve(b)
    t_cg = time.perf_counter() - t
    levels = solver._ml.levels
    rows = []
    for i, lvl in enumerate(levels):
        nb = lvl.A.shape[0] // 6
        row: dict[str, Any] = {
            "level": i,
            "block_rows": nb,
            "A_blocks_per_row": lvl.A.nnz / 36 / nb,
        }
        if i < len(levels) - 1:
            P = lvl.P
            row["P_blocks_per_row"] = P.nnz / 36 / nb
            row["rho_s"] = times["spectral_radius"][i]
            row["ST_s"] = times["bsr_matmat"][i]
            row["galerkin_s"] = times["galerkin"][i]
            if compare:
                row.update(_compare(lvl, rounds))
        rows.append(row)
    rows[0].update(setup_s=t_setup, cg_s=t_cg, iterations=solver.info["iterations"])
    rows[0]["hierarchy_bytes"] = solver.info["hierarchy_bytes"]
    return rows


def markdown(rows: list[dict[str, Any]]) -> str:
    """The per-level table."""
    cols = [
        ("level", "{}"), ("block_rows", "{:,}"), ("A_blocks_per_row", "{:.1f}"),
        ("P_blocks_per_row", "{:.1f}"), ("rho_s", "{:.3f}"), ("ST_s", "{:.3f}"),
        ("galerkin_s", "{:.3f}"), ("galerkin_fused_s", "{:.3f}"), ("galerkin_scipy_s", "{:.3f}"),
        ("galerkin_rel_diff", "{:.1e}"), ("restrict_from_P_ms", "{:.2f}"),
        ("restrict_stored_ms", "{:.2f}"),
    ]  # fmt: skip
    lines = ["| " + " | ".join(c for c, _ in cols) + " |", "|" + "---:|" * len(cols)]
    for r in rows:
        cells = [f.format(r[c]) if c in r else "" for c, f in cols]
        lines.append("| " + " | ".join(cells) + " |")
    r0 = rows[0]
    lines.append(
        f"\nset-up {r0['setup_s']:.2f} s, CG {r0['cg_s']:.2f} s, {r0['iterations']} iterations, "
        f"hierarchy {r0['hierarchy_bytes'] / 1e6:.1f} MB"
    )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``--scene``, ``--blocks``, ``--rounds``, ``--no-compare``."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scene", default="seed")
    p.add_argument("--blocks", default="1e5")
    p.add_argument("--rounds", type=int, default=1)
    p.add_argument("--no-compare", action="store_true")
    args = p.parse_args(argv)
    rows = profile(args.scene, int(float(args.blocks)), args.rounds, not args.no_compare)
    print(markdown(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
