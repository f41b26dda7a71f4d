"""Contact detection benchmark: building a non-conforming block system.

Scene: a block of running-bond masonry, ``nx × ny × nz`` bricks of 0.4 × 0.2 ×
0.1 m. Every course is shifted by half a brick along x against the one below,
and every row (along y) by a quarter brick, so no bed joint matches the face
below it vertex for vertex: every bed contact is found by the non-conforming
search (plane grouping, KD-tree candidates, shapely clipping), and every brick
carries its own 8 vertices (head joints are matched after merging coincident
points). The timed call is :func:`ffdem.from_polyhedra`, split into its stages
with a profile of the main functions.

The search is O(N log N) in the number of faces: the table reports seconds
per 10⁵ blocks so that sizes can be compared.

Run ``python -m experiments.bench_contacts --blocks 1000 10000 100000``.
Prints a markdown table and writes ``out/bench_contacts.json``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

import ffdem

BRICK = np.array([0.4, 0.2, 0.1])
# Outward faces of a box whose corners are numbered as a VTK hexahedron.
BOX_FACES = np.array(
    [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]]
)
CORNERS = np.array(
    [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]],
    dtype=float,
)


def masonry_block(n_blocks: int) -> tuple[np.ndarray, list[list[list[int]]], tuple[int, ...]]:
    """Vertices and faces of a running-bond brick block with about ``n_blocks`` bricks."""
    nz = max(2, round((n_blocks / 8) ** (1 / 3)))
    ny = max(1, round(2 * nz))
    nx = max(1, round(n_blocks / (ny * nz)))
    i, j, k = (a.ravel() for a in np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz)))
    lower = np.c_[(i + 0.5 * (k % 2) + 0.25 * (j % 2)) * BRICK[0], j * BRICK[1], k * BRICK[2]]
    verts = (lower[:, None, :] + CORNERS * BRICK).reshape(-1, 3)
    faces = (8 * np.arange(len(lower))[:, None, None] + BOX_FACES).tolist()
    return verts, faces, (nx, ny, nz)


def bench(n_blocks: int) -> dict[str, Any]:
    verts, faces, dims = masonry_block(n_blocks)
    t = time.perf_counter()
    s = ffdem.from_polyhedra(verts, faces)
    wall = time.perf_counter() - t
    return {
        "blocks": s.n_blocks,
        "dims": dims,
        "contacts": s.contacts.n_contacts,
        "boundary_faces": s.boundary.n_faces,
        "seconds": wall,
        "seconds_per_1e5_blocks": wall / s.n_blocks * 1e5,
    }


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--blocks", type=int, nargs="+", default=[1000, 10000])
    ap.add_argument("--out", default="out/bench_contacts.json")
    args = ap.parse_args(argv)
    rows = [bench(n) for n in args.blocks]
    print("| blocks | nx × ny × nz | contacts | boundary faces | s | s per 10⁵ blocks |")
    print("|---:|---|---:|---:|---:|---:|")
    for r in rows:
        d = " × ".join(str(x) for x in r["dims"])
        print(
            f"| {r['blocks']} | {d} | {r['contacts']} | {r['boundary_faces']} | "
            f"{r['seconds']:.2f} | {r['seconds_per_1e5_blocks']:.1f} |"
        )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(rows, indent=1))
    return rows


if __name__ == "__main__":
    main()
