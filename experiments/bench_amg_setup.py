"""AMG set-up benchmark: the lean set-up against pyamg's, iterations and peak memory.

For each scene of :mod:`ffdem.benchmarks.bench_solvers` (seed cube, layered
10⁶ contrast, 10:1 flat blocks, slender column) and each size, the linear
system ``K_ff u = F`` is built as ``ffdem.solve(method="amg")`` builds it,
and three set-up paths of :class:`~ffdem.solvers.amg.AMGSolver` (aggregate
reuse off, so aggregation is timed too) are compared:

``pyamg``
    ``setup="pyamg"``: ``pyamg.smoothed_aggregation_solver`` on ffdem's
    stiffness aggregates (the reference path).
``fast``
    ``setup="fast"``: ffdem's set-up on 6 × 6 BSR blocks (numba kernels when
    numba is installed).
``fast32``
    ``setup="fast", hierarchy_dtype="float32"``: the same, with coarse
    operators, P and R stored in float32 under a float64 CG.

Each case (scene, size, path, round) runs in a fresh child process, so that
its peak RSS (``ru_maxrss``) is its own; the child first sets up a small
scene on the same path (numba's cache load and pyamg's imports are not
timed), then times ``--repeat`` set-ups and solves once to the scene's
tolerance (:data:`SCENE_TOL`). Rounds are interleaved (pyamg, fast, fast32,
pyamg, ...) so that load on a shared machine hits the paths alike; the
set-up ratio ``fast / pyamg`` is taken per round and its median reported.
Iteration counts are deterministic up to pyamg's random start of the
spectral-radius estimate (seeded here), so they can be measured on a loaded
machine; times cannot: quote them only as ratios of one run, with the load
stated (the JSON records the load average).

Run ``python -m experiments.bench_amg_setup`` (``--scenes seed layered``,
``--sizes 1e3 1e4``, ``--rounds 3``, ``--repeat 1``). Prints a markdown table
and writes ``out/bench_amg_setup.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

#: The repository root, which holds the ``experiments`` package.
ROOT = Path(__file__).resolve().parents[1]

#: The set-up paths compared: AMGSolver keyword arguments.
PATHS: dict[str, dict[str, Any]] = {
    "pyamg": {"setup": "pyamg"},
    "fast": {"setup": "fast"},
    "fast32": {"setup": "fast", "hierarchy_dtype": "float32"},
}
SCENES = ("seed", "layered", "elongated", "column")
#: CG tolerance per scene: 1e-8, except the layered scene, whose residual floor
#: ``eps ‖|K| |u|‖ / ‖F‖`` is 6e-8 at 10⁴ blocks and 2.8e-7 at 10⁵
#: (ffdem.benchmarks.bench_solvers), so 1e-8 cannot be reached there.
SCENE_TOL = {"seed": 1e-8, "layered": 1e-6, "elongated": 1e-8, "column": 1e-8}


def run_case(scene: str, blocks: int, path: str, repeat: int) -> dict[str, Any]:
    """One child's measurement: set-up times, iterations, hierarchy bytes, peak RSS."""
    from ffdem.benchmarks.runner import _rss_now
    from ffdem.benchmarks.scenes import build_scene, linear_system
    from ffdem.solvers import amg_setup
    from ffdem.solvers.amg import AMGSolver

    kw = PATHS[path]
    # Warm-up (imports, numba's cache) on a small scene with every kernel in use:
    # several levels, with and without filtered smoothing.
    A0, B0, _ = linear_system(build_scene("column", 300))
    for weak in (2.0, 0.0):
        AMGSolver(reuse_aggregates=False, max_coarse=10, filter_weak_fraction=weak, **kw).factorize(
            A0, near_nullspace=B0
        )
    del A0, B0
    A, B, b = linear_system(build_scene(scene, blocks))
    rss_system = _rss_now()
    times = []
    tol = SCENE_TOL[scene]
    solver = AMGSolver(tol=tol, maxiter=300, reuse_aggregates=False, **kw)
    for _ in range(repeat):
        amg_setup.seed_spectral_estimate(
            0
        )  # pyamg's spectral-radius estimate starts from a random vector
        solver = AMGSolver(tol=tol, maxiter=300, reuse_aggregates=False, **kw)
        t = time.perf_counter()
        solver.factorize(A, near_nullspace=B)
        times.append(time.perf_counter() - t)
    t = time.perf_counter()
    x = solver.solve(b)
    t_solve = time.perf_counter() - t
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    n = A.shape[0]
    return {
        "scene": scene,
        "blocks": n // 6,
        "dofs": n,
        "path": path,
        "tol": tol,
        "setup_s": statistics.median(times),
        "solve_s": t_solve,
        "iterations": int(solver.info["iterations"]),
        "residual": float(np.linalg.norm(b - A @ x) / np.linalg.norm(b)),
        "levels": int(solver.info["levels"]),
        "operator_complexity": float(solver.info["operator_complexity"]),
        "hierarchy_bytes": int(solver.info["hierarchy_bytes"]),
        "matrix_bytes": int(A.data.nbytes + A.indices.nbytes + A.indptr.nbytes),
        "rss_after_system_bytes": int(rss_system),
        "peak_rss_bytes": int(peak),
        "peak_rss_per_dof": peak / n,
        "rss_growth_per_dof": (peak - rss_system) / n,
    }


