"""Per-rank costs measured by ``bench_distributed``, extrapolated to 10⁷ and 10⁸ blocks.

Reads the JSON rows of :mod:`ffdem.benchmarks.bench_distributed` (distributed
model, runs on P = 1 and P = 2 at one or more grid sizes) and prints the
tables of docs/scaling.md. Nothing is run at the target sizes; every figure is
a measured per-block cost times a block count, under these assumptions:

1. **Memory per rank** = the per-process floor (Python, NumPy, PETSc loaded;
   ``rss_floor_gb``) + the P = 2 rank's peak above that floor per *owned*
   block, times the blocks a rank owns, + the model bytes of the extra halo
   a brick with neighbours on all sides has. The P = 2 figure already holds
   the parallel overheads of a rank with one neighbour (the off-rank columns
   of K, PETSc's parallel products in GAMG's set-up) and a one-sided halo of
   ``local − owned`` blocks. A brick of m³ owned blocks inside a large grid
   has a halo of (m + 2)³ − m³; its extra blocks are costed at the build's
   peak per local block (``rss_build_gb`` above the floor), the upper figure.
   That a rank with 26 neighbours has the same parallel overhead per owned
   block as a rank with one is an assumption: the off-rank part grows with
   the halo fraction, which is larger for a small brick.
2. **Time per rank** of each stage (build, assembly, the preconditioner's set-up, one CG
   iteration) = the P = 2 rank's seconds per owned block times the blocks a
   rank owns, divided by an efficiency e (1 and 0.5). This is weak scaling
   from P = 2: communication at P ≫ 2 is not measured here. Times are those
   of the machine that ran the benchmark (its load average is in the rows).
3. **CG iterations** grow with the model: a least-squares fit
   ``its = a + b·log10(N)`` over the measured sizes (P = 2 rows), evaluated at N.
   Smoothed aggregation with the rigid-body near-null space is expected to
   converge at a rate independent of the size; the fit only carries the
   measured trend over.

``python -m ffdem.benchmarks.scaling_model out/bench_distributed_*.json``
(defaults: the GAMG files ``bench_distributed_<n>.json``, 10⁷ blocks on 128
ranks and 10⁸ on 1024); ``out/bench_distributed_*_sa.json`` for ffdem's own
hierarchy. Rows of two solvers are refused.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
GIB = 2**30

#: Default targets: (blocks, ranks).
SCALES = ((10**7, 128), (10**8, 1024))


@dataclass(frozen=True)
class Costs:
    """Per-rank costs measured at one size (the largest rank of P = 2 against P = 1).

    Bytes are per owned block above the floor unless named otherwise; seconds
    are per owned block.
    """

    n_blocks: int
    floor_gb: float
    peak_p1_gb: float
    peak_p2_gb: float
    bytes_owned: float  # P = 2 peak above the floor, per owned block
    bytes_owned_p1: float  # P = 1 peak above the floor, per block
    bytes_local_build: float  # P = 2 build peak above the floor, per local block
    halo_fraction: float  # P = 2: (local − owned) / owned
    stage_bytes: dict[str, float]  # P = 2 increase of the peak by stage, per owned block
    stage_bytes_p1: dict[str, float]  # the same for P = 1
    seconds: dict[str, float]  # P = 2: build, assemble, setup, one CG iteration
    wall_ratio: float  # mpiexec wall, P = 2 / P = 1
    solve_ratio: float  # ffdem.solve total, P = 2 / P = 1
    load_avg: float | None  # the machine's load when the P = 2 run started

    @property
    def peak_ratio(self) -> float:
        """Largest P = 2 rank's peak RSS over P = 1's, raw."""
        return self.peak_p2_gb / self.peak_p1_gb

    @property
    def peak_ratio_above_floor(self) -> float:
        """The same ratio with each process's floor taken off both sides."""
        return (self.peak_p2_gb - self.floor_gb) / (self.peak_p1_gb - self.floor_gb)


def load_rows(paths: list[Path]) -> list[dict[str, Any]]:
    """The distributed-mode rows of the given benchmark JSON files, all of one solver.

    Rows written before ``bench_distributed --solver`` existed are GAMG's.

    Raises
    ------
    ValueError
        Rows of more than one ``petsc_solver`` (their costs must not be mixed).
    """
    rows: list[dict[str, Any]] = []
    for p in paths:
        rows += [r for r in json.loads(Path(p).read_text()) if r["mode"] == "distributed"]
    solvers = sorted({r.get("solver", "gamg") for r in rows})
    if len(solvers) > 1:
        raise ValueError(f"rows of several solvers {solvers}: pass the files of one")
    return rows


STAGES = ("floor", "build", "assemble", "setup", "solve", "end")


