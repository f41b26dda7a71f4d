"""Joint-set model benchmark: cutting and contact detection at ~10⁵ blocks.

Scene: a 10 × 10 × 10 m box cut by three persistent dipping joint sets
(dip/dip direction 35/120, 75/300 and 85/30, one spacing for all three),
the spacing chosen so that about ``--blocks`` blocks result (each set of three
planes bounds parallelepipeds of volume s³ / |det(n₁, n₂, n₃)|; the boundary
fragments add more). Three stages are timed once each, in wall and process
CPU time:

- ``cut``: the pure geometry, clipping convex blocks plane by plane
  (:func:`ffdem.geometry.cutting.cut_region`);
- ``detect``: :func:`ffdem.from_polyhedra` on the blocks, which finds the
  face-to-face contacts (the target is ≤ 30 s at 10⁵ blocks);
- ``tags``: the joint-set index of every contact.

Run ``python -m experiments.bench_cut [--blocks N]``. Prints a markdown
table and writes ``out/bench_cut.json``. Timings depend on the machine and its
load; the script reports, it does not judge.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

import ffdem
from ffdem.geometry.cutting import blocks_to_polyhedra, contact_tags, cut_region

SETS = ((35.0, 120.0), (75.0, 300.0), (85.0, 30.0))
SIZE = 10.0


def _timed(f: Any) -> tuple[Any, float, float]:
    w, c = time.perf_counter(), time.process_time()
    out = f()
    return out, time.perf_counter() - w, time.process_time() - c


def spacing_for(n_blocks: int) -> float:
    """Spacing (m) that cuts the box into about ``n_blocks`` interior parallelepipeds."""
    normals = np.array([ffdem.JointSet(d, a, 1.0).normal for d, a in SETS])
    det = abs(float(np.linalg.det(normals)))
    return float((SIZE**3 * det / n_blocks) ** (1.0 / 3.0))


def run(n_blocks: int) -> dict[str, Any]:
    """One benchmark record for a target block count."""
    h = spacing_for(n_blocks)
    sets = [ffdem.JointSet(d, a, h, origin=(0.01, 0.02, 0.03)) for d, a in SETS]
    region = ((0.0, 0.0, 0.0), (SIZE, SIZE, SIZE))
    (blocks, size), t_cut, c_cut = _timed(lambda: cut_region(region, sets))
    verts, faces, _ = blocks_to_polyhedra(blocks)
    system, t_det, c_det = _timed(lambda: ffdem.from_polyhedra(verts, faces))
    tags, t_tag, c_tag = _timed(lambda: contact_tags(system, blocks, 1e-6 * size))
    return {
        "target_blocks": n_blocks,
        "spacing_m": h,
        "blocks": system.n_blocks,
        "contacts": system.contacts.n_contacts,
        "boundary_faces": system.boundary.n_faces,
        "untagged_contacts": int(np.sum(tags < 0)),
        "cut_wall_s": t_cut,
        "cut_cpu_s": c_cut,
        "detect_wall_s": t_det,
        "detect_cpu_s": c_det,
        "tags_wall_s": t_tag,
        "tags_cpu_s": c_tag,
    }


def table(records: list[dict[str, Any]]) -> str:
    """Markdown table of the records."""
    lines = [
        "| blocks | contacts | cut wall (s) | detect wall (s) | detect CPU (s) | tags wall (s) |",
        "|---:|---:|---:|---:|---:|---:|",
    ]
    for r in records:
        lines.append(
            f"| {r['blocks']} | {r['contacts']} | {r['cut_wall_s']:.2f} | "
            f"{r['detect_wall_s']:.2f} | {r['detect_cpu_s']:.2f} | {r['tags_wall_s']:.2f} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    """Run the benchmark; print the table and write ``out/bench_cut.json``."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--blocks", type=int, nargs="+", default=[100_000])
    p.add_argument("--out", type=Path, default=Path("out"))
    args = p.parse_args(argv)
    records = [run(n) for n in args.blocks]
    print(table(records))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench_cut.json").write_text(json.dumps(records, indent=2))
    return records


if __name__ == "__main__":
    main()
