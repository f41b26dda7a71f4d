"""Solves judged by what double precision can deliver (issue 16, items 7, 15 and 16).

- A model with nothing free has a trivial answer; every method returns it
  (AMG divided by zero on the empty hierarchy, on the elastic and Newton paths).
- A supported model with k_s / k_n = 1e-16 is not a mechanism: the lean
  assembly lost its torsion to a k_n-sized cancellation, and the direct
  factor met rounding-level pivots; AMG solved it all along.
- A residual below ε‖|K||u|‖/‖F‖ (the floor) cannot be certified; a solve is
  held to max(tol, FLOOR_FACTOR × floor), and AMG keeps its best iterate.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

import ffdem
from ffdem import MechanismError, SolverError
from ffdem.analyses.common import elastic_springs
from ffdem.assembly import contact_stiffness, stiffness_pattern
from ffdem.solvers.accuracy import FLOOR_FACTOR
from ffdem.solvers.direct import ScipyDirectSolver

METHODS = ("direct", "amg", "auto", "explicit")


def _all_held(nonlinear: bool) -> ffdem.Model:
    law = ffdem.MohrCoulomb(1e9, 1e9, 30, cohesion=1e4) if nonlinear else ffdem.Elastic(1e9, 1e9)
    m = ffdem.Model(ffdem.box_grid((1, 1, 3), 1.0), law)
    m.fix([0, 1])
    m.prescribe([2], (1e-6, 0.0, -1e-6), (0.0, 0.0, 0.0))  # every DOF of block 2
    m.add_force([2], (5.0, 0.0, 0.0))  # carried by the supports alone
    return m


@pytest.mark.parametrize("nonlinear", [False, True])
@pytest.mark.parametrize("method", METHODS)
def test_no_free_dofs_returns_the_trivial_answer(method, nonlinear) -> None:
    """Every DOF fixed or prescribed: the DOFs are the prescribed values, the contact
    stress is the spring's response to them (k_n · 1e-6 = 1000 Pa in compression)."""
    model = _all_held(nonlinear)
    r = ffdem.solve(model, method)
    assert r.converged
    assert np.array_equal(r.displacement[2], [1e-6, 0.0, -1e-6])
    assert np.all(r.displacement[:2] == 0) and np.all(r.rotation == 0)
    pairs = np.sort(model.system.contacts.pairs, axis=1)
    top = int(np.flatnonzero(np.all(pairs == [1, 2], axis=1))[0])
    assert r.contact_normal_stress[top] == pytest.approx(-1e3, rel=1e-12)


def test_lean_assembly_keeps_soft_shear_beside_stiff_normal() -> None:
    """K of the fused assembly equals the quadrature-moment reference entry by entry,
    relative to each entry's own DOF kind, at k_s / k_n = 1e-16 (the torsion
    k_s·tr J of a column was 0: the trace identity cancelled k_n-sized terms)."""
    m = ffdem.Model(ffdem.box_grid((2, 2, 3), (1.0, 1.3, 0.7)), ffdem.Elastic(1e9, 1e-7))
    pattern = stiffness_pattern(m.system)
    D = elastic_springs(m)
    gold = pattern.to_csr(pattern.fill(contact_stiffness(m.system, D))).toarray()
    d = np.sqrt(np.abs(np.diag(gold)))
    scale = np.outer(d, d)  # entries compared relative to sqrt(K_ii K_jj)
    for use_numba in (False, True):
        fast = pattern.to_csr(pattern.assemble_elastic(m.system, D, use_numba=use_numba)).toarray()
        assert np.all(np.abs(fast - gold) <= 1e-12 * scale)
        torsion = np.diag(fast)[5::6]
        assert np.all(torsion > 0)


def _layered(n, ks, load) -> ffdem.Model:
    m = ffdem.Model(ffdem.box_grid(n, 1.0), ffdem.Elastic(1.0 if ks < 1e-12 else 1e9, ks))
    m.fix(m.system.centroids[:, 2] < 1)
    m.add_force(m.system.centroids[:, 2] > n[2] - 1, load)
    return m


@pytest.mark.parametrize("n", [(1, 1, 3), (3, 3, 3), (5, 5, 2)])
def test_extreme_shear_ratio_is_not_a_mechanism(n) -> None:
    """k_s / k_n = 1e-16 under vertical loads: direct (CHOLMOD and SuperLU), auto and AMG
    give the same answer (direct and auto called it a mechanism); the vertical
    displacement is the closed form of springs in series, F·z / (k_n A) per layer."""
    results = {
        name: ffdem.solve(_layered(n, 1e-16, (0, 0, -1.0)), *args)
        for name, args in {"direct": ("direct",), "auto": ("auto",), "amg": ("amg",)}.items()
    }
    results["superlu"] = ffdem.solve(_layered(n, 1e-16, (0, 0, -1.0)), "direct", backend="superlu")
    z = _layered(n, 1e-16, (0, 0, -1.0)).system.centroids[:, 2]
    for r in results.values():
        uz = r.displacement[:, 2]
        # each free layer carries the load of the top layer: n_x·n_y blocks of 1 N on A = 1 m²
        expected = -(np.floor(z) * 1.0)  # kn = 1 Pa/m, 1 N per column
        assert np.allclose(uz, expected, rtol=1e-9, atol=1e-9)