def stage_increase(row: dict[str, Any]) -> dict[str, float]:
    """How much each stage raised the rank's peak RSS, bytes per owned block."""
    peaks = [row[f"rss_{s}_gb"] for s in STAGES]
    owned = row["owned"]
    return {s: (peaks[i + 1] - peaks[i]) * GIB / owned for i, s in enumerate(STAGES[1:])}


def costs_at(rows: list[dict[str, Any]], n_blocks: int) -> Costs:
    """:class:`Costs` of the P = 1 and P = 2 rows of one size (the largest P = 2 rank)."""
    one = [r for r in rows if r["n_blocks"] == n_blocks and r["ranks"] == 1]
    two = [r for r in rows if r["n_blocks"] == n_blocks and r["ranks"] == 2]
    if not one or not two:
        raise ValueError(f"{n_blocks} blocks: need rows of P = 1 and P = 2")
    p1, big = one[0], max(two, key=lambda r: r["rss_end_gb"])
    floor = max(r["rss_floor_gb"] for r in [*one, *two])
    owned, local = big["owned"], big["local"]
    its = max(int(big["iterations"]), 1)
    seconds = {
        "build": big["build"] / local,
        "assemble": big["assemble"] / owned,
        "setup": big["setup"] / owned,
        "cg_iteration": big["solve"] / its / owned,
    }
    return Costs(
        n_blocks=n_blocks,
        floor_gb=floor,
        peak_p1_gb=p1["rss_end_gb"],
        peak_p2_gb=big["rss_end_gb"],
        bytes_owned=(big["rss_end_gb"] - big["rss_floor_gb"]) * GIB / owned,
        bytes_owned_p1=(p1["rss_end_gb"] - p1["rss_floor_gb"]) * GIB / p1["owned"],
        bytes_local_build=(big["rss_build_gb"] - big["rss_floor_gb"]) * GIB / local,
        halo_fraction=(local - owned) / owned,
        stage_bytes=stage_increase(big),
        stage_bytes_p1=stage_increase(p1),
        seconds=seconds,
        wall_ratio=two[0]["wall"] / p1["wall"],
        solve_ratio=max(r["total"] for r in two) / p1["total"],
        load_avg=big.get("load_avg"),
    )


def iteration_fit(rows: list[dict[str, Any]]) -> tuple[float, float]:
    """(a, b) of ``its = a + b·log10(N)`` over the P = 2 rows (b = 0 from one size)."""
    pts = sorted({(r["n_blocks"], r["iterations"]) for r in rows if r["ranks"] == 2})
    x = np.log10([p[0] for p in pts])
    y = np.array([p[1] for p in pts], dtype=float)
    if len(np.unique(x)) < 2:
        return float(y.max()), 0.0
    b, a = np.polyfit(x, y, 1)
    return float(a), float(b)


def halo_blocks(owned: float) -> float:
    """Halo blocks of a cubic brick of ``owned`` blocks with neighbours on all sides."""
    m = owned ** (1.0 / 3.0)
    return (m + 2.0) ** 3 - m**3


def extrapolate(c: Costs, fit: tuple[float, float], n_blocks: int, ranks: int) -> dict[str, float]:
    """Per-rank memory and time of ``n_blocks`` on ``ranks`` ranks (assumptions: module doc)."""
    owned = n_blocks / ranks
    halo = halo_blocks(owned)
    # The P = 2 cost per owned block includes its own halo (halo_fraction);
    # only the halo beyond that is added, at the build's bytes per local block.
    extra = max(halo - c.halo_fraction * owned, 0.0)
    mem = c.floor_gb + (c.bytes_owned * owned + c.bytes_local_build * extra) / GIB
    its = fit[0] + fit[1] * np.log10(n_blocks)
    s = c.seconds
    t = {
        "build": s["build"] * (owned + halo),
        "assemble": s["assemble"] * owned,
        "setup": s["setup"] * owned,
        "cg": s["cg_iteration"] * its * owned,
    }
    return {
        "owned": owned,
        "halo_fraction": halo / owned,
        "mem_rank_gb": mem,
        "mem_total_gb": mem * ranks,
        "iterations": float(its),
        **{f"t_{k}": v for k, v in t.items()},
        "t_solve": t["assemble"] + t["setup"] + t["cg"],
    }


def pair_at(c: Costs, n_blocks: int) -> tuple[float, float]:
    """Peak per rank (GiB) of P = 1 and of P = 2 at ``n_blocks``, from the per-block costs.

    P = 1 at its own bytes per block, P = 2 at its bytes per owned block
    (halo as measured): the issue's 10⁶-block pair, without running it.
    """
    one = c.floor_gb + c.bytes_owned_p1 * n_blocks / GIB
    two = c.floor_gb + c.bytes_owned * n_blocks / 2 / GIB
    return one, two


