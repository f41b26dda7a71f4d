"""Incremental Newton with Mohr–Coulomb and no-tension joints.

Why these must hold: each case has a closed form (docs/theory.md §12.6,
docs/nonlinear.md and the module docstring of ffdem/validation/nonlinear.py),
the consistent tangent must make Newton converge quadratically once the
active set settles, a failed solve must keep its last converged state, and an
interrupted run must resume from its checkpoint to the same answer.
"""

import numpy as np
import pytest

import ffdem
from ffdem.assembly import gather_point_forces
from ffdem.assembly.joints import joint_response, tangent_contact_stiffness
from ffdem.assembly.pattern import stiffness_pattern
from ffdem.laws.constitutive import History, face_rotations, point_laws
from ffdem.validation import nonlinear


def test_global_tangent_matches_finite_differences_of_the_internal_force() -> None:
    s = ffdem.box_grid((2, 2, 2), 1.0)
    law = ffdem.MohrCoulomb(kn=1e9, ks=4e8, friction_angle=30, cohesion=1e3, dilation_angle=5)
    m = ffdem.Model(s, law)
    pl = point_laws(m.laws, m.law_index, s)
    R = face_rotations(s)
    rng = np.random.default_rng(0)
    q = rng.normal(scale=1e-5, size=(s.n_blocks, 6))
    q[:, 2] -= 1e-5 * s.centroids[:, 2]  # compress, so points slide rather than open
    hist = History.initial(pl.n_points)
    resp = joint_response(s, pl, q, hist, R)
    assert np.any(resp.local.state == 1)  # some points slip
    K = stiffness_pattern(s).fill(tangent_contact_stiffness(s, pl, resp.local, R)).toarray()
    h = 1e-11
    K_fd = np.zeros_like(K)
    for j in range(6 * s.n_blocks):
        e = np.zeros(6 * s.n_blocks)
        e[j] = h
        fp = gather_point_forces(s, joint_response(s, pl, q + e.reshape(-1, 6), hist, R).tau)
        fm = gather_point_forces(s, joint_response(s, pl, q - e.reshape(-1, 6), hist, R).tau)
        K_fd[:, j] = (fp - fm).ravel() / (2 * h)
    assert np.abs(K - K_fd).max() < 1e-5 * np.abs(K).max()


def test_incline_stable_below_friction_angle() -> None:
    out = nonlinear.incline(25.0, 30.0, 0.0)
    assert not out["collapsed"] and out["load_factor"] == 1.0


def test_incline_collapse_load_factor_matches_closed_form() -> None:
    out = nonlinear.incline(40.0, 30.0, 2e3)
    assert out["collapsed"]
    assert abs(out["rel_error"]) < 5e-3  # issue target: 0.5 %
    assert out["load_factor"] <= out["collapse_exact"]  # the last *converged* state


def test_no_tension_column_contact_length_and_rotation() -> None:
    out = nonlinear.no_tension_column(e_over_b=0.25, face_points=12)
    assert abs(out["contact_length"] - out["contact_length_exact"]) < out["point_spacing"]
    assert out["rotation_rel_error"] < 0.02
    assert 0 < out["open_points_base"] < out["points_base"]


def test_direct_shear_peak_residual_and_dilation() -> None:
    out = nonlinear.direct_shear(steps=20)
    assert abs(out["peak_rel_error"]) < 5e-3
    assert abs(out["residual_rel_error"]) < 1e-9
    assert out["dilation_rate"] == pytest.approx(out["dilation_rate_exact"], rel=1e-6)


