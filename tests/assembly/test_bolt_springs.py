"""Bolt springs: the return mapping, its tangent and energy, and the pair matrices.

References: the elastic–perfectly-plastic law worked by hand (a trial force
clipped to its capacity), the consistent tangent and the energy's gradient
against central finite differences, the pair matrices against finite
differences of the gathered block forces, and the pattern with anchor pairs
against the plain pattern it extends.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

import ffdem
from ffdem.analyses.bolts import point_maps
from ffdem.assembly import stiffness_pattern
from ffdem.assembly.bolts import (
    BoltedPattern,
    add_pair_blocks,
    bolt_springs,
    gather,
    missing_pairs,
    pair_matrices,
    pair_slots,
    relative,
)
from ffdem.laws.bolt_law import AXIAL_YIELD, SHEAR_YIELD, BoltHistory, BoltLaw, evaluate

KA, KS, T, C, S = 2e7, 1e7, 5e4, 3e4, 2e4


def _law(n: int = 1) -> BoltLaw:
    one = np.ones(n)
    return BoltLaw(KA * one, KS * one, T * one, C * one, S * one)


def _history(n: int = 1) -> BoltHistory:
    return BoltHistory(np.zeros(n), np.zeros((n, 3)), np.zeros(n, dtype=bool))


def test_axial_force_is_clipped_to_tension_and_compression_capacities() -> None:
    """N = k_a δ_a until T_y (tension) or −C_y (compression); beyond, the plastic
    elongation takes the rest: g_a = δ_a − N / k_a."""
    e = np.array([[0.0, 0.0, 1.0]] * 3)
    du = np.array([[0.0, 0.0, 1e-3], [0.0, 0.0, 5e-3], [0.0, 0.0, -5e-3]])
    r = evaluate(_law(3), e, du, _history(3))
    assert np.allclose(r.axial, [KA * 1e-3, T, -C])
    assert list(r.state) == [0, AXIAL_YIELD, AXIAL_YIELD]
    assert np.allclose(r.history.axial, [0.0, 5e-3 - T / KA, -5e-3 + C / KA])
    assert list(r.history.yielded) == [False, True, True]


def test_shear_returns_radially_onto_its_capacity() -> None:
    """The shear force is k_s δ_s within the disc |V| ≤ S_y, and on it along the trial."""
    e = np.array([[1.0, 0.0, 0.0]] * 2)
    du = np.array([[7.0, 3e-4, 4e-4], [-2.0, 3e-3, 4e-3]])  # δ_s = (0, 3, 4) × 1e-4, 1e-3
    r = evaluate(_law(2), e, du, _history(2))
    assert np.allclose(r.shear[0], KS * np.array([0.0, 3e-4, 4e-4]))
    assert np.allclose(r.shear[1], S * np.array([0.0, 0.6, 0.8]))
    assert list(r.state & SHEAR_YIELD) == [0, SHEAR_YIELD]


def _force(du: np.ndarray, e: np.ndarray, hist: BoltHistory) -> np.ndarray:
    r = evaluate(_law(len(du)), e, du, hist)
    return r.axial[:, None] * e + r.shear


@pytest.mark.parametrize(
    "du",
    [
        [1e-4, -2e-4, 3e-4],  # elastic
        [4e-3, 1e-4, 6e-3],  # axial and shear at capacity
        [3e-3, -2e-3, -1e-4],  # shear at capacity, axial elastic
    ],
)
def test_tangent_and_energy_gradient_match_finite_differences(du: list[float]) -> None:
    """∂f/∂Δu is the consistent tangent, and f is the gradient of the spring energy φ
    (the step's potential), away from the yield thresholds."""
    e = np.array([[0.6, 0.0, 0.8]])
    hist = BoltHistory(np.array([-1e-4]), np.array([[0.8e-4, 0.0, -0.6e-4]]), np.zeros(1, bool))
    x = np.array([du])
    r = evaluate(_law(), e, x, hist)
    h = 1e-9
    Kfd = np.zeros((3, 3))
    gfd = np.zeros(3)
    for j in range(3):
        dx = np.zeros((1, 3))
        dx[0, j] = h
        Kfd[:, j] = (_force(x + dx, e, hist) - _force(x - dx, e, hist))[0] / (2 * h)
        ep = evaluate(_law(), e, x + dx, hist).energy[0]
        em = evaluate(_law(), e, x - dx, hist).energy[0]
        gfd[j] = (ep - em) / (2 * h)
    assert np.allclose(r.tangent[0], Kfd, rtol=1e-6, atol=1e-6 * KA)
    assert np.allclose(_force(x, e, hist)[0], gfd, rtol=1e-6, atol=1e-6 * T)


def _bolted(kind: str = "grouted"):
    s = ffdem.box_grid((1, 1, 3), (2.0, 2.0, 0.5))
    m = ffdem.Model(s, ffdem.Elastic(1e9, 1e9))
    m.add_bolt((0.7, 1.2, 1.4), (1.3, 0.9, 0.1), capacity=T, stiffness=KA, kind=kind)
    return s, m


@pytest.mark.parametrize("kind", ["grouted", "end_anchored"])
@pytest.mark.parametrize("deformable", [False, True])
def test_pair_matrices_are_the_derivative_of_the_gathered_forces(
    kind: str, deformable: bool
) -> None:
    """``[−B_a, B_b]ᵀ C [−B_a, B_b]`` assembled equals the finite-difference derivative of
    the springs' block forces, for rigid and constant-strain point maps."""
    s, m = _bolted(kind)
    if deformable:
        m.set_deformable(None, E=1e9, nu=0.25)
    layout = m.layout()
    sp_ = bolt_springs(s, m.bolts)
    Ba = point_maps(layout, s, sp_.a, sp_.pa)
    Bb = point_maps(layout, s, sp_.b, sp_.pb)
    nd, n = layout.n_dofs, s.n_blocks
    rng = np.random.default_rng(3)
    q0 = 1e-4 * rng.standard_normal((n, nd))
    hist = BoltHistory(np.zeros(sp_.n_springs), np.zeros((sp_.n_springs, 3)),
                       np.zeros(sp_.n_springs, bool))  # fmt: skip

    def forces(q: np.ndarray) -> np.ndarray:
        r = evaluate(sp_.law, sp_.axis, relative(Ba, Bb, q[sp_.a], q[sp_.b]), hist)
        return gather(Ba, Bb, sp_.a, sp_.b, r.axial[:, None] * sp_.axis + r.shear, n).ravel()

    r0 = evaluate(sp_.law, sp_.axis, relative(Ba, Bb, q0[sp_.a], q0[sp_.b]), hist)
    K = pair_matrices(Ba, Bb, r0.tangent)
    extra = missing_pairs(s, sp_)  # the end-anchored bolt's anchor pair (0, 2)
    pat = BoltedPattern(s, extra) if len(extra) else stiffness_pattern(s)
    data = np.zeros((pat.nnzb, nd, nd))
    add_pair_blocks(data, pair_slots(pat, sp_), K)
    A = sp.bsr_matrix((data, pat.indices, pat.indptr), shape=(nd * n, nd * n)).toarray()
    h = 1e-9
    Afd = np.zeros_like(A)
    for j in range(nd * n):
        dq = np.zeros(nd * n)
        dq[j] = h
        Afd[:, j] = (forces(q0 + dq.reshape(n, nd)) - forces(q0 - dq.reshape(n, nd))) / (2 * h)
    assert np.allclose(A, Afd, rtol=1e-6, atol=1e-7 * np.abs(A).max())


def test_bolted_pattern_holds_the_anchor_pair_and_lifts_the_plain_one() -> None:
    """An end-anchored bolt from block 2 to block 0 (not in contact) needs the pair (0, 2):
    the extended pattern has it, its contact slots address the same blocks as the plain
    pattern's, and a lifted matrix equals the plain one."""
    s, m = _bolted("end_anchored")
    sp_ = bolt_springs(s, m.bolts)
    extra = missing_pairs(s, sp_)
    assert extra.tolist() == [[0, 2]]
    bp = BoltedPattern(s, extra)
    base = stiffness_pattern(s)
    assert bp.nnzb == base.nnzb + 2
    D = np.tile(np.diag([1e9, 2e9, 3e9]), (s.contacts.n_contacts, 1, 1))
    K0 = base.assemble_elastic(s, D).toarray()
    K1 = bp.assemble_elastic(s, D).toarray()
    assert np.array_equal(K0, K1)
    assert np.array_equal(bp.lift(base.assemble_elastic(s, D)).toarray(), K0)
    slots = pair_slots(bp, sp_)
    assert len(set(slots[0].tolist())) == 4
    with pytest.raises(ValueError, match="no block"):
        pair_slots(base, sp_)
