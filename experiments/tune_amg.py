"""AMG tuning evidence: setup, solve and iterations of each pyamg option on ffdem's operator.

For every variant (one change against :data:`ffdem.solvers.amg.DEFAULTS`),
the linear system ``K_ff u = F`` of a scene is built once, and then a fresh
:class:`~ffdem.solvers.amg.AMGSolver` (aggregate reuse off) is set up and
solved to ``--tol`` ``--repeat`` times; the table gives the medians of the
setup time, the solve time and the CG iterations, with the operator
complexity. Variants are timed in the same run, interleaved round by round,
so that load on a shared machine hits them alike.

Scenes come from :mod:`ffdem.benchmarks.scenes`: by default the seed scene
(35³ blocks, ν = 0.3, Boussinesq tractions, floating) and the layered scene
with a 10⁶ joint-stiffness contrast at about 10⁴ blocks.

An option that a variant sets explicitly is not replaced by the
anisotropic-lattice rule (``DEFAULTS["anisotropic"]``); the rule's other
options still apply on the 10:1 flat-block scene (``anisotropic off`` turns
it off; ``--no-anisotropic`` adds ``anisotropic={}`` to every variant that
does not set it, which measures each variant against the options of before).

Run ``python -m experiments.tune_amg`` (``--scene seed:35^3 layered:1e4``,
``--variants baseline theta=0.25 ...``, ``--repeat 3``). Prints a markdown
table per scene and writes ``out/tune_amg.json``.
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
import scipy.sparse as sp

from ffdem.benchmarks.scenes import SIZES, build_scene, linear_system
from ffdem.errors import ConvergenceError
from ffdem.solvers.amg import DEFAULTS, AMGSolver

_BGS = "block_gauss_seidel"
#: One change against DEFAULTS per variant (the name says what changed).
VARIANTS: dict[str, dict[str, Any]] = {
    "baseline": {},
    # coarse solver and coarse size
    "coarse=pinv": {"coarse_solver": "pinv"},
    "coarse=cholesky": {"coarse_solver": "cholesky"},
    "max_coarse=50": {"max_coarse": 50},
    "max_coarse=200": {"max_coarse": 200},
    "max_coarse=1000": {"max_coarse": 1000},
    "max_coarse=2000": {"max_coarse": 2000},
    # near-nullspace improvement
    "improve=default": {
        "improve_candidates": [("block_gauss_seidel", {"sweep": "symmetric", "iterations": 4})]
    },
    # strength of connection
    "strength=symmetric(0)": {"strength": ("symmetric", {"theta": 0.0})},
    "strength=symmetric(0.01)": {"strength": ("symmetric", {"theta": 0.01})},
    "strength=symmetric(0.1)": {"strength": ("symmetric", {"theta": 0.1})},
    "strength=symmetric(0.25)": {"strength": ("symmetric", {"theta": 0.25})},
    "strength=evolution": {"strength": "evolution"},
    "strength=stiffness(0.02)": {"strength": ("stiffness", {"theta": 0.02})},
    "strength=stiffness(0.1)": {"strength": ("stiffness", {"theta": 0.1})},
    "strength=stiffness(0.2)": {"strength": ("stiffness", {"theta": 0.2})},
    # the anisotropic-lattice rule (ffdem.solvers.amg.ANISOTROPIC) off, and its parts
    "anisotropic off": {"anisotropic": {}},
    "anisotropic theta only": {"anisotropic": {"strength": ("stiffness", {"theta": 0.02})}},
    "anisotropic max_coarse only": {"anisotropic": {"max_coarse": 2000}},
    "anisotropic theta + block GS x2 finest": {
        "anisotropic": {
            "strength": ("stiffness", {"theta": 0.02}),
            "presmoother": [(_BGS, {"sweep": "symmetric", "iterations": 2}), _BGS],
            "postsmoother": [(_BGS, {"sweep": "symmetric", "iterations": 2}), _BGS],
        }
    },
    "P-filter never": {"filter_weak_fraction": 2.0},
    "P-filter always": {"filter_weak_fraction": 0.0},
    # relaxation
    "smoother=block GS fwd/bwd": {
        "presmoother": (_BGS, {"sweep": "forward", "iterations": 1}),
        "postsmoother": (_BGS, {"sweep": "backward", "iterations": 1}),
    },
    "smoother=block GS x2": {
        "presmoother": (_BGS, {"sweep": "symmetric", "iterations": 2}),
        "postsmoother": (_BGS, {"sweep": "symmetric", "iterations": 2}),
    },
    "smoother=block GS x2 finest": {
        "presmoother": [
            (_BGS, {"sweep": "symmetric", "iterations": 2}),
            (_BGS, {"sweep": "symmetric", "iterations": 1}),
        ],
        "postsmoother": [
            (_BGS, {"sweep": "symmetric", "iterations": 2}),
            (_BGS, {"sweep": "symmetric", "iterations": 1}),
        ],
    },
    "smoother=block GS x2 pre finest": {
        "presmoother": [
            (_BGS, {"sweep": "symmetric", "iterations": 2}),
            (_BGS, {"sweep": "symmetric", "iterations": 1}),
        ],
    },
    "smoother=block GS x3 finest": {
        "presmoother": [
            (_BGS, {"sweep": "symmetric", "iterations": 3}),
            (_BGS, {"sweep": "symmetric", "iterations": 1}),
        ],
        "postsmoother": [
            (_BGS, {"sweep": "symmetric", "iterations": 3}),
            (_BGS, {"sweep": "symmetric", "iterations": 1}),
        ],
    },
    "smoother=block GS x2 coarse": {
        "presmoother": [
            (_BGS, {"sweep": "symmetric", "iterations": 1}),
            (_BGS, {"sweep": "symmetric", "iterations": 2}),
        ],
        "postsmoother": [
            (_BGS, {"sweep": "symmetric", "iterations": 1}),
            (_BGS, {"sweep": "symmetric", "iterations": 2}),
        ],
    },
    "smoother=chebyshev": {
        "presmoother": ("chebyshev", {"degree": 3}),
        "postsmoother": ("chebyshev", {"degree": 3}),
    },
    "P-smooth omega=1": {"smooth": ("jacobi", {"omega": 1.0})},
    "P-smooth omega=1.6": {"smooth": ("jacobi", {"omega": 1.6})},
    "P-smooth weighting=block": {"smooth": ("jacobi", {"omega": 4.0 / 3.0, "weighting": "block"})},
    "smoother=point GS": {
        "presmoother": ("gauss_seidel", {"sweep": "symmetric", "iterations": 1}),
        "postsmoother": ("gauss_seidel", {"sweep": "symmetric", "iterations": 1}),
    },
    "smoother=jacobi": {"presmoother": "jacobi", "postsmoother": "jacobi"},
    "smoother=block jacobi": {"presmoother": "block_jacobi", "postsmoother": "block_jacobi"},
    # prolongation smoothing
    "P-smooth weighting=local": {"smooth": ("jacobi", {"omega": 4.0 / 3.0, "weighting": "local"})},
    "P-smooth energy": {"smooth": ("energy", {"krylov": "cg", "maxiter": 2, "degree": 1})},
    "P-smooth none": {"smooth": None},
}


def run_variant(
    A: sp.bsr_matrix,
    B: np.ndarray,
    b: np.ndarray,
    options: dict[str, Any],
    tol: float,
    maxiter: int = 150,
) -> dict[str, Any]:
    """One fresh setup and solve; seconds, iterations and hierarchy data."""
    solver = AMGSolver(tol=tol, maxiter=maxiter, reuse_aggregates=False, **options)
    t = time.perf_counter()
    solver.factorize(A, near_nullspace=B)
    t_setup = time.perf_counter() - t
    t = time.perf_counter()
    try:
        solver.solve(b)
        ok = True
    except ConvergenceError:
        ok = False
    t_solve = time.perf_counter() - t
    return {
        "setup": t_setup,
        "solve": t_solve,
        "iterations": int(solver.info["iterations"]),
        "residual": float(solver.info["residual"]),
        "converged": ok,
        "levels": solver.info["levels"],
        "operator_complexity": solver.info["operator_complexity"],
        "coarse_size": solver.info["coarse_size"],
    }


def tune_scene(
    label: str, names: list[str], tol: float, repeat: int, maxiter: int = 150
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Time every variant on one scene (``"scene:size"``), interleaved over ``repeat`` rounds."""
    scene, size = label.split(":")
    model = build_scene(scene, SIZES[size] if size in SIZES else int(size))
    A, B, b = linear_system(model)
    meta = {"scene": scene, "size": size, "n_blocks": model.system.n_blocks, "n_dofs": A.shape[0]}
    runs: dict[str, list[dict[str, Any]]] = {n: [] for n in names}
    for r in range(repeat):
        for name in names:
            np.random.seed(r)  # noqa: NPY002 - pyamg's spectral-radius estimate starts from a random vector
            runs[name].append(run_variant(A, B, b, VARIANTS[name], tol, maxiter))
            print(f"  {label} round {r + 1}: {name}: {runs[name][-1]}", flush=True)
    rows = []
    for name in names:
        rs = runs[name]
        rows.append(
            {
                "variant": name,
                "setup": statistics.median(x["setup"] for x in rs),
                "solve": statistics.median(x["solve"] for x in rs),
                "total": statistics.median(x["setup"] + x["solve"] for x in rs),
                "iterations": statistics.median(x["iterations"] for x in rs),
                "converged": all(x["converged"] for x in rs),
                "levels": rs[0]["levels"],
                "operator_complexity": rs[0]["operator_complexity"],
                "coarse_size": rs[0]["coarse_size"],
                "runs": rs,
            }
        )
    return meta, rows


