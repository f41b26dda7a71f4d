"""Softening joints: is Newton's certified collapse where the explicit method finds one?

Question: with a residual strength below the peak (the MohrCoulomb default:
cohesion and tensile strength drop to 0 at first failure) a point that fails
within a load step drops to its residual strength, and the step's potential is
not convex. Newton's certificate (Π unbounded along the step's motion) then
proves no equilibrium in which the failing points keep only their residual
strength, not that none exists. Does the brittle collapse it reports agree with
dynamic relaxation (``method="explicit"``, the same joint law, none of Newton's
iteration) on the same proportional load path from zero?

Scenes: a 1 × 1 × 0.5 m block (ρ = 2500) on a fixed block under gravity tilted
25° (φ = 30°, peak cohesion 5 kPa, residual 0) and a push of 2 × the uniform-
failure closed form along the slope; ``ffdem.masonry.wall(4, 10)`` with brittle
mortar (c = 2 kPa, T = 1 kPa, residual 0, φ = ψ = 35°), its weight and 1.2 × its
weight laterally. For each: Newton's certified λ_n, then explicit solves of the
loads at 0.95 λ_n and 1.05 λ_n (20 or 40 relaxed stages, tol 1e-7).

What it decided (2026-12-25, one run each; docs/nonlinear.md, "Softening
joints"): the block stands at 0.95 λ_n and runs away at 1.05 λ_n (Newton
0.2604), the wall likewise (Newton 0.3240): on these scenes the brittle
collapse Newton certifies is the explicit method's, so the certificate is kept
and its message says what it proves.

    python -m experiments.softening_checks
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

import ffdem
from ffdem.validation import hardset_scenes as hs
from ffdem.validation.scenes import _twin

G = 9.81


def brittle_block() -> ffdem.Model:
    """The block on the 25° plane, weight and push together (λ scales both)."""
    th = np.radians(25.0)
    s = ffdem.box_grid((1, 1, 2), (1.0, 1.0, 0.5), origin=(0.0, 0.0, -0.5))
    law = ffdem.MohrCoulomb(kn=1e9, ks=1e9, friction_angle=30.0, dilation_angle=30.0,
                            cohesion=5e3, residual_cohesion=0.0)  # fmt: skip
    w = 2500.0 * 0.5 * G
    p_uniform = w * np.cos(th) * np.tan(np.radians(30.0)) + 5e3 - w * np.sin(th)
    m = ffdem.Model(s, law)
    m.fix([0])
    m.add_gravity(np.array([0.0, 2500.0]), g=(G * np.sin(th), 0.0, -G * np.cos(th)))
    m.add_force([1], (2.0 * p_uniform, 0.0, 0.0))
    return m


def brittle_wall() -> ffdem.Model:
    """wall(4, 10) with brittle mortar: weight + 1.2 × weight laterally."""
    law = ffdem.MohrCoulomb(kn=1e10, ks=4e9, friction_angle=35.0, dilation_angle=35.0,
                            cohesion=2e3, tensile_strength=1e3, residual_cohesion=0.0,
                            residual_tensile_strength=0.0)  # fmt: skip
    fam = dataclasses.replace(hs.wall_4_10(35.0), law=law)
    return fam.scene("zero", 1.2).live


def explicit(model: ffdem.Model, lam: float, stages: int) -> dict[str, Any]:
    m = _twin(model)
    m.add_loads_from(model, lam)
    t = time.perf_counter()
    try:
        r = ffdem.solve(m, method="explicit", steps=stages, tol=1e-7, maxiter=600_000)
        verdict, moved = "stands", float(np.abs(r.displacement).max())
    except ffdem.SolverError as exc:
        r = exc.result
        verdict = "runs away"
        moved = float(np.abs(r.displacement).max()) if r is not None else float("nan")
    return {"lam": lam, "verdict": verdict, "moved": moved, "time": time.perf_counter() - t}


def main() -> int:
    for name, build, stages in (("brittle block", brittle_block, 20),
                                ("brittle wall(4, 10)", brittle_wall, 40)):  # fmt: skip
        model = build()
        try:
            ffdem.solve(model, steps=stages)
            print(f"{name}: Newton carried λ = 1")
            continue
        except ffdem.ConvergenceError as exc:
            lam_n = exc.bracket[0]
            print(f"{name}: Newton collapse={exc.collapse} bracket {exc.bracket}")
            print(f"    {str(exc)[:300]}")
        for f in (0.95, 1.05):
            e = explicit(model, f * lam_n, stages)
            print(f"    explicit at {f:.2f} λ_n = {e['lam']:.5f}: {e['verdict']} "
                  f"(largest displacement {e['moved']:.3g} m, {e['time']:.1f} s)",
                  flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
