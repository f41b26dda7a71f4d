"""Direct solvers: sparse against dense, CHOLMOD against SuperLU, reuse, failures."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import warnings

import numpy as np
import pytest
import scipy.sparse as sp
from conftest import loaded_model

import ffdem
from ffdem import MechanismError
from ffdem.solvers import HAVE_CHOLMOD, CholmodSolver, ScipyDirectSolver, system_blas_kind

needs_cholmod = pytest.mark.skipif(not HAVE_CHOLMOD, reason="scikit-sparse not installed")


def _loaded_model(shape=(4, 3, 3)) -> ffdem.Model:
    return loaded_model(shape, seed=3)


def _dense_reference(m: ffdem.Model) -> np.ndarray:
    from conftest import global_K

    K, _ = global_K(m)
    free = ~m.constrained.ravel()
    A = K.toarray()[np.ix_(free, free)]
    q = np.zeros(m.system.n_dofs)
    q[free] = np.linalg.solve(A, m.loads.ravel()[free])
    return q.reshape(-1, 6)


@pytest.mark.parametrize("backend", ["superlu", pytest.param("cholmod", marks=needs_cholmod)])
def test_sparse_solution_matches_dense(backend: str) -> None:
    """Condensation + sparse factorisation reproduce numpy.linalg.solve of the dense system."""
    m = _loaded_model()
    r = ffdem.solve(m, backend=backend)
    ref = _dense_reference(m)
    np.testing.assert_allclose(r.dofs, ref, rtol=1e-9, atol=1e-9 * abs(ref).max())
    assert r.info["backend"] == backend
    for key in ("build", "assemble", "factor", "solve"):
        assert r.timings[key] >= 0.0


@needs_cholmod
def test_cholmod_matches_superlu_with_prescribed_displacement() -> None:
    """Both back ends give the same answer, including the K_fc u_c term of prescribed DOFs."""
    m = _loaded_model()
    top = m.system.centroids[:, 2] > m.system.centroids[:, 2].max() - 1e-9
    m.prescribe(top, (1e-4, 0.0, -2e-4))
    a = ffdem.solve(m, backend="cholmod")
    b = ffdem.solve(m, backend="superlu")
    np.testing.assert_allclose(a.dofs, b.dofs, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(
        a.displacement[top], np.broadcast_to([1e-4, 0, -2e-4], (top.sum(), 3))
    )


@needs_cholmod
def test_cholmod_analysis_reused_for_new_values() -> None:
    """A new stiffness in the same pattern refactors without a new symbolic analysis."""
    m = _loaded_model()
    solver = CholmodSolver()
    r1 = ffdem.solve(m, solver=solver)
    m.set_law(np.arange(m.system.contacts.n_contacts // 2), ffdem.Elastic(5e9, 1e9))
    r2 = ffdem.solve(m, solver=solver)
    assert solver.n_analyses == 1
    assert not np.allclose(r1.dofs, r2.dofs)
    np.testing.assert_allclose(
        r2.dofs, _dense_reference(m), rtol=1e-9, atol=1e-9 * abs(r2.dofs).max()
    )


@needs_cholmod
def test_cholmod_reports_indefinite_matrix() -> None:
    """Supernodal mode raises on an indefinite matrix (simplicial LDLᵀ would not)."""
    A = sp.csr_matrix(np.array([[2.0, 1.0, 0.0], [1.0, -3.0, 0.5], [0.0, 0.5, 4.0]]))
    with pytest.raises(MechanismError, match="not positive definite"):
        CholmodSolver().factorize(A)


def test_superlu_reports_indefinite_matrix() -> None:
    """The fallback also refuses an indefinite matrix instead of solving it."""
    A = sp.csr_matrix(np.array([[2.0, 1.0, 0.0], [1.0, -3.0, 0.5], [0.0, 0.5, 4.0]]))
    with pytest.raises(MechanismError, match="not positive definite"):
        ScipyDirectSolver().factorize(A)


@needs_cholmod
def test_cholmod_long_indices_give_same_answer() -> None:
    """64-bit index mode (needed above ~2³¹ factor entries) gives the same solution."""
    m = _loaded_model((3, 3, 3))
    a = ffdem.solve(m, solver=CholmodSolver(use_long=False))
    b = ffdem.solve(m, solver=CholmodSolver(use_long=True))
    np.testing.assert_allclose(a.dofs, b.dofs, rtol=1e-12, atol=1e-15)


@needs_cholmod
def test_blas_under_cholmod_is_not_reference() -> None:
    """The project's set-up installs OpenBLAS, so CHOLMOD must not be on the reference BLAS."""
    CholmodSolver()
    assert system_blas_kind() != "reference"


