"""Small polyhedral models for the geometry tests: boxes, walls, prisms."""

from __future__ import annotations

import numpy as np

# Outward faces of a box whose corners are numbered as a VTK hexahedron.
BOX_FACES = [
    (0, 3, 2, 1),
    (4, 5, 6, 7),
    (0, 1, 5, 4),
    (1, 2, 6, 5),
    (2, 3, 7, 6),
    (3, 0, 4, 7),
]


def box_vertices(lo, hi) -> np.ndarray:
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    return np.array(
        [
            [x0, y0, z0],
            [x1, y0, z0],
            [x1, y1, z0],
            [x0, y1, z0],
            [x0, y0, z1],
            [x1, y0, z1],
            [x1, y1, z1],
            [x0, y1, z1],
        ],
        dtype=float,
    )


def boxes(bounds) -> tuple[np.ndarray, list[list[list[int]]]]:
    """Vertices and faces of boxes given as (lo, hi) pairs, each with its own vertices."""
    verts, faces = [], []
    for b, (lo, hi) in enumerate(bounds):
        verts.append(box_vertices(lo, hi))
        faces.append([[8 * b + i for i in f] for f in BOX_FACES])
    return np.concatenate(verts), faces


def wall_bounds(n_bricks: int, n_courses: int, brick=(0.4, 0.2, 0.1), halves: bool = False):
    """Running-bond wall on a foundation block: box bounds and the brick of each piece.

    Course k (z from k·lz) has whole bricks at x = i·lx when k is even, and a half brick
    at each end when k is odd. With ``halves`` every brick is drawn as two half-bricks
    (a conforming mesh); ``brick_of`` then names the brick each half belongs to. Block 0
    is the foundation, one block under the whole wall.
    """
    lx, ly, lz = brick
    L = n_bricks * lx
    bounds = [((0.0, 0.0, -lz), (L, ly, 0.0))]
    brick_of = [-1]
    nb = 0
    for k in range(n_courses):
        z0, z1 = k * lz, (k + 1) * lz
        if k % 2 == 0:
            cuts = [i * lx for i in range(n_bricks + 1)]
        else:
            cuts = [0.0] + [lx / 2 + i * lx for i in range(n_bricks)] + [L]
        for a, b in zip(cuts[:-1], cuts[1:], strict=True):
            if halves and b - a > 0.75 * lx:
                m = 0.5 * (a + b)
                bounds += [((a, 0.0, z0), (m, ly, z1)), ((m, 0.0, z0), (b, ly, z1))]
                brick_of += [nb, nb]
            else:
                bounds.append(((a, 0.0, z0), (b, ly, z1)))
                brick_of.append(nb)
            nb += 1
    return bounds, np.array(brick_of)
