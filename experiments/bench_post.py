"""Post-processing benchmark: what ``ffdem.solve`` does after the CG, old path against new.

Scene: the seed cube (``build_scene("seed", n³)``, floating, Boussinesq
tractions), solved once with AMG to ``tol = 1e-8`` for a realistic state.
On that state, the work a linear solve does after its CG is timed in two
versions that take turns within each round (so both see the same load on a
shared machine):

``old``
    the numpy point tractions ``D δ`` (point chunks), ``block_stress``,
    ``face_traction_stress`` and ``contact_mean_tractions`` on their numpy
    paths (each forms the lever arms and face resultants again), the numba
    ``gather_point_forces`` kernel for the reactions, and two residual floors
    ``ε‖|K||x|‖`` by row slices (the CG's and the checked solve's);
``new``
    the numba kernels: fused tractions, the one-pass ``read_out`` (dyad
    sums, block forces and face resultants in one loop over the points, the
    face resultants shared), and ``|K| x`` read in place.

Both include one ``K x`` (the checked solve's residual) and the rigid-motion
removal of a floating model. The results are compared (they agree to
rounding; tests/assembly/test_post_kernels.py checks it). Then ``ffdem.solve`` is run
``--repeat`` times and ``timings["post"]`` (``finish``) and the time after the
CG (``total − build − assemble − factor − solve``) are reported.

Run ``python -m experiments.bench_post`` (``--n 35`` is the seed size).
Prints a markdown table and writes ``out/bench_post.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import ffdem
from ffdem.analyses.common import elastic_springs
from ffdem.analyses.supports import remove_mean_rigid_motion
from ffdem.assembly import kinematics as kin
from ffdem.assembly import stiffness_pattern
from ffdem.assembly import stress as st
from ffdem.benchmarks.scenes import build_scene
from ffdem.solvers.accuracy import EPS, abs_matvec


def _versions(model: ffdem.Model, dofs: np.ndarray) -> dict[str, Callable[[], Any]]:
    """The old and the new post-CG work on ``dofs`` (N, 6), as callables."""
    s = model.system
    D = elastic_springs(model)
    K = stiffness_pattern(s).assemble_elastic(s, D)
    x = dofs.ravel()
    b = K @ x
    dyads, couples = model.load_dyads, model.load_couples

    def floor(nb: bool) -> float:
        return EPS * float(np.linalg.norm(abs_matvec(K, np.abs(x), use_numba=nb)))

    def old() -> Any:
        r = float(np.linalg.norm(K @ x - b))
        fl = [floor(False) for _ in range(2)]
        q = remove_mean_rigid_motion(s, dofs)
        tau = kin.elastic_tractions(s, q, D, use_numba=False)
        sig = st.block_stress(s, tau, dyads, use_numba=False)
        rec = st.face_traction_stress(s, tau, dyads, couples, use_numba=False)
        sn, ss = st.contact_mean_tractions(s, tau, use_numba=False)
        f = kin.gather_point_forces(s, tau)
        return r, fl, sig, rec, sn, ss, f

    def new() -> Any:
        r = float(np.linalg.norm(K @ x - b))
        fl = [floor(True) for _ in range(2)]
        q = remove_mean_rigid_motion(s, dofs)
        tau = kin.elastic_tractions(s, q, D, use_numba=True)
        o = st.read_out(s, tau, dyads, couples, use_numba=True)
        return r, fl, o.stress, o.recovered, o.normal, o.shear, o.forces

    return {"old": old, "new": new}


def _max_rel_diff(a: Any, b: Any) -> float:
    """Largest difference of the arrays of two results, relative to each array's max."""
    worst = 0.0
    for u, v in zip(a[2:], b[2:], strict=True):
        worst = max(worst, float(np.abs(u - v).max() / max(np.abs(v).max(), 1e-300)))
    return worst


def bench(n: int, rounds: int, repeat: int) -> dict[str, Any]:
    """Timings of the old and the new post-CG work and of ``ffdem.solve`` at n³ blocks."""
    model = build_scene("seed", n**3)
    res = ffdem.solve(model, method="amg", tol=1e-8)  # also loads numba's caches
    dofs = np.hstack([res.displacement, res.rotation])
    runs = _versions(model, dofs)
    out = {k: f() for k, f in runs.items()}  # first calls: compile or cache load
    wall: dict[str, list[float]] = {k: [] for k in runs}
    for _ in range(rounds):
        for name, f in runs.items():
            t0 = time.perf_counter()
            f()
            wall[name].append(time.perf_counter() - t0)
    post, after = [], []
    for _ in range(repeat):
        t = ffdem.solve(build_scene("seed", n**3), method="amg", tol=1e-8).timings
        post.append(t["post"])
        after.append(t["total"] - t["build"] - t["assemble"] - t["factor"] - t["solve"])
    med = {k: statistics.median(v) for k, v in wall.items()}
    return {
        "n_blocks": model.system.n_blocks,
        "n_points": len(model.system.contacts.qp_face),
        "old_s": med["old"],
        "new_s": med["new"],
        "ratio": med["old"] / med["new"],
        "max_rel_diff": _max_rel_diff(out["new"], out["old"]),
        "solve_post_s": statistics.median(post),
        "solve_after_cg_s": statistics.median(after),
        "load_avg": os.getloadavg()[0],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, nargs="+", default=[35], help="cube edges (blocks)")
    parser.add_argument("--rounds", type=int, default=5, help="old/new rounds")
    parser.add_argument("--repeat", type=int, default=3, help="ffdem.solve runs")
    parser.add_argument("--out", type=Path, default=Path("out"))
    args = parser.parse_args(argv)
    print(f"load average at start {os.getloadavg()}")
    rows = [bench(n, args.rounds, args.repeat) for n in args.n]
    print()
    print(
        "| blocks | points | old (s) | new (s) | old / new | max rel. diff "
        "| solve: post (s) | solve: after CG (s) | load avg |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['n_blocks']:,} | {r['n_points']:,} | {r['old_s']:.3f} | {r['new_s']:.3f} "
            f"| {r['ratio']:.1f} | {r['max_rel_diff']:.1e} | {r['solve_post_s']:.3f} "
            f"| {r['solve_after_cg_s']:.3f} | {r['load_avg']:.1f} |"
        )
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench_post.json").write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
