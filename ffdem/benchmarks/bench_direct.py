"""Direct-solver benchmark: pattern build, assembly, factor and solve times.

Scene: the seed's Boussinesq cube (``validation.boussinesq``) at n³ blocks,
ν = 0.3, solved floating with CHOLMOD. For each size the stages are timed
``--repeat`` times on a fresh block system (so the pattern is really built)
and the median is reported. At the smallest size CHOLMOD and SciPy's SuperLU
fallback are timed in the same run and compared as a ratio.

Run ``python -m ffdem.benchmarks.bench_direct`` (``make bench``). Prints a markdown
table and writes ``out/bench_direct.json`` and ``out/bench_direct.png``.
"""

from __future__ import annotations

import argparse
import json
import logging
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np

from ffdem.assembly import contact_stiffness, face_frame_D, stiffness_pattern
from ffdem.solvers import CholmodSolver, ScipyDirectSolver, system_blas_kind
from ffdem.validation.boussinesq import Case, build_model


def time_stages(n: int, solver_cls: type, repeat: int) -> dict[str, Any]:
    """Median seconds of each stage over ``repeat`` fresh runs at n³ blocks."""
    runs: dict[str, list[float]] = {}
    for _ in range(repeat):
        case = Case(n=n)
        model = build_model(case)
        system = model.system
        t = time.perf_counter()
        pattern = stiffness_pattern(system)
        free = np.ones(system.n_dofs, dtype=bool)
        free[:6] = False  # pin one block, as a floating solve does
        reduced = pattern.reduced(free)
        t_build = time.perf_counter() - t

        t = time.perf_counter()
        kn, ks = model.spring_stiffness()
        D = face_frame_D(system.contacts.normals, kn, ks)
        K = pattern.to_csr(pattern.fill(contact_stiffness(system, D)))
        K_ff = reduced.matrix(K)
        t_assemble = time.perf_counter() - t

        solver = solver_cls()
        t = time.perf_counter()
        solver.factorize(K_ff)
        t_factor = time.perf_counter() - t
        # Refactor with new values in the same pattern: the analysis is reused.
        t = time.perf_counter()
        solver.factorize(K_ff)
        t_refactor = time.perf_counter() - t
        b = model.loads.ravel()[reduced.free]
        t = time.perf_counter()
        x = solver.solve(b)
        t_solve = time.perf_counter() - t
        res = float(np.linalg.norm(K_ff @ x - b) / np.linalg.norm(b))
        for k, v in (
            ("build", t_build),
            ("assemble", t_assemble),
            ("factor", t_factor),
            ("refactor", t_refactor),
            ("solve", t_solve),
            ("residual", res),
        ):
            runs.setdefault(k, []).append(v)
    out = {k: statistics.median(v) for k, v in runs.items()}
    out["n_blocks"] = n**3
    out["n_dofs"] = 6 * n**3
    out["nnz_K"] = int(K_ff.nnz)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[15, 25, 35])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--out", type=Path, default=Path("out"))
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    print(f"BLAS under CHOLMOD: {system_blas_kind()}")
    rows = []
    for n in args.sizes:
        r = time_stages(n, CholmodSolver, args.repeat)
        r["backend"] = "cholmod"
        rows.append(r)
        print(f"n={n}: {r}", flush=True)
    n0 = min(args.sizes)
    lu = time_stages(n0, ScipyDirectSolver, args.repeat)
    lu["backend"] = "superlu"
    rows.append(lu)
    chol0 = next(r for r in rows if r["n_blocks"] == n0**3 and r["backend"] == "cholmod")

    print()
    print(f"Medians of {args.repeat} runs (seconds); BLAS: {system_blas_kind()}")
    print()
    print("| blocks | DOFs | nnz(K_ff) | backend | build | assemble | factor | refactor | solve |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['n_blocks']:,} | {r['n_dofs']:,} | {r['nnz_K']:,} | {r['backend']} | "
            f"{r['build']:.3f} | {r['assemble']:.3f} | {r['factor']:.3f} | {r['refactor']:.3f} | "
            f"{r['solve']:.3f} |"
        )
    print()
    print(f"SuperLU / CHOLMOD factor time at {n0}³ blocks: {lu['factor'] / chol0['factor']:.1f}x")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench_direct.json").write_text(json.dumps(rows, indent=2))
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        ch = [r for r in rows if r["backend"] == "cholmod"]
        nd = [r["n_dofs"] for r in ch]
        fig, ax = plt.subplots(figsize=(6, 4))
        for key in ("build", "assemble", "factor", "solve"):
            ax.loglog(nd, [r[key] for r in ch], "o-", label=key)
        ax.set(xlabel="DOFs", ylabel="median seconds", title="CHOLMOD direct solve stages")
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.out / "bench_direct.png", dpi=120)
    except ImportError:
        pass
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
