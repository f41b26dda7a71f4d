"""Per-rank costs of Newton on a distributed model, extrapolated to 10⁶, 10⁷ and 10⁸ blocks.

Reads the JSON rows of :mod:`ffdem.benchmarks.bench_newton_distributed` (the
Mohr–Coulomb seed cube, P = 1 and P = 2, one or more sizes) and prints the
tables of docs/scaling.md's nonlinear section. Nothing is run at the target
sizes; every figure is a measured per-block cost times a block count, under
the assumptions of :mod:`ffdem.benchmarks.scaling_model` for the elastic
solve, adapted:

1. **Memory per rank** = the per-process floor + the P = 2 rank's peak above
   it per *owned* block (the Newton solve's end: elastic set-up, point
   history, the tangent's rows and its preconditioner) times the blocks a rank
   owns, + the extra halo of a brick with neighbours on all sides at the same
   bytes per block (an upper figure: halo blocks hold no tangent rows).
2. **Time per rank** = the P = 2 rank's Newton CPU seconds per owned block and
   per Krylov iteration, times the blocks a rank owns and the Krylov
   iterations, divided by an efficiency e (1 and 0.5): weak scaling from
   P = 2; communication at P ≫ 2 is not measured here. CPU time is used
   because the machine that measured it was shared: it does not count the
   waits for another process, so it is a lower figure of the wall time on an
   idle core.
3. **Krylov iterations** of the whole solve (10 load steps): a least-squares
   fit ``its = a + b·log10(N)`` over the measured sizes (P = 2 rows). Joints
   that slip sit under the load, so their number and the Newton iterations
   change with the resolution; the fit carries the measured trend over and
   nothing more.

``python -m ffdem.benchmarks.scaling_newton out/bench_newton_distributed_*.json``
(defaults: those files in ``out/``; targets 10⁷ blocks on 128 ranks and 10⁸
on 1024).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .scaling_model import GIB, SCALES, _scale, halo_blocks

ROOT = Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class NewtonCosts:
    """Costs at one size: the largest P = 2 rank against P = 1 (bytes per owned block
    above the floor; seconds per owned block and Krylov iteration)."""

    n_blocks: int
    floor_gb: float
    peak_p1_gb: float
    peak_p2_gb: float
    bytes_owned: float
    bytes_owned_p1: float
    halo_fraction: float  # P = 2: (local − owned) / owned
    newton_bytes: float  # P = 2: Newton's rise of the peak over the elastic solve's
    cpu_krylov: float  # P = 2: Newton CPU s per owned block per Krylov iteration
    krylov: int
    newton_iterations: int
    ratio_p1: float  # Newton / elastic wall time, P = 1
    wall_ratio: float  # Newton wall, P = 2 / P = 1
    load_avg: float

    @property
    def peak_ratio(self) -> float:
        return self.peak_p2_gb / self.peak_p1_gb


def costs_at(rows: list[dict[str, Any]], n_blocks: int) -> NewtonCosts:
    """:class:`NewtonCosts` of the P = 1 and P = 2 rows of one size."""
    one = [r for r in rows if r["n_blocks"] == n_blocks and r["ranks"] == 1]
    two = [r for r in rows if r["n_blocks"] == n_blocks and r["ranks"] == 2]
    if not one or not two:
        raise ValueError(f"{n_blocks} blocks: need rows of P = 1 and P = 2")
    p1, big = one[0], max(two, key=lambda r: r["rss_end_gb"])
    owned = big["owned"]
    return NewtonCosts(
        n_blocks=n_blocks,
        floor_gb=max(r["rss_floor_gb"] for r in [*one, *two]),
        peak_p1_gb=p1["rss_end_gb"],
        peak_p2_gb=big["rss_end_gb"],
        bytes_owned=(big["rss_end_gb"] - big["rss_floor_gb"]) * GIB / owned,
        bytes_owned_p1=(p1["rss_end_gb"] - p1["rss_floor_gb"]) * GIB / p1["owned"],
        halo_fraction=(big["local"] - owned) / owned,
        newton_bytes=(big["rss_end_gb"] - big["rss_elastic_gb"]) * GIB / owned,
        cpu_krylov=big["newton_cpu"] / max(big["krylov_iterations"], 1) / owned,
        krylov=int(big["krylov_iterations"]),
        newton_iterations=int(big["newton_iterations"]),
        ratio_p1=float(p1["ratio"]),
        wall_ratio=max(r["newton_wall"] for r in two) / p1["newton_wall"],
        load_avg=float(big.get("load_avg", float("nan"))),
    )


def krylov_fit(rows: list[dict[str, Any]]) -> tuple[float, float]:
    """(a, b) of ``its = a + b·log10(N)`` over the P = 2 rows (b = 0 from one size)."""
    pts = sorted({(r["n_blocks"], r["krylov_iterations"]) for r in rows if r["ranks"] == 2})
    x = np.log10([p[0] for p in pts])
    y = np.array([p[1] for p in pts], dtype=float)
    if len(np.unique(x)) < 2:
        return float(y.max()), 0.0
    b, a = np.polyfit(x, y, 1)
    return float(a), float(b)


def extrapolate(
    c: NewtonCosts, fit: tuple[float, float], n_blocks: int, ranks: int
) -> dict[str, float]:
    """Per-rank memory (GiB) and Newton time (s, e = 1) of ``n_blocks`` on ``ranks``."""
    owned = n_blocks / ranks
    its = max(fit[0] + fit[1] * np.log10(n_blocks), 1.0)
    if ranks == 1:
        halo, mem = 0.0, c.floor_gb + c.bytes_owned_p1 * owned / GIB
    else:
        # P = 2's bytes per owned block include its one-sided halo; a brick inside
        # a large grid (P > 2) adds the rest of its halo at the same bytes per block.
        halo = halo_blocks(owned) if ranks > 2 else c.halo_fraction * owned
        extra = max(halo - c.halo_fraction * owned, 0.0)
        mem = c.floor_gb + c.bytes_owned * (owned + extra) / GIB
    return {"owned": owned, "halo_fraction": halo / owned, "mem_rank_gb": mem,
            "mem_total_gb": mem * ranks, "krylov": float(its),
            "t_newton": c.cpu_krylov * its * owned}  # fmt: skip


def measured_table(rows: list[dict[str, Any]]) -> str:
    """Markdown: the measured costs of every size."""
    lines = [
        "| blocks | floor (GiB) | P = 1 peak | P = 2 peak (largest rank) | ratio raw "
        "| B/owned block P = 1 / P = 2 | Newton's rise over elastic (B/owned block, P = 2) "
        "| Newton its | Krylov its | Newton CPU per owned block per Krylov it (µs) "
        "| Newton / elastic wall, P = 1 | Newton wall P = 2 / P = 1 | load avg |",
        "|" + "---|" * 13,
    ]
    for n in sorted({r["n_blocks"] for r in rows}):
        c = costs_at(rows, n)
        lines.append(
            f"| {n:,} | {c.floor_gb:.3f} | {c.peak_p1_gb:.3f} | {c.peak_p2_gb:.3f} "
            f"| {c.peak_ratio:.2f} | {c.bytes_owned_p1:,.0f} / {c.bytes_owned:,.0f} "
            f"| {c.newton_bytes:,.0f} | {c.newton_iterations} | {c.krylov} "
            f"| {1e6 * c.cpu_krylov:.2f} | {c.ratio_p1:.2f} | {c.wall_ratio:.2f} "
            f"| {c.load_avg:.1f} |"
        )
    return "\n".join(lines)


def scale_table(c: NewtonCosts, fit: tuple[float, float], scales: list[tuple[int, int]]) -> str:
    """Markdown: per-rank memory and Newton time at the target scales."""
    lines = [
        "| blocks | ranks | owned per rank | halo | per rank (GiB) | total (GiB) "
        "| Krylov its | Newton, e = 1 | Newton, e = 0.5 |",
        "|" + "---|" * 9,
    ]
    for n, p in scales:
        e = extrapolate(c, fit, n, p)
        lines.append(
            f"| {n:.0e} | {p} | {e['owned']:,.0f} | {100 * e['halo_fraction']:.0f} % "
            f"| {e['mem_rank_gb']:.2f} | {e['mem_total_gb']:,.0f} | {e['krylov']:.0f} "
            f"| {e['t_newton']:.0f} s | {2 * e['t_newton']:.0f} s |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("json", nargs="*", type=Path, help="bench_newton_distributed files")
    parser.add_argument(
        "--scale", type=_scale, action="append", help="BLOCKS:RANKS (default 1e7:128, 1e8:1024)"
    )
    args = parser.parse_args(argv)
    paths = args.json or sorted((ROOT / "out").glob("bench_newton_distributed_*.json"))
    rows: list[dict[str, Any]] = []
    for p in paths:
        rows += json.loads(Path(p).read_text())
    if not rows:
        parser.error("no rows in " + ", ".join(map(str, paths)))
    sizes = sorted({r["n_blocks"] for r in rows})
    c = costs_at(rows, sizes[-1])  # the largest size: the floor weighs least there
    fit = krylov_fit(rows)
    print("Measured (RSS in GiB, ru_maxrss):\n")
    print(measured_table(rows))
    one = extrapolate(c, fit, 10**6, 1)["mem_rank_gb"]
    two = extrapolate(c, fit, 10**6, 2)["mem_rank_gb"]
    print(f"\nAt 10⁶ blocks from the {c.n_blocks:,}-block costs: P = 1 {one:.1f} GiB, "
          f"P = 2 {two:.1f} GiB per rank ({two / one:.2f}×)")  # fmt: skip
    print(f"\nKrylov iterations: {fit[0]:.1f} + {fit[1]:.2f} log10(N) ({len(sizes)} sizes)\n")
    print(scale_table(c, fit, [(10**6, 1), (10**6, 2), *(args.scale or SCALES)]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
