"""Newton's linear solves: forcing term, recycled guesses, AMG tangents, fast point kernels.

Why these must hold: an inexact Newton solve is only as right as its
convergence test, so every piece here is held to an exact reference. The
forcing term follows its closed form (Eisenstat–Walker choice 2 with the
oversolve bound); the recycled Galerkin guess reproduces a solution already
in its space to round-off and never changes what CG converges to; the AMG
tangent solver (GMRES preconditioned by the kept elastic hierarchy) meets its
tolerance on the true residual of a nonsymmetric tangent, rebuilds its
hierarchy when its iterations grow, and gives the direct solver's answer
inside a Newton solve; ``method="auto"`` on a model whose factor would be
large takes the AMG tangent. The numba point kernels of the residual
(relative displacement, face rotations, force gathering) equal their numpy
references.
"""

import numpy as np
import pytest
import scipy.sparse as sp

import ffdem
from ffdem.assembly import kinematics
from ffdem.assembly.lean import numba_available
from ffdem.benchmarks.scenes import build_scene, linear_system
from ffdem.laws import constitutive
from ffdem.solvers import krylov
from ffdem.solvers.amg import AMGSolver
from ffdem.validation import nonlinear


@pytest.fixture(scope="module")
def seed_system():
    A, B, b = linear_system(build_scene("seed", 300))
    return A, B, b


def test_forcing_term_closed_form() -> None:
    """First iteration: OVERSOLVE·tol/ρ; later: γ(ρ_k/ρ_{k-1})^α with safeguard and bounds."""
    tol = 1e-8
    assert krylov.forcing_term([0.2], None, tol, 1e-12) == pytest.approx(0.1 * tol / 0.2)
    eta = krylov.forcing_term([0.2, 1e-4], 1e-9, tol, 1e-12)
    assert eta == pytest.approx(max(0.9 * (1e-4 / 0.2) ** 2, 0.1 * tol / 1e-4))
    # slow convergence: capped at ETA_MAX; the floor (krylov_tol) wins when it is looser
    assert krylov.forcing_term([0.2, 0.19], 1e-9, tol, 1e-12) == krylov.ETA_MAX
    assert krylov.forcing_term([0.2], None, tol, 1e-3) == pytest.approx(1e-3)
    # safeguard: a large previous η keeps the next from dropping abruptly
    prev = 0.9
    eta = krylov.forcing_term([0.2, 1e-3], prev, tol, 1e-12)
    assert eta == pytest.approx(min(0.9 * prev**2, krylov.ETA_MAX))
    # Not adaptive (a solver whose tight solves are cheap): the step's accuracy every time.
    eta = krylov.forcing_term([0.2, 1e-4], 1e-9, tol, 1e-12, adaptive=False)
    assert eta == pytest.approx(0.1 * tol / 1e-4)
    eta = krylov.forcing_term([0.2, 0.19], 1e-9, tol, 1e-12, adaptive=False)
    assert eta == pytest.approx(0.1 * tol / 0.19)


def test_newton_asks_the_amg_tangent_for_the_step_accuracy() -> None:
    """The corrector's forcing term (analyses/corrector.py, _Corrector.tolerance) is
    Eisenstat–Walker's for a tangent solver without ``tight_forcing`` and the bound
    that ends the step for the AMG tangent, whose solves start from the recycled fit;
    the closed forms are those of :func:`forcing_term`."""
    from ffdem.analyses.corrector import _Corrector
    from ffdem.analyses.options import NewtonOptions

    assert krylov.AMGTangent.tight_forcing
    opts = NewtonOptions()
    ratios, tol = [0.05, 1e-2], 1e-8
    for solver, adaptive in ((None, True), (krylov.AMGTangent(None, 1e-8), False)):
        c = _Corrector(None, None, 0.5, opts, None, None, solver)  # type: ignore[arg-type]
        c.tolerance(ratios[:1], tol)
        first = krylov.forcing_term(ratios[:1], None, tol, opts.krylov_tol)
        assert c.rtol == pytest.approx(first)
        c.tolerance(ratios, tol)
        assert c.rtol == pytest.approx(
            krylov.forcing_term(ratios, first, tol, opts.krylov_tol, adaptive)
        )
    assert krylov.forcing_term(ratios, first, tol, opts.krylov_tol) > c.rtol


def test_solution_space_reproduces_its_solutions(seed_system) -> None:
    """K-orthonormal basis; the Galerkin guess of a combination of stored solutions is exact."""
    import scipy.sparse.linalg as spla

    A, _, b = seed_system
    K = sp.csc_matrix(A)
    rng = np.random.default_rng(0)
    b2 = rng.normal(size=b.shape)
    x1, x2 = spla.spsolve(K, b), spla.spsolve(K, b2)
    space = krylov.SolutionSpace(A, 4)
    assert space.guess(b) is None
    space.add(x1)
    space.add(x2)
    space.add(x1 + x2)  # in the span already: not kept
    assert len(space.V) == 2
    V = np.column_stack(space.V)
    np.testing.assert_allclose(V.T @ (A @ V), np.eye(2), atol=1e-10)
    g = space.guess(2 * b - 3 * b2)
    assert np.linalg.norm(g - (2 * x1 - 3 * x2)) <= 1e-9 * np.linalg.norm(2 * x1 - 3 * x2)