def test_newton_converges_quadratically_with_full_tangent() -> None:
    """Once the active set settles, each iteration squares the residual ratio."""
    s = ffdem.box_grid((1, 1, 2), (2.0, 2.0, 0.5))
    law = ffdem.MohrCoulomb(kn=1e9, ks=1e9, friction_angle=30, cohesion=2e3, dilation_angle=10,
                            residual_cohesion=2e3, tensile_strength=1e6,
                            residual_tensile_strength=1e6)  # fmt: skip
    m = ffdem.Model(s, law)
    m.fix([0])
    t = np.radians(35)  # below collapse (λ_c = 1.6 without dilation), partial slip
    m.add_gravity(np.array([0.0, 2500.0]), g=(9.81 * np.sin(t), 0, -9.81 * np.cos(t)))
    # ψ ≠ φ: Newton on the true law, whose nonsymmetric consistent tangent this tests
    # (the default frozen-bound scheme solves symmetric associative problems instead).
    r = ffdem.solve(m, steps=2, tangent="full", tol=1e-12, non_associative="residual")
    assert r.load_factor == 1.0
    res = [h for h in r.history if h["n_slip"] > 0][-1]["residuals"]
    # Quadratic: log r_{k+1} / log r_k ≥ 2 once r < 1 (roundoff floors the last one).
    j = next(k for k, x in enumerate(res) if x < 1e-12)
    assert j >= 2, res
    assert np.log(res[j]) / np.log(res[j - 1]) > 1.6, res


def test_modified_newton_matches_full_newton() -> None:
    m = _shear_box()
    full = ffdem.solve(m, steps=5, tangent="full")
    mod = ffdem.solve(m, steps=5, tangent="modified")
    np.testing.assert_allclose(mod.dofs, full.dofs, rtol=1e-7, atol=1e-12)
    assert all(h["tangent"] == "modified" for h in mod.history)


def _shear_box() -> ffdem.Model:
    s = ffdem.box_grid((3, 2, 2), 1.0)
    # A tensile strength keeps points closed: this scene tests slip, not opening.
    law = ffdem.MohrCoulomb(kn=2e9, ks=1e9, friction_angle=35, cohesion=3e4, tensile_strength=1e6)
    m = ffdem.Model(s, law)
    m.fix(s.cell_sets["boundary-z"])
    top = s.cell_sets["boundary+z"]
    m.add_force(top, (4e4, 1e4, -1e5))
    return m


def test_failure_raises_with_last_converged_state() -> None:
    """A softening, non-associative (ψ = 0 < φ) scene that cannot reach λ = 1: the error keeps
    the last converged state. Newton on the true law (``non_associative="residual"``) has no
    potential to certify a mechanism with, so it must not call the stop a collapse; the
    default frozen-bound scheme stops at the same λ and labels its certificate as that of
    the frozen-normal-bound problem (docs/nonlinear.md, "Non-associative joints")."""
    m = _shear_box()
    m.clear_loads()
    m.add_force(m.system.cell_sets["boundary+z"], (5e5, 0.0, -1e5))
    with pytest.raises(ffdem.ConvergenceError) as frozen:
        ffdem.solve(m, steps=4)
    if frozen.value.collapse:  # by its frozen bounds, or (undecided) dynamic relaxation
        assert str(frozen.value).startswith(
            ("collapse of the frozen-normal-bound problem", "collapse, indicated by dynamic")
        )
    else:
        assert "not a confirmed collapse" in str(frozen.value)
    with pytest.raises(ffdem.ConvergenceError, match="not a confirmed collapse") as err:
        # The scheme alone: by default its undecided stop would be relaxed dynamically.
        ffdem.solve(m, steps=4, non_associative="residual", dynamic_check="none")
    assert err.value.collapse is False
    assert frozen.value.result.load_factor == pytest.approx(err.value.result.load_factor, rel=1e-3)
    lo, hi = err.value.bracket
    res = err.value.result
    assert isinstance(res, ffdem.Result) and res.load_factor < 1.0 and not res.converged
    assert lo == res.load_factor < hi
    assert len(res.history) >= 1 and np.all(np.isfinite(res.displacement))


