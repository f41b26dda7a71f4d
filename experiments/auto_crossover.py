"""Where ``method="auto"`` switches from direct to AMG on the seed geometry.

Prints, for the seed cube at n³ blocks, the factor cost that
:func:`ffdem.solvers.choice.estimate_factor` predicts (flops per DOF) and the
wall time of one direct and one AMG (tol 1e-8) solve, measured in the same run,
so that :data:`ffdem.solvers.choice.FLOPS_PER_DOF_LIMIT` can be checked
against the crossover. Run ``python -m experiments.auto_crossover``.
"""

from __future__ import annotations

import statistics
import time

import ffdem
from ffdem.analyses.common import prepare
from ffdem.assembly import stiffness_pattern
from ffdem.solvers.choice import FLOPS_PER_DOF_LIMIT, estimate_factor
from ffdem.validation.boussinesq import Case, build_model


def _time(model: ffdem.Model, method: str, repeat: int = 3) -> float:
    times = []
    for _ in range(repeat):
        model.solver_cache.clear()  # a fresh factor / hierarchy each time
        t = time.perf_counter()
        ffdem.solve(model, method=method)
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> int:
    print(f"FLOPS_PER_DOF_LIMIT = {FLOPS_PER_DOF_LIMIT:.3g}")
    print("| n | blocks | estimated flops/DOF | direct (s) | AMG 1e-8 (s) | auto picks |")
    print("|---|---|---|---|---|---|")
    for n in (7, 11, 15, 21, 25):
        m = build_model(Case(n=n, nu=0.3))
        red = stiffness_pattern(m.system).reduced_blocks(prepare(m).free_mask)
        k = len(red.blocks)
        est = estimate_factor(red.graph())
        per_dof = est.flops / est.n_dofs
        td, ta = _time(m, "direct"), _time(m, "amg")
        pick = ffdem.solve(m).info["auto"]["method"]
        print(f"| {n} | {k + 1} | {per_dof:.3g} | {td:.3f} | {ta:.3f} | {pick} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