def test_recycled_amg_solve_is_the_same_solution(seed_system) -> None:
    """With recycling, a repeated right-hand side takes no iteration and meets tol."""
    A, B, b = seed_system
    s = AMGSolver(tol=1e-10, max_coarse=10)
    s.factorize(A, near_nullspace=B)
    x_ref = s.solve(b)
    its_ref = s.info["iterations"]
    s.enable_recycling(4)
    x1 = s.solve(b)
    assert s.info["iterations"] == its_ref  # empty space: the same solve
    x2 = s.solve(0.5 * b)
    assert s.info["iterations"] == 0
    for x, scale in ((x1, 1.0), (x2, 0.5)):
        assert np.linalg.norm(b * scale - A @ x) <= 1e-10 * np.linalg.norm(b * scale)
        assert np.linalg.norm(x - scale * x_ref) <= 1e-8 * np.linalg.norm(scale * x_ref)
    x3 = s.solve_to(b + 0.1 * A @ np.ones_like(b), 1e-4)  # tol override: loose, still met
    assert np.linalg.norm(b + 0.1 * A @ np.ones_like(b) - A @ x3) <= 1e-4 * np.linalg.norm(
        b + 0.1 * A @ np.ones_like(b)
    )
    s.factorize(2.0 * A, near_nullspace=B)  # new values: the space is emptied
    assert s.space is not None and not s.space.V


def _nonsymmetric_tangent(A: sp.bsr_matrix, fraction: float, seed: int) -> sp.bsr_matrix:
    """A with a nonsymmetric perturbation on a ``fraction`` of its off-diagonal blocks."""
    rng = np.random.default_rng(seed)
    K = A.copy()
    nb = A.shape[0] // 6
    rows = np.repeat(np.arange(nb), np.diff(A.indptr))
    off = np.flatnonzero(rows != A.indices)
    pick = rng.choice(off, size=max(1, int(fraction * len(off))), replace=False)
    K.data[pick] *= 1.0 + 0.3 * rng.random((len(pick), 6, 6))
    return K


def test_amg_tangent_meets_its_tolerance_and_rebuilds(seed_system, monkeypatch) -> None:
    """GMRES + kept hierarchy: true residual ≤ rtol; a far tangent triggers a rebuild."""
    import scipy.sparse.linalg as spla

    A, B, b = seed_system
    el = AMGSolver(tol=1e-10, max_coarse=10)
    el.factorize(A, near_nullspace=B)
    el.enable_recycling(4)
    t = krylov.AMGTangent(el, 1e-10)
    K = _nonsymmetric_tangent(A, 0.05, 1)
    assert abs(K - K.T).max() > 0
    t.factorize(K)
    x = t.solve_to(b, 1e-9)
    assert np.linalg.norm(b - K @ x) <= 1e-8 * np.linalg.norm(b)
    x_ref = spla.spsolve(sp.csc_matrix(K), b)
    assert np.linalg.norm(x - x_ref) <= 1e-6 * np.linalg.norm(x_ref)
    assert t.info["rebuilds"] == 0
    # Growth past the first solve's iterations per decade flags a rebuild, done
    # at the next factorize from the tangent's symmetric part; still exact.
    monkeypatch.setattr(krylov, "REBUILD_MIN_ITERATIONS", 1)
    t._per_decade = 1e-3
    t.factorize(K)
    t.solve_to(b + 1.0, 1e-9)
    assert t._rebuild
    K2 = _nonsymmetric_tangent(0.1 * A, 0.5, 2)
    t.factorize(K2)
    assert t.info["rebuilds"] == 1 and t._own is not None
    x2 = t.solve_to(b, 1e-9)
    assert np.linalg.norm(b - K2 @ x2) <= 1e-8 * np.linalg.norm(b)


