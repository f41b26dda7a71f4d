"""AMG iterations with and without the anisotropic-lattice options, on every benchmark scene.

:data:`ffdem.solvers.amg.ANISOTROPIC` replaces the strength threshold and
the coarse size on lattices where at least
:data:`~ffdem.solvers.amg.FILTER_WEAK_FRACTION` of the fine connections are
weak (the 10:1 flat-block scene: 2/3). This script builds each scene's
``K_ff u = F`` once (as ``ffdem.solve(method="amg")`` does), sets up
:class:`~ffdem.solvers.amg.AMGSolver` with the defaults and, where the rule
fires, also with ``anisotropic={}`` (the options of before), solves to
``--tol`` (1e-6 on the layered scene, whose residual floor lies above 1e-8;
docs/performance.md) and prints per run: CG iterations, whether the rule
fired, the fine weak fraction, levels, operator complexity, coarse DOFs, the
nonzeros of the coarse LU factor, and smoother sweeps × levels (symmetric
block Gauss–Seidel sweeps per V-cycle summed over the smoothed levels,
weighted by each level's share of the fine nonzeros: the smoothing work of
one V-cycle in fine-level sweeps).

Run ``python -m experiments.anisotropy --scene elongated:1e5 seed:1e4 ...``;
the table is printed and written to ``out/anisotropy.md``. Timings are not
reported: the iterations and the operator sizes are what the rule changes.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from ffdem.benchmarks.scenes import SIZES, build_scene, linear_system
from ffdem.solvers.amg import AMGSolver

#: Tolerance per scene: the layered scene's 1e-8 lies below its residual floor.
TOLS = {"layered": 1e-6}


def _coarse_lu_nnz(ml: Any) -> int | None:
    """Nonzeros of the coarse ``splu`` factor (L + U), when the coarse solver keeps one."""
    lu = getattr(getattr(ml, "coarse_solver", None), "LU", None)
    if lu is None:
        return None
    return int(lu.L.nnz + lu.U.nnz)


def _sweeps(ml: Any) -> float:
    """Smoother sweeps per V-cycle over the smoothed levels, in fine-level nonzeros."""
    nnz0 = ml.levels[0].A.nnz
    total = 0.0
    for lvl in ml.levels[:-1]:
        sweeps = 0
        for fn in (lvl.presmoother, lvl.postsmoother):
            kw = getattr(fn, "keywords", {}) or {}
            sweeps += 2 * int(kw.get("iterations", 1)) if kw.get("sweep") == "symmetric" else 1
        total += sweeps * lvl.A.nnz / nnz0
    return total


def run(label: str, options: dict[str, Any], name: str) -> dict[str, Any]:
    """One set-up and solve of scene ``"scene:size"`` with these AMG options."""
    scene, size = label.split(":")
    model = build_scene(scene, SIZES[size] if size in SIZES else int(size))
    A, B, b = linear_system(model)
    tol = TOLS.get(scene, 1e-8)
    np.random.seed(0)  # noqa: NPY002 - the spectral-radius estimate starts from a random vector
    solver = AMGSolver(tol=tol, reuse_aggregates=False, **options)
    solver.factorize(A, near_nullspace=B)
    solver.solve(b)
    info = solver.info
    ml = solver._ml
    return {
        "scene": scene,
        "blocks": model.system.n_blocks,
        "variant": name,
        "tol": tol,
        "iterations": int(info["iterations"]),
        "anisotropic": bool(info["anisotropic"]),
        "weak": float(info["weak_fraction"]),
        "levels": int(info["levels"]),
        "operator_complexity": float(info["operator_complexity"]),
        "coarse": int(info["coarse_size"]),
        "lu_nnz": _coarse_lu_nnz(ml),
        "fine_nnz": int(ml.levels[0].A.nnz),
        "sweeps": _sweeps(ml),
    }


def row(r: dict[str, Any]) -> str:
    """One markdown table row."""
    lu = "-" if r["lu_nnz"] is None else f"{r['lu_nnz'] / r['fine_nnz']:.2f}"
    return (
        f"| {r['scene']} | {r['blocks']:,} | {r['variant']} | {r['tol']:g} | {r['iterations']} | "
        f"{'yes' if r['anisotropic'] else 'no'} ({r['weak']:.2f}) | {r['levels']} | "
        f"{r['operator_complexity']:.2f} | {r['coarse']:,} | {lu} | {r['sweeps']:.2f} |"
    )


HEADER = (
    "| scene | blocks | options | tol | iterations | rule fires (weak fraction) | levels "
    "| op. complexity | coarse DOFs | coarse LU nnz / fine nnz | sweeps × levels |\n"
    "|---|---|---|---|---|---|---|---|---|---|---|"
)


def main(argv: list[str] | None = None) -> int:
    """Command line: see the module docstring."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--scene", nargs="+", default=["elongated:1e3", "elongated:1e4"])
    parser.add_argument("--out", type=Path, default=Path("out"))
    args = parser.parse_args(argv)
    lines = [HEADER]
    print(HEADER, flush=True)
    for label in args.scene:
        r = run(label, {}, "default")
        lines.append(row(r))
        print(lines[-1], flush=True)
        if r["anisotropic"]:
            lines.append(row(run(label, {"anisotropic": {}}, "anisotropic={} (before)")))
            print(lines[-1], flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "anisotropy.md").write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
