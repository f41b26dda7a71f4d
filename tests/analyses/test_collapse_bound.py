"""The limit analysis as the upper end of a Newton collapse search (collapse_bound).

Why these must hold (docs/nonlinear.md, "How a collapse search ends"): any
equilibrium Newton reaches is feasible for the lower-bound LP, so no
equilibrium exists beyond the LP's λ_A, for any dilation. A search that stops
within ``min_step`` below λ_A is a certified collapse whatever the flow rule;
a stop well below it is a solver failure; a scene whose λ_A ≥ 1 has no bound
on the solve; prescribed motion has no LP at all. The references are closed
forms (Coulomb sliding at tan φ, toppling at b/h), not the LP itself.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

import ffdem

G = 9.81
TAN20 = float(np.tan(np.radians(20.0)))


def _slide(psi: float, scale: float = 1.0, **kw: Any) -> Any:
    """A 2 × 2 × 0.5 m block on a fixed base (φ = 20°): weight, then scale × a lateral g."""
    s = ffdem.box_grid((1, 1, 2), (2.0, 2.0, 0.5))
    law = ffdem.MohrCoulomb(kn=1e9, ks=1e9, friction_angle=20, dilation_angle=psi)
    rho = np.array([0.0, 2500.0])
    dead = ffdem.Model(s, law)
    dead.fix([0])
    dead.add_gravity(rho)
    settled = ffdem.solve(dead, **kw)
    live = ffdem.Model(s, law)
    live.fix([0])
    live.add_gravity(rho, g=(scale * G, 0.0, -G))
    return ffdem.solve(live, steps=10, initial=settled, **kw)


@pytest.mark.parametrize("psi", [20.0, 0.0])
def test_search_ends_certified_at_the_bound(psi: float) -> None:
    """Both flow rules: a certified collapse whose bracket holds tan φ, ended by the LP."""
    with pytest.raises(ffdem.ConvergenceError) as err:
        _slide(psi)
    e = err.value
    assert e.collapse is True and "limit analysis" in str(e)
    assert e.result.info["certificate"] == "limit analysis"
    lo, hi = e.bracket
    assert lo <= TAN20 * (1 + 1e-6) and hi >= TAN20 * (1 - 1e-6)
    assert hi - lo < 1e-4  # min_step: the search ended at the bound
    assert e.result.info["collapse_bound"] == pytest.approx(TAN20, rel=1e-6)
    # No step went past the bound, so none failed above the collapse.
    assert all(f["load_factor"] <= hi for f in e.result.info["failed_steps"])


def test_newton_alone_finds_the_same_collapse() -> None:
    """collapse_bound='none' is Newton's own search: the same bracket, its own certificate."""
    with pytest.raises(ffdem.ConvergenceError) as err:
        _slide(20.0, collapse_bound="none")
    e = err.value
    assert e.collapse is True and "limit analysis" not in str(e)
    assert e.result.info["collapse_bound"] is None
    assert e.bracket[0] <= TAN20 <= e.bracket[1] * (1 + 1e-6)


def test_a_stable_scene_is_not_bounded() -> None:
    """Half the collapse load: λ_A = 2 > 1, the solve reaches λ = 1 and reports λ_A."""
    r = _slide(20.0, scale=0.5 * TAN20)
    assert r.converged and r.load_factor == pytest.approx(1.0, abs=1e-12)
    assert r.info["collapse_bound"] == pytest.approx(2.0, rel=1e-6)
    assert r.info["failed_steps"] == [] and r.info["failed_step_time"] == 0.0


def test_a_stop_far_below_the_bound_is_a_solver_failure() -> None:
    """A crippled tangent solve (one GMRES iteration, no fall-back) fails the first plastic
    step of a 2 × 4 stack: the stop is no collapse, though the LP bounds it, and the
    message says both."""
    s = ffdem.box_grid((2, 1, 4), 1.0)
    law = ffdem.MohrCoulomb(kn=1e9, ks=1e9, friction_angle=30, dilation_angle=30)
    rho = np.full(s.n_blocks, 2000.0)
    base = s.centroids[:, 2] < 1
    dead = ffdem.Model(s, law)
    dead.fix(base)
    dead.add_gravity(rho)
    settled = ffdem.solve(dead)
    live = ffdem.Model(s, law)
    live.fix(base)
    live.add_gravity(rho, g=(G, 0.0, -G))
    with pytest.raises(ffdem.ConvergenceError) as err:
        ffdem.solve(live, steps=10, initial=settled, tangent="modified", krylov_maxiter=1,
                    krylov_restart=1, min_step=0.01)  # fmt: skip
    e = err.value
    bound = e.result.info["collapse_bound"]
    assert bound is not None and e.bracket[1] < bound - 0.01
    assert e.collapse is False and "not a confirmed collapse" in str(e)
    assert "limit analysis bounds the collapse load factor" in str(e)
    assert e.result.info["failed_step_time"] > 0.0 and len(e.result.info["failed_steps"]) >= 3


def test_prescribed_motion_has_no_bound() -> None:
    """Kinematic loading (λ scales a prescribed displacement): no LP is solved."""
    s = ffdem.box_grid((1, 1, 2), (2.0, 2.0, 0.5))
    m = ffdem.Model(s, ffdem.MohrCoulomb(kn=1e9, ks=1e9, friction_angle=20, dilation_angle=20))
    m.fix([0])
    m.add_gravity(np.array([0.0, 2500.0]))
    m.prescribe([1], (1e-4, 0.0, 0.0), dofs="ux")
    r = ffdem.solve(m, steps=2)
    assert r.info["collapse_bound"] is None


def test_bad_value_is_an_input_error() -> None:
    with pytest.raises(ffdem.InputError, match="collapse_bound"):
        _slide(20.0, collapse_bound="lp")
