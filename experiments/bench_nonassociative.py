"""Cost of the non-associative schemes on the Mohr–Coulomb seed cube.

Physics: the seed cube of :func:`ffdem.validation.nonlinear.seed_mohr_coulomb`
(n³ blocks, point load at the top centre, outer blocks clamped, Mohr–Coulomb
joints with φ = 30°, ψ = 0, c = T = 1 kPa kept after failure), solved in
``--steps`` equal load steps with each ``non_associative`` scheme in turn, in
one process (numba warmed up on a 5³ cube first). Printed per scheme: wall
time, Newton iterations, steps and the largest settlement, so that the schemes
can be compared as a ratio from one run (docs/nonlinear.md).

Run ``python -m experiments.bench_nonassociative --n 25``.
"""

from __future__ import annotations

import argparse
import time

import ffdem
from ffdem.analyses.options import NON_ASSOCIATIVE
from ffdem.validation import nonlinear


def main(argv: list[str] | None = None) -> int:
    """Command line: time every scheme on one seed cube and print one row each."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=25, help="blocks per side")
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--schemes", nargs="+", default=list(NON_ASSOCIATIVE), choices=NON_ASSOCIATIVE)
    p.add_argument("--method", default="auto")
    a = p.parse_args(argv)
    nonlinear.seed_mohr_coulomb(5, steps=2, warm_up=False)
    _, model, _ = nonlinear.seed_mohr_coulomb(a.n, steps=1, method=a.method, warm_up=False)
    print("scheme    time (s)  iterations  steps  max settlement (m)")
    for scheme in a.schemes:
        t = time.perf_counter()
        r = ffdem.solve(
            model, method=a.method, steps=a.steps, max_step=1.0 / a.steps, non_associative=scheme
        )
        dt = time.perf_counter() - t
        settle = float(-r.displacement[:, 2].min())
        print(f"{scheme:9s} {dt:8.2f}  {r.iterations:10d}  {len(r.history):5d}  {settle:.10e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
