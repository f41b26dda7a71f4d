"""AMG-CG against the direct solve, its near-nullspace, and the auto choice.

Why these must hold: AMG is only a faster route to the same ``K u = F``, so it
must agree with CHOLMOD to the requested tolerance on every kind of support
(floating, fully fixed, partly fixed DOFs kept as decoupled rows); smoothed
aggregation is only scalable when ``B`` spans the rigid-body modes exactly;
and ``auto`` must pick each side of its threshold for the reason it states.
"""

import numpy as np
import pytest

import ffdem
from ffdem.analyses.common import prepare
from ffdem.analyses.linear import block_near_nullspace
from ffdem.assembly import contact_stiffness, face_frame_D, stiffness_pattern
from ffdem.solvers import choice
from ffdem.solvers.amg import AMGSolver


def _scene(kind: str) -> ffdem.Model:
    s = ffdem.box_grid((7, 6, 5), (1.0, 1.2, 0.8))
    m = ffdem.Model(s, ffdem.Elastic(kn=2e9, ks=8e8))
    top = s.boundary.normals[:, 2] > 0.5
    if kind == "fixed":
        m.fix(s.cell_sets["boundary-z"])
        m.add_traction(
            top, lambda p: np.column_stack([1e4 * p[:, 0], 0 * p[:, 0], -1e5 + 0 * p[:, 0]])
        )
    elif kind == "partial":
        m.fix(s.cell_sets["boundary-z"], ["uz"])
        m.fix(s.cell_sets["boundary-x"], ["ux"])
        m.fix(s.cell_sets["boundary-y"], ["uy"])
        m.add_gravity(2500.0)
    else:  # floating, self-equilibrated squeeze
        m.add_traction(s.boundary.normals[:, 0] > 0.5, (-1e5, 0.0, 0.0))
        m.add_traction(s.boundary.normals[:, 0] < -0.5, (1e5, 0.0, 0.0))
    return m


@pytest.mark.parametrize("kind", ["fixed", "partial", "floating"])
def test_amg_matches_direct(kind: str) -> None:
    m = _scene(kind)
    d = ffdem.solve(m, method="direct")
    a = ffdem.solve(m, method="amg", tol=1e-10)
    assert a.info["method"] == "amg" and a.iterations > 0
    assert a.info["residual"] <= 1e-10
    rel = np.linalg.norm(a.dofs - d.dofs) / np.linalg.norm(d.dofs)
    assert rel < 1e-7
    hist = a.history[0]["residuals"]
    assert hist[-1] <= 1e-10 and hist[0] == pytest.approx(1.0)


def test_near_nullspace_is_exact_for_the_unconstrained_stiffness() -> None:
    s = ffdem.box_grid((5, 4, 3), 1.0)
    m = ffdem.Model(s, ffdem.Elastic(kn=1e9, ks=3e8))
    setup = prepare(m)  # floating: one pinned block
    pat = stiffness_pattern(s)
    kn, ks = m.spring_stiffness()
    K = pat.fill(contact_stiffness(s, face_frame_D(s.contacts.normals, kn, ks)))
    B_all = ffdem.analyses.rigid_modes(s)
    KB = K @ B_all
    assert np.abs(KB).max() / (abs(K).max() * np.abs(B_all).max()) < 1e-12
    red = pat.reduced_blocks(setup.free_mask)
    B = block_near_nullspace(setup, red)
    assert B.shape == (6 * (s.n_blocks - 1), 6)
    assert np.linalg.matrix_rank(B) == 6


def test_amg_reuses_aggregates_for_new_values() -> None:
    m = _scene("fixed")
    solver = AMGSolver(tol=1e-10, max_coarse=50)  # force a multilevel hierarchy
    r1 = ffdem.solve(m, method="amg", tol=1e-10, solver=solver)
    assert not solver.info["aggregates_reused"]
    m.set_law(np.arange(m.system.contacts.n_contacts), ffdem.Elastic(kn=4e9, ks=1.6e9))
    r2 = ffdem.solve(m, method="amg", tol=1e-10, solver=solver)
    assert solver.info["aggregates_reused"]
    np.testing.assert_allclose(r2.displacement, r1.displacement / 2, rtol=1e-6, atol=1e-14)


