"""Non-associative joints solved as a sequence of associative problems (frozen normal bounds).

Why these must hold: the scheme is only right if the frozen (associative) law
coincides with the true non-associative law where the frozen normal traction
equals the actual one (checked point by point), and if the solve it drives
reaches the closed-form sliding load and certifies it honestly, while the
earlier residual-merit scheme stays available and uncertified
(docs/nonlinear.md, "Non-associative joints").
"""

import numpy as np
import pytest

import ffdem
from ffdem.analyses.nonassociative import (
    CERTIFICATE,
    STAGNANT,
    STAGNANT_BRACKETED,
    _stagnant,
    frozen_law,
    non_associative_points,
)
from ffdem.laws.constitutive import OPEN, SLIP, STICK, History, evaluate, point_laws
from ffdem.validation import hardcases


def _points(law, n):
    sysm = ffdem.box_grid((2, 1, 1), 1.0)
    pl = point_laws([law], np.zeros(1, dtype=np.int64), sysm)
    take = np.resize(np.arange(pl.n_points), n)
    return type(pl)(**{k: getattr(pl, k)[take] for k in pl.__dataclass_fields__})


@pytest.mark.parametrize("psi", [0.0, 10.0])
def test_frozen_law_is_the_true_law_at_its_fixed_point(psi):
    """With σ̄_n equal to the true law's returned σ_n, the frozen associative law returns
    the same traction at sticking, sliding and open points (perfectly plastic joint)."""
    mc = ffdem.MohrCoulomb(
        kn=2e9, ks=8e8, friction_angle=30.0, cohesion=2e4, tensile_strength=1e4,
        dilation_angle=psi, residual_cohesion=2e4, residual_tensile_strength=1e4,
    )  # fmt: skip
    n = 400
    law = _points(mc, n)
    assert non_associative_points(law).all()
    rng = np.random.default_rng(3)
    delta = np.column_stack(
        [rng.uniform(-4e-5, 2e-5, n), rng.normal(0, 6e-5, n), rng.normal(0, 6e-5, n)]
    )
    hist = History(failed=np.ones(n, dtype=bool), plastic=np.zeros((n, 3)))
    true = evaluate(law, delta, hist)
    frozen = evaluate(frozen_law(law, true.traction[:, 0]), delta, hist)
    states = set(true.state.tolist())
    assert {STICK, SLIP, OPEN} <= states  # every branch is exercised
    np.testing.assert_array_equal(frozen.state, true.state)
    np.testing.assert_allclose(frozen.traction, true.traction, atol=1e-9 * 2e4)
    np.testing.assert_allclose(frozen.history.plastic, true.history.plastic, atol=1e-15)
    # The frozen law is associative: its tangent is symmetric (a potential exists).
    C = frozen.tangent
    assert np.abs(C - np.swapaxes(C, 1, 2)).max() < 1e-9 * 8e8


def test_associative_points_are_left_alone():
    mc = ffdem.MohrCoulomb(kn=1e9, ks=1e9, friction_angle=30.0, cohesion=1e3, dilation_angle=30.0)
    law = _points(mc, 9)
    frozen = frozen_law(law, np.full(9, -1e5))
    assert not non_associative_points(law).any()
    np.testing.assert_array_equal(frozen.cohesion, law.cohesion)
    np.testing.assert_array_equal(frozen.tan_phi, law.tan_phi)


def _run(non_associative, **kw):
    sc, ref = hardcases.sliding(0.0)
    dead = ffdem.solve(sc.dead, steps=4)
    total = hardcases._twin(sc.live)
    scale = 1.25 * ref
    total.clear_loads()
    total.add_loads_from(sc.live, scale)
    total.add_loads_from(sc.dead)
    with pytest.raises(ffdem.ConvergenceError) as err:
        # The scheme's own search and certificate: the limit analysis's bound would
        # end the search and certify it first (tests/analyses/test_collapse_bound.py).
        ffdem.solve(total, steps=10, initial=dead, non_associative=non_associative,
                    collapse_bound="none", **kw)  # fmt: skip
    return err.value, scale, ref


