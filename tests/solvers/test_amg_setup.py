"""The lean AMG set-up against its references: pyamg's path and the numpy twins.

Why these must hold: the fast set-up (``AMGSolver(setup="fast")``, the
default) is only a faster route to the hierarchy pyamg's
``smoothed_aggregation_solver`` builds from the same aggregates, so its
aggregates must be identical, its tentative prolongator must reproduce the
rigid-body modes exactly (``T B_c = B``, what makes smoothed aggregation
scalable), its P and coarse operators must equal pyamg's to round-off, and
CG must take the same number of iterations. Each numba kernel has a numpy
twin that it must match. The scenes are the benchmark's (seed cube, 10⁶
stiffness contrast, 10:1 flat blocks with filtered smoothing, slender
column) at a few hundred blocks, with a small ``max_coarse`` so that every
scene has three to five levels.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

import ffdem
from ffdem.benchmarks.scenes import build_scene, linear_system
from ffdem.solvers import amg_setup
from ffdem.solvers.amg import AMGSolver

SCENES = ["seed", "layered", "elongated", "column"]
MAX_COARSE = 10
numba_or_skip = pytest.mark.skipif(
    not amg_setup.use_numba_default(None), reason="numba is not installed"
)


@pytest.fixture(scope="module", params=SCENES)
def system(request):
    A, B, b = linear_system(build_scene(request.param, 300))
    return request.param, amg_setup.as_bsr6(A), B, b


def _norm(X) -> float:
    return float(sp.linalg.norm(sp.csr_matrix(X)))


def _rel(X, Y) -> float:
    return _norm(X - Y) / _norm(Y)


@numba_or_skip
def test_aggregates_equal_the_reference(system) -> None:
    """numba weights, strong graphs and coarse graphs give the reference's aggregates."""
    _, A, _, _ = system
    W_ref = amg_setup.contact_weights(A, use_numba=False)
    W = amg_setup.contact_weights(A, use_numba=True)
    assert np.array_equal(W.indptr, W_ref.indptr) and np.array_equal(W.indices, W_ref.indices)
    np.testing.assert_allclose(W.data, W_ref.data, rtol=1e-14)
    ref = amg_setup.stiffness_aggregates(W_ref, 0.05, MAX_COARSE, 12, use_numba=False)
    fast = amg_setup.stiffness_aggregates(W, 0.05, MAX_COARSE, 12, use_numba=True)
    assert len(ref[0]) >= 2 and len(fast[0]) == len(ref[0])
    for agg, C, agg_ref, C_ref in zip(*fast, *ref, strict=True):
        assert agg.shape == agg_ref.shape and (agg != agg_ref).nnz == 0
        assert np.array_equal(C.indptr, C_ref.indptr)
        assert np.array_equal(C.indices, C_ref.indices)


def test_tentative_prolongator_reproduces_the_modes(system) -> None:
    """On every level ``T B_c = B`` to round-off: rigid motions are coarse-grid exact."""
    from pyamg.aggregation.tentative import fit_candidates

    _, A, B, _ = system
    aggs, _ = amg_setup.stiffness_aggregates(amg_setup.contact_weights(A), 0.05, MAX_COARSE, 12)
    Bl = B
    for agg in aggs:
        T, Bc = fit_candidates(agg, Bl)
        assert T.blocksize == (6, 6)
        assert np.abs(T @ Bc - Bl).max() <= 1e-12 * np.abs(Bl).max()
        Bl = Bc


@numba_or_skip
def test_numba_tentative_prolongator_gives_pyamgs_bits(system) -> None:
    """The numba ``fit_candidates`` equals pyamg's C++ one bit for bit on every level.

    Same Gram–Schmidt, same order of every sum: T's pattern and blocks and
    the coarse modes must be identical, not merely close, so that the fast
    set-up's hierarchy does not move.
    """
    from pyamg.aggregation.tentative import fit_candidates

    _, A, B, _ = system
    aggs, _ = amg_setup.stiffness_aggregates(amg_setup.contact_weights(A), 0.05, MAX_COARSE, 12)
    Bl = B
    for agg in aggs:
        T_ref, Bc_ref = fit_candidates(agg, Bl)
        T, Bc = amg_setup.tentative_prolongator(agg, Bl, use_numba=True)
        assert T.shape == T_ref.shape and T.blocksize == T_ref.blocksize
        assert np.array_equal(T.indptr, T_ref.indptr)
        assert np.array_equal(T.indices, T_ref.indices)
        assert np.array_equal(T.data, T_ref.data) and np.array_equal(Bc, Bc_ref)
        Bl = Bc


