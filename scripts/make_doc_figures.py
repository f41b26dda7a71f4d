"""Draw the figures of docs/output.md (docs/img/plot_*.png) with ffdem.plot.

Run from the repository root: ``python scripts/make_doc_figures.py`` (needs
matplotlib: ``pip install 'ffdem[report]'``). The scene is the one of the
docs' own example: a column of three 1 m blocks on a fixed base, under its
weight and a lateral force on the top block, with Mohr–Coulomb joints
(cohesion 3 kPa, tensile strength 5 kPa) that open at the heel and slip.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import ffdem  # noqa: E402
from ffdem import plot  # noqa: E402

OUT = Path(__file__).resolve().parents[1] / "docs" / "img"


def column() -> ffdem.Model:
    """The docs' push-over column (docs/output.md, "Figures")."""
    s = ffdem.box_grid((1, 1, 3), 1.0, face_points=3)
    law = ffdem.MohrCoulomb(kn=1e9, ks=1e9, friction_angle=30, cohesion=3e3, tensile_strength=5e3)
    m = ffdem.Model(s, law)
    m.fix(s.centroids[:, 2] < 1)
    m.add_gravity(2000.0)
    m.add_force(s.centroids[:, 2] > 2, (1.0e4, 0, 0))
    return m


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    m = column()
    steps = ffdem.io.StepRecorder(m)
    r = ffdem.solve(m, steps=10, max_step=0.1, callback=steps)
    figures = {
        "plot_pushover.png": lambda ax: plot.pushover(
            steps, block=2, dof="ux", point=(1.0, 1.0, 3.0), model=m, ax=ax
        ),
        "plot_section.png": lambda ax: plot.section(m, r, (0.5, 0.5, 0.0), (0, 1, 0), ax=ax),
        "plot_convergence.png": lambda ax: plot.convergence(r, ax=ax),
    }
    for name, draw in figures.items():
        fig, ax = plt.subplots(figsize=(5.5, 3.6) if name != "plot_section.png" else (4, 5))
        draw(ax)
        fig.tight_layout()
        fig.savefig(OUT / name, dpi=90)
        plt.close(fig)
        print(OUT / name)


if __name__ == "__main__":
    main()
