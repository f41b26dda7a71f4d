"""The seed case with deformable (constant-strain) blocks: errors and observed order.

Physics
-------
The Boussinesq cube of :mod:`ffdem.validation.boussinesq` (70 m, point load
100 kN on the free top face, G = 3·10⁷ Pa, traction boundary conditions from
the half-space solution on the five other faces, no supports: a floating,
self-equilibrated model). The law is ``Elastic.from_continuum(E, ν, h)`` and
``model.set_deformable()`` turns every block into a constant-strain block with
the continuum calibration: blocks ``(E_b, ν_b)`` and bonding springs
``k_n = α E/h`` that together have the continuum's full compliance on the
regular grid (docs/theory.md, "Deformable blocks"). Unlike rigid blocks
(effective ν = 0) the model has Poisson's effect, so at ν = 0.3 its error
should fall with h instead of stalling at the rigid lattice's 24 %.

Errors are the boussinesq module's: relative L2 over the block centroids at
R ≥ 5h after a least-squares rigid fit, and over the fixed region
R ≥ 20 m, where the observed order is fitted (log error against log h).
Block stress is ``C : ε`` (the raw block average); the ``recovered`` columns
measure the face-traction read-out ``Result.recovered_stress`` (every face's
traction as its resultant at the face centroid, docs/theory.md §13, "Stress
recovery") with the same metric.

Run ``python -m ffdem.validation.deformable --n 11 15 21 [--nu 0.3] [--method direct]``;
it prints one row per size and the fitted orders, and writes ``deformable.json``
into ``--out`` when given. ``--alphas 2.52 2.625 3 4 10`` runs every size once per
bonding factor α instead (the error/iteration trade-off of docs/theory.md), and
``--cond`` adds the condition number of the Jacobi-scaled free stiffness (dense
eigenvalues: small n only).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from .boussinesq import Case, build_model, fitted_rate, run


def condition_number(n: int, nu: float = 0.3, alpha: float | None = None) -> float:
    """Condition number of the Jacobi-scaled free stiffness of the deformable seed case.

    Dense eigenvalues of ``D^-1/2 K_ff D^-1/2`` with the DOFs the solve keeps
    (the pinned block of the floating model and rigid strains removed); for n ≲ 9.
    """
    import scipy.linalg as la

    from ffdem.analyses.common import elastic_springs, prepare
    from ffdem.analyses.dofs import engine_dofs

    model = build_model(Case(n=n, nu=nu, deformable=True, alpha=alpha))
    setup = prepare(model, equilibrium_tol=1.0)  # K only: the loads' balance is irrelevant
    dofs = engine_dofs(setup)
    K = dofs.layout.assemble(model.system, elastic_springs(model)).tocsr()
    free = np.flatnonzero(dofs.free_mask)
    A = K[free][:, free].toarray()
    d = 1.0 / np.sqrt(np.diag(A))
    w = la.eigvalsh(A * d[:, None] * d[None, :])
    return float(w[-1] / w[0])


def ladder(
    sizes: list[int], nu: float = 0.3, method: str = "direct", alpha: float | None = None
) -> dict[str, Any]:
    """Solve the deformable seed case at each size; errors (%) and fitted orders.

    Returns
    -------
    dict
        ``rows``: one dict per size (``n``, ``h``, ``iterations``, errors in %
        at R ≥ 5h and over the fixed region, raw and ``*_recovered``, ``wall``
        in s on this machine); ``order``: fitted orders of the fixed-region
        displacement, σ_z and recovered σ_z errors (None with fewer than two sizes).
    """
    rows = []
    for n in sizes:
        case = Case(n=n, nu=nu, deformable=True, alpha=alpha)
        t = time.perf_counter()
        r = run(case, solver=method)
        e, f = r.metrics["errors"], r.metrics["errors_fixed"]
        er, fr = r.metrics["errors_recovered"], r.metrics["errors_fixed_recovered"]
        rows.append(
            {
                "n": n,
                "h": case.h,
                "method": r.result.info.get("method"),
                "iterations": r.result.iterations,
                "displacement": 100 * e["displacement"]["l2"],
                "w": 100 * e["w"]["l2"],
                "sigma_z": 100 * e["sigma_z"]["l2"],
                "stress": 100 * e["stress"]["l2"],
                "fixed_displacement": 100 * f["displacement"]["l2"],
                "fixed_sigma_z": 100 * f["sigma_z"]["l2"],
                "sigma_z_recovered": 100 * er["sigma_z"]["l2"],
                "stress_recovered": 100 * er["stress"]["l2"],
                "fixed_sigma_z_recovered": 100 * fr["sigma_z"]["l2"],
                "wall": time.perf_counter() - t,
            }
        )
    order = None
    if len(rows) >= 2:
        h = np.array([r["h"] for r in rows])
        order = {
            k: fitted_rate(h, np.array([r[f"fixed_{k}"] for r in rows]))
            for k in ("displacement", "sigma_z", "sigma_z_recovered")
        }
    return {"nu": nu, "alpha": alpha, "rows": rows, "order": order}


def main(argv: list[str] | None = None) -> int:
    """Run the ladder and print its table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, nargs="+", default=[11, 15, 21])
    p.add_argument("--nu", type=float, default=0.3)
    p.add_argument("--alpha", type=float, default=None)
    p.add_argument("--method", default="direct", choices=("direct", "amg", "auto"))
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--alphas", type=float, nargs="+", default=None)
    p.add_argument("--cond", action="store_true", help="condition numbers (small n only)")
    args = p.parse_args(argv)
    if args.alphas:
        print("n  alpha  iterations  displacement %  sigma_z %  recovered %  [cond]")
        for n in args.n:
            for a in args.alphas:
                r = ladder([n], args.nu, args.method, a)["rows"][0]
                cond = f"  {condition_number(n, args.nu, a):.3e}" if args.cond else ""
                print(
                    f"{n:3d} {a:6.3f} {r['iterations']:4d} {r['displacement']:8.3f} "
                    f"{r['sigma_z']:7.3f} {r['sigma_z_recovered']:7.3f}{cond}"
                )
        return 0
    out = ladder(args.n, args.nu, args.method, args.alpha)
    print(
        "n  iterations  displacement %  w %  sigma_z %  recovered %  "
        "| R>=20m: displacement %  sigma_z %  recovered %  | wall s"
    )
    for r in out["rows"]:
        print(
            f"{r['n']:3d} {r['iterations']:4d} {r['displacement']:8.3f} {r['w']:7.3f} "
            f"{r['sigma_z']:7.3f} {r['sigma_z_recovered']:7.3f} "
            f"| {r['fixed_displacement']:7.3f} {r['fixed_sigma_z']:7.3f} "
            f"{r['fixed_sigma_z_recovered']:7.3f} | {r['wall']:.1f}"
        )
    if out["order"]:
        print("observed order (R >= 20 m):", {k: round(v, 2) for k, v in out["order"].items()})
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "deformable.json").write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