@numba_or_skip
def test_numba_tentative_prolongator_edge_cases() -> None:
    """Unaggregated nodes, one-node aggregates and dependent modes: pyamg's bits.

    A random aggregation of 40 nodes into 7 aggregates leaves 5 nodes out
    (empty rows of T); the modes have 4 columns, the fourth equal to the
    first on every node, so it is dropped (zeroed, zero on R's diagonal) in
    each aggregate, and the third is zero on some nodes.
    """
    from pyamg.aggregation.tentative import fit_candidates

    rng = np.random.default_rng(3)
    n, m, k1 = 40, 7, 3
    owner = rng.integers(0, m, n)
    owner[[2, 9, 17, 30, 31]] = -1  # unaggregated
    owner[5], owner[6] = 6, 5  # aggregates 5 and 6 get at least one node
    rows = np.flatnonzero(owner >= 0)
    agg = sp.csr_matrix((np.ones(rows.size), (rows, owner[rows])), shape=(n, m))
    B = rng.standard_normal((n * k1, 4))
    B[:, 3] = B[:, 0]
    B[: 4 * k1, 2] = 0.0
    T_ref, Bc_ref = fit_candidates(agg, B)
    T, Bc = amg_setup.tentative_prolongator(agg, B, use_numba=True)
    assert np.array_equal(T.indptr, T_ref.indptr) and np.array_equal(T.indices, T_ref.indices)
    assert np.array_equal(T.data, T_ref.data) and np.array_equal(Bc, Bc_ref)
    assert np.all(Bc.reshape(m, 4, 4)[:, 3, 3] == 0.0)  # the dependent mode is dropped


@pytest.mark.parametrize("use_numba", [True, False])
def test_hierarchy_equals_pyamg(system, use_numba: bool) -> None:
    """P and every coarse A equal pyamg's to 1e-12 (same seed and estimator for ρ).

    The fast path is run with pyamg's Arnoldi ρ estimate (``rho_estimate``),
    so that both paths smooth with the same ρ; the default Lanczos estimate
    is held to the exact ρ in :func:`test_lanczos_rho_matches_the_exact_radius`.

    P is compared relative to its norm. A coarse operator ``A_c = R A P`` is
    a sum of terms of size ``‖R‖ ‖A‖ ‖P‖``; on the 10⁶-contrast scene the
    rigid modes cancel so much that the coarsest ``‖A_c‖`` is about 2·10⁶
    times smaller than that (measured), and two summation orders (scaling
    ``S T`` instead of ``S``) differ there by 7.5e-11 relative to ``‖A_c‖``
    while agreeing to 4e-17 of the terms' size. So ``A_c`` is held to
    ``max(1e-12 ‖A_c‖, 1e-15 ‖R‖ ‖A‖ ‖P‖)``: 1e-12 relative, or a few
    round-offs of the summed terms where the product cancels by more than
    three digits (only that coarsest level of the contrast scene).
    """
    if use_numba and not amg_setup.use_numba_default(None):
        pytest.skip("numba is not installed")
    scene, A, B, _ = system
    mls = {}
    for setup in ("pyamg", "fast"):
        amg_setup.seed_spectral_estimate(
            7
        )  # pyamg's spectral-radius estimate starts from a random vector
        s = AMGSolver(
            reuse_aggregates=False,
            setup=setup,
            use_numba=use_numba,
            max_coarse=MAX_COARSE,
            rho_estimate="arnoldi",
        )
        s.factorize(A, near_nullspace=B)
        assert s.info["setup"] == setup
        mls[setup] = s._ml
    assert s.info["filtered_smoothing"] == (scene == "elongated")
    ref, fast = mls["pyamg"], mls["fast"]
    assert len(fast.levels) == len(ref.levels) >= 3
    scale = 0.0
    for lf, lr in zip(fast.levels, ref.levels, strict=True):
        nA = _norm(lr.A)
        assert _norm(lf.A - lr.A) <= max(1e-12 * nA, 1e-15 * scale)
        if hasattr(lr, "P"):
            scale = _norm(lr.R) * nA * _norm(lr.P)
            assert _rel(lf.P, lr.P) <= 1e-12
            if use_numba:  # no stored R: Pᵀ applied from P's blocks
                assert isinstance(lf.R, amg_setup.Restriction)
                v = np.random.default_rng(5).normal(size=lf.P.shape[0])
                np.testing.assert_allclose(
                    lf.R @ v, lr.R @ v, rtol=0, atol=1e-12 * _norm(lr.R) * np.linalg.norm(v)
                )
                assert _rel(lf.R.tobsr(), lr.R) <= 1e-12
            else:
                assert _rel(lf.R, lr.R) <= 1e-12