def measured_table(rows: list[dict[str, Any]]) -> str:
    """Markdown: the measured per-rank costs of every size (P = 2 against P = 1)."""
    head = (
        "| blocks | floor (GiB) | P = 1 peak | P = 2 peak (largest rank) | ratio raw "
        "| ratio above floor | B/owned block, P = 1 | B/owned block, P = 2 | CG its P = 1 / 2 "
        "| wall P = 2 / P = 1 | load avg |"
    )
    lines = [head, "|" + "---|" * 11]
    for n in sorted({r["n_blocks"] for r in rows}):
        c = costs_at(rows, n)
        its = [r["iterations"] for r in rows if r["n_blocks"] == n]
        load = "–" if c.load_avg is None else f"{c.load_avg:.1f}"
        lines.append(
            f"| {n:,} | {c.floor_gb:.3f} | {c.peak_p1_gb:.3f} | {c.peak_p2_gb:.3f} "
            f"| {c.peak_ratio:.2f} | {c.peak_ratio_above_floor:.2f} | {c.bytes_owned_p1:,.0f} "
            f"| {c.bytes_owned:,.0f} | {min(its)} / {max(its)} | {c.wall_ratio:.2f} | {load} |"
        )
    return "\n".join(lines)


def stage_table(c: Costs) -> str:
    """Markdown: how much each stage raised the peak, P = 1 and P = 2, and P = 2's seconds."""
    lines = [
        "| stage | P = 1: peak increase (B per block) | P = 2: peak increase (B per owned "
        "block) | P = 2: seconds per owned block |",
        "|---|---|---|---|",
    ]
    secs = {"build": "build", "assemble": "assemble", "setup": "setup", "solve": "cg_iteration"}
    for stage, b in c.stage_bytes.items():
        sec = c.seconds.get(secs.get(stage, ""))
        cell = "–" if sec is None else f"{sec * 1e6:.1f} µs"
        if stage == "solve" and sec is not None:
            cell += " per CG iteration"
        lines.append(f"| {stage} | {c.stage_bytes_p1[stage]:,.0f} | {b:,.0f} | {cell} |")
    return "\n".join(lines)


def scale_table(c: Costs, fit: tuple[float, float], scales: list[tuple[int, int]]) -> str:
    """Markdown: per-rank memory and times at the target scales."""
    lines = [
        "| blocks | ranks | owned per rank | halo | per rank (GiB) | total (GiB) | CG its "
        "| build | assembly | set-up | CG | solve, e = 1 | solve, e = 0.5 |",
        "|" + "---|" * 13,
    ]
    for n, p in scales:
        e = extrapolate(c, fit, n, p)
        lines.append(
            f"| {n:.0e} | {p} | {e['owned']:,.0f} | {100 * e['halo_fraction']:.0f} % "
            f"| {e['mem_rank_gb']:.2f} | {e['mem_total_gb']:,.0f} | {e['iterations']:.0f} "
            f"| {e['t_build']:.1f} s | {e['t_assemble']:.1f} s | {e['t_setup']:.1f} s "
            f"| {e['t_cg']:.1f} s | {e['t_solve']:.0f} s | {2 * e['t_solve']:.0f} s |"
        )
    return "\n".join(lines)


def _scale(text: str) -> tuple[int, int]:
    n, p = text.split(":")
    return int(float(n)), int(p)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("json", nargs="*", type=Path, help="bench_distributed JSON files")
    parser.add_argument(
        "--scale", type=_scale, action="append", help="BLOCKS:RANKS (default 1e7:128, 1e8:1024)"
    )
    args = parser.parse_args(argv)
    paths = args.json or sorted((ROOT / "out").glob("bench_distributed_[0-9]*[0-9].json"))
    rows = load_rows(paths)
    if not rows:
        parser.error("no distributed rows in " + ", ".join(map(str, paths)))
    sizes = sorted({r["n_blocks"] for r in rows})
    c = costs_at(rows, sizes[-1])  # the largest size: the floor weighs least there
    fit = iteration_fit(rows)
    print("Measured (RSS in GiB, ru_maxrss; ratios P = 2 / P = 1):\n")
    print(measured_table(rows))
    print(f"\nP = 2 rank by stage at {c.n_blocks:,} blocks:\n")
    print(stage_table(c))
    one, two = pair_at(c, 10**6)
    print(
        f"\nAt 10⁶ blocks from these costs: P = 1 {one:.1f} GiB, P = 2 {two:.1f} GiB per rank "
        f"({two / one:.2f}×)"
    )
    print(f"\nCG iterations: {fit[0]:.1f} + {fit[1]:.2f} log10(N) (fit over {len(sizes)} sizes)\n")
    print(scale_table(c, fit, args.scale or list(SCALES)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