def test_sliding_block_psi_zero_is_certified_as_frozen_bound_collapse():
    """Flat block, φ = 20°, ψ = 0, under a lateral body force: λ = tan φ. The frozen-bound
    scheme certifies it (the normal tractions are fixed by equilibrium here, so the
    certificate is a proof) and labels the certificate as that of the frozen problem."""
    err, scale, ref = _run("frozen")
    lam = err.result.load_factor * scale
    lo, hi = (b * scale for b in err.bracket)
    assert -1e-3 < lam / ref - 1 <= 1e-9
    assert err.collapse is True
    assert lo <= ref * (1 + 1e-5) and ref <= hi * (1 + 1e-5)
    assert "frozen-normal-bound" in str(err) and str(err).startswith("collapse")
    assert err.result.info["certificate"] == CERTIFICATE
    steps = err.result.history
    assert all("fixed_point_iterations" in h or h.get("fallback") for h in steps)


def test_residual_scheme_stays_available_and_uncertified():
    """Newton on the true law's residual certifies nothing (``dynamic_check="none"``:
    the scheme alone); by default its undecided stop is then relaxed dynamically, which
    runs away 1 % above it (ffdem/analyses/dynamic_check.py), a collapse of another
    kind whose bracket holds the closed form."""
    err, scale, ref = _run("residual", dynamic_check="none")
    assert abs(err.result.load_factor * scale / ref - 1) < 1e-3
    assert err.collapse is False and "not a confirmed collapse" in str(err)
    err, scale, ref = _run("residual")
    assert err.collapse is True and err.result.info["certificate"] == "dynamic relaxation"
    lo, hi = np.asarray(err.bracket) * scale
    assert lo <= ref * (1 + 1e-5) and ref <= hi


def test_unknown_scheme_is_refused():
    sc, _ = hardcases.sliding(0.0)
    with pytest.raises(ffdem.InputError, match="non_associative"):
        ffdem.solve(sc.live, steps=2, non_associative="tresca")


def test_schemes_reach_one_equilibrium_on_a_small_seed_cube():
    """On a small Mohr–Coulomb seed cube every step converges, so every scheme must
    reach the same equilibrium (the comparison experiments/bench_nonassociative.py
    times at 25³ rests on it)."""
    from ffdem.analyses.options import NON_ASSOCIATIVE
    from ffdem.validation import nonlinear

    _, model, _ = nonlinear.seed_mohr_coulomb(7, steps=1, warm_up=False)
    settle = {}
    for scheme in NON_ASSOCIATIVE:
        r = ffdem.solve(model, steps=3, max_step=1.0 / 3, non_associative=scheme)
        settle[scheme] = float(-r.displacement[:, 2].min())
    assert set(settle) == {"auto", "frozen", "residual"}
    ref = settle["auto"]
    assert ref > 0
    assert max(settle.values()) - min(settle.values()) <= 1e-10 * ref


def test_stagnation_window_is_shorter_below_a_certified_collapse():
    """A frozen sequence whose true-law force ratio stops halving is given up after
    STAGNANT further solves, and after STAGNANT_BRACKETED (2) below a certified
    collapse (docs/nonlinear.md, "How a collapse search ends"); a sequence still
    converging by decades is never called stagnant."""
    assert STAGNANT_BRACKETED < STAGNANT
    flat = [1e-3] + [8e-4] * 6
    assert _stagnant(flat[:3], STAGNANT_BRACKETED)
    assert not _stagnant(flat[:3])
    assert not _stagnant(flat[:STAGNANT])
    assert _stagnant(flat[: STAGNANT + 1])
    converging = [10.0**-k for k in range(1, 9)]
    assert not any(_stagnant(converging[:n], STAGNANT_BRACKETED) for n in range(1, 9))
