"""The operation-count benchmark of the Mohr–Coulomb seed cube (experiments/newton_counts.py).

Why: docs/nonlinear.md judges the Newton speed-ups by these counts (they do not
depend on the machine's load), so the counting must see every V-cycle and law
evaluation, attribute them to the right solve, and leave the library unpatched.
"""

from __future__ import annotations

from experiments import newton_counts
from ffdem.assembly import joints
from ffdem.solvers import amg


def test_counts_at_coarse_size() -> None:
    v_cycle, evaluate = amg.v_cycle, joints.evaluate
    c = newton_counts.counts(7)
    assert amg.v_cycle is v_cycle and joints.evaluate is evaluate  # restored
    # An elastic AMG solve: V-cycles and no law; Newton: at least one law
    # evaluation per load step, and one V-cycle per Krylov iteration at least.
    assert c["elastic_amg"]["v_cycles"] > 0 and c["elastic_amg"]["law_evaluations"] == 0
    assert c["newton"]["law_evaluations"] >= len(c["per_step"]) == 10
    assert c["newton"]["v_cycles"] >= c["krylov_iterations"]
    assert c["newton_iterations"] == sum(it for it, _ in c["per_step"])