def markdown(meta: dict[str, Any], rows: list[dict[str, Any]], tol: float, repeat: int) -> str:
    """The table of one scene, with times relative to the baseline of the same run."""
    base = next((r for r in rows if r["variant"] == "baseline"), rows[0])
    lines = [
        f"{meta['scene']} scene, {meta['n_blocks']:,} blocks ({meta['n_dofs']:,} DOFs), "
        f"tol {tol:g}, medians of {repeat}:",
        "",
        "| variant | setup (s) | solve (s) | total (s) | total / baseline | iterations "
        "| levels | op. complexity | coarse DOFs |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        it = f"{r['iterations']:g}" + ("" if r["converged"] else " (not converged)")
        lines.append(
            f"| {r['variant']} | {r['setup']:.2f} | {r['solve']:.2f} | {r['total']:.2f} | "
            f"{r['total'] / base['total']:.2f} | {it} | {r['levels']} | "
            f"{r['operator_complexity']:.2f} | {r['coarse_size']} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Command line: see the module docstring."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--scene", nargs="+", default=["seed:35^3", "layered:1e4"])
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--tol", type=float, default=1e-8)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--maxiter", type=int, default=150, help="CG cap (slow variants stop)")
    parser.add_argument("--out", type=Path, default=Path("out"))
    parser.add_argument(
        "--no-anisotropic", action="store_true", help="anisotropic={} in every variant"
    )
    args = parser.parse_args(argv)
    if args.no_anisotropic:
        for options in VARIANTS.values():
            options.setdefault("anisotropic", {})
    logging.basicConfig(level=logging.WARNING)
    print(f"DEFAULTS: {DEFAULTS}")
    report = []
    tables = []
    for label in args.scene:
        meta, rows = tune_scene(label, args.variants, args.tol, args.repeat, args.maxiter)
        report.append({**meta, "tol": args.tol, "repeat": args.repeat, "rows": rows})
        tables.append(markdown(meta, rows, args.tol, args.repeat))
    print()
    print("\n\n".join(tables))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "tune_amg.json").write_text(json.dumps(report, indent=2))
    (args.out / "tune_amg.md").write_text("\n\n".join(tables) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
