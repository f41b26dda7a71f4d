"""The face-traction stress read-out (``Result.recovered_stress``) and the equal-error timing.

docs/theory.md §13, "Stress recovery": every face's traction replaced by its resultant
at the face centroid. These tests check what the read-out must do exactly (uniform
stress on any block, linear stress on boxes, a solved uniform patch), that the
boundary-traction couples are what makes it exact on boundary blocks, that on the seed
case it is a better estimate of the centroid stress than the raw ``C : ε`` and converges,
and the log–log interpolation of :mod:`ffdem.validation.equal_error`.
"""

from __future__ import annotations

import numpy as np
import pytest

import ffdem
from ffdem.assembly import block_stress, face_traction_stress
from ffdem.validation import equal_error
from ffdem.validation.boussinesq import Case, fitted_rate, run

SIG0 = np.array([[3.0, 0.4, -0.7], [0.4, -1.2, 0.9], [-0.7, 0.9, 2.1]]) * 1e5
# Gradient of a linear stress field: ∂σ/∂x_k = GRAD[k] (not in equilibrium: the
# read-out's exactness is a property of the geometry, not of the equations).
GRAD = (
    np.array(
        [
            [[1.0, 0.3, 0.0], [0.3, -2.0, 0.5], [0.0, 0.5, 0.7]],
            [[-0.4, 1.1, 0.2], [1.1, 0.6, -0.3], [0.2, -0.3, 1.5]],
            [[0.8, -0.2, 0.9], [-0.2, 0.1, 0.4], [0.9, 0.4, -1.3]],
        ]
    )
    * 3e4
)


#: Where the grids sit (far from 0: lever arms come from model-local positions).
ORIGIN = np.array([1e3, -2e3, 50.0])


def _field(x: np.ndarray, grad: np.ndarray = GRAD) -> np.ndarray:
    """σ(x) = SIG0 + Σ_k (x − ORIGIN)_k GRAD[k], (k, 3, 3), Pa."""
    return SIG0 + np.einsum("pk,kij->pij", x - ORIGIN, grad)


def _loaded(system: ffdem.BlockSystem, grad: np.ndarray) -> tuple[ffdem.Model, np.ndarray]:
    """A model whose boundary faces carry σ·n of the field, and the field's contact tractions."""
    model = ffdem.Model(system, ffdem.Elastic(kn=1e9, ks=1e9))
    bnd = system.boundary
    for f in range(bnd.n_faces):
        nrm = bnd.normals[f]
        model.add_traction([f], lambda p, nrm=nrm: _field(p, grad) @ nrm)
    c = system.contacts
    tau = np.einsum("qij,qj->qi", _field(c.qp_points, grad), c.normals[c.qp_face])
    return model, tau


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


def test_linear_stress_on_boxes_is_exact() -> None:
    """On boxes (unequal sides, far from the origin) the read-out of a linear stress field
    is its value at every centroid, boundary blocks included; leaving out the boundary
    tractions' couples breaks that on the boundary blocks (the test can fail)."""
    s = ffdem.box_grid((4, 3, 5), (1.0, 0.7, 1.3), origin=ORIGIN)
    model, tau = _loaded(s, GRAD)
    want = _field(s.centroids)
    got = face_traction_stress(s, tau, model.load_dyads, model.load_couples)
    assert _rel(got, want) < 1e-10
    # The raw Love–Weber average is the volume average: also the centroid value here.
    assert _rel(block_stress(s, tau, model.load_dyads), want) < 1e-10
    bad = face_traction_stress(s, tau, model.load_dyads)  # couples kept
    assert _rel(bad, want) > 5e-3  # measured 1.1e-2


def test_uniform_stress_on_polyhedra_is_exact() -> None:
    """Blocks cut by dipping joint sets (general convex polyhedra): a uniform stress is
    read out exactly."""
    sets = [ffdem.JointSet(35, 120, 0.4), ffdem.JointSet(70, 300, 0.45)]
    s = ffdem.cut_blocks((ORIGIN, ORIGIN + (1.2, 1.0, 0.9)), sets)
    model, tau = _loaded(s, np.zeros((3, 3, 3)))
    got = face_traction_stress(s, tau, model.load_dyads, model.load_couples)
    assert _rel(got, np.broadcast_to(SIG0, got.shape)) < 1e-10


def test_solved_uniaxial_patch_recovers_the_applied_stress() -> None:
    """A floating grid of deformable blocks under uniaxial traction: the recovered stress
    and the raw C : ε both equal the applied stress in every block (to 1e-9)."""
    E, nu, h = 3e10, 0.25, 1.0
    s = ffdem.box_grid((4, 3, 3), h)
    m = ffdem.Model(s, ffdem.Elastic.from_continuum(E, nu, h))
    m.set_deformable(alpha=4.0)
    n = s.boundary.normals
    m.add_traction(n[:, 0] > 0.5, (1e6, 0, 0))
    m.add_traction(n[:, 0] < -0.5, (-1e6, 0, 0))
    r = ffdem.solve(m, method="direct", tol=1e-12)
    want = np.zeros((s.n_blocks, 3, 3))
    want[:, 0, 0] = 1e6
    assert r.recovered_stress is not None
    assert _rel(r.recovered_stress, want) < 1e-9
    assert _rel(r.stress, want) < 1e-9


