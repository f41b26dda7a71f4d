"""The one Newton driver on deformable blocks: every option a rigid model has.

Before the engine change a deformable model ran a second Newton that read two
of the options, refused ``initial=`` and never certified a collapse. Each test
names what it would catch.
"""

from __future__ import annotations

import numpy as np
import pytest

import ffdem

RHO, G = 2500.0, 9.81
PHI = 30.0


def _block_on_base(deform: bool, lateral: float = 0.0) -> ffdem.Model:
    """A 2 × 2 × 0.5 m block on a fixed base; its weight W, a lateral force ``lateral`` W."""
    s = ffdem.box_grid((1, 1, 2), (2.0, 2.0, 0.5))
    law = ffdem.MohrCoulomb(kn=1e9, ks=1e9, friction_angle=PHI)
    m = ffdem.Model(s, law)
    if deform:
        m.set_deformable([1], E=1e9, nu=0.25)
    m.fix([0])
    m.add_gravity(np.array([0.0, RHO]))
    if lateral:
        W = RHO * G * s.volumes[1]
        m.add_force([1], (lateral * W, 0.0, 0.0))
    return m


@pytest.mark.parametrize("deform", [False, True])
def test_staged_collapse_is_certified_with_tan_phi_in_the_bracket(deform: bool) -> None:
    """Dead weight first, then a lateral force W by λ: Coulomb sliding at λ = tan φ.

    The deformable block must take the same path as the rigid one: ``initial=`` from
    the dead-load stage, and a certified collapse (``collapse=True``) whose bracket
    holds tan φ to 1e-3 (the old deformable Newton raised an uncertified failure)."""
    dead = ffdem.solve(_block_on_base(deform), steps=1)
    with pytest.raises(ffdem.ConvergenceError) as err:
        ffdem.solve(_block_on_base(deform, lateral=1.0), steps=10, initial=dead)
    lo, hi = err.value.bracket
    mu = np.tan(np.radians(PHI))
    assert err.value.collapse
    assert lo <= mu <= hi and hi - lo < 1e-3
    assert err.value.result.load_factor == lo  # the last converged state is kept
    if deform:
        assert err.value.result.strain is not None


def test_deformable_newton_honours_the_options(tmp_path) -> None:
    """callback, keep_steps, checkpoint and resume on a deformable model (all ignored
    before): the resumed run must end on the uninterrupted run's state."""
    m = _block_on_base(True, lateral=0.3)
    seen: list[int] = []
    full = ffdem.solve(m, steps=4, keep_steps=True, callback=lambda rec, q, tau: seen.append(1))
    assert len(seen) == len(full.history) == len(full.steps) >= 2
    assert full.steps[-1].strain is not None and full.kind_dofs is not None
    ck = tmp_path / "ck.npz"
    stop = []

    def interrupt(rec, q, tau):
        stop.append(1)
        if len(stop) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        ffdem.solve(_block_on_base(True, lateral=0.3), steps=4, checkpoint=ck, callback=interrupt)
    resumed = ffdem.solve(_block_on_base(True, lateral=0.3), steps=4, checkpoint=ck, resume=ck)
    np.testing.assert_allclose(resumed.displacement, full.displacement, rtol=1e-10, atol=1e-15)
    np.testing.assert_allclose(resumed.kind_dofs, full.kind_dofs, rtol=1e-10, atol=1e-18)


@pytest.mark.parametrize("method", ["direct", "amg"])
def test_deformable_newton_honours_method(method: str) -> None:
    """``method`` reaches the deformable Newton (it always used SuperLU before): the
    backend that ran is the one asked for, and both give the same state."""
    r = ffdem.solve(_block_on_base(True, lateral=0.3), method=method, steps=2)
    assert r.info["method"] == method
    ref = ffdem.solve(_block_on_base(True, lateral=0.3), method="direct", steps=2)
    np.testing.assert_allclose(r.displacement, ref.displacement, rtol=1e-6,
                               atol=1e-9 * np.abs(ref.displacement).max())  # fmt: skip


def test_a_rigid_stage_starts_a_deformable_one() -> None:
    """A rigid model's result starts a deformable stage of the same blocks: it has no
    strains, so they start at zero, which is exact (a rigid state strains nothing)."""
    dead = ffdem.solve(_block_on_base(False), steps=1)
    r = ffdem.solve(_block_on_base(True, lateral=0.2), steps=2, initial=dead)
    assert r.converged and r.kind_dofs is not None


def test_elastic_initial_is_refused() -> None:
    """``initial=`` on an elastic solve was silently ignored; now it says why."""
    s = ffdem.box_grid((1, 1, 2), 1.0)
    m = ffdem.Model(s, ffdem.Elastic(1e9, 1e9))
    m.fix([0])
    m.add_gravity(RHO)
    r = ffdem.solve(_block_on_base(False), steps=1)
    with pytest.raises(ffdem.InputError, match="initial="):
        ffdem.solve(m, initial=r)
