"""The V-cycle: ffdem's numba cycle against pyamg's, in one run on one hierarchy.

The seed scene is built and its AMG hierarchy set up once (the default
options, ``hierarchy_dtype`` as given); then, interleaved ``--repeat`` times,
one V-cycle applied to the right-hand side by pyamg's own cycle
(``MultilevelSolver.__solve``), by :func:`ffdem.solvers.vcycle.v_cycle` without
numba (pyamg's smoothers, scipy's products) and with numba (the default),
and a whole CG solve with each of ffdem's two. All three cycles give the same
bits (checked here, and in tests/solvers/test_vcycle.py), so the CG iterations are
equal and the times compare like for like. Medians and ratios to pyamg's
cycle of the same run are printed; the ratios are what to quote on a shared
machine.

Run ``python -m experiments.bench_vcycle --blocks 35^3`` (``--dtype
float32``, ``--repeat 7``, ``--json out.json``).
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ffdem.benchmarks.scenes import SIZES


def _median_time(f: Callable[[], Any], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def measure(blocks: int, dtype: str = "float64", repeat: int = 5) -> dict[str, Any]:
    """Median seconds of one V-cycle (three ways) and of CG (two ways), one hierarchy."""
    from ffdem.benchmarks.scenes import build_scene, linear_system
    from ffdem.solvers.amg import AMGSolver
    from ffdem.solvers.vcycle import v_cycle

    A, B, b = linear_system(build_scene("seed", blocks))
    solver = AMGSolver(tol=1e-8, hierarchy_dtype=dtype)
    solver.factorize(A, near_nullspace=B)
    ml = solver._ml
    cycle = ml._MultilevelSolver__solve

    def pyamg_cycle() -> np.ndarray:
        x = np.zeros_like(b)
        cycle(0, x, b, "V", 1)
        return x

    ours, plain = v_cycle(ml, True), v_cycle(ml, False)
    same = bool(np.array_equal(ours @ b, pyamg_cycle()) and np.array_equal(plain @ b, ours @ b))
    rec: dict[str, Any] = {"blocks": int(A.shape[0] // 6), "dtype": dtype, "repeat": repeat}
    rec["levels"] = len(ml.levels)
    rec["fast_levels"] = int(ours.cycle.fast_levels)
    rec["same_bits"] = same
    rec["vcycle_pyamg_s"] = _median_time(pyamg_cycle, repeat)
    rec["vcycle_plain_s"] = _median_time(lambda: plain @ b, repeat)
    rec["vcycle_numba_s"] = _median_time(lambda: ours @ b, repeat)
    for key, use in (("cg_plain_s", False), ("cg_numba_s", True)):
        solver.use_numba, solver._M = use, None

        def cg() -> None:
            solver.solve(b)

        rec[key] = _median_time(cg, max(1, repeat // 2))
        rec[key.replace("_s", "_iterations")] = int(solver.info["iterations"])
    rec["vcycle_ratio"] = rec["vcycle_numba_s"] / rec["vcycle_pyamg_s"]
    rec["cg_ratio"] = rec["cg_numba_s"] / rec["cg_plain_s"]
    return rec


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: see the module docstring."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--blocks", default="35^3", choices=list(SIZES), help="scene size")
    parser.add_argument("--dtype", default="float64", choices=("float64", "float32"))
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    rec = measure(SIZES[args.blocks], args.dtype, args.repeat)
    print(
        f"seed, {rec['blocks']:,} blocks, {rec['dtype']} hierarchy, {rec['levels']} levels "
        f"({rec['fast_levels']} on the numba path), same bits: {rec['same_bits']}\n"
        f"V-cycle: pyamg {rec['vcycle_pyamg_s']:.4f} s, ffdem without numba "
        f"{rec['vcycle_plain_s']:.4f} s, ffdem {rec['vcycle_numba_s']:.4f} s "
        f"(ratio to pyamg {rec['vcycle_ratio']:.2f})\n"
        f"CG: without numba {rec['cg_plain_s']:.3f} s ({rec['cg_plain_iterations']} its), "
        f"ffdem {rec['cg_numba_s']:.3f} s ({rec['cg_numba_iterations']} its), "
        f"ratio {rec['cg_ratio']:.2f}"
    )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rec, indent=1))
    return 0 if rec["same_bits"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