def test_auto_picks_direct_when_cheap_and_amg_when_not(monkeypatch) -> None:
    m = _scene("fixed")
    r = ffdem.solve(m)
    assert r.info["method"] == "direct" and "cheap enough" in r.info["auto"]["reason"]
    assert r.info["auto"]["nnz_L"] > 0
    monkeypatch.setattr(choice, "FLOPS_PER_DOF_LIMIT", 1.0)
    m2 = _scene("fixed")
    r2 = ffdem.solve(m2)
    assert r2.info["method"] == "amg" and "per DOF" in r2.info["auto"]["reason"]
    monkeypatch.setattr(choice, "MAX_ESTIMATE_BLOCKS", 10)
    r3 = ffdem.solve(_scene("fixed"))
    assert r3.info["method"] == "amg" and "blocks >" in r3.info["auto"]["reason"]
    np.testing.assert_allclose(r2.displacement, r.displacement, rtol=1e-6, atol=1e-12)


def test_factor_estimate_tracks_the_real_factor() -> None:
    """The block-graph estimate of nnz(L) is within 2× of CHOLMOD's real factor."""
    sksparse = pytest.importorskip("sksparse.cholmod")
    s = ffdem.box_grid((10, 10, 10), 1.0)
    m = ffdem.Model(s, ffdem.Elastic(kn=1e9, ks=1e9))
    m.fix(s.cell_sets["boundary-z"])
    setup = prepare(m)
    pat = stiffness_pattern(s)
    red = pat.reduced_blocks(setup.free_mask)
    est = choice.estimate_factor(red.graph())
    kn, ks = m.spring_stiffness()
    K = pat.to_csr(pat.fill(contact_stiffness(s, face_frame_D(s.contacts.normals, kn, ks))))
    K_ff = pat.reduced(setup.free_mask).matrix(K).tocsc()
    L = sksparse.cholesky(K_ff, ordering_method="nesdis", mode="supernodal").L()
    ratio = est.nnz_L / L.nnz
    assert 0.5 < ratio < 2.0, ratio


def test_factor_estimate_is_kept_for_the_same_pattern(monkeypatch) -> None:
    """``method="auto"`` keeps its factor estimates by a digest of the pattern
    (solvers/choice.py, cached_estimate): the same pattern, in another matrix object,
    gives the very estimate of ``estimate_factor`` without estimating again, while a
    different pattern (one more support) is estimated anew."""
    pytest.importorskip("sksparse.cholmod")
    s = ffdem.box_grid((6, 6, 6), 1.0)
    m = ffdem.Model(s, ffdem.Elastic(kn=1e9, ks=1e9))
    m.fix(s.cell_sets["boundary-z"])
    pat = stiffness_pattern(s)
    graph = pat.reduced_blocks(prepare(m).free_mask).graph()
    ref = choice.estimate_factor(graph)
    calls = []
    monkeypatch.setattr(choice, "_ESTIMATES", {})
    monkeypatch.setattr(choice, "estimate_factor",
                        lambda g, **kw: calls.append(1) or ref)  # fmt: skip
    assert choice.cached_estimate(graph) == ref
    assert choice.cached_estimate(graph.copy()) == ref and len(calls) == 1
    m.fix(s.cell_sets["boundary+z"])
    other = pat.reduced_blocks(prepare(m).free_mask).graph()
    choice.cached_estimate(other)
    assert len(calls) == 2


def test_amg_bad_options() -> None:
    with pytest.raises(ffdem.InputError, match="unknown AMG options"):
        AMGSolver(smoother="x")
    m = _scene("fixed")
    with pytest.raises(ffdem.InputError, match="unknown AMG options"):
        ffdem.solve(m, method="amg", amg={"bogus": 1})
