"""Excavation stages: ``model.excavate(blocks)`` solved with ``ffdem.solve(stage, initial=r)``.

References: the superposition of the earlier state and the remaining model's
response to the released tractions (computed here by hand from the earlier
displacements and the in-situ field), the memoryless elastic answer, and a
closed-form Mohr–Coulomb path whose answer depends on the slip of an earlier
stage (ffdem/analyses/stages.py, docs/stages.md).
"""

from __future__ import annotations

import numpy as np
import pytest

import ffdem
from ffdem.laws.insitu import geostatic

NX, NZ, H, RHO, E, NU = 6, 5, 1.0, 2500.0, 5e9, 0.25
KN, KS = 1e10, 4e9


def _rock(law, deform: bool, insitu: bool = True) -> ffdem.Model:
    """A 6 × 1 × 5 jointed section: a fixed base layer and side columns, gravity, K0 = 0.5.

    Deformable blocks are in plane strain (eyy, gxy, gyz held): the y faces
    are free surfaces, which no σ_yy of the in-situ state could load.
    """
    s = ffdem.box_grid((NX, 1, NZ), H)
    m = ffdem.Model(s, law)
    x = s.centroids
    wall = (x[:, 2] < H) | (x[:, 0] < H) | (x[:, 0] > (NX - 1) * H)
    if deform:
        m.set_deformable(~wall, E=E, nu=NU)
        m.fix(~wall, ["eyy", "gxy", "gyz"])
    m.fix(wall)
    m.add_gravity(RHO)
    if insitu:
        m.set_initial_stress(geostatic(RHO, NZ * H, K0=0.5))
    return m


def _first(c):
    return (np.abs(c[:, 0] - 3.0) < 0.6) & (c[:, 2] > 3.0)  # 4 blocks at the top centre


def _second(c):
    return (np.abs(c[:, 0] - 3.0) < 0.6) & (c[:, 2] > 2.0)  # 2 more below them


def _point_motion(result, system, blocks, p):
    """Displacement of points p (k, 3) moving with ``blocks``: u + θ × r (+ ε r)."""
    r = p - system.centroids[blocks]
    u = result.displacement[blocks] + np.cross(result.rotation[blocks], r)
    if result.strain is not None:
        u = u + np.einsum("kij,kj->ki", result.strain[blocks], r)
    return u


def _released_by_hand(parent: ffdem.Model, earlier, stage: ffdem.Model, sigma):
    """(kept block (new index), force on it (k, 3), point (k, 3)) at every severed contact point.

    The traction of the earlier elastic state at a point is ``D δ + σ₀ n``
    (δ from the blocks' motions, σ₀ the in-situ field), acting on the
    contact's first block; the removed block exerted it (or its opposite) on
    the kept one.
    """
    s, sub = parent.system, stage.stage_subset
    c = s.contacts
    blocks, forces, points = [], [], []
    for f, side in zip(sub.severed, sub.severed_side, strict=True):
        q = np.arange(c.qp_offsets[f], c.qp_offsets[f + 1])
        p = c.qp_points[q]
        a, b = c.pairs[f]
        delta = _point_motion(earlier, s, np.full(len(q), b), p) - _point_motion(
            earlier, s, np.full(len(q), a), p
        )
        n = c.normals[f]
        D = KN * np.outer(n, n) + KS * (np.eye(3) - np.outer(n, n))
        tau = delta @ D.T + np.einsum("qij,j->qi", sigma(p), n)
        F = c.qp_weights[q, None] * tau * (1.0 if side == 0 else -1.0)
        blocks.append(np.full(len(q), sub.block_map[c.pairs[f, side]]))
        forces.append(F)
        points.append(p)
    return np.concatenate(blocks), np.concatenate(forces), np.concatenate(points)


