"""ffdem's right-preconditioned GMRES (solvers/krylov.right_gmres) against pyamg's fgmres.

Why: the AMG Newton tangents are solved by ``right_gmres``, a hand-written
flexible GMRES (classical Gram–Schmidt twice, in matrix products, where
pyamg's ``fgmres`` orthogonalises vector by vector). pyamg's ``fgmres`` is the
same method, so it is the gold reference here: the same answer, about the
same iterations, the true-residual stop, restarts, an initial guess; and a
singular operator, where the safeguard must keep the answer finite.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from pyamg.krylov import fgmres

from ffdem.solvers.krylov import right_gmres


def _system(n: int = 400, seed: int = 3) -> tuple[sp.csr_matrix, np.ndarray, spla.LinearOperator]:
    """A nonsymmetric convection–diffusion-like matrix and a Jacobi preconditioner."""
    rng = np.random.default_rng(seed)
    main = 4.0 + rng.random(n)
    A = sp.diags([-1.3 * np.ones(n - 1), main, -0.7 * np.ones(n - 1)], [-1, 0, 1], format="csr")
    A = A + sp.random(n, n, density=0.01, random_state=seed, format="csr") * 0.2
    d = 1.0 / A.diagonal()
    M = spla.LinearOperator((n, n), matvec=lambda v: d * np.ravel(v))
    return A.tocsr(), rng.standard_normal(n), M


@pytest.mark.parametrize("restart", [5, 50])
@pytest.mark.parametrize("guess", [False, True])
def test_right_gmres_matches_pyamg_fgmres(restart: int, guess: bool) -> None:
    A, b, M = _system()
    x0 = 0.5 * spla.spsolve(A.tocsc(), b) if guess else None
    rtol = 1e-10
    x, its, res = right_gmres(A, b, M, x0, rtol, restart, 400)
    assert res == pytest.approx(np.linalg.norm(b - A @ x), rel=1e-6)
    assert res <= rtol * np.linalg.norm(b)
    history: list[float] = []
    y, flag = fgmres(A, b, x0=x0, tol=rtol, restart=restart, maxiter=80, M=M, residuals=history)
    assert flag == 0
    np.testing.assert_allclose(x, y, rtol=0, atol=1e-8 * np.abs(y).max())
    assert abs(its - (len(history) - 1)) <= 1 + its // 10


def test_right_gmres_stops_at_once_on_an_exact_guess_and_never_ends_worse_than_it_began() -> None:
    # A singular operator (a zero row the right-hand side reaches): the Krylov
    # basis breaks down and the triangular solve amplifies round-off (before
    # the safeguard it returned |x| ~ 1e44 with a residual 1,100 times the
    # initial one; pyamg's fgmres also grows there). A cycle that does not lower
    # the true residual is discarded, so the answer is finite and no worse
    # than the start; the caller's rtol check then refuses it.
    A, b, M = _system(60)
    x_exact = spla.spsolve(A.tocsc(), b)
    _, its, _ = right_gmres(A, A @ x_exact, M, x_exact, 1e-8, 20, 100)
    assert its == 0
    S = sp.diags(np.r_[np.ones(59), 0.0]).tocsr()
    b1 = np.ones(60)
    x, its, res = right_gmres(S, b1, spla.aslinearoperator(sp.eye(60)), None, 1e-12, 20, 100)
    assert np.all(np.isfinite(x))
    assert res == pytest.approx(np.linalg.norm(b1 - S @ x), rel=1e-9)
    assert res <= np.linalg.norm(b1) and its < 100


def test_kept_workspace_and_final_residual_change_nothing() -> None:
    """A GMRESWorkspace kept across solves (the AMG tangent's) holds vectors of earlier
    solves, which right_gmres must overwrite before reading: two different systems solved
    one after the other through one workspace (a larger restart first, then a smaller one)
    must give the bits of solves with fresh arrays; and ``residual_out`` must be the true
    residual ``b − A x`` of the answer (the recycled space takes ``A x`` from it)."""
    from ffdem.solvers.krylov import GMRESWorkspace

    work = GMRESWorkspace()
    for seed, restart in ((3, 20), (5, 7), (3, 20)):
        A, b, M = _system(seed=seed)
        fresh = right_gmres(A, b, M, None, 1e-10, restart, 400)
        r = np.empty_like(b)
        kept = right_gmres(A, b, M, None, 1e-10, restart, 400, residual_out=r, workspace=work)
        np.testing.assert_array_equal(kept[0], fresh[0])
        assert kept[1:] == fresh[1:]
        assert np.abs(r - (b - A @ kept[0])).max() <= 1e-12 * np.linalg.norm(b)
