"""A near-critical jointed slope loaded from zero: does Newton leave the cone apex?

A 10 m high, 2 m wide slope prism (face at ~40°) is cut by three joint sets
(dip 80° into the slope every 2 m, bedding 10° out of it every 1 m, vertical
joints every 1 m), Mohr–Coulomb φ = 40°, ψ = 40° (``--psi`` to change), c = 0,
base row fixed. Its weight
and a lateral k·g are applied together from an unstressed state (every joint at
the apex of its cone). The associative limit analysis gives the collapse k.
With c = 0 and proportional loads the problem is homogeneous in λ: a smaller
load step is the same problem scaled, so step halving cannot help where the
first step fails.

    python -m experiments.apex_slope --k 0.04 0.3 0.5 [--psi 0]

Fifth session (``--dynamic-check``, the solve's ``dynamic_check`` option): with
ψ = 0 at k = 0.4428 (0.9 of the non-associative LP) Newton alone fails its first
step from the apex, a solver failure at λ = 0; by default the relaxation of that
undecided stop comes to rest at λ = 0.1 and the solve goes on from there to
λ = 1 (docs/nonlinear.md, "Dynamic check of an undecided stop"):

    python -m experiments.apex_slope --psi 0 --k 0.4428 --dynamic-check none
    python -m experiments.apex_slope --psi 0 --k 0.4428

A sweep (``--psi 0 --k 0.2 0.3 0.35 0.4 0.42 0.44 0.45 0.46 0.47``) carried every
load to λ = 1; k = 0.35 went on from a relaxation at rest too.
"""

from __future__ import annotations

import argparse
import time

import ffdem
from ffdem.validation.hardset_scenes import slope_system  # the same 92-block prism

RHO, G = 2500.0, 9.81
PSI = 40.0  # dilation, degrees (the law default would be 0)


def law() -> ffdem.MohrCoulomb:
    return ffdem.MohrCoulomb(kn=1e10, ks=4e9, friction_angle=40.0, dilation_angle=PSI)


def model(s: ffdem.BlockSystem, k: float) -> ffdem.Model:
    """Weight and a lateral k·g towards the face, one load vector (scaled by λ)."""
    m = ffdem.Model(s, law())
    m.fix(s.centroids[:, 2] < 1.0)
    m.add_gravity(RHO, g=(k * G, 0.0, -G))
    return m


def collapse_k(s: ffdem.BlockSystem) -> float:
    """The lateral k at collapse with the weight held (associative lower-bound LP)."""
    live = ffdem.Model(s, law())
    live.fix(s.centroids[:, 2] < 1.0)
    live.add_gravity(RHO, g=(G, 0.0, 0.0))
    dead = ffdem.Model(s, law())
    dead.add_gravity(RHO)
    return float(ffdem.limit_analysis(live, dead).load_factor)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--k", type=float, nargs="+", default=[0.04, 0.5])
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--psi", type=float, default=40.0, help="dilation angle, degrees")
    p.add_argument("--dynamic-check", default="auto", choices=["auto", "explicit", "none"])
    p.add_argument(
        "--lp",
        action="store_true",
        help="also the non-associative LP of the weight (dead) and a lateral g (live)",
    )
    a = p.parse_args(argv)
    global PSI
    PSI = a.psi
    s = slope_system()
    print(f"{s.n_blocks} blocks, {s.contacts.n_contacts} contacts; LP collapse k = "
          f"{collapse_k(s):.4f}")  # fmt: skip
    if a.lp:
        live = ffdem.Model(s, law())
        live.fix(s.centroids[:, 2] < 1.0)
        live.add_gravity(RHO, g=(G, 0.0, 0.0))
        dead = ffdem.Model(s, law())
        dead.add_gravity(RHO)
        t = time.perf_counter()
        na = ffdem.limit_analysis(live, dead, flow="non-associative")
        print(f"non-associative LP: k = {na.load_factor:.4f} after {na.iterations} LPs, "
              f"fixed point "
              f"{na.info['flow_converged']}, band {na.info.get('flow_band')} "
              f"({time.perf_counter() - t:.1f} s)")  # fmt: skip
    for k in a.k:
        t = time.perf_counter()
        try:
            r = ffdem.solve(model(s, k), steps=a.steps, dynamic_check=a.dynamic_check)
            out = f"carried λ = {r.load_factor:g} in {len(r.history)} steps"
            for rest in r.info.get("dynamic_resumes", []):
                out += (f"; went on from dynamic relaxation at rest at λ = "
                        f"{rest['load_factor']:g} ({rest['steps']} time steps, "
                        f"{rest['time']:.1f} s)")  # fmt: skip
        except ffdem.ConvergenceError as err:
            out = f"stopped: collapse={err.collapse}, bracket={err.bracket}, {str(err)[:120]}"
        print(f"k = {k:g}: {out} ({time.perf_counter() - t:.1f} s)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
