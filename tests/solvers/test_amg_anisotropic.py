"""The anisotropic-lattice rule of the AMG set-up (``AMGSolver`` option ``"anisotropic"``).

Why these must hold: on a lattice where at least ``FILTER_WEAK_FRACTION`` of
the fine connections are weak (the 10:1 flat-block scene), the solver
replaces the options named in ``ANISOTROPIC`` (strength threshold, coarse
size) and aggregates again; everywhere else it must build exactly the
hierarchy of before, so that no other scene's iterations change
(docs/performance.md, "Anisotropic lattices"). The rule is a shortcut for
options a caller could set by hand, so its hierarchy must equal the one
built from those options explicitly; options the caller sets must win; and a
Newton loop's reused aggregates must keep the rule's options.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from ffdem.benchmarks.scenes import build_scene, linear_system
from ffdem.errors import InputError
from ffdem.solvers import amg_setup
from ffdem.solvers.amg import ANISOTROPIC, DEFAULTS, AMGSolver

MAX_COARSE = 10  # a few hundred blocks: three to five levels


@pytest.fixture(scope="module", params=["seed", "layered", "elongated", "column"])
def system(request):
    A, B, b = linear_system(build_scene(request.param, 300))
    return request.param, amg_setup.as_bsr6(A), B, b


def _solver(A, B, **kw) -> AMGSolver:
    amg_setup.seed_spectral_estimate(3)  # the ρ estimate starts from a random vector
    s = AMGSolver(tol=1e-8, reuse_aggregates=False, max_coarse=MAX_COARSE, **kw)
    s.factorize(A, near_nullspace=B)
    return s


def _same_hierarchy(s1: AMGSolver, s2: AMGSolver) -> None:
    assert len(s1._ml.levels) == len(s2._ml.levels)
    for l1, l2 in zip(s1._ml.levels, s2._ml.levels, strict=True):
        assert l1.A.shape == l2.A.shape
        assert float(sp.linalg.norm(sp.csr_matrix(l1.A - l2.A))) == 0.0


def test_rule_fires_on_the_flat_blocks_only(system) -> None:
    """Detected on the 10:1 scene (2/3 weak), not on the seed, layered or column scenes."""
    scene, A, B, _ = system
    s = _solver(A, B)
    assert s.info["anisotropic"] == (scene == "elongated")
    if scene == "elongated":
        assert s.info["weak_fraction"] >= 0.5  # 2/3 inside; fewer side contacts at 3 × 3 × 30
    else:
        assert s.info["weak_fraction"] < 1 / 3


def test_isotropic_scenes_keep_the_hierarchy_of_before(system) -> None:
    """Where the rule does not fire, the default equals ``anisotropic={}`` exactly."""
    scene, A, B, b = system
    if scene == "elongated":
        pytest.skip("the rule fires here")
    s, before = _solver(A, B), _solver(A, B, anisotropic={})
    _same_hierarchy(s, before)
    s.solve(b)
    before.solve(b)
    assert s.info["iterations"] == before.info["iterations"]


def test_rule_equals_its_options_set_by_hand(system) -> None:
    """On the flat blocks the rule's hierarchy is that of its options given explicitly."""
    scene, A, B, b = system
    if scene != "elongated":
        pytest.skip("the rule fires only on the flat blocks")
    auto = _solver(A, B)
    by_hand = _solver(A, B, strength=ANISOTROPIC["strength"], anisotropic={})
    before = _solver(A, B, anisotropic={})
    assert auto.info["filtered_smoothing"] and by_hand.info["filtered_smoothing"]
    _same_hierarchy(auto, by_hand)
    # ... and it did change something: θ = 0.02 makes other aggregates than θ = 0.05.
    shapes = [[lvl.A.shape for lvl in s._ml.levels] for s in (auto, before)]
    assert shapes[0] != shapes[1]
    auto.solve(b)
    by_hand.solve(b)
    assert auto.info["iterations"] == by_hand.info["iterations"]
    assert auto.info["residual"] <= 1e-8


def test_explicit_options_win_and_reuse_keeps_the_rule(system) -> None:
    """A caller's strength is not replaced; reused aggregates keep the rule's options."""
    scene, A, B, b = system
    if scene != "elongated":
        pytest.skip("the rule fires only on the flat blocks")
    mine = ("stiffness", {"theta": 0.05})
    explicit = _solver(A, B, strength=mine)
    _same_hierarchy(explicit, _solver(A, B, anisotropic={}))
    amg_setup.seed_spectral_estimate(3)
    s = AMGSolver(tol=1e-8, max_coarse=MAX_COARSE)  # reuse on
    s.factorize(A, near_nullspace=B)
    first = [lvl.A.shape for lvl in s._ml.levels]
    s.factorize(A * 2.0, near_nullspace=B)  # new values, same pattern: Newton's case
    assert s.info["aggregates_reused"] and s.info["anisotropic"]
    assert [lvl.A.shape for lvl in s._ml.levels] == first
    x = s.solve(2.0 * b)
    assert np.linalg.norm(2.0 * A @ x - 2.0 * b) <= 1e-8 * np.linalg.norm(2.0 * b)


@pytest.mark.parametrize(
    ("value", "match"),
    [
        ({"smooth": None}, "cannot set"),
        ({"strength": ("symmetric", {"theta": 0.0})}, "stiffness"),
        ({"max_coarse": 0}, "max_coarse"),
        ([("max_coarse", 10)], "dict"),
    ],
)
def test_bad_anisotropic_options_raise(value, match) -> None:
    """Bad overrides fail at ``AMGOptions`` time, naming the item."""
    from ffdem.solvers.registry import AMGOptions

    with pytest.raises(InputError, match=match):
        AMGOptions(amg={"anisotropic": value})


def test_defaults_name_the_rule() -> None:
    """The default options carry the rule (so ``anisotropic={}`` turns it off)."""
    assert DEFAULTS["anisotropic"] == ANISOTROPIC