def test_iterations_equal_pyamg_and_float32_holds(system) -> None:
    """CG takes the same iterations on the fast path; a float32 hierarchy at most one more."""
    scene, A, B, b = system
    its = {}
    for key, kw in {
        "pyamg": {"setup": "pyamg"},
        "fast": {},
        "fast32": {"hierarchy_dtype": "float32"},
    }.items():
        s = AMGSolver(tol=1e-8, reuse_aggregates=False, max_coarse=MAX_COARSE, **kw)
        s.factorize(A, near_nullspace=B)
        x = s.solve(b)
        assert np.linalg.norm(b - A @ x) <= 1e-8 * np.linalg.norm(b)
        its[key] = (s.info["iterations"], s.info["hierarchy_bytes"])
    assert its["fast"][0] <= its["pyamg"][0], its
    assert its["fast32"][0] <= its["fast"][0] + 1, its
    assert its["fast32"][1] < 0.75 * its["fast"][1], its  # P, R and coarse A halved


@numba_or_skip
def test_block_kernels_match_their_twins() -> None:
    """numba BSR products, filtering and smoothing equal scipy's on random 6 × 6 blocks."""
    rng = np.random.default_rng(1)
    A = sp.random(40, 40, density=0.15, random_state=2, format="csr") + sp.identity(40)
    A = amg_setup.as_bsr6(sp.kron(A, np.ones((6, 6))).tobsr(blocksize=(6, 6)))
    A.data[...] = rng.normal(size=A.data.shape)
    Bm = sp.random(40, 9, density=0.2, random_state=3, format="csr")
    Bm = sp.kron(Bm, np.ones((6, 6))).tobsr(blocksize=(6, 6))
    Bm.data[...] = rng.normal(size=Bm.data.shape)
    C_fast = amg_setup.bsr_matmat(A, Bm, use_numba=True)
    C_ref = amg_setup.bsr_matmat(A, Bm, use_numba=False)
    assert _rel(C_fast, C_ref) <= 1e-14
    assert C_fast.has_sorted_indices
    Bm.sort_indices()
    R = Bm.T.tobsr()
    R.sort_indices()
    # The fused kernel sums only the upper blocks of Pᵀ A P and mirrors them,
    # which needs A symmetric (as every AMG level is): A + Aᵀ here.
    As = amg_setup.as_bsr6(sp.bsr_matrix(A + A.T, blocksize=(6, 6)))
    G_ref = amg_setup.galerkin(As, Bm, R, use_numba=False)
    for given in (R, None):  # R is used only by the reference; the fused kernel needs none
        G_fast = amg_setup.galerkin(As, Bm, given, use_numba=True)  # no A P, no R stored
        assert _rel(G_fast, G_ref) <= 1e-14
        assert G_fast.has_sorted_indices and _rel(G_fast, G_fast.T) <= 1e-15
        np.testing.assert_array_equal(G_fast.indptr, G_ref.indptr)
        np.testing.assert_array_equal(G_fast.indices, G_ref.indices)
    Rp = amg_setup.Restriction(Bm)  # Pᵀ v from P's blocks against the stored transpose
    v = rng.normal(size=Bm.shape[0])
    np.testing.assert_allclose(Rp @ v, R @ v, rtol=1e-13, atol=1e-13 * np.abs(R @ v).max())
    V = rng.normal(size=(Bm.shape[0], 2))
    np.testing.assert_allclose(Rp @ V, R @ V, rtol=1e-13, atol=1e-13 * np.abs(R @ V).max())
    G = sp.csr_matrix((np.ones(A.nnz // 36), A.indices, A.indptr), shape=(40, 40))
    G = sp.csr_matrix(G.multiply(sp.random(40, 40, density=0.5, random_state=4) > 0)) + sp.identity(
        40
    )
    G = sp.csr_matrix(G)
    G.sort_indices()
    Bc = rng.normal(size=(Bm.shape[1], 6))
    for filt in (False, True):
        for weighting in ("diagonal", "block"):
            P1 = amg_setup.smoothed_prolongator(A, Bm, G, Bc, 4 / 3, filt, weighting, True)
            P2 = amg_setup.smoothed_prolongator(A, Bm, G, Bc, 4 / 3, filt, weighting, False)
            assert _rel(P1, P2) <= 1e-12, (filt, weighting)


@pytest.mark.parametrize("weighting", ["diagonal", "block"])
def test_lanczos_rho_matches_the_exact_radius(system, weighting: str) -> None:
    """The Lanczos ρ(D⁻¹ S) is a Ritz value: at most the exact ρ and within 2 % of it.

    Why: ρ scales the Jacobi step of P (ω/ρ); a value above ρ would weaken
    the smoothing, one far below it would overshoot and amplify the highest
    modes. The exact ρ is the largest eigenvalue of the dense ``D⁻¹ S``
    (a few hundred blocks), on the fine operator and on the filtered one.
    pyamg's Arnoldi estimate (the reference path's) is held to the same band.
    """
    scene, A, _, _ = system
    W = amg_setup.contact_weights(A)
    _, strong = amg_setup.stiffness_aggregates(W, 0.05, MAX_COARSE, 12)
    C = strong[0].copy()
    C.sort_indices()
    ones = sp.bsr_matrix((np.ones((C.nnz, 6, 6)), C.indices, C.indptr), shape=A.shape)
    for S in (A, amg_setup.as_bsr6(sp.bsr_matrix(A.multiply(ones), blocksize=(6, 6)))):
        dinv = amg_setup.block_diagonal_inverse(S, weighting)
        Dinv = sp.block_diag(list(dinv)).toarray()
        exact = float(np.max(np.abs(np.linalg.eigvals(Dinv @ S.toarray()))))
        diagonal = weighting == "diagonal"
        lanczos = amg_setup.spectral_radius(S, dinv, diagonal, "lanczos")
        assert exact * 0.98 <= lanczos <= exact * (1 + 1e-10), (scene, lanczos, exact)
        if amg_setup.use_numba_default(None):
            # the numba products have scipy's bits: the same ρ to the last bit
            fast = amg_setup.spectral_radius(S, dinv, diagonal, "lanczos", use_numba=True)
            assert fast == lanczos, (scene, fast, lanczos)
        amg_setup.seed_spectral_estimate(3)
        arnoldi = amg_setup.spectral_radius(S, dinv, diagonal, "arnoldi")
        assert exact * 0.98 <= arnoldi <= exact * (1 + 1e-10), (scene, arnoldi, exact)


def test_reuse_and_memory_report() -> None:
    """Reused aggregates give the same hierarchy; info reports bytes and dtype."""
    A, B, b = linear_system(build_scene("seed", 300))
    s = AMGSolver(max_coarse=MAX_COARSE)
    s.factorize(A, near_nullspace=B)
    x1 = s.solve(b)
    assert not s.info["aggregates_reused"] and s.info["hierarchy_bytes"] > 0
    s.factorize(2.0 * A, near_nullspace=B)
    assert s.info["aggregates_reused"] and s.info["hierarchy_dtype"] == "float64"
    x2 = s.solve(b)  # both solves meet tol 1e-8, so they agree to about that, norm-wise
    assert np.linalg.norm(x2 - x1 / 2) <= 1e-6 * np.linalg.norm(x1 / 2)


def test_auto_hierarchy_dtype_follows_the_size(monkeypatch: pytest.MonkeyPatch) -> None:
    """hierarchy_dtype="auto" (the default) is float64 below AUTO_FLOAT32_DOFS rows and
    float32 from there on; an explicit dtype is kept at every size, and the answer of
    the float32 hierarchy still meets tol (CG is float64 on the fine operator)."""
    from ffdem.solvers import amg as amg_module

    A, B, b = linear_system(build_scene("seed", 300))
    s = AMGSolver(max_coarse=MAX_COARSE)
    s.factorize(A, near_nullspace=B)
    assert s.info["hierarchy_dtype"] == "float64"
    x64 = s.solve(b)
    monkeypatch.setattr(amg_module, "AUTO_FLOAT32_DOFS", A.shape[0])
    s = AMGSolver(max_coarse=MAX_COARSE)
    s.factorize(A, near_nullspace=B)
    assert s.info["hierarchy_dtype"] == "float32" and s.hierarchy_dtype == np.float32
    x32 = s.solve(b)
    assert np.linalg.norm(A @ x32 - b) <= 1e-8 * np.linalg.norm(b)
    assert np.linalg.norm(x32 - x64) <= 1e-6 * np.linalg.norm(x64)
    explicit = AMGSolver(max_coarse=MAX_COARSE, hierarchy_dtype="float64")
    explicit.factorize(A, near_nullspace=B)
    assert explicit.info["hierarchy_dtype"] == "float64"
    with pytest.raises(ffdem.InputError, match="hierarchy_dtype"):
        AMGSolver(hierarchy_dtype="float16")


@numba_or_skip
def test_fused_galerkin_equals_scipys_on_every_level(system) -> None:
    """On every level of a real hierarchy the fused Galerkin pass equals scipy's
    ``R (A P)``, and the stored coarse operator is that product.

    Why: the fused pass is the set-up's largest cost and makes every coarse operator;
    the random blocks of test_block_kernels_match_their_twins do not have a real
    level's pattern (a wider P on each coarser level). This was checked through the
    per-level profile of experiments/bench_amg_levels.py before.
    """
    _, A, B, _ = system
    s = AMGSolver(max_coarse=MAX_COARSE, reuse_aggregates=False)
    s.factorize(A, near_nullspace=B)
    levels = s._ml.levels
    assert len(levels) >= 3
    v = np.random.default_rng(0).random(A.shape[0])
    for lvl, coarse in zip(levels[:-1], levels[1:], strict=True):
        P = lvl.P
        R = amg_setup._transpose(P)
        G = amg_setup.galerkin(lvl.A, P, None, use_numba=True)
        G_ref = amg_setup.galerkin(lvl.A, P, R, use_numba=False)
        assert _rel(G, G_ref) <= 1e-14
        assert _rel(coarse.A, G_ref) <= 1e-14
        w = v[: P.shape[0]]
        np.testing.assert_allclose(lvl.R @ w, R @ w, rtol=1e-13, atol=1e-13 * np.abs(R @ w).max())


@numba_or_skip
def test_symmetric_galerkin_refuses_an_unsymmetric_pattern() -> None:
    """The fused pass mirrors upper blocks, so a lower block missing its mirror must raise.

    Why: writing a mirror into whichever block ``searchsorted`` lands on would
    return a wrong coarse operator silently; AMG levels are symmetric, but a
    caller's matrix need not be.
    """
    A = sp.bsr_matrix(sp.kron(sp.csr_matrix(np.triu(np.ones((3, 3)))), np.eye(6)), blocksize=(6, 6))
    A = amg_setup.as_bsr6(A)
    P = amg_setup.as_bsr6(sp.bsr_matrix(sp.identity(18), blocksize=(6, 6)))
    with pytest.raises(ValueError, match="not symmetric"):
        amg_setup.galerkin(A, P, None, use_numba=True)


def test_narrow_in_place_equals_astype_and_frees_half() -> None:
    """The float32 copy of a coarse operator is made in its own float64 buffer.

    Why: at 10⁶ blocks a coarse level is about 1 GiB in float64; holding its
    float32 copy beside it set the set-up's peak. The in-place narrowing must
    give exactly ``astype(float32)`` and leave a buffer of half the bytes.
    """
    rng = np.random.default_rng(5)
    for nb in (1, 3, 40_000):  # below and above the first chunk of 2¹⁶ values
        data = rng.standard_normal((nb, 6, 6))
        M = sp.bsr_matrix(
            (data, np.arange(nb, dtype=np.int32), np.arange(nb + 1, dtype=np.int32)),
            shape=(6 * nb, 6 * nb),
            copy=False,
        )
        ref = M.astype(np.float32)
        out = amg_setup.narrow_in_place(M)
        assert out is M and out.dtype == np.float32
        assert np.array_equal(out.data, ref.data) and out.data.shape == (nb, 6, 6)
        owner = out.data.base
        while owner is not None and not owner.flags.owndata:
            owner = owner.base
        assert owner is not None and owner.nbytes == (nb * 36 + 1) // 2 * 8


def test_float32_levels_are_galerkin_of_the_stored_prolongators(system) -> None:
    """A float32 hierarchy's coarse operators are P̃ᵀ A P̃ of the P̃ it stores.

    Why: P is rounded before the triple product (float64 arithmetic), so the
    stored operators stay Galerkin for the stored prolongators; the level
    above is rounded only after the level below is built, in place.
    """
    scene, A, B, b = system
    s = AMGSolver(
        tol=1e-8, reuse_aggregates=False, max_coarse=MAX_COARSE, hierarchy_dtype="float32"
    )
    s.factorize(A, near_nullspace=B)
    levels = s._ml.levels
    P0 = levels[0].P.astype(np.float64)
    ref = (P0.T @ A @ P0).astype(np.float32)
    assert levels[1].A.dtype == np.float32 and levels[0].P.dtype == np.float32
    assert _rel(levels[1].A.astype(np.float64), ref.astype(np.float64)) < 1e-6


def test_disposable_modes_leave_the_hierarchy(system) -> None:
    """Handed over as DisposableModes, the rigid modes are not kept in the hierarchy.

    Why: ``ffdem.solve`` frees them (0.28 GiB at 10⁶ blocks) before the coarse
    set-up; the hierarchy, and so the V-cycle, must be the same bits as with
    the plain array, which Newton passes (it rebuilds from ``levels[0].B``).
    """
    from ffdem.solvers.vcycle import v_cycle

    scene, A, B, b = system
    kept = AMGSolver(tol=1e-8, reuse_aggregates=False, max_coarse=MAX_COARSE)
    kept.factorize(A, near_nullspace=B)
    assert kept._ml.levels[0].B is B
    modes = amg_setup.DisposableModes(B.copy())
    lean = AMGSolver(tol=1e-8, reuse_aggregates=False, max_coarse=MAX_COARSE)
    lean.factorize(A, near_nullspace=modes)
    assert lean._ml.levels[0].B is None
    with pytest.raises(ValueError, match="already taken"):
        modes.take()
    assert np.array_equal(v_cycle(lean._ml) @ b, v_cycle(kept._ml) @ b)


def test_solve_releases_its_hierarchy_and_reuses_the_aggregates() -> None:
    """After ``ffdem.solve`` the cached AMG solver holds no hierarchy, and a new solve reuses
    its aggregates with the same answer.

    Why: the hierarchy and K are freed before the post-processing (at 10⁶
    blocks the post-processing's peak fell from 8.7 to 4.1 GiB); the model's
    solver cache is kept for the aggregates only.
    """
    model = build_scene("seed", 300)
    r1 = ffdem.solve(model, method="amg")
    (solver,) = model.solver_cache.values()
    assert solver._ml is None and solver._A is None and solver._aggs is not None
    r2 = ffdem.solve(model, method="amg")
    assert r2.info["aggregates_reused"] and not r1.info["aggregates_reused"]
    assert np.array_equal(r1.dofs, r2.dofs)
    mine = AMGSolver(tol=1e-8)  # a caller's instance is left as it is
    ffdem.solve(model, method=mine)
    assert mine._ml is not None


@numba_or_skip
def test_diagonal_jacobi_kernels_equal_the_block_ones(system) -> None:
    """The point-diagonal D⁻¹ kernels give the values of the (nb, 6, 6) block path.

    Why: with pyamg's default point-diagonal weighting the lean set-up keeps
    D⁻¹ as its (nb, 6) diagonal and scales ``S T`` by it directly; that must
    be the same D⁻¹ (zeros where the diagonal is zero) and the same scaled
    blocks as the general 6 × 6 product, whose off-diagonal terms are zeros.
    """
    _, A, _, _ = system
    k = amg_setup._kernels()
    full = amg_setup.block_diagonal_inverse(A, "diagonal")
    d = k.diagonal_inverse(A.indptr, A.indices, A.data)
    assert np.array_equal(d, np.einsum("kii->ki", full))
    assert np.count_nonzero(full) == np.count_nonzero(d)  # nothing off the diagonal
    Z = A.copy()
    Z.data[np.flatnonzero(np.repeat(np.arange(A.shape[0] // 6), np.diff(A.indptr)) == 0)] = 0.0
    assert np.all(k.diagonal_inverse(Z.indptr, Z.indices, Z.data)[0] == 0.0)  # zero diagonal
    U1, U2 = A.data.copy(), A.data.copy()
    k.scale_block_rows(A.indptr, U1, full, 0.37)
    k.scale_block_rows_diagonal(A.indptr, U2, d, 0.37)
    assert np.array_equal(U1, U2)
