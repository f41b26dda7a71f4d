"""PETSc back-end benchmark: CG + GAMG iterations and times on P = 1 and P = 2 ranks.

Scene: the seed's Boussinesq cube (``validation.boussinesq``, ν = 0.3) at n³
blocks, solved floating (one block pinned, balanced loads), as in
``benchmarks.bench_direct``. n must be odd: 21³ ≈ 10⁴, 47³ ≈ 10⁵, 101³ ≈ 10⁶.

The driver (run it without mpiexec) launches one ``mpiexec -n P`` worker per
(size, P) and prints a markdown table of rank 0's figures:

- ``build``: the block system and the model (every rank builds the whole
  model from the same script, so this does not shrink with P);
- ``partition``: PT-Scotch on the contact graph (0 on one rank);
- ``assemble``: this rank's contact stiffnesses and block rows into BAIJ;
- ``setup``: the in-place BAIJ → AIJ conversion for GAMG and GAMG's hierarchy;
- ``solve``: the CG iterations; ``total``: ``ffdem.solve`` end to end, with
  the gather and the post-processing on every rank.

Each worker also checks its answer: the relative residual in the serial K of
the gathered solution, and, at sizes where CHOLMOD is quick (``--check-max``
blocks), the difference to the direct solution.

Run ``python -m ffdem.benchmarks.bench_petsc`` (``make bench-petsc``): sizes 21 and 47
on 1 and 2 ranks, plus a weak-scaling pair (37³ on one rank, 47³ on two).
``--big`` adds 101³ ≈ 10⁶ blocks, which needs about 20 GB per rank pair; do
not run it on a shared small machine. Writes ``out/bench_petsc.json``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from .mpirun import mpiexec

ROOT = Path(__file__).resolve().parents[2]


def worker(n: int, check_max: int, out: Path, petsc_options: str) -> None:
    """Run under mpiexec: one floating Boussinesq solve at n³ blocks; rank 0 writes JSON."""
    import resource

    import ffdem
    from ffdem.parallel import is_root
    from ffdem.validation.boussinesq import Case, build_model

    t = time.perf_counter()
    model = build_model(Case(n=n))
    t_build = time.perf_counter() - t
    # GAMG by name: the tables of docs/petsc.md are its; bench_distributed --solver
    # compares it with ffdem's own hierarchy (the default "auto" on rigid blocks).
    r = ffdem.solve(
        model, method="petsc", tol=1e-8, petsc_options=petsc_options or None, petsc_solver="gamg"
    )
    row: dict[str, float | int | str | None] = {
        "n_blocks": n**3,
        "n_dofs": 6 * n**3,
        "ranks": int(r.info["ranks"]),
        "partitioner": str(r.info["partitioner"]),
        "iterations": int(r.iterations),
        "residual": float(r.info["residual"]),
        "build": t_build,
        **{k: float(v) for k, v in r.timings.items()},
        # Peak resident memory of this rank (KiB on Linux).
        "max_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
        "direct_difference": None,
        "rss_model_gb": r.info.get("peak_rss_before_gb"),
        "rss_solve_gb": r.info.get("peak_rss_solve_gb"),
    }
    if n**3 <= check_max:
        ref = ffdem.solve(model, method="direct")
        row["direct_difference"] = float(np.abs(r.dofs - ref.dofs).max() / np.abs(ref.dofs).max())
    if is_root():
        out.write_text(json.dumps(row))


def run(n: int, ranks: int, check_max: int, petsc_options: str, tmp: Path) -> dict:
    """Launch one worker and return rank 0's row."""
    out = tmp / f"petsc_{n}_{ranks}.json"
    args = ["--worker", str(n), "--out", str(out), "--check-max", str(check_max)]
    if petsc_options:
        args += ["--petsc-options=" + petsc_options]
    wall = mpiexec("ffdem.benchmarks.bench_petsc", ranks, args)
    row = json.loads(out.read_text())
    row["wall"] = wall
    return dict(row)


COLUMNS = [
    ("n_blocks", "blocks", "{:,}"),
    ("ranks", "P", "{}"),
    ("iterations", "CG its", "{}"),
    ("build", "build (s)", "{:.2f}"),
    ("partition", "partition (s)", "{:.2f}"),
    ("assemble", "assemble (s)", "{:.2f}"),
    ("setup", "GAMG setup (s)", "{:.2f}"),
    ("solve", "CG solve (s)", "{:.2f}"),
    ("total", "ffdem.solve (s)", "{:.2f}"),
    ("rss_model_gb", "RSS model (GB)", "{:.2f}"),
    ("rss_solve_gb", "RSS solve (GB)", "{:.2f}"),
    ("max_rss_gb", "RSS end (GB)", "{:.2f}"),
    ("residual", "residual", "{:.1e}"),
    ("direct_difference", "vs direct", "{:.1e}"),
]


def table(rows: list[dict]) -> str:
    head = "| " + " | ".join(c[1] for c in COLUMNS) + " |"
    sep = "|" + "---|" * len(COLUMNS)
    lines = [head, sep]
    for r in rows:
        cells = [fmt.format(r[k]) if r.get(k) is not None else "–" for k, _, fmt in COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--worker", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--out", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--sizes", type=int, nargs="+", default=[21, 47], help="odd n, n³ blocks")
    parser.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    parser.add_argument(
        "--weak",
        type=int,
        nargs=2,
        default=[37, 47],
        metavar=("N1", "N2"),
        help="weak scaling: N1³ blocks on 1 rank, N2³ on 2 (0 0 to skip)",
    )
    parser.add_argument("--big", action="store_true", help="add 101³ ≈ 10⁶ blocks (~20 GB)")
    parser.add_argument(
        "--check-max", type=int, default=20_000, help="compare with CHOLMOD up to this many blocks"
    )
    parser.add_argument("--petsc-options", default="", help="extra PETSc options (a string)")
    args = parser.parse_args(argv)
    if args.worker:
        worker(args.worker, args.check_max, args.out, args.petsc_options)
        return 0

    sizes = list(args.sizes) + ([101] if args.big else [])
    tmp = ROOT / "out"
    tmp.mkdir(exist_ok=True)
    rows = []
    for n in sizes:
        for p in args.ranks:
            rows.append(run(n, p, args.check_max, args.petsc_options, tmp))
            print(table(rows[-1:]).splitlines()[-1], flush=True)
    weak = []
    if args.weak[0] and args.weak[1]:
        for n, p in ((args.weak[0], 1), (args.weak[1], 2)):
            done = [r for r in rows if r["n_blocks"] == n**3 and r["ranks"] == p]
            weak.append(done[0] if done else run(n, p, args.check_max, args.petsc_options, tmp))
    print("\nStrong scaling (same size, P = 1 and 2):\n")
    print(table(rows))
    if weak:
        print("\nWeak scaling (about the same blocks per rank):\n")
        print(table(weak))
    (tmp / "bench_petsc.json").write_text(json.dumps({"rows": rows, "weak": weak}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
