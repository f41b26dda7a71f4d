"""Every Newton solve inside one case's collapse search: kind, λ, outcome, force ratios.

Question: where does a collapse search spend its failed steps, and on what do
they end? This settled the constants of ``ffdem/analyses/step_stops.py``
(docs/nonlinear.md, "Bounded effort in failed steps"): the failing frozen-bound
solves of the hard set's ψ = 0 slope sat at force ratios 0.9–1.0 from about
their fifth iteration (``UNBOUNDED_EVERY``), the last failed step below the
ψ = φ slope's collapse cycled with period 3, repeating to about 3e-8
(``CYCLE_RTOL``), a converging ψ = 0 step held a ratio near 3.5e-5 for four
iterations (why a period of one needs ``STILL_RTOL``), and the lintel wall's
iterates (ψ = φ) stuck at 1.1e-6 for 30 iterations 0.2 % below the LP (the probe
beyond an undecided stop). ``--undecided-width`` sets
``step_control.UNDECIDED_WIDTH`` for the run, which settled it: with 0 (never end
a ψ < φ search at an undecided step) the ψ = 0 slope bisects on through four more
undecided steps and one converged one; with 1 (end at the first) the two-window
wall of ``experiments/unseen_scenes.py`` ("wall C, push-over, ψ = 0") keeps a
bracket twice as wide as with the default 1 %.

The solves are watched by wrapping, for the run only, ``_newton_step`` where
the incremental driver and the non-associative schemes call it, and
``step_stops.hopeless``, which sees every iteration's force ratios at full
precision. A case is named by a part of its name in ``ffdem.validation.hardset``
or ``experiments.unseen_scenes``:

    python -m experiments.trace_collapse_search "jointed slope, push-over, ψ = 0"
    python -m experiments.trace_collapse_search "jointed slope, push-over, ψ = φ"
    python -m experiments.trace_collapse_search "lintel wall, push-over"
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

from ffdem.analyses import newton, nonassociative, step, step_control, step_stops
from ffdem.validation import hardset

from . import unseen_scenes


def _case(name: str) -> hardset.Case:
    for case in [*hardset.cases(), *unseen_scenes.cases()]:
        if name in case.name:
            return case
    raise SystemExit(f"no case named like {name!r}")


def trace(case: hardset.Case) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """The case's row and one record per Newton solve (all wrappers restored after)."""
    solves: list[dict[str, Any]] = []
    ratios: list[float] = []
    newton_step, hopeless = step._newton_step, step_stops.hopeless

    def watched_hopeless(residuals: list[float], *args: Any) -> Any:
        ratios[:] = residuals
        return hopeless(residuals, *args)

    def watched(where: str) -> Any:
        # Within the non-associative schemes an associative problem is a frozen one.
        def watched_step(problem: Any, state: Any, lam: float, *args: Any) -> Any:
            kind = "true law" if not problem.associative else where
            ratios.clear()
            t = time.perf_counter()
            rec: dict[str, Any] = {"lam": lam, "kind": kind}
            try:
                out = newton_step(problem, state, lam, *args)
                rec.update(outcome="converged", ratios=list(out[2]["residuals"]))
                return out
            except step._StepFailed as exc:
                rec.update(outcome=f"failed: {exc}", ratios=list(ratios))
                raise
            finally:
                rec["time"] = time.perf_counter() - t
                solves.append(rec)

        return watched_step

    newton._newton_step = watched("associative")
    nonassociative._newton_step = watched("frozen")
    step.stops.hopeless = watched_hopeless
    try:
        row = hardset.run_case(case)
    finally:
        newton._newton_step = nonassociative._newton_step = newton_step
        step.stops.hopeless = hopeless
    return solves, row


def _repeat(r: list[float]) -> str:
    """The relative repeat of the last period-p cycle of the ratios, p = 1..6."""
    out = []
    for p in range(1, step_stops.MAX_CYCLE + 1):
        if len(r) >= 2 * p + 1:
            a, b = np.array(r[-p:]), np.array(r[-2 * p : -p])
            out.append(f"p={p}: {np.max(np.abs(a - b) / np.abs(a)):.1e}")
    return ", ".join(out)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    p.add_argument("case", help="part of a case's name")
    p.add_argument("--undecided-width", type=float, default=None,
                   help="step_control.UNDECIDED_WIDTH for this run (0: a ψ < φ search never "
                   "ends at an undecided step; 1: at the first one)")  # fmt: skip
    a = p.parse_args(argv)
    width = step_control.UNDECIDED_WIDTH
    if a.undecided_width is not None:
        step_control.UNDECIDED_WIDTH = a.undecided_width
    try:
        solves, row = trace(_case(a.case))
    finally:
        step_control.UNDECIDED_WIDTH = width
    for s in solves:
        r = s["ratios"]
        print(f"λ = {s['lam']:.6f}  {s['kind']:11s} {s['time'] * 1e3:7.1f} ms  {s['outcome']}")
        print("    force ratios: " + " ".join(f"{x:.3e}" for x in r))
        if s["outcome"].startswith("failed") and r:
            print(f"    last periods repeat to: {_repeat(r[1:])}")
    inc = row["incremental"]
    print("failed steps of the live stage (λ in the reference's units):")
    for f in inc.get("failed_log") or []:
        cert = "certified" if f["certified"] else "undecided"
        print(f"    {f['load_factor']:.6f}  {cert}  {f['time']:.2f} s  {f['why'][:90]}")
    spent = f"{inc['failed_step_time']:.2f} of {inc['solve_time']:.2f} s on failed steps"
    print(f"{row['case']}: {inc['status']}, bracket {inc.get('bracket')}, {spent}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
