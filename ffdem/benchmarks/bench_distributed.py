"""Distributed model against replicated model: per-rank memory and wall time, P = 1 and 2.

Scene: an n × n × n box grid of unit blocks, bottom layer fixed, under its own
weight (ρ = 2500 kg/m³), elastic joints of a 3 GPa, ν = 0.25 continuum,
solved with ``method="petsc"`` to ``tol=1e-8``: CG + GAMG, or with ``--solver sa``
CG + ffdem's own distributed smoothed aggregation (docs/petsc.md). Two ways to build it:

- ``distributed``: :func:`ffdem.parallel.distributed_box_grid`: each rank builds
  its brick plus one halo layer (docs/petsc.md, "A distributed model");
- ``replicated``: :func:`ffdem.box_grid`: every rank builds the whole model and
  only the linear algebra is distributed.

The driver (run it without mpiexec) launches one ``mpiexec -n P`` worker per
(mode, P) and prints one row per rank:

- ``local``/``owned``: the blocks the rank holds and owns;
- ``model bytes/block``: the bytes of the rank's ``BlockSystem`` and ``Model``
  arrays, **counted** (``nbytes`` of every array), per local block;
- ``RSS floor``: the rank's peak resident memory once Python, NumPy, SciPy,
  ffdem, mpi4py and PETSc are loaded and PETSc has made one vector, before
  any model exists: a fixed cost of every process, whatever its share;
- ``RSS build``/``assemble``/``setup``/``solve``/``end``: the rank's peak
  resident memory up to the end of each stage (``ru_maxrss``; it includes
  the floor), so the stage whose figure jumps holds the peak;
- ``build``, ``assemble``, ``setup``, ``solve``, ``total``: seconds, and the
  wall time of the whole ``mpiexec`` run.

After the table, one line per mode compares P = 2 with P = 1: the largest
rank's peak, raw and with each process's floor taken off, and the wall times
(issue 17: ≤ 0.6× and ≤ 0.7× at 10⁶ blocks). ``--petsc-options`` passes
PETSc options to every solve, ``--parallel-options`` to those on P > 1 only
(e.g. ``--parallel-options="-matptap_via allatonce_merged"``, GAMG's
memory-lean parallel Galerkin product, which one rank's matrices refuse).

``python -m ffdem.benchmarks.bench_distributed --n 12`` checks that it works
in seconds. Writes ``out/bench_distributed.json`` and a copy named by the
size, ``out/bench_distributed_<n>.json``, which
:mod:`ffdem.benchmarks.scaling_model` reads to extrapolate the per-rank
costs to 10⁷ and 10⁸ blocks (docs/scaling.md). Its peaks (RSS) do not
depend on the machine's load; its times do, so each row carries the load
average at its start.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from .mpirun import mpiexec

ROOT = Path(__file__).resolve().parents[2]


def counted_bytes(obj: Any, seen: set[int] | None = None) -> int:
    """Bytes of the NumPy arrays reachable from ``obj`` (dataclasses, mappings, sequences).

    Each array is counted once (views count as their own ``nbytes``); what
    Python objects around them weigh is left out, so this is a lower bound of
    what the model takes, and the part that grows with the blocks.
    """
    seen = set() if seen is None else seen
    if id(obj) in seen:
        return 0
    seen.add(id(obj))
    if isinstance(obj, np.ndarray):
        return int(obj.nbytes)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return sum(counted_bytes(getattr(obj, f.name), seen) for f in dataclasses.fields(obj))
    if isinstance(obj, dict) or hasattr(obj, "items"):
        try:
            return sum(counted_bytes(v, seen) for v in obj.values())
        except (AttributeError, TypeError):
            return 0
    if isinstance(obj, (list, tuple)):
        return sum(counted_bytes(v, seen) for v in obj)
    return 0


def model_bytes(model: Any) -> int:
    """Counted bytes of a model: its block system and its own arrays (supports, loads, laws)."""
    seen: set[int] = set()
    total = counted_bytes(model.system, seen)
    for name in ("law_index", "fixed", "prescribed", "prescribed_values", "loads", "load_dyads"):
        total += counted_bytes(getattr(model, name), seen)
    return total


def _peak_gb() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


def build(n: int, mode: str, comm: Any) -> Any:
    """The scene's model on this rank."""
    import ffdem
    from ffdem.parallel import distributed_box_grid

    if mode == "distributed":
        system: Any = distributed_box_grid((n, n, n), 1.0, comm=comm)
    else:
        system = ffdem.box_grid((n, n, n), 1.0)
    model = ffdem.Model(system, ffdem.Elastic.from_continuum(3e9, 0.25, 1.0))
    model.fix(system.centroids[:, 2] < 1.0)
    model.add_gravity(2500.0)
    return model


