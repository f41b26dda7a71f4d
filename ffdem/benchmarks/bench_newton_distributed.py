"""Newton on a distributed model: per-rank memory, wall and CPU time, P = 1 and 2.

Scene: the seed cube with Mohr–Coulomb joints (``ffdem.validation.nonlinear.
seed_mohr_coulomb``): n × n × n blocks of side h = 70 m / n, the outer blocks
(sides and bottom) clamped, a point load P = 10⁵ N at the centre of the top
face, joints of the seed's stiffness (E = 7.8e7 Pa, ν = 0.3 continuum) with
friction φ = 30°, cohesion and tensile strength 10³ Pa kept after failure.
One difference from the serial case: the dilation is ψ = φ (associative) by
default, the case whose solve is one Newton per step (``--psi 0``: the
serial case's dilation, solved by the non-associative scheme). The
load is applied in 10 equal steps (``max_step = 0.1``) to ``tol = 1e-8``,
``method="petsc"`` on :func:`ffdem.parallel.distributed_box_grid` (each rank
builds its brick and one halo layer). Before the Newton solve every rank
solves the elastic problem of the same model (``method="petsc"``, CG with
``petsc_solver``), for the Newton/elastic ratio of one run.

The driver (run it without mpiexec) launches one ``mpiexec -n P`` worker per
P and prints one row per rank: blocks held and owned, the elastic and Newton
times (wall and the process's CPU time), Newton iterations and Krylov
iterations, slipping and open contacts, and the rank's peak resident memory
(``ru_maxrss``, GiB, including the per-process floor of Python, NumPy, PETSc)
after the elastic solve and at the end. After the table, the ratios of P = 2
to P = 1: the largest rank's peak and the wall time (issue 30's targets at
10⁶ blocks: ≤ 0.6× and ≤ 0.7×).

``python -m ffdem.benchmarks.bench_newton_distributed --n 9`` checks that it
works in seconds; ``ffdem bench`` does not run it (it needs mpiexec). Writes
``out/bench_newton_distributed_<n>.json``. Peaks do not depend on the
machine's load; times do, so each row carries the load average at its start.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from .bench_distributed import _peak_gb, floor_gb, table
from .mpirun import mpiexec

ROOT = Path(__file__).resolve().parents[2]
PHI, COHESION, STEPS, TOL = 30.0, 1e3, 10, 1e-8


def build(n: int, comm: Any, psi: float = PHI) -> tuple[Any, Any, np.ndarray]:
    """The seed cube on this rank: its elastic model, its Mohr–Coulomb law, the loaded blocks."""
    from ffdem.parallel import distributed_box_grid
    from ffdem.validation.boussinesq import Case
    from ffdem.validation.nonlinear import seed_law, seed_scene

    case = Case(n=n, nu=0.3)
    model, el, top = seed_scene(distributed_box_grid((n, n, n), case.h, comm=comm), case)
    return model, seed_law(el, PHI, COHESION, dilation=psi), top


def _timed(fn: Any) -> tuple[Any, float, float]:
    """``fn()``, its wall time and this process's CPU time, s."""
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def worker(n: int, out: Path, solver: str, psi: float = PHI) -> None:
    """Run under mpiexec: the elastic and the Newton solve; rank 0 writes every rank's row."""
    from mpi4py import MPI

    import ffdem

    comm = MPI.COMM_WORLD
    load = os.getloadavg()[0]
    rss_floor = floor_gb()
    (model, law, top), t_build, _ = _timed(lambda: build(n, comm, psi))
    el, t_el, c_el = _timed(lambda: ffdem.solve(model, method="petsc", tol=TOL,
                                                 petsc_solver=solver))  # fmt: skip
    rss_elastic = _peak_gb()
    model.set_law(np.arange(model.system.contacts.n_contacts), law)
    opts: dict[str, Any] = dict(
        method="petsc", tol=TOL, steps=STEPS, max_step=1.0 / STEPS, petsc_solver=solver
    )
    r, t_nl, c_nl = _timed(lambda: ffdem.solve(model, **opts))
    s = model.system
    st = r.contact_state
    settle = float(-r.displacement[top, 2].min()) if top.size else float("nan")
    row = {
        "n_blocks": n**3,
        "ranks": comm.size,
        "rank": comm.rank,
        "solver": solver,
        "psi": psi,
        "load_avg": load,
        "local": s.n_blocks,
        "owned": int(s.owned.sum()),
        "build": t_build,
        "elastic_wall": t_el,
        "elastic_cpu": c_el,
        "elastic_iterations": int(el.iterations),
        "newton_wall": t_nl,
        "newton_cpu": c_nl,
        "ratio": t_nl / t_el,
        "steps": len(r.history),
        "newton_iterations": int(r.iterations),
        "krylov_iterations": int(sum(h.get("krylov_iterations", 0) for h in r.history)),
        "slipping_contacts_local": int(np.sum(st == 1)),
        "open_contacts_local": int(np.sum(st == 2)),
        "settlement": settle,
        "rss_floor_gb": rss_floor,
        "rss_elastic_gb": rss_elastic,
        "rss_end_gb": _peak_gb(),
    }
    rows = comm.gather(row, root=0)
    if comm.rank == 0:
        out.write_text(json.dumps(rows))