def test_soft_mode_loaded_at_rounding_level_is_a_solver_error_not_a_mechanism() -> None:
    """Lateral load on a 3 × 3 × 3 model with k_s / k_n = 1e-16: its layer-shear mode is
    singular to double precision. The supports are sound, so the error is a
    SolverError that says so, not a MechanismError."""
    m = _layered((3, 3, 3), 1e-16, (1.0, 1.0, -1.0))
    with pytest.raises(SolverError, match="double precision") as exc:
        ffdem.solve(m, "direct")
    assert not isinstance(exc.value, MechanismError)


def test_chain_direct_solve_judged_against_its_floor() -> None:
    """A 1 × 1 × 200 chain at tol = 1e-14: the closed form (springs in series) is met to
    1e-9 relative, but the residual cannot go below ε‖|K||u|‖/‖F‖ ≈ 1e-12; the
    solve was refused. It is accepted within FLOOR_FACTOR × its floor."""
    n = 200
    m = ffdem.Model(ffdem.box_grid((1, 1, n), 1.0), ffdem.Elastic(1e9, 1e9))
    m.fix([0])
    m.add_force([n - 1], (0.0, 0.0, -1e4))
    for backend in ("cholmod", "superlu"):
        r = ffdem.solve(m, "direct", tol=1e-14, backend=backend)
        assert r.info["residual"] <= FLOOR_FACTOR * r.info["residual_floor"]
        assert r.info["residual_floor"] > 1e-14  # the tol really was below the floor
        expected = -1e4 * np.arange(n) / 1e9
        assert np.allclose(r.displacement[:, 2], expected, rtol=1e-9, atol=0)


def test_direct_residual_above_floor_is_still_refused() -> None:
    """The floor does not excuse a bad solve: a perturbed factor gives a residual far
    above tol and floor, and SolverError names both."""
    m = ffdem.Model(ffdem.box_grid((3, 3, 3), 1.0), ffdem.Elastic(1e9, 1e9))
    m.fix(m.system.centroids[:, 2] < 1)
    m.add_force(np.arange(27), (1.0, 2.0, -3.0))

    class Wrong(ScipyDirectSolver):
        def solve(self, b):
            return super().solve(b) * 1.5  # refinement gains 2× a step

    with pytest.raises(SolverError, match="floor"):
        ffdem.solve(m, Wrong())


def test_amg_below_its_floor_keeps_the_best_iterate() -> None:
    """AMG at tol = 1e-16 (below any floor) on 600 blocks (max_coarse 50: CG iterates):
    it returned NaN after restarting from an iterate at the floor. It now stops at
    the best iterate, within FLOOR_FACTOR × the floor, equal to the direct solve."""
    m = ffdem.Model(ffdem.box_grid((10, 10, 6), 1.0), ffdem.Elastic(1e9, 4e8))
    m.fix(m.system.centroids[:, 2] < 1)
    m.add_force(m.system.centroids[:, 2] > 5, (1e3, 0.0, -1e4))
    r = ffdem.solve(m, "amg", tol=1e-16, amg={"max_coarse": 50})
    assert r.info["levels"] >= 2 and r.iterations > 1
    assert np.all(np.isfinite(r.dofs))
    assert r.info["residual"] <= FLOOR_FACTOR * r.info["residual_floor"]
    ref = ffdem.solve(m, "direct", tol=1e-12)
    assert np.allclose(r.dofs, ref.dofs, rtol=0, atol=1e-10 * np.abs(ref.dofs).max())


def test_amg_known_residual_is_the_checked_residual() -> None:
    """The checked solve takes AMG's own true residual and floor (known_residual) instead
    of forming K x and |K||x| again: they must be the numbers that the check would
    compute for that x, and none are known for any other array."""
    from ffdem.analyses.linear_checks import _rel, checked_solve
    from ffdem.solvers.accuracy import residual_floor
    from ffdem.solvers.amg import AMGSolver

    m = ffdem.Model(ffdem.box_grid((10, 10, 6), 1.0), ffdem.Elastic(1e9, 4e8))
    m.fix(m.system.centroids[:, 2] < 1)
    m.add_force(m.system.centroids[:, 2] > 5, (1e3, 0.0, -1e4))
    pattern = stiffness_pattern(m.system)
    K = pattern.to_csr(pattern.assemble_elastic(m.system, elastic_springs(m))).tocsr()
    keep = np.repeat(~np.asarray(m.constrained.any(axis=1)), 6)
    K = sp.bsr_matrix(K[keep][:, keep], blocksize=(6, 6))
    rhs = np.random.default_rng(1).standard_normal(K.shape[0])
    solver = AMGSolver(tol=1e-10, max_coarse=50)
    from ffdem.assembly.nullspace import near_nullspace

    free = np.flatnonzero(~np.asarray(m.constrained.any(axis=1)))
    B = near_nullspace(m.system, free)
    solved = checked_solve(solver, K, rhs, 1e-10, B, block_rows=True)
    assert solver.info["setup"] == "fast" and solver.info["levels"] >= 2
    assert solved.residual == pytest.approx(_rel(K, solved.x, rhs), rel=1e-6)
    assert solved.floor == pytest.approx(residual_floor(K, solved.x, rhs), rel=1e-12)
    assert solver.known_residual(solved.x) == (solved.residual, solved.floor)
    assert solver.known_residual(solved.x.copy()) is None
    assert ScipyDirectSolver().known_residual(solved.x) is None
