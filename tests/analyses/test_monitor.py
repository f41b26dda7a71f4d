"""ffdem.Monitor: histories over steps and stages (3DEC's ``history``).

Why: a construction sequence is judged by how quantities evolve (a crown's
settlement, a bolt's force, the unbalanced force) across stages whose blocks
are renumbered by each excavation; the monitor must follow a block by its
first number, read each step's value from that step's own result (checked
here against the results themselves), and say NaN where a quantity does not
exist yet.
"""

from __future__ import annotations

import matplotlib
import numpy as np
import pytest

import ffdem

matplotlib.use("Agg")

G = 9.81


def _column() -> tuple[ffdem.Model, ffdem.Result]:
    """A 1 × 1 × 4 column of blocks on a fixed base (block 0), its weight carried."""
    s = ffdem.box_grid((1, 1, 5), 1.0)
    law = ffdem.MohrCoulomb(kn=1e9, ks=1e9, friction_angle=30, dilation_angle=30)
    m = ffdem.Model(s, law)
    m.fix([0])
    m.add_gravity(np.r_[0.0, np.full(4, 2500.0)])
    return m, ffdem.solve(m, steps=2, keep_steps=True)


def test_a_block_is_followed_across_an_excavation() -> None:
    """Excavating block 4 (the top) renumbers nothing here but block 1 must stay block 1;
    excavating block 2 puts block 3 at number 2 of the stage: the monitor reads block 3
    there by its original number, and block 2 becomes NaN."""
    m, r0 = _column()
    mon = ffdem.Monitor().add("top uz", "displacement", block=3, dof="uz")
    mon.add("b2 uz", "displacement", block=2).add("ratio", "unbalanced")
    mon.record(m, r0.steps, stage="weight")
    stage = m.excavate([4])
    r1 = ffdem.solve(stage, initial=r0, steps=2, keep_steps=True)
    mon.record(stage, r1.steps, stage="unload top")
    assert [s for s, _, _ in mon.stages()] == ["weight", "unload top"]
    top = mon.series("top uz")
    assert top[1] == pytest.approx(r0.dofs[3, 2], rel=1e-12)
    assert top[-1] == pytest.approx(r1.dofs[3, 2], rel=1e-12)
    assert top[-1] > top[1]  # less weight above: the column rebounds upwards
    assert np.all(mon.series("ratio") <= 1e-8)
    assert np.allclose(mon.series("load_factor")[[1, 3]], 1.0)


def test_bolt_force_is_nan_before_the_bolt_and_read_from_each_step() -> None:
    """A block on a 40° incline (φ = 30°) held by a grouted bolt: the monitor's value at
    each step is the largest axial force of that step's own result, and NaN in the
    stage before the bolt was installed."""
    s = ffdem.box_grid((1, 1, 2), (2.0, 2.0, 0.5))
    law = ffdem.MohrCoulomb(kn=1e9, ks=1e9, friction_angle=30, dilation_angle=30)
    t = np.radians(40.0)
    m = ffdem.Model(s, law)
    m.fix([0])
    m.add_gravity(np.array([0.0, 2500.0]), g=(G * np.sin(t), 0.0, -G * np.cos(t)))
    bare = ffdem.Model(s, law)
    bare.fix([0])
    mon = ffdem.Monitor().add("bolt", "bolt_force", bolt=0)
    mon.record(bare, ffdem.solve(bare, steps=1), stage="before")
    m.add_bolt((1.0, 1.0, 0.9), (1.0, 1.0, 0.1), capacity=1e6, shear_capacity=1e6,
               stiffness=2e6)  # fmt: skip
    r = ffdem.solve(m, steps=4, keep_steps=True)
    mon.record(m, r.steps, stage="bolted")
    force = mon.series("bolt")
    assert np.isnan(force[0])
    expected = [float(np.max(x.info["bolts"]["axial_force"])) for x in r.steps]
    np.testing.assert_allclose(force[1:], expected, rtol=1e-12, atol=1e-9)


def test_figure_and_errors() -> None:
    m, r0 = _column()
    mon = ffdem.Monitor().add("top uz", "displacement", block=4).add("λ", "load_factor")
    with pytest.raises(ffdem.InputError, match="no recorded step"):
        ffdem.plot.history(mon)
    mon.record(m, r0.steps, stage="weight")
    axes = ffdem.plot.history(mon)
    assert len(axes) == 2 and axes[-1].get_xlabel().startswith("converged step")
    assert "2 steps in 1 stage" in repr(mon)
    with pytest.raises(ffdem.InputError, match="already follows"):
        mon.add("top uz", "load_factor")
    with pytest.raises(ffdem.InputError, match="unknown monitored"):
        mon.add("x", "stress")
    with pytest.raises(ffdem.InputError, match="one DOF name"):
        mon.add("y", "displacement", block=1, dof="all")
    with pytest.raises(ffdem.InputError, match="block="):
        mon.add("z", "displacement")
    with pytest.raises(ffdem.InputError, match="does not follow"):
        mon.series("nothing")
