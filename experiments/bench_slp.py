"""ffdem's block kernels with and without LLVM's SLP vectoriser, in one run.

numba keeps LLVM's SLP (superword-level parallelism) vectoriser off by
default; ffdem compiles its AMG set-up and V-cycle kernels with it on
(:mod:`ffdem.solvers._slp`). This benchmark compiles a second, plain copy of
each kernel (numba's default ``njit`` of the same Python function) in the
same process, and times the two interleaved on the seed scene's own
operators: the fused symmetric Galerkin product of the first two levels, the
``A P`` product of the fine level, one symmetric block Gauss–Seidel sweep
and one product ``A x`` on the fine level. Packed or not, each lane does the
same operations in the same order, so the two copies give the same bits
(checked here on every call). Medians over ``--repeat`` and their ratios
(vectorised / plain) are printed; the ratios are what to quote on a shared
machine.

Run ``python -m experiments.bench_slp --blocks 35^3`` (``--repeat 7``,
``--json out.json``).
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ffdem.benchmarks.scenes import SIZES


def _operators(blocks: int) -> tuple[Any, list[tuple[Any, Any]]]:
    """The fine operator and ``(A_l, P_l)`` (float64) of the first two levels."""
    from ffdem.benchmarks.scenes import build_scene, linear_system
    from ffdem.solvers import amg_setup
    from ffdem.solvers.amg import AMGSolver

    A, B, _ = linear_system(build_scene("seed", blocks))
    A = amg_setup.as_bsr6(A)
    solver = AMGSolver(hierarchy_dtype="float64")
    solver.factorize(A, B)
    ml = solver._ml
    pairs = [(ml.levels[i].A, ml.levels[i].P) for i in range(min(2, len(ml.levels) - 1))]
    return ml, pairs


def _cases(ml: Any, pairs: list[tuple[Any, Any]]) -> dict[str, tuple[str, str, Callable]]:
    """name → (kernel module, kernel name, make-arguments function)."""
    from ffdem.solvers import amg_setup

    k = amg_setup._kernels()
    cases: dict[str, tuple[str, str, Callable]] = {}
    for lvl, (A, P) in enumerate(pairs):
        cp, cj = amg_setup.galerkin_pattern(A, P)
        nc = P.shape[1] // 6

        def gal(A=A, P=P, cp=cp, cj=cj, nc=nc) -> tuple:
            cx = np.zeros((cj.shape[0], 6, 6))
            return (A.indptr, A.indices, A.data, P.indptr, P.indices, P.data, cp, cj, nc, cx)

        cases[f"galerkin, level {lvl}"] = ("_amg_kernels", "galerkin_values_sym", gal)
    A, P = pairs[0]
    nc = P.shape[1] // 6
    qp, qj = k.bsr_spgemm_pattern(A.indptr, A.indices, P.indptr, P.indices, nc)

    def ap() -> tuple:
        cx = np.zeros((qj.shape[0], 6, 6))
        return (A.indptr, A.indices, A.data, P.indptr, P.indices, P.data, qp, qj, nc, cx)

    cases["A P, level 0"] = ("_amg_kernels", "bsr_spgemm_values", ap)
    A0 = ml.levels[0].A
    dinv = np.ascontiguousarray(ml.levels[0].presmoother.keywords["Dinv"])
    b = np.random.default_rng(0).standard_normal(A0.shape[0])

    def gs() -> tuple:
        return (A0.indptr, A0.indices, A0.data, np.zeros_like(b), b, dinv, 1, False)

    def mv() -> tuple:
        return (A0.indptr, A0.indices, A0.data, b, np.empty_like(b))

    cases["Gauss-Seidel sweep, level 0"] = ("_vcycle_kernels", "symmetric_sweeps", gs)
    cases["A x, level 0"] = ("_vcycle_kernels", "matvec", mv)
    return cases


def _time(f: Callable, args: tuple) -> float:
    t = time.perf_counter()
    f(*args)
    return time.perf_counter() - t


def run(blocks: int, repeat: int = 5) -> dict:
    """Interleaved medians of each kernel, vectorised and plain, with their ratios."""
    import importlib

    from numba import njit

    ml, pairs = _operators(blocks)
    out: dict[str, Any] = {"blocks": blocks, "repeat": repeat, "kernels": {}}
    for name, (module, kernel, make) in _cases(ml, pairs).items():
        fast = getattr(importlib.import_module(f"ffdem.solvers.{module}"), kernel)
        plain = njit(nogil=True, boundscheck=False)(fast.py_func)
        a1, a2 = make(), make()
        fast(*a1)
        plain(*a2)  # compile both; check the bits
        same = all(np.array_equal(x, y) for x, y in zip(a1, a2, strict=True))
        times: dict[str, list[float]] = {"slp": [], "plain": []}
        for _ in range(repeat):
            times["slp"].append(_time(fast, make()))
            times["plain"].append(_time(plain, make()))
        med = {key: float(np.median(v)) for key, v in times.items()}
        out["kernels"][name] = {**med, "ratio": med["slp"] / med["plain"], "same_bits": same}
    return out


def main(argv: list[str] | None = None) -> dict:
    """Command line: run, print a table, optionally write JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--blocks", default="35^3", help=f"seed size, one of {sorted(SIZES)}")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    result = run(SIZES[args.blocks], args.repeat)
    print(f"seed, {result['blocks']:,} blocks, medians of {args.repeat}")
    print("| kernel | SLP s | plain s | ratio | same bits |")
    print("|---|---:|---:|---:|---|")
    for name, r in result["kernels"].items():
        cells = f"{r['slp']:.4f} | {r['plain']:.4f} | {r['ratio']:.2f} | {r['same_bits']}"
        print(f"| {name} | {cells} |")
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
