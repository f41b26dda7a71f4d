"""ffdem.plot: the numbers behind each figure, and each figure rendered with Agg.

``test_figures_of_a_wall_pushover_are_readable`` renders every figure of a real scene
(a dry-stack wall of 4 courses × 10 bricks, Mohr–Coulomb joints, settled under its
weight and then pushed sideways) and checks what a reader would otherwise find
unreadable. Set ``FFDEM_PLOT_DIR`` to a folder to keep its PNGs and look at them::

    FFDEM_PLOT_DIR=/tmp/figs .venv/bin/pytest -q tests/test_plot.py -k readable
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

import ffdem
from ffdem import plot

matplotlib = pytest.importorskip("matplotlib")
matplotlib.use("Agg")


@pytest.fixture(scope="module")
def rocking():
    """A 1 × 1 × 3 no-tension column rocking under a lateral top force, step by step."""
    s = ffdem.box_grid((1, 1, 3), 1.0, face_points=3)
    m = ffdem.Model(s, ffdem.NoTension(1e9, 1e9))
    m.fix(s.centroids[:, 2] < 1)
    m.add_gravity(2000.0)
    m.add_force(s.centroids[:, 2] > 2, (1.0e4, 0, 0))
    steps = ffdem.io.StepRecorder(m)
    r = ffdem.solve(m, steps=4, max_step=0.25, callback=steps)
    return m, r, steps


def test_pushover_curve_is_lambda_against_the_chosen_dof(rocking) -> None:
    # Why: the curve must be the solve's own numbers, starting unloaded.
    m, r, steps = rocking
    x, lam = plot.pushover_curve(steps, block=2, dof="ux")
    np.testing.assert_array_equal(lam, [0.0] + [s.load_factor for s in steps.results])
    np.testing.assert_array_equal(x[1:], [s.displacement[2, 0] for s in steps.results])
    assert x[-1] == r.displacement[2, 0] and np.all(np.diff(x) > 0)
    # A monitored point: the top corner moves with block 2 as u + θ × (p − c).
    p = np.array([1.0, 1.0, 3.0])
    xp, _ = plot.pushover_curve(steps.results, block=2, dof="ux", point=p, model=m)
    c = m.system.centroids[2]
    np.testing.assert_allclose(xp[-1], (r.displacement[2] + np.cross(r.rotation[2], p - c))[0])
    assert xp[-1] > x[-1]  # rocking: the top corner moves more than the centroid


def test_section_pieces_carry_the_point_states(rocking) -> None:
    # Why: a section shows where along a joint it opens, not only that it does.
    m, r, _ = rocking
    seg = plot.section_segments(m, r, origin=(0.5, 0.5, 0.0), normal=(0, 1, 0), pieces=6)
    assert set(seg["contacts"]) == {0, 1}  # both horizontal joints cut by y = 0.5
    st = seg["state"].reshape(-1, 6)
    ps = r.point_state
    for k, f in enumerate(seg["contacts"]):
        face = ps[m.system.contacts.qp_offsets[f] : m.system.contacts.qp_offsets[f + 1]]
        assert set(st[k]) <= set(face)
    assert 2 in st and 0 in st  # the base joint opens at its heel and stays shut at its toe
    assert len(seg["boundary"]) == 3 * 2 + 2  # two sides of three blocks, base and top
    np.testing.assert_allclose(seg["boundary"].reshape(-1, 2).min(axis=0), [-0.5, 0.0])
    np.testing.assert_allclose(seg["boundary"].reshape(-1, 2).max(axis=0), [0.5, 3.0])


def test_figures_render_with_agg(rocking, tmp_path) -> None:
    # Why: every figure function draws without error and writes a non-empty PNG.
    import matplotlib.pyplot as plt

    m, r, steps = rocking
    for name, draw in [
        ("pushover", lambda: plot.pushover(steps, block=2)),
        ("section", lambda: plot.section(m, r, (0.5, 0.5, 0), (0, 1, 0))),
        ("convergence", lambda: plot.convergence(r)),
    ]:
        ax = draw()
        path = tmp_path / f"{name}.png"
        ax.figure.savefig(path)
        plt.close(ax.figure)
        assert path.stat().st_size > 5000


def test_plot_bad_arguments(rocking) -> None:
    m, r, steps = rocking
    with pytest.raises(ffdem.InputError, match="dof must be one of"):
        plot.pushover_curve(steps, 0, dof="uq")
    with pytest.raises(ffdem.InputError, match="block must be a block index"):
        plot.pushover_curve(steps, 7)
    with pytest.raises(ffdem.InputError, match="non-empty list"):
        plot.pushover_curve([], 0)
    with pytest.raises(ffdem.InputError, match="needs model="):
        plot.pushover_curve(steps, 0, point=(0, 0, 0))
    elastic = ffdem.Model(m.system, ffdem.Elastic(1e9, 1e9))
    elastic.fix([0])
    with pytest.raises(ffdem.InputError, match="no Newton residuals"):
        plot.convergence(ffdem.solve(elastic))
    with pytest.raises(ffdem.InputError, match="non-zero"):
        plot.section_segments(m, r, (0, 0, 0), (0, 0, 0))


def test_import_ffdem_does_not_import_matplotlib() -> None:
    # Why: matplotlib is optional (the `report` extra).
    import subprocess
    import sys

    code = "import sys, ffdem, ffdem.plot; assert 'matplotlib' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.fixture(scope="module")
def wall_pushover():
    """wall(4, 10) on a fixed base, dry joints (φ = 30°, no cohesion or tension): settled
    under its weight, then a lateral body force of λ × 0.5 g in ten steps, every step kept.
    Its joints stick, slip and open; about a second."""
    s = ffdem.masonry.wall(4, 10)
    law = ffdem.MohrCoulomb(kn=1e9, ks=1e9, friction_angle=30, cohesion=0, tensile_strength=0)
    rho = np.where(np.isin(np.arange(s.n_blocks), s.cell_sets["bricks"]), 1800.0, 0.0)
    dead = ffdem.Model(s, law)
    dead.fix(s.cell_sets["base"])
    dead.add_gravity(rho)
    settled = ffdem.solve(dead)
    live = ffdem.Model(s, law)
    live.fix(s.cell_sets["base"])
    live.add_gravity(rho, g=(0.5 * 9.81, 0.0, -9.81))
    r = ffdem.solve(live, steps=10, max_step=0.1, initial=settled, keep_steps=True)
    return live, settled, r


def _assert_readable(fig) -> None:
    """Constrained layout, and nothing drawn outside the figure (clipped labels): the
    tight box of each axes holds its tick and axis labels, title, legend and notes."""
    from matplotlib.layout_engine import ConstrainedLayoutEngine

    assert isinstance(fig.get_layout_engine(), ConstrainedLayoutEngine)
    fig.canvas.draw()
    r, box = fig.canvas.get_renderer(), fig.bbox
    for ax in fig.axes:
        tight = ax.get_tightbbox(r)
        assert tight.x0 >= box.x0 - 1 and tight.x1 <= box.x1 + 1, "clipped left or right"
        assert tight.y0 >= box.y0 - 1 and tight.y1 <= box.y1 + 1, "clipped at top or bottom"
        for t in ax.texts:
            e = t.get_window_extent(r)
            assert box.x0 - 1 <= e.x0 and e.x1 <= box.x1 + 1, t.get_text()
            assert box.y0 - 1 <= e.y0 and e.y1 <= box.y1 + 1, t.get_text()


def test_figures_of_a_wall_pushover_are_readable(wall_pushover, tmp_path) -> None:
    # Why: labels were clipped, λ labels overlapped, blocks were named by index and a
    # wall's section was a thin strip under its legend (issue "No silent wrong answer",
    # UX part). The figures were looked at; these checks keep what was fixed.
    import matplotlib.pyplot as plt

    m, settled, r = wall_pushover
    s = m.system
    out = Path(os.environ.get("FFDEM_PLOT_DIR") or tmp_path)
    out.mkdir(parents=True, exist_ok=True)
    top = int(s.cell_sets["top"][-1])  # the top brick at the far end

    ax = plot.pushover(r.steps, block=top, model=m, initial=settled)
    _assert_readable(ax.figure)
    c = s.centroids[top]
    assert f"block at ({c[0]:.3g}, {c[1]:.3g}, {c[2]:.3g}) m" in ax.get_xlabel()
    assert f"block {top}" not in ax.get_xlabel()
    assert "[µm]" in ax.get_xlabel() and "λ" in ax.get_ylabel()  # 25 µm: no 0.000 mm ticks
    assert any("λ = 1" in t.get_text() for t in ax.texts)  # the highest λ, marked once
    ax.figure.savefig(out / "wall_pushover.png", dpi=80)
    plt.close(ax.figure)

    ax = plot.convergence(r)
    _assert_readable(ax.figure)
    rend = ax.figure.canvas.get_renderer()
    labels = [t.get_window_extent(rend) for t in ax.texts if t.get_text().startswith("λ=")]
    assert 2 <= len(labels) <= 12
    for i, a in enumerate(labels):  # no two λ labels overlap
        for b in labels[i + 1 :]:
            assert not a.overlaps(b)
    assert ax.texts[-1].get_text() == "λ=1"  # the final step is always labelled
    ax.figure.savefig(out / "wall_convergence.png", dpi=80)
    plt.close(ax.figure)

    mid = (0.0, 0.5 * 0.115, 0.0)
    ax = plot.section(m, r, mid, (0, 1, 0))
    _assert_readable(ax.figure)
    w, h = ax.figure.get_size_inches()
    assert 2.5 < w / h < 5  # shaped by the 2.4 m × 0.35 m wall, not a strip in a 6 × 4 box
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("x [m]", "z [m]")
    assert "y = 0.0575 m" in ax.get_title(loc="left")
    rend = ax.figure.canvas.get_renderer()
    legend = ax.get_legend().get_window_extent(rend)
    assert not legend.overlaps(ax.get_window_extent(rend))  # above the wall, not on it
    ax.figure.savefig(out / "wall_section.png", dpi=80)
    plt.close(ax.figure)

    ax = plot.section(m, r, (1.1, 0.0, 0.0), (1, 0, 0))  # through the wall: tall and narrow
    _assert_readable(ax.figure)
    w, h = ax.figure.get_size_inches()
    assert h > w and h <= 6.2
    assert ax.get_xlabel() == "y [m]" and ax.xaxis_inverted()  # seen from +x: y to the left
    rend = ax.figure.canvas.get_renderer()
    assert not ax.get_legend().get_window_extent(rend).overlaps(ax.get_window_extent(rend))
    ax.figure.savefig(out / "wall_section_across.png", dpi=80)
    plt.close(ax.figure)


def test_staged_pushover_starts_at_the_initial_state(wall_pushover) -> None:
    # Why: a staged solve's displacements include the first stage; the curve started at
    # (0, 0) whatever the initial state (wrong for uz under self-weight).
    m, settled, r = wall_pushover
    top = int(m.system.cell_sets["top"][-1])
    z, lam = plot.pushover_curve(r.steps, top, "uz", initial=settled)
    assert lam[0] == 0 and z[0] == settled.displacement[top, 2] < 0
    z0, _ = plot.pushover_curve(r.steps, top, "uz")
    assert z0[0] == 0.0 and np.array_equal(z0[1:], z[1:])
    with pytest.raises(ffdem.InputError, match="initial must be an ffdem.Result"):
        plot.pushover_curve(r.steps, top, initial=settled.displacement)


def test_convergence_labels_only_key_steps() -> None:
    # Why: ten steps at λ = 0.577 gave ten overlapping "λ=0.58" labels.
    x = np.arange(0.0, 50.0, 5.0)
    labels = ["λ=0.1", "λ=0.25", "λ=0.475", "λ=0.531"] + ["λ=0.577"] * 6
    keep = plot._key_steps(x, labels, width=4.0)
    assert keep[0] == 0 and labels[keep[-1]] == "λ=0.577"
    shown = [labels[i] for i in keep]
    assert len(shown) == len(set(shown))  # each λ once
    assert np.all(np.diff(x[keep]) >= 4.0)  # a label width apart
    # The last label too close to the one kept before it: it takes that one's place.
    assert plot._key_steps(np.array([0.0, 5, 10, 14]), list("abcd"), width=8.0) == [0, 3]
    assert plot._key_steps(np.array([0.0, 0.5]), ["λ=0.5", "λ=1"], width=2.0) == [1]
    assert plot._key_steps(np.array([0.0]), ["λ=1"], width=2.0) == [0]


def test_block_names_and_section_size() -> None:
    s = ffdem.box_grid((2, 1, 1), 1.0)
    m = ffdem.Model(s, ffdem.Elastic(1e9, 1e9))
    assert plot.block_name(m, 1) == "block at (1.5, 0.5, 0.5) m"
    assert plot.block_name(None, 1) == "block 1"
    w, h = plot.section_figsize((10.0, 1.0))
    assert w == 8.0 and 2.2 <= h < 3
    w, h = plot.section_figsize((1.0, 10.0))
    assert h > w and h <= 6.2