def _direct_release(stage: ffdem.Model, deform: bool, blocks, forces, points):
    """The remaining blocks without in-situ state, loaded by the opposite of the released forces."""
    d = ffdem.Model(stage.system, ffdem.Elastic(KN, KS))
    x = stage.system.centroids
    wall = (x[:, 2] < H) | (x[:, 0] < H) | (x[:, 0] > (NX - 1) * H)
    if deform:
        d.set_deformable(~wall, E=E, nu=NU)
        d.fix(~wall, ["eyy", "gxy", "gyz"])
    d.fix(wall)
    d.add_force(blocks, -forces, point=points)
    return ffdem.solve(d, method="direct", tol=1e-12)


@pytest.mark.parametrize("deform", [False, True], ids=["rigid", "deformable"])
def test_elastic_stages_superpose_the_released_tractions(deform):
    """An elastic excavation is the earlier state plus the response to the released tractions.

    From a balanced K0 = 0.5 in-situ state, two excavation stages; each must
    equal the earlier state on the remaining blocks plus the direct solve of
    the remaining blocks (no in-situ state) under the opposite of the
    tractions the removed blocks exerted, computed here from the earlier
    displacements and the geostatic field (DESIGN: exact superposition).
    """
    sigma = geostatic(RHO, NZ * H, K0=0.5)
    law = ffdem.Elastic(KN, KS)
    m = _rock(law, deform)
    r0 = ffdem.solve(m, method="direct", tol=1e-12)
    assert np.abs(r0.displacement).max() < 1e-14  # the balanced state moves nothing
    model, earlier = m, r0
    for region in (_first, _second):
        stage = model.excavate(region)
        r = ffdem.solve(stage, initial=earlier, method="direct", tol=1e-12)
        dr = _direct_release(stage, deform, *_released_by_hand(model, earlier, stage, sigma))
        kb = stage.stage_subset.blocks
        scale = np.abs(dr.displacement).max()
        assert scale > 1e-7  # the release moves the blocks
        np.testing.assert_allclose(
            r.displacement, earlier.displacement[kb] + dr.displacement, rtol=0, atol=1e-10 * scale
        )
        np.testing.assert_allclose(
            r.rotation, earlier.rotation[kb] + dr.rotation, rtol=0, atol=1e-10 * scale
        )
        s_scale = np.abs(r.stress).max()
        np.testing.assert_allclose(
            r.stress, earlier.stress[kb] + dr.stress, rtol=0, atol=1e-10 * s_scale
        )
        kc = stage.stage_subset.contacts
        np.testing.assert_allclose(
            r.contact_normal_stress,
            earlier.contact_normal_stress[kc] + dr.contact_normal_stress,
            rtol=0,
            atol=1e-10 * s_scale,
        )
        if deform:
            e_scale = np.abs(dr.strain).max()
            np.testing.assert_allclose(
                r.strain, earlier.strain[kb] + dr.strain, rtol=0, atol=1e-10 * e_scale
            )
        model, earlier = stage, r