def test_fallback_without_scikit_sparse() -> None:
    """Without scikit-sparse ffdem imports, warns once at the user's line (no log line too),
    and solves with SuperLU; ``auto`` then prefers AMG, which beats SuperLU
    (docs/theory.md §12.4)."""
    code = textwrap.dedent(
        """
        import logging, sys, warnings
        sys.modules["sksparse"] = None  # make 'import sksparse' fail
        logging.basicConfig(level=logging.INFO, stream=sys.stdout, format="LOG %(message)s")
        import numpy as np, ffdem
        s = ffdem.box_grid((2, 2, 2), 1.0)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            for _ in range(2):
                m = ffdem.Model(s, ffdem.Elastic(1e9, 1e9))
                m.fix([0, 1, 2, 3])
                m.add_force([7], (0, 0, -1e3))
                r = ffdem.solve(m, method="direct")  # the user's line
            a = ffdem.solve(m)
        for w in caught:
            print("WARNING", w.category.__name__, w.filename, w.lineno, w.message)
        print("AUTO", a.info["method"], "CHOLMOD" in a.info["auto"]["reason"])
        print("BACKEND", r.info["backend"], float(r.displacement[7, 2]))
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.count("scikit-sparse (CHOLMOD) is not installed") == 1
    line = next(i for i, t in enumerate(code.splitlines(), 1) if "the user's line" in t)
    assert f"WARNING UserWarning <string> {line} scikit-sparse (CHOLMOD)" in out.stdout
    assert "LOG scikit-sparse" not in out.stdout  # one message, not a log line as well
    assert "BACKEND superlu" in out.stdout
    assert "AUTO amg True" in out.stdout
    uz = float(out.stdout.split()[-1])
    assert uz < 0


def test_auto_without_cholmod_warns_once_at_the_callers_line(monkeypatch) -> None:
    """``auto`` switching to AMG for want of CHOLMOD says so, once, at the ``solve`` call."""
    import ffdem.solvers.choice as choice
    import ffdem.solvers.direct as direct

    monkeypatch.setattr(choice, "HAVE_CHOLMOD", False)
    monkeypatch.setattr(direct, "_warned", set())
    monkeypatch.delenv("FFDEM_AUTO_METHOD", raising=False)
    m = _loaded_model((3, 3, 3))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        line = sys._getframe().f_lineno + 1
        r = ffdem.solve(m)
        ffdem.solve(m)
    assert [(w.filename, w.lineno) for w in caught] == [(__file__, line)]
    assert "method='auto' uses AMG" in str(caught[0].message)
    assert r.info["method"] == "amg" and "CHOLMOD is not installed" in r.info["auto"]["reason"]


@pytest.mark.parametrize(
    ("paths", "kind"),
    [
        (["/usr/lib/x86_64-linux-gnu/blas/libblas.so.3.11.0"], "reference"),
        (["/usr/lib/x86_64-linux-gnu/openblas-pthread/libblas.so.3"], "openblas"),
        (
            [
                "/x/site-packages/numpy.libs/libscipy_openblas64_-ff651d7f.so",
                "/usr/lib/x86_64-linux-gnu/blas/libblas.so.3.11.0",
            ],
            "reference",
        ),
        ([], "unknown"),
    ],
)
def test_blas_kind_from_mapped_libraries(monkeypatch, paths, kind) -> None:
    """The system BLAS is told from the mapped files; wheels' private OpenBLAS is ignored."""
    import ffdem.solvers.blas as blas

    monkeypatch.setattr(blas, "loaded_blas_libraries", lambda: paths)
    assert blas.system_blas_kind() == kind


@needs_cholmod
def test_reference_blas_warns_once(monkeypatch, caplog) -> None:
    """On the reference BLAS, CholmodSolver warns (a RuntimeWarning only), once per process."""
    import ffdem.solvers.direct as direct

    monkeypatch.setattr(direct, "system_blas_kind", lambda: "reference")
    monkeypatch.setattr(direct, "_warned", set())
    with pytest.warns(RuntimeWarning, match="reference BLAS"):
        CholmodSolver()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        CholmodSolver()  # no second warning
    # One message, not two: no log line at WARNING besides the warning itself.
    assert not [r for r in caplog.records if r.levelno >= 30 and "reference BLAS" in r.message]


@needs_cholmod
def test_long_indices_chosen_above_threshold(monkeypatch) -> None:
    """Above LONG_INDEX_DOFS the analysis uses 64-bit indices by itself, same answer."""
    import ffdem.solvers.direct as direct

    m = _loaded_model((3, 3, 3))
    a = ffdem.solve(m, solver=CholmodSolver())
    assert a.info["use_long"] is False
    monkeypatch.setattr(direct, "LONG_INDEX_DOFS", 0)
    b = ffdem.solve(m, solver=CholmodSolver())
    assert b.info["use_long"] is True
    np.testing.assert_allclose(a.dofs, b.dofs, rtol=1e-12, atol=1e-15)


def test_timings_cover_the_stages() -> None:
    """The stage timings are positive and add up to no more than the total."""
    r = ffdem.solve(_loaded_model())
    stages = [r.timings[k] for k in ("build", "assemble", "factor", "solve", "post")]
    assert all(t > 0 for t in stages)
    assert sum(stages) <= r.timings["total"] * (1 + 1e-9)
