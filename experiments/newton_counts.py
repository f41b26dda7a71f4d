"""Operation counts of the Mohr–Coulomb seed cube's Newton solve (no timing).

The Newton-time target of docs/nonlinear.md ("Linear solves inside Newton") is
judged on a shared machine by counts that do not depend on its load: how many
AMG V-cycles and how many evaluations of the joint law (the return mapping at
every contact point) each of the three solves of
:func:`ffdem.validation.nonlinear.seed_mohr_coulomb` takes (the elastic solve
with ``method="auto"``, the elastic AMG solve, the Newton solve), and the
Newton and Krylov iterations of the last.

The counts come from wrapping ``ffdem.solvers.amg.v_cycle`` (each application
of the returned operator is one V-cycle) and ``ffdem.assembly.joints.evaluate``
for the duration of the run; both are restored afterwards.

Run ``python -m experiments.newton_counts --n 25`` (or 35).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import scipy.sparse.linalg as spla


@contextmanager
def _counting() -> Iterator[dict[str, int]]:
    """Count V-cycle applications and law evaluations while the block runs."""
    from ffdem.assembly import joints
    from ffdem.solvers import amg

    count = {"v_cycles": 0, "law_evaluations": 0}
    v_cycle, evaluate = amg.v_cycle, joints.evaluate

    def counted_v_cycle(ml: Any, *args: Any, **kwargs: Any) -> spla.LinearOperator:
        op = v_cycle(ml, *args, **kwargs)

        def apply(b: Any) -> Any:
            count["v_cycles"] += 1
            return op.matvec(b)

        return spla.LinearOperator(op.shape, matvec=apply, dtype=op.dtype)

    def counted_evaluate(*args: Any, **kwargs: Any) -> Any:
        count["law_evaluations"] += 1
        return evaluate(*args, **kwargs)

    amg.v_cycle, joints.evaluate = counted_v_cycle, counted_evaluate
    try:
        yield count
    finally:
        amg.v_cycle, joints.evaluate = v_cycle, evaluate


def counts(n: int = 25) -> dict[str, Any]:
    """The counts of the three solves of the n³ Mohr–Coulomb seed case.

    Returns
    -------
    dict
        ``elastic_auto``, ``elastic_amg``, ``newton``: each ``{"v_cycles",
        "law_evaluations"}``; ``newton_iterations``, ``krylov_iterations``
        and ``per_step`` ((iterations, Krylov iterations) per load step).
    """
    import ffdem
    from ffdem.validation import nonlinear

    nonlinear.seed_mohr_coulomb(5, warm_up=False)  # numba compiled or loaded first
    solve: Callable[..., Any] = ffdem.solve
    per_solve: list[dict[str, int]] = []
    with _counting() as count:

        def counted_solve(*args: Any, **kwargs: Any) -> Any:
            start = dict(count)
            try:
                return solve(*args, **kwargs)
            finally:
                per_solve.append({k: count[k] - start[k] for k in count})

        nonlinear.ffdem.solve = counted_solve
        try:
            key, _, result = nonlinear.seed_mohr_coulomb(n, warm_up=False)
        finally:
            nonlinear.ffdem.solve = solve
    names = ("elastic_auto", "elastic_amg", "newton")
    return {
        "n": n,
        **dict(zip(names, per_solve[-3:], strict=True)),
        "newton_iterations": key["newton_iterations"],
        "krylov_iterations": key["krylov_iterations"],
        "per_step": [(h["iterations"], h.get("krylov_iterations", 0)) for h in result.history],
    }


def main(argv: list[str] | None = None) -> int:
    """Print the counts as JSON."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=25, help="blocks per side")
    args = p.parse_args(argv)
    print(json.dumps(counts(args.n), indent=1))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