def test_detached_block_is_named() -> None:
    """Pulling the top block off no-tension joints is a mechanism from λ = 0: a certified
    collapse (the potential falls without bound as the block lifts), naming the block."""
    s = ffdem.box_grid((1, 1, 3), 1.0)
    m = ffdem.Model(s, ffdem.NoTension(kn=1e9, ks=1e9))
    m.fix([0])
    m.add_force([2], (0.0, 0.0, 1e4))  # pulls the top block off
    with pytest.raises(ffdem.ConvergenceError, match="without stiffness") as err:
        ffdem.solve(m, steps=2, collapse_bound="none")  # Newton's own certificate
    assert err.value.collapse is True
    assert 2 in err.value.blocks
    assert err.value.result is not None
    # By default the limit analysis finds no equilibrium for any λ > 0 first, and
    # names the blocks its mechanism moves (the top one, maybe the middle with it).
    with pytest.raises(ffdem.ConvergenceError, match="mechanism moves") as err:
        ffdem.solve(m, steps=2)
    assert err.value.collapse is True and 2 in err.value.blocks and 0 not in err.value.blocks
    assert err.value.result.info["certificate"] == "limit analysis"


def test_checkpoint_resume_gives_the_same_answer(tmp_path) -> None:
    ck = tmp_path / "run.npz"
    whole = ffdem.solve(_shear_box(), steps=4, tangent="full")
    part = ffdem.solve(_shear_box(), steps=4, tangent="full", checkpoint=ck)
    assert ck.exists()
    resumed = ffdem.solve(_shear_box(), steps=4, tangent="full", resume=ck)
    assert resumed.history == [] or resumed.load_factor == 1.0
    np.testing.assert_allclose(resumed.dofs, whole.dofs, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(part.dofs, whole.dofs, rtol=1e-12, atol=1e-15)
    with pytest.raises(ffdem.InputError, match="different model"):
        ffdem.solve(ffdem.Model(ffdem.box_grid((2, 2, 2), 1.0), _shear_box().laws[0]), resume=ck)


def test_elastic_model_takes_the_single_linear_solve() -> None:
    s = ffdem.box_grid((2, 2, 2), 1.0)
    m = ffdem.Model(s, ffdem.Elastic(1e9, 1e9))
    m.fix(s.cell_sets["boundary-z"])
    m.add_force([7], (0, 0, -1e3))
    r = ffdem.solve(m, steps=5)
    assert r.iterations == 1 and len(r.history) == 1 and "solver" not in r.info


def test_bad_newton_options() -> None:
    m = _shear_box()
    with pytest.raises(ffdem.InputError, match="unknown tangent"):
        ffdem.solve(m, tangent="secant")
    with pytest.raises(ffdem.InputError, match="max_iterations"):
        ffdem.solve(m, max_iterations=0)
    with pytest.raises(ffdem.InputError, match="callback"):
        ffdem.solve(m, callback=3)


def test_tangent_from_the_elastic_matrix_equals_the_assembled_one() -> None:
    """A Newton tangent is formed as the reduced elastic K plus the change at the contacts
    with a slipping or open point (analyses/newton.py, _Problem._updated); the gold
    reference is the tangent assembled over every contact and reduced. They must agree
    to rounding at states with slipping and open points, with partly constrained blocks
    (identity rows kept), for the consistent tangent, the damped one (μ) and the
    regularised one."""
    from ffdem.analyses.common import prepare
    from ffdem.analyses.newton import _linear_solvers
    from ffdem.analyses.step import _Problem
    from ffdem.assembly.joints import tangent_stiffness
    from ffdem.laws.constitutive import OPEN, SLIP, History
    from ffdem.solvers.registry import parse_method

    s = ffdem.box_grid((3, 2, 3), 1.0)
    law = ffdem.MohrCoulomb(kn=2e9, ks=8e8, friction_angle=30, cohesion=1e3,
                            tensile_strength=1e3, dilation_angle=10)  # fmt: skip
    m = ffdem.Model(s, law)
    m.fix(s.cell_sets["boundary-z"])
    m.fix([int(s.cell_sets["boundary+z"][0])], ["ux", "rz"])  # a partly constrained block
    m.add_force(s.cell_sets["boundary+z"], (3e4, 1e3, -5e4))
    problem = _Problem(prepare(m))
    spec = parse_method("direct", {})[0]
    _linear_solvers(problem, spec.choose(problem.red), 1e-10)
    assert problem.K_e is not None
    rng = np.random.default_rng(3)
    u = rng.normal(scale=3e-6, size=6 * s.n_blocks)
    u[~problem.setup.free_mask] = 0.0
    resp = problem.respond(u, History.initial(problem.law.n_points))
    st = resp.local.state
    assert np.any(st == SLIP) and np.any(st == OPEN) and np.any(st == 0)
    for kw in ({}, {"mu": 1e-2}, {"regularise": 1e-8}):
        fast = problem.tangent(resp, **kw)
        K_e, problem.K_e = problem.K_e, None  # the assembled path
        ref = problem.tangent(resp, **kw)
        problem.K_e = K_e
        scale = np.abs(ref.data).max()
        assert np.array_equal(fast.indices, ref.indices)
        assert np.abs(fast.toarray() - ref.toarray()).max() <= 1e-12 * scale, kw
        # ... and the assembled path is the full tangent (no contact left out).
        full = problem.red.matrix(tangent_stiffness(problem.system, problem.law, resp.local))
        if not kw:
            assert np.abs(full.toarray() - ref.toarray()).max() <= 1e-12 * scale


def test_tangents_in_the_kept_buffer_follow_their_states() -> None:
    """Successive tangents refill one buffer of K_e's values: the blocks the last tangent
    changed are put back before this one's are added (analyses/step.py, _Problem._updated).
    The gold reference is the tangent assembled over every contact: each of a sequence of
    states (inelastic at different contacts, then elastic again) must match it to rounding,
    so no change of an earlier state is left behind; and the blocks recorded as changed
    (solvers/krylov.py, mark_changed) must give the same differing blocks as comparing
    every value with K_e."""
    from ffdem.analyses.common import prepare
    from ffdem.analyses.newton import _linear_solvers
    from ffdem.analyses.step import _Problem
    from ffdem.laws.constitutive import History
    from ffdem.solvers.krylov import differing_blocks
    from ffdem.solvers.registry import parse_method

    s = ffdem.box_grid((3, 3, 3), 1.0)
    law = ffdem.MohrCoulomb(kn=2e9, ks=8e8, friction_angle=30, cohesion=1e3,
                            tensile_strength=1e3, dilation_angle=10)  # fmt: skip
    m = ffdem.Model(s, law)
    m.fix(s.cell_sets["boundary-z"])
    m.fix([int(s.cell_sets["boundary+z"][0])], ["ux", "rz"])  # a partly constrained block
    problem = _Problem(prepare(m))
    _linear_solvers(problem, parse_method("direct", {})[0].choose(problem.red), 1e-10)
    K_e = problem.K_e
    assert K_e is not None
    rng = np.random.default_rng(5)
    hist = History.initial(problem.law.n_points)
    seen = []
    for scale in (3e-6, 1e-6, 3e-6, 1e-9):  # the last: every point sticks
        u = rng.normal(scale=scale, size=6 * s.n_blocks)
        u[~problem.setup.free_mask] = 0.0
        resp = problem.respond(u, hist)
        fast = problem.tangent(resp)
        seen.append(int(np.sum(resp.local.state != 0)))
        problem.K_e = None  # the assembled path
        ref = problem.tangent(resp)
        problem.K_e = K_e
        tol = 1e-12 * np.abs(ref.data).max()
        assert np.abs(fast.toarray() - ref.toarray()).max() <= tol, scale
        marked = differing_blocks(fast, K_e)
        plain = differing_blocks(fast.copy(), K_e)  # a copy carries no record
        assert marked is not None and plain is not None
        assert np.array_equal(marked, plain), scale
    assert min(seen[:3]) > 0 and seen[3] == 0  # inelastic states, then an elastic one


def test_a_shallow_copy_of_the_problem_shares_the_kept_tangent_consistently() -> None:
    """The frozen-bound problems of non-associative joints are shallow copies of the
    step's problem (analyses/nonassociative.py, _frozen_problem), and they and the
    problem form tangents in turn within a step. The kept buffer must then put back
    whatever the last tangent changed, whoever formed it: with the buffer shared and
    the changed blocks recorded per copy, the problem's next tangent kept the copy's
    changes (the ψ = 0 window wall of the hard set stopped at λ = 0.603 instead of
    0.636). Gold reference: the tangent assembled over every contact."""
    import copy

    from ffdem.analyses.common import prepare
    from ffdem.analyses.newton import _linear_solvers
    from ffdem.analyses.step import _Problem
    from ffdem.laws.constitutive import History
    from ffdem.solvers.registry import parse_method

    s = ffdem.box_grid((3, 3, 3), 1.0)
    law = ffdem.MohrCoulomb(kn=2e9, ks=8e8, friction_angle=30, cohesion=1e3,
                            tensile_strength=1e3, dilation_angle=10)  # fmt: skip
    m = ffdem.Model(s, law)
    m.fix(s.cell_sets["boundary-z"])
    problem = _Problem(prepare(m))
    _linear_solvers(problem, parse_method("direct", {})[0].choose(problem.red), 1e-10)
    K_e = problem.K_e
    assert K_e is not None
    rng = np.random.default_rng(7)
    hist = History.initial(problem.law.n_points)
    problem.tangent(problem.respond(np.zeros(6 * s.n_blocks), hist))  # the buffer exists
    twin = copy.copy(problem)
    for who, scale in ((problem, 3e-6), (twin, 2e-6), (problem, 1e-9), (twin, 3e-6),
                       (problem, 2e-6)):  # fmt: skip
        u = rng.normal(scale=scale, size=6 * s.n_blocks)
        u[~problem.setup.free_mask] = 0.0
        resp = who.respond(u, hist)
        fast = who.tangent(resp).toarray()
        who.K_e = None  # the assembled path
        ref = who.tangent(resp).toarray()
        who.K_e = K_e
        assert np.abs(fast - ref).max() <= 1e-12 * np.abs(ref).max(), (who is twin, scale)


@pytest.mark.parametrize("dilation", [10.0, 30.0])
def test_plain_start_from_the_converged_response_equals_a_fresh_evaluation(dilation) -> None:
    """A load step compares its secant prediction with the plain start (the converged
    DOFs); where no prescribed DOF moves, that start's residual and merit are taken from
    the converged response instead of evaluating the law again (analyses/step.py,
    _known_start). The gold reference is the law evaluated afresh there from the
    committed history: residual and merit must agree to rounding at a state with slipping
    and open points, for non-associative (ψ = 10°) and associative (ψ = φ) joints. A
    response of another problem is not used, nor one where prescribed DOFs move, and a
    refused prediction starts from a fresh evaluation."""
    from dataclasses import replace

    from ffdem.analyses import potential
    from ffdem.analyses.common import prepare
    from ffdem.analyses.step import _known_start, _Problem, _start, _State
    from ffdem.laws.constitutive import OPEN, SLIP

    s = ffdem.box_grid((3, 2, 3), 1.0)
    law = ffdem.MohrCoulomb(kn=2e9, ks=8e8, friction_angle=30, cohesion=1e3,
                            tensile_strength=1e3, dilation_angle=dilation)  # fmt: skip
    m = ffdem.Model(s, law)
    m.fix(s.cell_sets["boundary-z"])
    m.add_force(s.cell_sets["boundary+z"], (3e4, 1e3, -5e4))
    problem = _Problem(prepare(m))
    assert problem.associative == (dilation == 30.0)
    rng = np.random.default_rng(3)
    u = rng.normal(scale=3e-6, size=6 * s.n_blocks)
    u[~problem.setup.free_mask] = 0.0
    resp = problem.respond(u, History.initial(problem.law.n_points))
    st = resp.local.state
    assert np.any(st == SLIP) and np.any(st == OPEN)
    state = _State(0.3, u, resp.local.history, response=(problem, resp))
    lam = 0.45
    known = _known_start(problem, state, u.copy(), lam)
    fresh = potential.evaluate(problem, u, state.history, lam, 1.0, problem.associative)
    assert known is not None
    assert np.abs(known.r - fresh.r).max() <= 1e-10 * fresh.ref
    assert known.ref == pytest.approx(fresh.ref, rel=1e-12)
    assert abs(known.merit - fresh.merit) <= 1e-10 * max(fresh.scale, 1e-300)
    # Not used: another problem's response, or a start whose prescribed DOFs moved.
    assert _known_start(_Problem(prepare(m)), state, u.copy(), lam) is None
    moved = u.copy()
    moved[np.flatnonzero(~problem.free_mask)[0]] += 1e-9
    assert _known_start(problem, state, moved, lam) is None
    # A prediction worse than the plain start is refused, and the step starts from a
    # fresh evaluation of the law, not from the converged response.
    bad = u + 1e-3 * np.where(problem.free_mask, 1.0, 0.0)
    plain, cur = _start(problem, replace(state, guess=bad), lam, 1e-8)
    assert cur is plain and plain.resp is not resp
    assert np.abs(plain.r - fresh.r).max() <= 1e-10 * fresh.ref


def test_a_softening_collapse_says_what_its_certificate_proves() -> None:
    """A cohesion that drops to 0 at first failure makes the step's potential non-convex:
    the certified collapse of a block held on a 25° plane by cohesion (φ = 30°) says so
    and counts the intact softening points; with the residual strength kept at the
    peak (a perfectly plastic joint) the same collapse carries no such caveat, at the
    uniform-failure closed form W cos θ tan φ + c A − W sin θ (the LP's, exact there).
    Which softening collapse the explicit method agrees with: experiments/softening_checks.py."""
    th = np.radians(25.0)
    s = ffdem.box_grid((1, 1, 2), (1.0, 1.0, 0.5), origin=(0.0, 0.0, -0.5))
    w = 2500.0 * 0.5 * 9.81
    p_c = w * np.cos(th) * np.tan(np.radians(30.0)) + 5e3 - w * np.sin(th)
    out = {}
    for residual in (0.0, 5e3):
        law = ffdem.MohrCoulomb(kn=1e9, ks=1e9, friction_angle=30.0, dilation_angle=30.0,
                                cohesion=5e3, residual_cohesion=residual)  # fmt: skip
        dead, total = ffdem.Model(s, law), ffdem.Model(s, law)
        for m in (dead, total):
            m.fix([0])
            m.add_gravity(np.array([0.0, 2500.0]), g=(9.81 * np.sin(th), 0.0, -9.81 * np.cos(th)))
        total.add_force([1], (2.0 * p_c, 0.0, 0.0))
        r0 = ffdem.solve(dead, steps=4)
        with pytest.raises(ffdem.ConvergenceError) as info:
            ffdem.solve(total, initial=r0, steps=20)
        out[residual] = info.value
    brittle, plastic = out[0.0], out[5e3]
    assert brittle.collapse and plastic.collapse
    assert "residual strengths below their peak" in str(brittle)
    assert brittle.result.info["softening_points"] > 0
    assert "residual strengths below their peak" not in str(plastic)
    assert "softening_points" not in plastic.result.info
    lo, hi = 2.0 * np.asarray(plastic.bracket)
    assert lo - 1e-3 <= 1.0 <= hi + 1e-3
    assert 2.0 * brittle.bracket[1] < 0.99  # the brittle block goes before the uniform peak