def floor_gb() -> float:
    """Peak RSS (GiB) of this process with ffdem, mpi4py and PETSc loaded and one PETSc vector.

    What every rank costs before it holds any part of a model; the benchmark
    reports it so that ratios can be quoted with and without it.
    """
    import ffdem.analyses.petsc.distributed  # noqa: F401  (the modules a solve loads)
    import ffdem.parallel  # noqa: F401
    from ffdem.solvers.petsc import import_petsc

    PETSc = import_petsc()
    v = PETSc.Vec().createMPI(12, comm=PETSc.COMM_WORLD)
    v.set(1.0)
    v.norm()
    v.destroy()
    return _peak_gb()


def worker(
    n: int, mode: str, out: Path, petsc_options: str | None = None, solver: str = "gamg"
) -> None:
    """Run under mpiexec: build and solve; rank 0 writes every rank's row as JSON."""
    from mpi4py import MPI

    import ffdem

    comm = MPI.COMM_WORLD
    load = os.getloadavg()[0]  # the machine's load as the run starts: times depend on it
    rss_floor = floor_gb()
    t = time.perf_counter()
    model = build(n, mode, comm)
    t_build = time.perf_counter() - t
    rss_build = _peak_gb()
    counted = model_bytes(model)
    r = ffdem.solve(
        model, method="petsc", tol=1e-8, petsc_options=petsc_options or None, petsc_solver=solver
    )
    system = model.system
    owned = int(system.owned.sum()) if mode == "distributed" else system.n_blocks // comm.size
    row = {
        "mode": mode,
        "n_blocks": n**3,
        "ranks": comm.size,
        "petsc_options": petsc_options or "",
        "solver": solver,
        "levels": (r.info.get("hierarchy") or {}).get("block_rows"),
        "load_avg": load,
        "rank": comm.rank,
        "local": system.n_blocks,
        "owned": owned,
        "model_bytes": counted,
        "bytes_per_block": counted / system.n_blocks,
        "iterations": int(r.iterations),
        "residual": float(r.info["residual"]),
        "build": t_build,
        "rss_floor_gb": rss_floor,
        **{k: float(v) for k, v in r.timings.items()},
        "rss_build_gb": rss_build,
        **{f"rss_{k}_gb": r.info.get(f"peak_rss_{k}_gb") for k in ("assemble", "setup", "solve")},
        "rss_end_gb": _peak_gb(),
    }
    rows = comm.gather(row, root=0)
    if comm.rank == 0:
        out.write_text(json.dumps(rows))


def run(
    n: int, mode: str, ranks: int, tmp: Path, petsc_options: str = "", solver: str = "gamg"
) -> list[dict]:
    """Launch one worker; every rank's row."""
    out = tmp / f"distributed_{mode}_{n}_{ranks}_{solver}.json"
    args = ["--worker", str(n), "--mode", mode, "--out", str(out), "--solver", solver]
    if petsc_options:
        args += [f"--petsc-options={petsc_options}"]
    wall = mpiexec("ffdem.benchmarks.bench_distributed", ranks, args)
    rows: list[dict] = json.loads(out.read_text())
    for row in rows:
        row["wall"] = wall
    return rows


COLUMNS = [
    ("mode", "model", "{}"),
    ("n_blocks", "blocks", "{:,}"),
    ("ranks", "P", "{}"),
    ("rank", "rank", "{}"),
    ("local", "local", "{:,}"),
    ("owned", "owned", "{:,}"),
    ("bytes_per_block", "model bytes/block", "{:,.0f}"),
    ("solver", "solver", "{}"),
    ("iterations", "CG its", "{}"),
    ("build", "build (s)", "{:.2f}"),
    ("assemble", "assemble (s)", "{:.2f}"),
    ("setup", "setup (s)", "{:.2f}"),
    ("solve", "solve (s)", "{:.2f}"),
    ("total", "solve total (s)", "{:.2f}"),
    ("rss_floor_gb", "RSS floor (GB)", "{:.3f}"),
    ("rss_build_gb", "RSS build (GB)", "{:.3f}"),
    ("rss_assemble_gb", "RSS assemble (GB)", "{:.3f}"),
    ("rss_setup_gb", "RSS setup (GB)", "{:.3f}"),
    ("rss_solve_gb", "RSS solve (GB)", "{:.3f}"),
    ("rss_end_gb", "RSS end (GB)", "{:.3f}"),
    ("wall", "mpiexec wall (s)", "{:.1f}"),
]


