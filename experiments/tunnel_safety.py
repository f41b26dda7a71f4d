"""Does the tunnel's unsupported crown have the same factor of safety by the LP and by Newton?

The heading stage of ``ffdem.validation.tunnel`` (in-situ K0 = 0.5, φ = ψ = 25°,
c = 0, no bolts) collapses at the design strengths. Its factor of safety is
below 1. This prints the LP route's F (``factor_of_safety(method="limit")``)
and the outcome of single incremental trials (the heading stage solved from
its in-situ start with the strengths divided by F, ``collapse_bound="none"``),
under either dilation rule of ``ffdem.laws.reduction``.

What it decided: with 3DEC's cap ψ_F = min(ψ, φ_F) at every F (``--dilation
cap``) the trials at F < 1 keep ψ = 25° while φ_F grows, so they are
non-associative and the routes part: the LP route gives F = 0.0973 (its
frozen-normal-force iteration), the trials stand at F = 0.1 and 0.2 and
collapse at 0.5. Scaling tan ψ with tan φ below F = 1 (``--dilation auto``,
now the default of ``factor_of_safety``) keeps the joints associative and
both routes find tan 25° / tan 30° = 0.8077 (``python -m
ffdem.validation.tunnel``: LP 0.80786, incremental 0.80744).

    python -m experiments.tunnel_safety [--dilation cap|auto] [--factors 0.2 0.5]
"""

from __future__ import annotations

import argparse
import time

import ffdem
from ffdem.laws.reduction import reduce_law
from ffdem.validation import tunnel as T


def heading() -> ffdem.Model:
    return T._stage(T.rock(), T.HEADING)


def trial(factor: float, dilation: str) -> str:
    h = heading()
    h.laws = [
        reduce_law(w, factor, dilation=dilation) if isinstance(w, ffdem.MohrCoulomb) else w
        for w in h.laws
    ]
    try:
        ffdem.solve(h, steps=10, collapse_bound="none", min_step=1e-2)
        return "stands"
    except ffdem.ConvergenceError as err:
        return f"collapse={err.collapse}, bracket={err.bracket}"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--factors", type=float, nargs="+", default=[0.2, 0.5])
    p.add_argument("--dilation", choices=["cap", "auto"], default="cap")
    a = p.parse_args(argv)
    t = time.perf_counter()
    lp = ffdem.factor_of_safety(heading(), method="limit", dilation=a.dilation)
    print(f"limit route: F = {lp.factor:.5f}, bracket {lp.bracket}, flow {lp.info.get('flow')} "
          f"({time.perf_counter() - t:.1f} s)")  # fmt: skip
    for f in a.factors:
        t = time.perf_counter()
        outcome = trial(f, a.dilation)
        print(f"incremental trial at F = {f:g}: {outcome} ({time.perf_counter() - t:.1f} s)",
              flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
