"""Pictures of generated block systems for ``docs/geometry.md``.

Two figures, redrawn by ``python -m ffdem.validation.figures_geometry [out_dir]``
(default ``docs/img``):

- ``cut_rock_mass.png``: a box cut by three dipping joint sets
  (:func:`ffdem.cut_blocks`), blocks drawn slightly shrunk towards their
  centroids so that the joints show; every face is coloured by the joint set
  it lies on (grey: the region's own faces).
- ``masonry_wall.png``: a running-bond wall with a window
  (:func:`ffdem.masonry.wall`); bricks coloured by kind (full, half, cut back
  at the window, base), and the bed and head joints outlined.

Nothing is solved: the figures show geometry only. Rendering uses matplotlib's
Agg back end (no display needed).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np

import ffdem

ROCK_SETS = (
    ffdem.JointSet(dip=35, dip_direction=120, spacing=0.45, origin=(0.1, 0.2, 0.3)),
    ffdem.JointSet(dip=75, dip_direction=300, spacing=0.5),
    ffdem.JointSet(dip=85, dip_direction=30, spacing=0.6),
)
ROCK_REGION = ((0.0, 0.0, 0.0), (2.0, 1.6, 1.2))
SET_COLOURS = ("#d95f02", "#1b9e77", "#7570b3")
REGION_COLOUR = "#bdbdbd"


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def block_faces(system: ffdem.BlockSystem) -> list[tuple[int, np.ndarray, int]]:
    """Every face of every block: ``(block, vertices (k, 3), contact index or -1)``.

    A block's surface is its boundary faces plus its side of every contact it
    takes part in.
    """
    out = []
    for faces, owners, is_contact in (
        (system.contacts, system.contacts.pairs, True),
        (system.boundary, system.boundary.blocks[:, None], False),
    ):
        off, xyz = faces.vertex_offsets, faces.vertex_coords
        for f in range(faces.n_faces):
            for b in owners[f]:
                out.append((int(b), xyz[off[f] : off[f + 1]], f if is_contact else -1))
    return out


def _draw(ax: Any, system: ffdem.BlockSystem, colours: list[str], shrink: np.ndarray) -> None:
    """Faces of every block, shrunk by ``shrink[b]`` towards the block centroid."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    polys = []
    for b, P, _ in block_faces(system):
        c = system.centroids[b]
        polys.append(c + shrink[b] * (P - c))
    ax.add_collection3d(
        Poly3DCollection(polys, facecolors=colours, edgecolors="k", linewidths=0.2, alpha=1.0)
    )
    lo, hi = system.mesh_points.min(axis=0), system.mesh_points.max(axis=0)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(hi - lo)
    ax.set_xlabel("x (east), m")
    ax.set_ylabel("y (north), m")
    ax.set_zlabel("z, m")


def rock_mass_figure(out: Path) -> str:
    """Draw the cut rock mass; returns the file name."""
    plt = _plt()
    s = ffdem.cut_blocks(ROCK_REGION, ROCK_SETS)
    tags = s.contact_data["joint_set"]
    colours = [
        SET_COLOURS[tags[f]] if f >= 0 and tags[f] >= 0 else REGION_COLOUR
        for _, _, f in block_faces(s)
    ]
    fig = plt.figure(figsize=(7, 5.5))
    ax = fig.add_subplot(projection="3d")
    _draw(ax, s, colours, np.full(s.n_blocks, 0.85))
    ax.view_init(elev=22, azim=-60)
    labels = [
        f"set {k}: dip {js.dip:g}°, dip dir. {js.dip_direction:g}°, spacing {js.spacing:g} m"
        for k, js in enumerate(ROCK_SETS)
    ]
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in SET_COLOURS]
    ax.legend(handles, labels, loc="upper left", fontsize=8)
    ax.set_title(f"cut_blocks: {s.n_blocks} convex blocks, {s.contacts.n_contacts} contacts")
    fig.savefig(out / "cut_rock_mass.png", dpi=110)
    plt.close(fig)
    return "cut_rock_mass.png"


def wall_figure(out: Path) -> str:
    """Draw a running-bond wall with a window; returns the file name."""
    plt = _plt()
    brick = (0.24, 0.115, 0.07)
    s = ffdem.masonry.wall(10, 6, brick, openings=[(0.42, 0.21, 0.98, 0.56)])
    full = np.prod(brick)
    kind = np.where(np.isclose(s.volumes, full, rtol=1e-9), 0, 1)
    kind[np.isclose(s.volumes, full / 2, rtol=1e-9)] = 2
    kind[s.cell_sets["base"]] = 3
    palette = ("#b2432f", "#e6ab02", "#f4a582", "#969696")
    colours = [palette[kind[b]] for b, _, _ in block_faces(s)]
    fig = plt.figure(figsize=(7, 5))
    ax = fig.add_subplot(projection="3d")
    shrink = np.full(s.n_blocks, 0.96)
    shrink[s.cell_sets["base"]] = 1.0  # a long base would drift visibly
    _draw(ax, s, colours, shrink)
    ax.set_yticks([])
    ax.set_ylabel("")
    ax.view_init(elev=15, azim=-75)
    names = ("full brick", "cut at the window", "half brick", "base")
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in palette]
    ax.legend(handles, names, loc="upper left", fontsize=8)
    ax.set_title(
        f"masonry.wall, running bond: {s.n_blocks} blocks, {s.contacts.n_contacts} contacts"
    )
    fig.savefig(out / "masonry_wall.png", dpi=110)
    plt.close(fig)
    return "masonry_wall.png"


def main(argv: list[str] | None = None) -> list[str]:
    """Write both figures into the folder given (default ``docs/img``)."""
    args = sys.argv[1:] if argv is None else argv
    out = Path(args[0]) if args else Path(__file__).resolve().parents[2] / "docs" / "img"
    out.mkdir(parents=True, exist_ok=True)
    names = [rock_mass_figure(out), wall_figure(out)]
    for n in names:
        print(out / n)
    return names


if __name__ == "__main__":
    main()