def ratios(rows: list[dict]) -> list[str]:
    """Per mode, P > 1 against P = 1: the largest rank's peak RSS and the wall times.

    Issue 17's targets at 10⁶ blocks are a per-rank peak ≤ 0.6× and a wall
    time ≤ 0.7× of P = 1. The peak is ``ru_maxrss`` (load does not change it);
    the times are only meaningful on a quiet machine with a core per rank.
    The peak ratio is given raw and with each process's ``rss_floor_gb``
    (Python, NumPy, PETSc loaded) taken off both sides, where the rows have it.
    """
    lines = []
    for mode in dict.fromkeys(r["mode"] for r in rows):
        by_p: dict[int, list[dict]] = {}
        for r in rows:
            if r["mode"] == mode:
                by_p.setdefault(int(r["ranks"]), []).append(r)
        if 1 not in by_p:
            continue
        one = by_p[1][0]
        for p, rs in sorted(by_p.items()):
            if p == 1:
                continue
            big = max(rs, key=lambda r: r["rss_end_gb"])
            peak = big["rss_end_gb"] / one["rss_end_gb"]
            net = ""
            if "rss_floor_gb" in big and "rss_floor_gb" in one:
                above = (big["rss_end_gb"] - big["rss_floor_gb"]) / (
                    one["rss_end_gb"] - one["rss_floor_gb"]
                )
                net = f" raw, {above:.2f}× above the per-process floor"
            total = max(r.get("total", float("nan")) for r in rs) / one.get("total", float("nan"))
            wall = rs[0]["wall"] / one["wall"]
            lines.append(
                f"- {mode}, {one['n_blocks']:,} blocks, P = {p} / P = 1: largest rank's peak RSS "
                f"{peak:.2f}×{net} (target ≤ 0.6), ffdem.solve {total:.2f}×, mpiexec wall "
                f"{wall:.2f}× (target ≤ 0.7; times need a quiet machine)"
            )
    return lines


def table(rows: list[dict], columns: list[tuple[str, str, str]] | None = None) -> str:
    """Markdown table of the rows; ``columns``: (key, header, format) triples (default
    :data:`COLUMNS`)."""
    cols = COLUMNS if columns is None else columns
    lines = ["| " + " | ".join(c[1] for c in cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        cells = [fmt.format(r[k]) if r.get(k) is not None else "–" for k, _, fmt in cols]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--worker", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--mode", default="distributed", help=argparse.SUPPRESS)
    parser.add_argument("--out", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--n", type=int, default=30, help="n³ blocks (default 30)")
    parser.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--modes", nargs="+", default=["distributed", "replicated"])
    parser.add_argument("--dir", type=Path, default=ROOT / "out", help="output folder")
    parser.add_argument(
        "--petsc-options", default="", help='PETSc options of the solve, e.g. "-ksp_monitor"'
    )
    parser.add_argument(
        "--parallel-options",
        default="",
        help="PETSc options added on P > 1 only, e.g. -matptap_via allatonce_merged "
        "(an algorithm of parallel matrices that one rank's matrices refuse)",
    )
    parser.add_argument(
        "--solver",
        default="gamg",
        choices=("gamg", "sa", "auto"),
        help="petsc_solver: PETSc's GAMG (default here: the tables of docs/scaling.md are "
        "its), ffdem's distributed smoothed aggregation, or ffdem.solve's default",
    )
    args = parser.parse_args(argv)
    if args.worker:
        worker(args.worker, args.mode, args.out, args.petsc_options, args.solver)
        return 0
    tmp = args.dir
    tmp.mkdir(exist_ok=True)
    rows: list[dict] = []
    for mode in args.modes:
        for p in args.ranks:
            opts = " ".join(o for o in (args.petsc_options, args.parallel_options * (p > 1)) if o)
            rows += run(args.n, mode, p, tmp, opts, args.solver)
    print(table(rows))
    print("\n".join(["", *ratios(rows)]))
    text = json.dumps(rows, indent=1)
    (tmp / "bench_distributed.json").write_text(text)
    suffix = "" if args.solver == "gamg" else f"_{args.solver}"
    (tmp / f"bench_distributed_{args.n}{suffix}.json").write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
