"""How a collapse search ends: at a step end, and for ψ = 0 against ψ = φ.

1. Collapse exactly on a step end: the toppling block, the ψ = 0 sliding block and
   the 4 × 4 stack-bond wall of the hard set (``ffdem.validation.hardcases``), dead
   loads first, then the live load scaled to ``mult`` × its LP collapse load in 10
   steps, so that the collapse falls on step 10 / mult.
2. The 43-block running-bond wall ``ffdem.masonry.wall(4, 10)`` (Mohr–Coulomb
   φ = 35°, c = 0): gravity, then a lateral g in 10 steps, with ψ = φ and ψ = 0,
   timed, beside the limit analysis of each flow rule.

    python -m experiments.collapse_search [--skip-wall]
"""

from __future__ import annotations

import argparse
import time

import ffdem
from ffdem.validation import hardcases as hc

G = 9.81


def step_ends(mults: tuple[float, ...] = (2.0, 1.6)) -> None:
    for name, make in (("toppling block", lambda: hc.toppling(1)),
                       ("sliding block, psi = 0", lambda: hc.sliding(0.0)),
                       ("stack-bond wall 4 x 4", hc.wall)):  # fmt: skip
        sc, _ = make()
        lam = hc.limit(sc)["load_factor"]
        for mult in mults:
            t = time.perf_counter()
            out = hc.incremental(sc, mult * lam, steps=10)
            print(f"{name}: LP {lam:.10g}, live x {mult}: {out.get('status')}, collapse "
                  f"{out.get('collapse')}, bracket {out.get('bracket')} "
                  f"({time.perf_counter() - t:.2f} s)", flush=True)  # fmt: skip


def wall_pushover() -> None:
    s = ffdem.masonry.wall(4, 10)
    base = s.centroids[:, 2] < s.centroids[:, 2].min() + 1e-9
    for psi in (35.0, 0.0):
        law = ffdem.MohrCoulomb(kn=1e10, ks=4e9, friction_angle=35.0, dilation_angle=psi)

        def model(lateral: float, law: ffdem.MohrCoulomb = law) -> ffdem.Model:
            m = ffdem.Model(s, law)
            m.fix(base)
            m.add_gravity(2000.0)
            if lateral:
                m.add_gravity(2000.0, g=(lateral * G, 0.0, 0.0))
            return m

        t = time.perf_counter()
        dead = ffdem.solve(model(0.0), steps=2)
        try:
            r = ffdem.solve(model(1.0), steps=10, initial=dead)
            out = f"carried λ = {r.load_factor}"
        except ffdem.ConvergenceError as err:
            out = f"collapse={err.collapse}, bracket={err.bracket}"
        wall = time.perf_counter() - t
        live = ffdem.Model(s, law)
        live.fix(base)
        live.add_gravity(2000.0, g=(G, 0.0, 0.0))
        flow = "associative" if psi == 35.0 else "non-associative"
        la = ffdem.limit_analysis(live, model(0.0), flow=flow)
        print(f"wall(4, 10), psi = {psi:g}: {out} in {wall:.1f} s; LP ({flow}) "
              f"{la.load_factor:.6f}", flush=True)  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--skip-wall", action="store_true", help="only the step-end cases")
    a = p.parse_args(argv)
    step_ends()
    if not a.skip_wall:
        wall_pushover()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
