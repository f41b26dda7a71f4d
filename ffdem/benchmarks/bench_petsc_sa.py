"""GAMG against ffdem's own distributed hierarchy (``petsc_solver="sa"``) on the benchmark scenes.

The four scenes of :mod:`ffdem.benchmarks.scenes` (the seed cube, the column
under inclined gravity, the layered lattice with a 10⁶ stiffness contrast and
the 10:1 flat blocks), each solved with ``method="petsc"`` to ``tol=1e-8`` on
P ranks, replicated model (every rank builds the scene), by CG + GAMG and by
CG + ffdem's smoothed aggregation in PCMG (docs/petsc.md, "ffdem's own
distributed hierarchy"). Per scene and solver: CG iterations (restarts
included), the set-up and the whole ``ffdem.solve`` in seconds (rank 0), and
the largest difference of the two answers relative to the largest DOF.

``python -m ffdem.benchmarks.bench_petsc_sa --blocks 1e4 --ranks 2`` launches
``mpiexec -n 2`` once (run it without mpiexec) and prints a markdown table;
writes ``out/bench_petsc_sa_<blocks>_<P>.json``. The times depend on the
machine's load (the load average is printed); compare the two solvers of one
run.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from .mpirun import mpiexec
from .scenes import SCENES

ROOT = Path(__file__).resolve().parents[2]
SOLVERS = ("gamg", "sa")


def worker(blocks: int, out: Path) -> None:
    """Run under mpiexec: every scene with both solvers; rank 0 writes the rows."""
    from mpi4py import MPI

    import ffdem

    from .scenes import build_scene

    comm = MPI.COMM_WORLD
    rows = []
    for scene in SCENES:
        model = build_scene(scene, blocks)
        dofs = {}
        for solver in SOLVERS:
            comm.Barrier()
            row = {"scene": scene, "blocks": model.system.n_blocks, "ranks": comm.size,
                   "solver": solver}  # fmt: skip
            t = time.perf_counter()
            try:
                r = ffdem.solve(model, method="petsc", petsc_solver=solver, tol=1e-8)
            except ffdem.SolverError as exc:  # a solver that fails is a result, not a crash
                rows.append({**row, "error": str(exc)})
                continue
            row.update(total=time.perf_counter() - t, iterations=int(r.iterations),
                       restarts=int(r.info.get("restarts", 0)), setup=r.timings["setup"],
                       residual=float(r.info["residual"]),
                       levels=(r.info.get("hierarchy") or {}).get("block_rows"))  # fmt: skip
            dofs[solver] = r.dofs
            rows.append(row)
        if len(dofs) == 2:
            scale = float(np.abs(dofs["gamg"]).max())
            rows[-1]["difference"] = float(np.abs(dofs["sa"] - dofs["gamg"]).max() / scale)
    if comm.rank == 0:
        out.write_text(json.dumps(rows))


def table(rows: list[dict]) -> str:
    """Markdown table, one row per scene: both solvers side by side and their ratios."""
    head = (
        "| scene | blocks | P | CG its GAMG / sa | set-up GAMG / sa (s) | "
        "ffdem.solve GAMG / sa (s) | time sa / GAMG | sa levels (block rows) | difference "
        "| residual GAMG / sa | CG restarts GAMG / sa |"
    )
    lines = [head, "|---|---:|---:|---|---|---|---:|---|---:|---|---|"]
    for scene in dict.fromkeys(r["scene"] for r in rows):
        g, s = (next(r for r in rows if r["scene"] == scene and r["solver"] == k) for k in SOLVERS)

        def cell(key: str, fmt: str, pair: tuple = (g, s)) -> str:
            return " / ".join("failed" if "error" in r else fmt.format(r[key]) for r in pair)

        ratio = "–" if "error" in g or "error" in s else f"{s['total'] / g['total']:.2f}"
        diff = f"{s['difference']:.1e}" if "difference" in s else "–"
        lines.append(
            f"| {scene} | {g['blocks']:,} | {g['ranks']} | {cell('iterations', '{}')} "
            f"| {cell('setup', '{:.2f}')} | {cell('total', '{:.2f}')} | {ratio} "
            f"| {s.get('levels', '–')} | {diff} | {cell('residual', '{:.1e}')} "
            f"| {cell('restarts', '{}')} |"
        )
    for r in rows:
        if "error" in r:
            lines.append(f"\n{r['scene']}, {r['solver']}: {r['error']}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--worker", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--out", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--blocks", default="1e4", help="about this many blocks per scene")
    parser.add_argument("--ranks", type=int, default=2)
    parser.add_argument("--dir", type=Path, default=ROOT / "out", help="output folder")
    args = parser.parse_args(argv)
    if args.worker:
        worker(args.worker, args.out)
        return 0
    blocks = int(float(args.blocks))
    args.dir.mkdir(exist_ok=True)
    out = args.dir / f"bench_petsc_sa_{args.blocks}_{args.ranks}.json"
    print(f"load average at start: {os.getloadavg()[0]:.2f}")
    mpiexec(
        "ffdem.benchmarks.bench_petsc_sa", args.ranks, ["--worker", str(blocks), "--out", str(out)]
    )
    print(table(json.loads(out.read_text())))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