def test_rigid_result_carries_the_read_out_and_keeps_its_stress() -> None:
    """Rigid blocks: ``stress`` is still the Love–Weber block average (the seed numbers),
    and the read-out sits beside it; under a uniform stress the two agree."""
    s = ffdem.box_grid((3, 3, 3), 1.0)
    m = ffdem.Model(s, ffdem.Elastic(kn=1e10, ks=1e10))
    n = s.boundary.normals
    m.add_traction(n[:, 2] > 0.5, (0, 0, -2e5))
    m.add_traction(n[:, 2] < -0.5, (0, 0, 2e5))
    r = ffdem.solve(m, method="direct")
    assert r.recovered_stress is not None
    assert _rel(r.recovered_stress, r.stress) < 1e-9
    assert abs(r.stress[:, 2, 2] + 2e5).max() < 1e-6 * 2e5


@pytest.mark.parametrize("n", [11, 15])
def test_seed_case_read_out_beats_raw_block_stress(n: int) -> None:
    """Seed case, ν = 0.3, deformable blocks: the read-out's σ_z error (R ≥ 5h) is at least
    20 % below the raw C : ε's (measured 5.66 % against 7.54 % at 11³, 4.86 % against
    6.36 % at 15³), and the read-out is a field of its own beside ``stress`` (not a copy)."""
    r = run(Case(n=n, nu=0.3, deformable=True), "direct")
    raw = r.metrics["errors"]["sigma_z"]["l2"]
    rec = r.metrics["errors_recovered"]["sigma_z"]["l2"]
    assert rec < 0.8 * raw
    assert r.result.recovered_stress is not None
    assert not np.allclose(r.result.recovered_stress, r.result.stress)


def test_seed_case_read_out_converges_over_the_fixed_region() -> None:
    """Over the fixed region R ≥ 20 m the recovered σ_z error falls with h at an observed
    order of at least 1 between 9³, 11³ and 15³ (measured about 1.4)."""
    sizes = [9, 11, 15]
    runs = [run(Case(n=n, nu=0.3, deformable=True), "direct") for n in sizes]
    h = np.array([r.case.h for r in runs])
    err = np.array([r.metrics["errors_fixed_recovered"]["sigma_z"]["l2"] for r in runs])
    assert np.all(np.diff(err) < 0)
    assert fitted_rate(h, err) >= 1.0


def test_equal_error_interpolation_is_exact_on_a_power_law() -> None:
    """FE rows on t = 2 e^-3 exactly: the interpolated FE time at any error inside the
    ladder is the power law's, outside it is extrapolated along it and flagged; a row whose
    error does not fall with n is left out, whatever its time; one usable row, or a
    row that cannot be put on a log scale, is an InputError naming it."""
    e = np.array([4.0, 2.0, 1.0, 0.5])
    fe = [{"n": k, "wall": 2 * x**-3, "displacement": x} for k, x in enumerate(e)]
    fe.insert(2, {"n": 1.5, "wall": 20.0, "displacement": 3.0})  # worse than n = 1: dropped
    blocks = [
        {"n": 1, "wall": 10.0, "displacement": 1.5},
        {"n": 2, "wall": 40.0, "displacement": 0.25},
    ]
    a, b = equal_error.compare(blocks, fe, "displacement")
    assert a.fe_wall == pytest.approx(2 * 1.5**-3, rel=1e-12) and not a.extrapolated
    assert a.ratio == pytest.approx(10.0 / (2 * 1.5**-3), rel=1e-12)
    assert b.fe_wall == pytest.approx(2 * 0.25**-3, rel=1e-12) and b.extrapolated
    with pytest.raises(ffdem.InputError, match="of 2 rows .* only 1 do"):
        equal_error.fe_time_at(1.0, [1.0, 2.0], [1.0, 2.0])  # the error rises with n
    with pytest.raises(ffdem.InputError, match="FE row 1 has wall time 0.0"):
        equal_error.fe_time_at(1.0, [2.0, 0.5], [1.0, 0.0])


def test_equal_error_tolerates_noisy_times() -> None:
    """On a loaded machine a larger FE size may run faster than a smaller one: the rows
    still bracket the error (ladder order), and the interpolated time lies between theirs."""
    t, extra = equal_error.fe_time_at(3.0, [4.0, 2.0, 1.0], [1.0, 0.5, 3.0])
    assert not extra and 0.5 < t < 1.0
