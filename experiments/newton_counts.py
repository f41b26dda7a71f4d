"""Operation counts of the Mohr–Coulomb seed cube's Newton solve (no timing).

The Newton-time target of docs/nonlinear.md ("Linear solves inside Newton") is
judged on a shared machine by counts that do not depend on its load: how many
AMG V-cycles and how many evaluations of the joint law (the return mapping at
every contact point) each of the three solves of
:func:`ffdem.validation.nonlinear.seed_mohr_coulomb` takes (the elastic solve
with ``method="auto"``, the elastic AMG solve, the Newton solve), and the
Newton and Krylov iterations of the last.

The counts come from wrapping, for the duration of the run (all restored
afterwards): ``ffdem.solvers.amg.v_cycle`` (each application of the returned
operator is one V-cycle), ``ffdem.assembly.joints.evaluate`` (one law
evaluation: the return mapping at every point), ``_Problem.tangent`` (one
tangent formed), ``LocalPatch.__init__`` (one sparse LU of the patch around the
V-cycle), ``AMGSolver.factorize`` (one AMG set-up) and
``ffdem.solvers.choice.estimate_factor`` (one factor-cost estimate of
``method="auto"``).

Run ``python -m experiments.newton_counts --n 25`` (or 35); ``--cpu`` adds the
CPU time (``time.process_time``) of each solve and the ratio of the Newton
solve's to the elastic AMG solve's (the issue's ``time_ratio_amg`` without the
load of other processes; set ``OPENBLAS_NUM_THREADS=1``), and each solve's
system time and minor page faults (``getrusage``: fresh memory, zeroed by the
kernel on first touch, was a large part of the Newton solve's CPU time).
"""

from __future__ import annotations

import argparse
import json
import resource
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import scipy.sparse.linalg as spla


@contextmanager
def _counting() -> Iterator[dict[str, int]]:
    """Count the operations named in the module docstring while the block runs."""
    from ffdem.analyses import step
    from ffdem.assembly import joints
    from ffdem.solvers import amg, choice, krylov

    count = {
        "v_cycles": 0,
        "law_evaluations": 0,
        "tangents": 0,
        "patch_factors": 0,
        "amg_setups": 0,
        "factor_estimates": 0,
    }
    saved = (
        amg.v_cycle,
        joints.evaluate,
        step._Problem.tangent,
        krylov.LocalPatch.__init__,
        amg.AMGSolver.factorize,
        choice.estimate_factor,
    )
    v_cycle, evaluate, tangent, patch_init, factorize, estimate = saved

    def counted_v_cycle(ml: Any, *args: Any, **kwargs: Any) -> spla.LinearOperator:
        op = v_cycle(ml, *args, **kwargs)

        def apply(b: Any) -> Any:
            count["v_cycles"] += 1
            return op.matvec(b)

        return spla.LinearOperator(op.shape, matvec=apply, dtype=op.dtype)

    def counting(key: str, f: Callable[..., Any]) -> Callable[..., Any]:
        def counted(*args: Any, **kwargs: Any) -> Any:
            count[key] += 1
            return f(*args, **kwargs)

        return counted

    amg.v_cycle = counted_v_cycle
    joints.evaluate = counting("law_evaluations", evaluate)
    step._Problem.tangent = counting("tangents", tangent)  # type: ignore[method-assign]
    krylov.LocalPatch.__init__ = counting("patch_factors", patch_init)  # type: ignore[method-assign]
    amg.AMGSolver.factorize = counting("amg_setups", factorize)  # type: ignore[method-assign]
    choice.estimate_factor = counting("factor_estimates", estimate)
    try:
        yield count
    finally:
        amg.v_cycle, joints.evaluate = v_cycle, evaluate
        step._Problem.tangent = tangent  # type: ignore[method-assign]
        krylov.LocalPatch.__init__ = patch_init  # type: ignore[method-assign]
        amg.AMGSolver.factorize = factorize  # type: ignore[method-assign]
        choice.estimate_factor = estimate


def counts(n: int = 25, cpu: bool = False) -> dict[str, Any]:
    """The counts of the three solves of the n³ Mohr–Coulomb seed case.

    Parameters
    ----------
    n : int
        Blocks per side.
    cpu : bool
        Also give each solve's CPU time (s, ``time.process_time``) and
        ``cpu_ratio_amg``, the Newton solve's over the elastic AMG solve's.

    Returns
    -------
    dict
        ``elastic_auto``, ``elastic_amg``, ``newton``: each a dict of the
        counts of the module docstring; ``newton_iterations``,
        ``krylov_iterations``, ``per_step`` ((iterations, Krylov iterations)
        per load step), ``start_ratios`` (each step's force ratio at its
        start), ``max_settlement`` (m).
    """
    import ffdem
    from ffdem.validation import nonlinear

    nonlinear.seed_mohr_coulomb(5, warm_up=False)  # numba compiled or loaded first
    solve: Callable[..., Any] = ffdem.solve
    per_solve: list[dict[str, int]] = []
    with _counting() as count:

        def counted_solve(*args: Any, **kwargs: Any) -> Any:
            start = dict(count)
            t = time.process_time()
            r0 = resource.getrusage(resource.RUSAGE_SELF)
            try:
                return solve(*args, **kwargs)
            finally:
                r1 = resource.getrusage(resource.RUSAGE_SELF)
                spent = (
                    {
                        "cpu_s": round(time.process_time() - t, 3),
                        # of which in the kernel, mostly zeroing fresh pages
                        "sys_s": round(r1.ru_stime - r0.ru_stime, 3),
                        "minor_faults": r1.ru_minflt - r0.ru_minflt,
                    }
                    if cpu
                    else {}
                )
                per_solve.append({**{k: count[k] - start[k] for k in count}, **spent})

        nonlinear.ffdem.solve = counted_solve
        try:
            key, _, result = nonlinear.seed_mohr_coulomb(n, warm_up=False)
        finally:
            nonlinear.ffdem.solve = solve
    names = ("elastic_auto", "elastic_amg", "newton")
    out = {
        "n": n,
        **dict(zip(names, per_solve[-3:], strict=True)),
        "newton_iterations": key["newton_iterations"],
        "krylov_iterations": key["krylov_iterations"],
        "per_step": [(h["iterations"], h.get("krylov_iterations", 0)) for h in result.history],
        "start_ratios": [float(f"{h['residuals'][0]:.2e}") for h in result.history],
        "max_settlement": key["max_settlement"],
    }
    if cpu:
        out["cpu_ratio_amg"] = round(out["newton"]["cpu_s"] / out["elastic_amg"]["cpu_s"], 2)
    return out


def main(argv: list[str] | None = None) -> int:
    """Print the counts as JSON."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=25, help="blocks per side")
    p.add_argument("--cpu", action="store_true", help="also the CPU time of each solve")
    args = p.parse_args(argv)
    out = counts(args.n, args.cpu)
    print(json.dumps({k: v for k, v in out.items() if k != "per_step"}, indent=1))
    print("per step (iterations, Krylov iterations):", out["per_step"])
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
