"""Assembly benchmark: contacts per second and peak memory of the global stiffness.

Scene: the seed's cube of 2 m blocks at n³ blocks (3 n² (n − 1) contacts,
2 × 2 Gauss points per face), with k_n = E/h and k_s = 2G/h for G = 3e7 Pa,
ν = 0.3. For each size and back end, ``StiffnessPattern.assemble_elastic`` is
timed ``--repeat`` times on a built pattern (the pattern is built once per
system, so refills are what a solve and every Newton iteration pay), together
with the old dense path ``fill(contact_stiffness(...))``. The back ends take
turns within each repeat, so all of them see the same load on a shared
machine; the medians of wall and of process CPU time are reported. The peak ratio is the
tracemalloc peak of one call over the bytes of the BSR data it returns (the
matrix itself counts as 1).

Run ``python -m experiments.bench_assembly``. Prints a markdown table and
writes ``out/bench_assembly.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import ffdem
from ffdem.assembly import contact_stiffness, face_frame_D, lean, stiffness_pattern


def _peak_ratio(f: Callable[[], Any]) -> float:
    tracemalloc.start()
    try:
        K = f()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return peak / K.data.nbytes


def bench_size(
    n: int, repeat: int, backends: list[str], dense: bool, refill: bool = False
) -> list[dict[str, Any]]:
    """Rows (one per back end) for the n³-block cube."""
    system = ffdem.box_grid((n, n, n), 2.0)
    c = system.contacts
    law = ffdem.Elastic.from_continuum(2 * 3e7 * 1.3, 0.3, 2.0)
    m = c.n_contacts
    D = face_frame_D(c.normals, np.full(m, law.kn), np.full(m, law.ks))
    t = time.perf_counter()
    pattern = stiffness_pattern(system)
    t_pattern = time.perf_counter() - t
    rows = []
    runs: dict[str, Callable[[], Any]] = {
        "numba": lambda: pattern.assemble_elastic(system, D, use_numba=True),
        "numpy": lambda: pattern.assemble_elastic(system, D, use_numba=False),
    }
    if refill:
        # Values overwritten in an existing K of the pattern (what Newton can do):
        # no fresh matrix to allocate and fault in.
        K_out = pattern.assemble_elastic(system, D, use_numba=False)
        runs["numba (out=K)"] = lambda: pattern.assemble_elastic(
            system, D, use_numba=True, out=K_out
        )
        runs["numpy (out=K)"] = lambda: pattern.assemble_elastic(
            system, D, use_numba=False, out=K_out
        )
    if dense:
        runs["dense (old)"] = lambda: pattern.fill(contact_stiffness(system, D), use_numba=False)
    runs = {k: f for k, f in runs.items() if k.split()[0] in backends or k.startswith("dense")}
    first = {}
    for name, f in runs.items():
        t = time.perf_counter()
        K = f()
        first[name] = time.perf_counter() - t
    # Rounds that time every back end once, so that all of them see the same load
    # on a shared machine; wall and process CPU time are both kept.
    wall: dict[str, list[float]] = {k: [] for k in runs}
    cpu: dict[str, list[float]] = {k: [] for k in runs}
    for _ in range(repeat):
        for name, f in runs.items():
            t, tc = time.perf_counter(), time.process_time()
            f()
            wall[name].append(time.perf_counter() - t)
            cpu[name].append(time.process_time() - tc)
    for name, f in runs.items():
        sec = statistics.median(wall[name])
        sec_cpu = statistics.median(cpu[name])
        rows.append(
            {
                "n_blocks": n**3,
                "n_contacts": m,
                "backend": name,
                "pattern_s": t_pattern,
                "first_call_s": first[name],
                "median_s": sec,
                "median_cpu_s": sec_cpu,
                "contacts_per_s": m / sec,
                "contacts_per_cpu_s": m / sec_cpu,
                "peak_ratio": _peak_ratio(f),
                "bsr_data_MB": K.data.nbytes / 1e6,
                "load_avg": os.getloadavg()[0],
            }
        )
        print(
            f"n={n} {name}: {sec:.4f} s, {m / sec:,.0f} contacts/s "
            f"({m / sec_cpu:,.0f} per CPU s), peak {rows[-1]['peak_ratio']:.2f}x",
            flush=True,
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[15, 25, 35, 60])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--no-dense", action="store_true", help="skip the old dense path")
    parser.add_argument("--refill", action="store_true", help="also time refills in place (out=K)")
    parser.add_argument("--out", type=Path, default=Path("out"))
    args = parser.parse_args(argv)
    backends = ["numba", "numpy"] if lean.numba_available() else ["numpy"]
    print(f"back ends: {backends}; load average at start {os.getloadavg()}")
    rows = []
    for n in args.sizes:
        rows += bench_size(n, args.repeat, backends, not args.no_dense, args.refill)
    print()
    print(f"Medians of {args.repeat} calls; load average at end {os.getloadavg()}")
    print()
    print(
        "| blocks | contacts | back end | median wall (s) | contacts/s | contacts/CPU s "
        "| peak / matrix | load avg |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['n_blocks']:,} | {r['n_contacts']:,} | {r['backend']} | "
            f"{r['median_s']:.4f} | {r['contacts_per_s']:,.0f} | "
            f"{r['contacts_per_cpu_s']:,.0f} | {r['peak_ratio']:.2f} | {r['load_avg']:.1f} |"
        )
    first = [r for r in rows if r["backend"] == "numba"]
    if first:
        print(
            f"\nnumba first call (compile or cache load) at {first[0]['n_blocks']:,} blocks: "
            f"{first[0]['first_call_s']:.2f} s"
        )
    args.out.mkdir(parents=True, exist_ok=True)
    name = "bench_assembly.json" if not args.refill else "bench_assembly_refill.json"
    (args.out / name).write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
