"""ffdem.plot: the numbers behind each figure, and each figure rendered with Agg."""

from __future__ import annotations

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