def _child(scene: str, blocks: int, path: str, repeat: int) -> dict[str, Any]:
    cmd = [sys.executable, "-m", "experiments.bench_amg_setup", "--case"]
    cmd += [f"{scene}:{blocks}:{path}", "--repeat", str(repeat)]
    # The child finds ``experiments`` (the repository root) whatever its working directory.
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    out = subprocess.run(cmd, capture_output=True, text=True, check=False, env=env)
    if out.returncode != 0:
        return {"scene": scene, "path": path, "error": out.stderr[-2000:]}
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


def run_suite(
    scenes: Sequence[str], sizes: Sequence[int], rounds: int, repeat: int
) -> list[dict[str, Any]]:
    """Every (scene, size): ``rounds`` interleaved rounds of every path, summarised."""
    rows = []
    for scene in scenes:
        for blocks in sizes:
            recs: dict[str, list[dict[str, Any]]] = {p: [] for p in PATHS}
            for _ in range(rounds):
                for path in PATHS:
                    recs[path].append(_child(scene, blocks, path, repeat))
            failed = [r for rs in recs.values() for r in rs if "error" in r]
            if failed:
                rows.append({"scene": scene, "size": blocks, "error": failed[0]["error"]})
                continue
            row: dict[str, Any] = {"scene": scene, "blocks": recs["pyamg"][0]["blocks"]}
            for path, rs in recs.items():
                row[f"{path}_iterations"] = rs[0]["iterations"]
                row[f"{path}_setup_s"] = statistics.median(r["setup_s"] for r in rs)
                row[f"{path}_solve_s"] = statistics.median(r["solve_s"] for r in rs)
                row[f"{path}_hierarchy_bytes"] = rs[0]["hierarchy_bytes"]
                row[f"{path}_peak_rss_per_dof"] = max(r["peak_rss_per_dof"] for r in rs)
                row[f"{path}_rss_growth_per_dof"] = max(r["rss_growth_per_dof"] for r in rs)
                row[f"{path}_operator_complexity"] = rs[0]["operator_complexity"]
            for path in ("fast", "fast32"):
                ratios = [
                    f["setup_s"] / p["setup_s"]
                    for f, p in zip(recs[path], recs["pyamg"], strict=True)
                ]
                row[f"{path}_setup_ratio"] = statistics.median(ratios)
            row["matrix_bytes_per_dof"] = (
                recs["pyamg"][0]["matrix_bytes"] / recs["pyamg"][0]["dofs"]
            )
            rows.append(row)
    return rows


def markdown(rows: list[dict[str, Any]]) -> str:
    """The table: iterations, set-up ratio and memory per path."""
    head = (
        "| scene | blocks | tol | iterations pyamg / fast / fast32 | set-up fast/pyamg | "
        "fast32/pyamg | set-up + solve s (medians) pyamg / fast / fast32 | "
        "hierarchy MB pyamg / fast / fast32 | peak RSS B/DOF pyamg / fast / fast32 "
        "| RSS growth in set-up+solve B/DOF pyamg / fast / fast32 |\n"
        "|---|---:|---:|---|---:|---:|---|---|---|---|\n"
    )
    lines = []
    for r in rows:
        if "error" in r:
            lines.append(
                f"| {r['scene']} | {r['size']} | failed: {r['error'][-80:]!r} | | | | | | | |"
            )
            continue
        its = " / ".join(str(r[f"{p}_iterations"]) for p in PATHS)
        mb = " / ".join(f"{r[f'{p}_hierarchy_bytes'] / 1e6:.1f}" for p in PATHS)
        rss = " / ".join(f"{r[f'{p}_peak_rss_per_dof']:.0f}" for p in PATHS)
        grow = " / ".join(f"{r[f'{p}_rss_growth_per_dof']:.0f}" for p in PATHS)
        secs = " / ".join(f"{r[f'{p}_setup_s']:.2f} + {r[f'{p}_solve_s']:.2f}" for p in PATHS)
        lines.append(
            f"| {r['scene']} | {r['blocks']} | {SCENE_TOL[r['scene']]:g} | {its} | "
            f"{r['fast_setup_ratio']:.2f} | "
            f"{r['fast32_setup_ratio']:.2f} | {secs} | {mb} | {rss} | {grow} |"
        )
    return head + "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: run the suite (or one ``--case`` in this process, for the parent)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="+", default=list(SCENES), choices=SCENES)
    ap.add_argument("--sizes", nargs="+", default=["1e3", "1e4"])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--out", type=Path, default=Path("out"))
    ap.add_argument("--case", help="scene:blocks:path, run in this process (JSON on stdout)")
    args = ap.parse_args(argv)
    if args.case:
        scene, blocks, path = args.case.split(":")
        print(json.dumps(run_case(scene, int(blocks), path, args.repeat)))
        return 0
    sizes = [int(float(s)) for s in args.sizes]
    rows = run_suite(args.scenes, sizes, args.rounds, args.repeat)
    table = markdown(rows)
    print(table)
    args.out.mkdir(parents=True, exist_ok=True)
    load = os.getloadavg()
    (args.out / "bench_amg_setup.json").write_text(
        json.dumps({"load_average": load, "rows": rows}, indent=1)
    )
    return 0 if all("error" not in r for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