@pytest.mark.parametrize("deform", [False, True], ids=["rigid", "deformable"])
def test_elastic_stage_from_a_stress_free_start_is_the_remaining_model(deform):
    """Linear elasticity has no memory: from a state of the full model's own loads, the stage
    is the remaining model solved from scratch (same loads, supports, kinds), to rounding."""
    m = _rock(ffdem.Elastic(KN, KS), deform, insitu=False)
    r0 = ffdem.solve(m, method="direct", tol=1e-12)
    stage = m.excavate(_first)
    r1 = ffdem.solve(stage, initial=r0, method="direct", tol=1e-12)
    fresh = ffdem.solve(stage, method="direct", tol=1e-12)  # the stage's blocks from zero
    scale = np.abs(fresh.displacement).max()
    np.testing.assert_allclose(r1.displacement, fresh.displacement, rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(
        r1.stress, fresh.stress, rtol=0, atol=1e-10 * np.abs(r1.stress).max()
    )
    assert np.abs(r1.displacement - r0.displacement[stage.stage_subset.blocks]).max() > 1e-3 * scale


K, W, MU = 1e9, 1e5, float(np.tan(np.radians(30.0)))


def _propped(H_push: float) -> ffdem.Model:
    """Block 2 on a fixed base (Mohr–Coulomb, 30°, c = 0), pushed in +x against block 3.

    Blocks 0, 1 (base) and 3 (the prop) are fixed; the prop's face is
    frictionless (φ = 0). Block 2 only translates (rotations and uy fixed), so
    every point of its base carries the same traction.
    """
    s = ffdem.box_grid((2, 1, 2), 1.0)
    m = ffdem.Model(s, ffdem.MohrCoulomb(K, K, 30.0))
    c = s.contacts
    m.set_law((c.pairs[:, 0] == 2) & (c.pairs[:, 1] == 3), ffdem.MohrCoulomb(K, K, 0.0))
    m.fix([0, 1, 3])
    m.fix([2], ["uy", "rx", "ry", "rz"])
    m.add_force([2], (H_push, 0.0, -W))
    return m


def test_mohr_coulomb_stage_follows_the_path():
    """Removing the prop of a block that slid keeps its slip: a closed-form path.

    Stage 0: a push H₀ = 3 μW, shared by the base (k) and the prop (k), would
    load the base with 1.5 μW > μW: the base slides at μW, the prop takes
    2 μW, u₀ = 2 μW / k, and the base's plastic slip is u₀ − μW/k = μW/k.
    Stage 1: the prop is excavated and the push lowered to H₁ = μW/2; the
    released prop force takes the base from μW down to μW/2 (unloading,
    elastic): u₁ = μW/k + H₁/k = 1.5 μW/k. The same blocks solved from scratch
    give H₁/k: the stage must remember the slip.
    """
    dead = ffdem.solve(_propped(0.0), steps=1)  # gravity first: off the cone's apex
    m = _propped(3.0 * MU * W)
    r0 = ffdem.solve(m, steps=4, initial=dead)
    assert r0.displacement[2, 0] == pytest.approx(2.0 * MU * W / K, rel=1e-8)
    stage = m.excavate([3])
    assert stage.system.n_blocks == 3
    stage.clear_loads()
    stage.add_force([2], (0.5 * MU * W, 0.0, -W))
    r1 = ffdem.solve(stage, steps=4, initial=r0)
    assert r1.converged and r1.load_factor == 1.0
    assert r1.displacement[2, 0] == pytest.approx(1.5 * MU * W / K, rel=1e-8)
    assert r1.displacement[2, 2] == pytest.approx(-W / K, rel=1e-8)
    assert np.all(r1.point_state == 0)  # the base at half its strength sticks
    gravity = m.excavate([3])  # the stage's blocks under their dead load, from scratch
    gravity.clear_loads()
    gravity.add_force([2], (0.0, 0.0, -W))
    fresh = ffdem.solve(stage, steps=4, initial=ffdem.solve(gravity, steps=1))
    assert fresh.displacement[2, 0] == pytest.approx(0.5 * MU * W / K, rel=1e-8)


def test_a_release_past_the_strength_keeps_the_converged_state():
    """A stage that cannot stand raises ConvergenceError holding its start, the earlier state.

    Without its prop, the block of the closed-form case under H = 2 μW slides
    at once (F(λ) > μW for every λ > 0): no step converges, so the error's
    result is λ = 0 of the stage, the earlier state on the remaining blocks.
    """
    dead = ffdem.solve(_propped(0.0), steps=1)
    m = _propped(3.0 * MU * W)
    r0 = ffdem.solve(m, steps=4, initial=dead)
    stage = m.excavate([3])
    stage.clear_loads()
    stage.add_force([2], (2.0 * MU * W, 0.0, -W))
    with pytest.raises(ffdem.ConvergenceError) as err:
        ffdem.solve(stage, steps=4, initial=r0)
    res = err.value.result
    assert res is not None and res.load_factor == 0.0
    np.testing.assert_array_equal(res.displacement, r0.displacement[:3])
    assert err.value.bracket[0] == 0.0


def test_the_stage_keeps_the_model_on_the_remaining_blocks():
    """A stage carries laws, kinds, supports, loads and the in-situ state of the kept blocks.

    Loads on removed blocks go with them; the parent is unchanged; a mask, an
    index list and a region callable select the same stage. The stage's
    in-situ state is balanced by the loads it records (those of the parent
    plus the removed blocks' in-situ tractions), so solved without
    ``initial=`` it is the excavation of the virgin state: the staged answer.
    """
    m = _rock(ffdem.MohrCoulomb(KN, KS, 35.0, cohesion=1e7, tensile_strength=1e7), True)
    mask = _first(m.system.centroids)
    gone = int(np.flatnonzero(mask)[0])
    stays = int(np.flatnonzero(~mask & (m.system.centroids[:, 2] > 4.0))[1])  # a free top block
    m.add_force([gone, stays], [(1e4, 0.0, 0.0), (3e4, 0.0, 0.0)])
    before = m.loads.copy()
    stages = [m.excavate(mask), m.excavate(np.flatnonzero(mask)), m.excavate(_first)]
    for st in stages[1:]:
        np.testing.assert_array_equal(st.system.centroids, stages[0].system.centroids)
    st = stages[0]
    kb = st.stage_subset.blocks
    np.testing.assert_array_equal(m.loads, before)
    assert m.system.n_blocks == NX * NZ and st.system.n_blocks == NX * NZ - 4
    np.testing.assert_array_equal(st.loads, m.loads[kb])
    assert st.loads[:, 0].sum() == pytest.approx(3e4)  # the excavated block's push went with it
    np.testing.assert_array_equal(st.fixed, m.fixed[kb])
    np.testing.assert_array_equal(st.deformable, m.deformable[kb])
    np.testing.assert_array_equal(st.law_index, m.law_index[st.stage_subset.contacts])
    np.testing.assert_array_equal(st.extra_fixed["eyy"], m.extra_fixed["eyy"][kb])
    np.testing.assert_array_equal(
        st.initial_stress.tractions, m.initial_stress.tractions[st.stage_subset.points]
    )
    assert st.stage_parent is m
    assert len(st.stage_subset.exposed) == 6  # the excavation's floor and two sides
    # the stage's in-situ state is balanced by its recorded loads: a fresh solve of the
    # stage is the excavation of the virgin state, the same as the staged one
    el = _rock(ffdem.Elastic(KN, KS), True)
    r0 = ffdem.solve(el, method="direct", tol=1e-12)
    est = el.excavate(_first)
    staged = ffdem.solve(est, initial=r0, method="direct", tol=1e-12)
    fresh = ffdem.solve(est, method="direct", tol=1e-12)
    scale = np.abs(staged.displacement).max()
    np.testing.assert_allclose(fresh.displacement, staged.displacement, rtol=0, atol=1e-10 * scale)


def test_checkpoints_keep_steps_and_output_across_stages(tmp_path):
    """Checkpoints, keep_steps and write_pvd work on a stage solve.

    A resumed stage solve takes the same steps to the same state; a
    checkpoint of another stage is refused by its fingerprint; the stage's
    kept steps and the earlier result write one ParaView series, each with
    its own model, the excavated blocks gone from the stage's files.
    """
    meshio = pytest.importorskip("meshio")
    law = ffdem.MohrCoulomb(KN, KS, 30.0)
    m = _rock(law, False, insitu=False)
    r0 = ffdem.solve(m, steps=2)
    stage = m.excavate(_first)
    ck = tmp_path / "stage.npz"
    r1 = ffdem.solve(stage, initial=r0, steps=3, keep_steps=True, checkpoint=ck)
    assert len(r1.steps) == 3 and r1.steps[-1].load_factor == 1.0
    again = ffdem.solve(stage, initial=r0, steps=3, resume=ck)
    np.testing.assert_array_equal(again.displacement, r1.displacement)
    other = m.excavate(_second)
    with pytest.raises(ffdem.InputError, match="geometry"):
        ffdem.solve(other, initial=r0, steps=3, resume=ck)
    out = tmp_path / "sequence.pvd"
    results = [r0, *r1.steps]
    ffdem.write_pvd(out, [m] + [stage] * len(r1.steps), results, times=range(len(results)))
    first = meshio.read(tmp_path / "sequence_steps" / "step_0000.vtu")
    last = meshio.read(tmp_path / "sequence_steps" / "step_0003.vtu")
    assert sum(len(c.data) for c in first.cells) == NX * NZ
    assert sum(len(c.data) for c in last.cells) == NX * NZ - 4
    ids = np.concatenate(last.cell_data["original_block_id"])
    np.testing.assert_array_equal(ids, stage.stage_subset.blocks)
    with pytest.raises(ffdem.InputError, match="another"):
        ffdem.write_pvd(out, m, results, times=range(len(results)))


def test_bad_excavations_and_foreign_states_are_input_errors():
    """Removing every block, no block or blocks that do not exist, or starting a stage from
    a state of another block system, is an InputError naming the problem."""
    m = _rock(ffdem.Elastic(KN, KS), False, insitu=False)
    n = m.system.n_blocks
    with pytest.raises(ffdem.InputError, match="every block"):
        m.excavate(np.ones(n, dtype=bool))
    with pytest.raises(ffdem.InputError, match="out of range"):
        m.excavate([n + 3])
    with pytest.raises(ffdem.InputError, match="no block"):
        m.excavate([])
    with pytest.raises(ffdem.InputError, match="region callable"):
        m.excavate(lambda c: c[:, 2])
    other = ffdem.Model(ffdem.box_grid((5, 1, 6), H), ffdem.Elastic(KN, KS))
    other.fix([0])
    foreign = ffdem.solve(other)
    stage = m.excavate(_first)
    with pytest.raises(ffdem.InputError, match="another block system"):
        ffdem.solve(stage, initial=foreign)
    mc = _rock(ffdem.MohrCoulomb(KN, KS, 30.0), False, insitu=False)
    rmc = ffdem.solve(mc)
    shifted = ffdem.Model(ffdem.box_grid((NX, 1, NZ), H, origin=(0.1, 0, 0)), mc.laws[0])
    shifted.fix(shifted.system.centroids[:, 2] < H)
    with pytest.raises(ffdem.InputError, match="different block system"):
        ffdem.solve(shifted, initial=rmc)  # same counts, another geometry


def test_a_stage_whose_laws_cannot_hold_the_earlier_state_is_refused():
    """A stage that weakens loaded joints (set_law) starts outside their strength: InputError.

    After a first elastic excavation the joints around the opening carry
    shear; a second stage whose joints have 5° of friction and no cohesion
    cannot hold it. The excess would be released at once at λ = 0, not along
    the ramp, so it is refused, naming a contact. The same stage with strong
    joints is held and solved.
    """
    m = _rock(ffdem.Elastic(KN, KS), False)
    r0 = ffdem.solve(m, method="direct", tol=1e-12)
    s1 = m.excavate(_first)
    r1 = ffdem.solve(s1, initial=r0, method="direct", tol=1e-12)
    weak = s1.excavate(_second)
    every = np.ones(weak.system.contacts.n_contacts, dtype=bool)
    weak.set_law(every, ffdem.MohrCoulomb(KN, KS, 5.0))
    with pytest.raises(ffdem.InputError, match="earlier state carried onto the stage exceeds"):
        ffdem.solve(weak, initial=r1, steps=2)
    strong = s1.excavate(_second)
    strong.set_law(every, ffdem.MohrCoulomb(KN, KS, 35.0, cohesion=1e7, tensile_strength=1e7))
    r2 = ffdem.solve(strong, initial=r1, steps=2)
    el = ffdem.solve(s1.excavate(_second), initial=r1, method="direct", tol=1e-12)
    scale = np.abs(el.displacement).max()
    np.testing.assert_allclose(r2.displacement, el.displacement, rtol=0, atol=1e-8 * scale)