COLUMNS = [
    ("n_blocks", "blocks", "{:,}"),
    ("ranks", "P", "{}"),
    ("rank", "rank", "{}"),
    ("local", "local", "{:,}"),
    ("owned", "owned", "{:,}"),
    ("elastic_wall", "elastic wall (s)", "{:.2f}"),
    ("elastic_cpu", "elastic CPU (s)", "{:.2f}"),
    ("newton_wall", "Newton wall (s)", "{:.2f}"),
    ("newton_cpu", "Newton CPU (s)", "{:.2f}"),
    ("ratio", "Newton / elastic", "{:.2f}"),
    ("steps", "steps", "{}"),
    ("newton_iterations", "Newton its", "{}"),
    ("krylov_iterations", "Krylov its", "{}"),
    ("slipping_contacts_local", "slipping contacts (local)", "{}"),
    ("open_contacts_local", "open contacts (local)", "{}"),
    ("rss_floor_gb", "RSS floor (GiB)", "{:.3f}"),
    ("rss_elastic_gb", "RSS elastic (GiB)", "{:.3f}"),
    ("rss_end_gb", "RSS end (GiB)", "{:.3f}"),
    ("wall", "mpiexec wall (s)", "{:.1f}"),
]


def ratios(rows: list[dict]) -> list[str]:
    """P > 1 against P = 1: the largest rank's peak RSS, the Newton wall time, the settlement."""
    by_p: dict[int, list[dict]] = {}
    for r in rows:
        by_p.setdefault(int(r["ranks"]), []).append(r)
    if 1 not in by_p:
        return []
    one = by_p[1][0]
    lines = []
    for p, rs in sorted(by_p.items()):
        if p == 1:
            continue
        big = max(rs, key=lambda r: r["rss_end_gb"])
        peak = big["rss_end_gb"] / one["rss_end_gb"]
        above = (big["rss_end_gb"] - big["rss_floor_gb"]) / (
            one["rss_end_gb"] - one["rss_floor_gb"]
        )
        newton = max(r["newton_wall"] for r in rs) / one["newton_wall"]
        wall = rs[0]["wall"] / one["wall"]
        settle = np.nanmax([r["settlement"] for r in rs])
        lines.append(
            f"- {one['n_blocks']:,} blocks, P = {p} / P = 1: largest rank's peak RSS {peak:.2f}× "
            f"raw, {above:.2f}× above the per-process floor (target ≤ 0.6); Newton wall "
            f"{newton:.2f}×, mpiexec wall {wall:.2f}× (target ≤ 0.7; times need a quiet machine "
            f"with a core per rank); settlement {settle:.9g} m against {one['settlement']:.9g} m"
        )
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--worker", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--out", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--n", type=int, default=35, help="n³ blocks (default 35)")
    parser.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--solver", default="gamg", choices=("gamg", "sa", "auto"),
                        help="petsc_solver of the elastic solve (and of Newton's K_e)")  # fmt: skip
    parser.add_argument("--dir", type=Path, default=ROOT / "out", help="output folder")
    parser.add_argument("--psi", type=float, default=PHI, help="dilation angle, degrees")
    args = parser.parse_args(argv)
    if args.worker:
        worker(args.worker, args.out, args.solver, args.psi)
        return 0
    args.dir.mkdir(exist_ok=True)
    rows: list[dict] = []
    for p in args.ranks:
        out = args.dir / f"newton_distributed_{args.n}_{p}.json"
        job = ["--worker", str(args.n), "--out", str(out), "--solver", args.solver,
               "--psi", str(args.psi)]  # fmt: skip
        wall = mpiexec("ffdem.benchmarks.bench_newton_distributed", p, job)
        got = json.loads(out.read_text())
        for row in got:
            row["wall"] = wall
        rows += got
    print(table(rows, COLUMNS))
    print("\n".join(["", *ratios(rows)]))
    (args.dir / f"bench_newton_distributed_{args.n}.json").write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