def test_amg_tangent_guess_fits_the_tangent_over_the_recycled_space(seed_system) -> None:
    """The AMG tangent's initial guess is the least-squares fit of b by K_t V over the
    recycled space V (solvers/krylov.py, AMGTangent._guess). K_t V is not formed in full
    but as K_e V (kept by the space) plus (K_t − K_e) V on the blocks that differ; the gold
    reference is K_t @ V, which it must equal to rounding. A right-hand side in the span
    of K_t V is then fitted to round-off, so GMRES takes no iteration; and the fit's
    residual is never above the Galerkin guess's, which lies in the same span."""
    A, B, b = seed_system
    el = AMGSolver(tol=1e-10, max_coarse=10)
    el.factorize(A, near_nullspace=B)
    el.enable_recycling(4)
    rng = np.random.default_rng(5)
    for _ in range(3):  # three earlier solutions in the space
        el.solve(rng.normal(size=b.shape))
    assert el.space is not None and len(el.space.V) == 3
    t = krylov.AMGTangent(el, 1e-10)
    K = _nonsymmetric_tangent(A, 0.02, 1)
    t.factorize(K)
    assert t._dK is not None and t._dK.nnz < K.nnz // 10  # only the blocks that differ
    V = np.column_stack(el.space.V)
    KV = np.column_stack(el.space.KV) + t._dK @ V
    ref = K @ V
    assert np.abs(KV - ref).max() <= 1e-12 * np.abs(ref).max()
    in_span = ref @ rng.normal(size=V.shape[1])
    x = t.solve_to(in_span, 1e-9)
    assert t.info["iterations"] == 0
    assert np.linalg.norm(in_span - K @ x) <= 1e-9 * np.linalg.norm(in_span)
    other = rng.normal(size=b.shape)
    x0, r0 = t._guess(el.space, other)
    assert x0 is not None and r0 is not None
    assert np.linalg.norm(r0 - (other - K @ x0)) <= 1e-10 * np.linalg.norm(other)
    galerkin = el.space.guess(other)
    assert np.linalg.norm(r0) <= np.linalg.norm(other - K @ galerkin) * (1 + 1e-12)


def test_newton_with_amg_tangents_matches_direct() -> None:
    """The seed cube with Mohr–Coulomb joints: AMG tangents give the direct solve's answer."""
    out = {}
    for method in ("direct", "amg"):
        key, _, r = nonlinear.seed_mohr_coulomb(9, c=100.0, method=method, warm_up=False)
        out[method] = (key, r)
    (kd, rd), (ka, ra) = out["direct"], out["amg"]
    assert kd["slipping_contacts"] > 0 and ka["slipping_contacts"] == kd["slipping_contacts"]
    assert ra.info["tangent_backend"] == "amg"
    assert any(h["tangent"] == "amg" for h in ra.history)
    u_d, u_a = rd.displacement, ra.displacement
    assert np.abs(u_a - u_d).max() <= 1e-6 * np.abs(u_d).max()


def test_auto_takes_amg_tangents_where_the_factor_is_large(monkeypatch) -> None:
    """``method="auto"`` picks AMG (and its tangent) when the factor estimate is too costly."""
    from ffdem.solvers import choice

    monkeypatch.setattr(choice, "FLOPS_PER_DOF_LIMIT", 1.0)  # any factor is "too large"
    s = ffdem.box_grid((4, 4, 4), 1.0)
    law = ffdem.MohrCoulomb(kn=1e9, ks=4e8, friction_angle=30, cohesion=1e2, tensile_strength=1e2)
    m = ffdem.Model(s, law)
    m.fix(s.centroids[:, 2] < 0.5)
    top = np.flatnonzero(s.centroids[:, 2] > 3.5)
    m.add_force(top, (2e3, 0.0, -1e4))
    r = ffdem.solve(m, method="auto", steps=4)
    assert r.info["auto"]["method"] == "amg" and r.info["tangent_backend"] == "amg"
    ref = ffdem.solve(m, method="direct", steps=4)
    assert np.abs(r.displacement - ref.displacement).max() <= 1e-6 * np.abs(ref.displacement).max()


@pytest.mark.skipif(not numba_available(), reason="numba is not installed")
def test_point_kernels_match_their_numpy_references() -> None:
    """Relative displacement (global, and in the face frame in one loop), force gathering and
    face rotations: numba = numpy to round-off."""
    m = build_scene("seed", 300)
    s = m.system
    rng = np.random.default_rng(3)
    q = rng.normal(size=(s.n_blocks, 6))
    Q = len(s.contacts.qp_weights)
    tau, C = rng.normal(size=(Q, 3)), rng.normal(size=(Q, 3, 3))
    R = constitutive.face_rotations(s)
    pairs = [
        (
            kinematics.relative_displacement(s, q, True),
            kinematics.relative_displacement(s, q, False),
        ),
        (
            kinematics.gather_point_forces(s, tau, True),
            kinematics.gather_point_forces(s, tau, False),
        ),
        (
            kinematics.local_relative_displacement(s, q, R, True),
            kinematics.local_relative_displacement(s, q, R, False),
        ),
        (constitutive.to_local(s, tau, R), constitutive.to_local(s, tau, R, use_numba=False)),
        (constitutive.to_global(s, tau, R), constitutive.to_global(s, tau, R, use_numba=False)),
        (
            constitutive.tangent_to_global(s, C, R),
            constitutive.tangent_to_global(s, C, R, use_numba=False),
        ),
    ]
    for fast, ref in pairs:
        assert fast.shape == ref.shape
        assert np.abs(fast - ref).max() <= 1e-13 * np.abs(ref).max()
    # The fused face-frame δ is the two numba steps to the last bit (the same sums).
    two_steps = constitutive.to_local(s, kinematics.relative_displacement(s, q, True), R)
    assert np.array_equal(kinematics.local_relative_displacement(s, q, R, True), two_steps)
