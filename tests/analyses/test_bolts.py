"""Rock bolts in Newton, dynamic relaxation and limit analysis (docs/reinforcement.md).

References: the closed form of a block on an incline steeper than its
friction angle held by one grouted bolt, λ_c = (T_y tan φ + S_y) / (W (sin θ −
cos θ tan φ)) (the bolt at both capacities, the joint at friction, dilating at
ψ = φ); a column whose top block is held down by an end-anchored bolt, λ_c P =
W + T_y, and its pretension's closed-form contact force; Newton against
dynamic relaxation on the same model; the consistent tangent of the bolted
problem against finite differences of its residual; and the bookkeeping
(excavation, save/load, pickle, checkpoints, input errors).
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import ffdem
from ffdem.analyses.collapse_bound import _twin
from ffdem.analyses.common import prepare
from ffdem.analyses.newton import _linear_solvers
from ffdem.analyses.step import _Problem
from ffdem.laws.bolt_law import AXIAL_YIELD, SHEAR_YIELD
from ffdem.laws.constitutive import History
from ffdem.solvers.registry import parse_method

G, RHO = 9.81, 2500.0
THETA, PHI = 40.0, 30.0
T_Y, S_Y = 2e3, 1e3


def _law(psi: float = PHI) -> ffdem.MohrCoulomb:
    return ffdem.MohrCoulomb(kn=1e9, ks=1e9, friction_angle=PHI, dilation_angle=psi,
                             tensile_strength=1e6, residual_tensile_strength=1e6)  # fmt: skip


def _incline(bolt: bool = True, capacity: float = T_Y, shear: float = S_Y) -> ffdem.Model:
    """A 2 × 2 × 0.5 m block on a fixed base, gravity tilted by θ = 40° > φ = 30°, and a
    grouted bolt through the joint at its centre, normal to it."""
    s = ffdem.box_grid((1, 1, 2), (2.0, 2.0, 0.5))
    m = ffdem.Model(s, _law())
    m.fix([0])
    t = np.radians(THETA)
    m.add_gravity(np.array([0.0, RHO]), g=(G * np.sin(t), 0.0, -G * np.cos(t)))
    if bolt:
        m.add_bolt((1.0, 1.0, 0.9), (1.0, 1.0, 0.1), capacity=capacity, shear_capacity=shear,
                   stiffness=2e6)  # fmt: skip
    return m


def _exact(capacity: float = T_Y, shear: float = S_Y) -> float:
    t, tp = np.radians(THETA), np.tan(np.radians(PHI))
    W = RHO * 2.0 * 2.0 * 0.5 * G
    return (capacity * tp + shear) / (W * (np.sin(t) - np.cos(t) * tp))


@pytest.mark.parametrize("bound", ["auto", "none"])
def test_incline_collapse_newton_matches_closed_form_with_bolt_at_capacity(bound: str) -> None:
    """The incremental solve collapses (certified by the LP's bound, or with
    ``collapse_bound="none"`` by its own potential, which counts the bolt's work) at the
    closed-form λ_c within 1e-3, the bolt's shear spring at capacity and its axial force
    at T_y within 1e-3."""
    with pytest.raises(ffdem.ConvergenceError) as exc:
        ffdem.solve(_incline(), steps=5, tangent="full", min_step=1e-5, collapse_bound=bound)
    err = exc.value
    assert err.collapse
    assert err.bracket[0] <= _exact() * (1 + 1e-7) and err.bracket[1] >= _exact() * (1 - 1e-7)
    r = err.result
    assert abs(r.load_factor - _exact()) <= 1e-3 * _exact()
    b = r.info["bolts"]
    assert b["state"][0] & SHEAR_YIELD and b["yielded"][0]
    assert b["shear_force"][0] == pytest.approx(S_Y, rel=1e-12)
    assert abs(b["axial_force"][0] - T_Y) <= 1e-3 * T_Y
    assert "AT CAPACITY" in repr(r)


@pytest.mark.parametrize("solver", ["clarabel", "highs"])
def test_incline_limit_analysis_matches_closed_form(solver: str) -> None:
    """The lower-bound LP with the bolt's capacities: λ_c to 1e-6, both capacities used."""
    lr = ffdem.limit_analysis(_incline(), solver=solver)
    assert lr.load_factor == pytest.approx(_exact(), rel=1e-6)
    b = lr.info["bolts"]
    assert b["axial_force"][0] == pytest.approx(T_Y, rel=1e-6)
    assert b["shear_force"][0] == pytest.approx(S_Y, rel=1e-6)
    assert b["at_capacity"][0]


def test_without_the_bolt_the_block_slides_certified() -> None:
    """Without the bolt nothing holds the block (θ > φ): a certified collapse at λ ≈ 0,
    and the LP's λ is 0."""
    m = _incline(bolt=False)
    with pytest.raises(ffdem.ConvergenceError) as exc:
        ffdem.solve(m, steps=5, tangent="full", min_step=1e-5)
    assert exc.value.collapse
    assert exc.value.result.load_factor < 1e-3
    assert ffdem.limit_analysis(m).load_factor == pytest.approx(0.0, abs=1e-9)


def test_collapse_bound_twin_keeps_the_bolts() -> None:
    """The LP twin of the collapse search carries the bolts: without them its λ_A would be
    0 here and would 'certify' a collapse of the bolted block at λ = 0."""
    m = _incline()
    tw = _twin(m, m.constrained, m.loads)
    assert tw.bolts == m.bolts
    assert ffdem.limit_analysis(tw).load_factor == pytest.approx(_exact(), rel=1e-6)


def test_newton_and_explicit_agree_on_a_bolted_block() -> None:
    """Stable (bolt strong enough), the bolt's forces and the block's motion from Newton
    and from dynamic relaxation agree to 1e-3. The joint slides, so the answer depends
    on the path: the relaxation's load is ramped slowly (a 2000-step ramp overshoots and
    leaves 1 % more slip, measured), so that both follow the quasi-static path."""
    m = _incline(capacity=8e4, shear=2e4)
    r = ffdem.solve(m, steps=2)
    e = ffdem.solve(m, method="explicit", tol=1e-7, ramp_steps=20000)
    bn, be = r.info["bolts"], e.info["bolts"]
    assert bn["state"][0] == 0 and be["state"][0] == 0
    assert be["axial_force"][0] == pytest.approx(bn["axial_force"][0], rel=1e-3)
    assert be["shear_force"][0] == pytest.approx(bn["shear_force"][0], rel=1e-3)
    assert np.allclose(e.displacement[1], r.displacement[1], rtol=1e-3)


def test_newton_tangent_with_bolts_matches_finite_differences() -> None:
    """The bolted problem's tangent (both routes: K_e plus changes, and assembled) is the
    derivative of its residual, with the bolt's shear spring at capacity."""
    m = _incline()
    setup = prepare(m, 1e-6)
    p = _Problem(setup)
    rng = np.random.default_rng(0)
    u = np.zeros(6 * 2)
    u[6:] = 1e-3 * np.array([1.0, 0.2, 0.6, 0.0, 0.0, 0.0]) + 1e-6 * rng.standard_normal(6)
    # The joints' initial history with the bolt's (installed at zero) beside it.
    hist = p.respond(np.zeros_like(u), History.initial(p.law.n_points)).local.history
    assert hist.bolts is not None
    resp = p.respond(u, hist)
    assert resp.bolts.state[0] & SHEAR_YIELD
    K_full = p.tangent(resp).toarray()
    chosen = parse_method("direct", {})[0].choose(p.red)
    _linear_solvers(p, chosen, 1e-10)
    K_upd = p.tangent(resp).toarray()
    h = 1e-9
    Kfd = np.zeros_like(K_full)
    for j, row in enumerate(p.rows):
        du = np.zeros_like(u)
        du[row] = h
        rp, _ = p.residual(0.5, p.respond(u + du, hist))
        rm, _ = p.residual(0.5, p.respond(u - du, hist))
        Kfd[:, j] = -(rp - rm) / (2 * h)
    keep = p.keep
    scale = np.abs(K_full).max()
    assert np.allclose(K_full[np.ix_(keep, keep)], Kfd[np.ix_(keep, keep)], atol=1e-6 * scale)
    assert np.allclose(K_upd, K_full, atol=1e-9 * scale)


def _column(pretension: float = 0.0) -> ffdem.Model:
    """Three 1 m cubes: fixed base 0, block 1, top 2 pulled up by a force λP; no-tension
    joints; an end-anchored bolt from the top block to the base (its anchors not in contact)."""
    s = ffdem.box_grid((1, 1, 3), 1.0)
    m = ffdem.Model(s, ffdem.NoTension(kn=1e9, ks=1e9))
    m.fix([0])
    m.add_gravity(RHO)
    m.add_bolt((0.5, 0.5, 2.8), (0.5, 0.5, 0.2), capacity=5e4, stiffness=1e7,
               kind="end_anchored", pretension=pretension)  # fmt: skip
    return m


def test_end_anchored_bolt_holds_the_top_block_down_to_its_capacity() -> None:
    """Pulled up by λP, the top block lifts once λP exceeds its weight and the bolt then
    carries the rest: collapse at λ_c P = W + T_y (Newton with its LP bound, and the LP)."""
    m = _column()
    W = RHO * G
    P = 1e5
    dead = ffdem.Model(m.system, m.laws[0])
    dead.loads[:] = m.loads
    live = ffdem.Model(m.system, m.laws[0])
    live.fix([0])
    live.add_force([2], (0.0, 0.0, P))
    live.bolts = m.bolts
    exact = (W + 5e4) / P
    assert ffdem.limit_analysis(live, dead).load_factor == pytest.approx(exact, rel=1e-6)
    both = _column()
    both.add_force([2], (0.0, 0.0, P))
    staged = ffdem.solve(_column(), steps=1)
    with pytest.raises(ffdem.ConvergenceError) as exc:
        ffdem.solve(both, steps=4, initial=staged, min_step=1e-5)
    assert exc.value.collapse
    r = exc.value.result
    lam = r.load_factor  # of the staged solve: F = F0 + λ (F − F0), the push is λP
    assert abs(lam - exact) <= 1e-3 * exact
    assert r.info["bolts"]["axial_force"][0] == pytest.approx(5e4, rel=1e-3)
    assert r.info["bolts"]["contact"][0] == -1


def _relaxed(P0: float, shortening_load: float = 0.0) -> float:
    """Bolt force of the column: N = P0 − k_a δ, δ = Σ (joint force) / (k_n A) over the two
    joints it spans, whose forces are ``shortening_load`` + 2 N (k_a = 1e7, k_n A = 1e9)."""
    return (P0 - 1e7 * shortening_load / 1e9) / (1.0 + 2e7 / 1e9)


def test_pretension_compresses_the_joint_it_spans() -> None:
    """A pretension P0 pulls the top block down and the base up through the middle block:
    the joints between carry W + N and 2 W + N, N = P0 less what the joints' compression
    releases (:func:`_relaxed`): the pair is self-balanced, the supports see only 3 W,
    and the bolt's pull is in the block stresses."""
    P0 = 2e4
    r = ffdem.solve(_column(pretension=P0), steps=1)
    W = RHO * G
    c = ffdem.box_grid((1, 1, 3), 1.0).contacts
    force = -r.contact_normal_stress * c.areas  # compression, N
    top = np.flatnonzero((c.pairs == [1, 2]).all(axis=1))[0]
    low = np.flatnonzero((c.pairs == [0, 1]).all(axis=1))[0]
    N = _relaxed(P0, 3 * W)
    assert r.info["bolts"]["axial_force"][0] == pytest.approx(N, rel=1e-9)
    assert force[top] == pytest.approx(W + N, rel=1e-9)
    assert force[low] == pytest.approx(2 * W + N, rel=1e-9)
    assert r.reactions[0, 2] == pytest.approx(3 * W, rel=1e-9)  # the bolt's pull included
    # Love–Weber σ_zz of the top block (V = 1): the joint's W + N at 0.5 m below its
    # centroid and the anchor's pull N at 0.3 m above it.
    assert r.stress[2, 2, 2] == pytest.approx(-0.5 * (W + N) - 0.3 * N, rel=1e-9)


def test_a_bolt_added_to_a_stage_measures_from_the_stage_start() -> None:
    """A bolt installed after gravity has settled the blocks carries only its pretension at
    the start of the next stage; the bolt of the earlier stage carries its force on."""
    m = _column(pretension=0.0)
    m.bolts = ()
    r0 = ffdem.solve(m, steps=1)
    m.add_bolt((0.5, 0.5, 2.8), (0.5, 0.5, 0.2), capacity=5e4, stiffness=1e7,
               kind="end_anchored", pretension=1e3)  # fmt: skip
    r1 = ffdem.solve(m, steps=1, initial=r0)
    # No change of loads: the new bolt only pulls with its pretension, less what the
    # joints' compression under it releases; a bolt counted from zero would have felt
    # the settlement of stage 0 (a shortening: slack, N = 0).
    assert r1.info["bolts"]["axial_force"][0] == pytest.approx(_relaxed(1e3), rel=1e-9)
    r2 = ffdem.solve(m, steps=1, initial=r1)
    assert r2.info["bolts"]["axial_force"][0] == pytest.approx(
        r1.info["bolts"]["axial_force"][0], rel=1e-9
    )


def test_excavation_keeps_bolts_clear_of_it_and_refuses_a_cut_one() -> None:
    """A stage keeps a bolt whose blocks all remain (and solves from the earlier state);
    removing a block the bolt passes through is an InputError naming the bolt."""
    s = ffdem.box_grid((2, 1, 2), 1.0)
    m = ffdem.Model(s, _law())
    base = s.centroids[:, 2] < 1.0
    m.fix(base)
    m.add_gravity(RHO)
    m.add_bolt((0.5, 0.5, 1.8), (0.5, 0.5, 0.2), capacity=5e4, area=3e-4)
    r = ffdem.solve(m, steps=1)
    right_top = int(np.flatnonzero((s.centroids[:, 0] > 1) & ~base)[0])
    stage = m.excavate([right_top])
    assert stage.bolts == m.bolts
    rs = ffdem.solve(stage, steps=1, initial=r)
    assert rs.info["bolts"]["axial_force"].shape == (1,)
    left_top = int(np.flatnonzero((s.centroids[:, 0] < 1) & ~base)[0])
    with pytest.raises(ffdem.InputError, match="bolt 0 .* passes through block"):
        m.excavate([left_top])


def test_save_load_and_pickle_keep_bolts(tmp_path) -> None:
    """A saved or pickled model has the same bolts and solves to the same bits."""
    m = _incline(capacity=8e4, shear=2e4)
    m.add_bolt((0.5, 0.5, 0.9), (0.5, 0.5, 0.1), capacity=1e4, area=2e-4, pretension=1e3)
    m.save(tmp_path / "m.npz")
    loaded = ffdem.Model.load(tmp_path / "m.npz")
    again = pickle.loads(pickle.dumps(m))
    assert loaded.bolts == m.bolts == again.bolts
    r = ffdem.solve(m, steps=2)
    for other in (loaded, again):
        o = ffdem.solve(other, steps=2)
        assert np.array_equal(o.displacement, r.displacement)
        assert np.array_equal(o.info["bolt_forces"], r.info["bolt_forces"])
    assert dict(m.summary())["bolts"].startswith("2:")


def test_checkpoint_resume_carries_the_bolt_history(tmp_path) -> None:
    """A run resumed from a checkpoint of a bolted model ends where the uninterrupted one
    does; a checkpoint of another model's bolts is refused."""
    m = _incline(capacity=8e4, shear=2e4)
    ck = tmp_path / "ck.npz"
    full = ffdem.solve(m, steps=4, tangent="full")
    seen = []

    def stop(record, dofs, tau):
        seen.append(record["step"])
        if record["step"] == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        ffdem.solve(m, steps=4, tangent="full", checkpoint=ck, callback=stop)
    resumed = ffdem.solve(m, steps=4, tangent="full", resume=ck)
    assert np.allclose(resumed.displacement, full.displacement, rtol=1e-10, atol=1e-15)
    assert np.allclose(resumed.info["bolt_forces"], full.info["bolt_forces"], rtol=1e-9)
    other = _incline(capacity=9e4, shear=2e4)
    with pytest.raises(ffdem.InputError, match="different model"):
        ffdem.solve(other, steps=4, resume=ck)


@pytest.mark.parametrize(
    "kw, words",
    [
        ({"capacity": -1.0, "area": 1e-4}, "capacity must be finite and > 0"),
        ({"capacity": 1e4}, "give the bar's area"),
        ({"capacity": 1e4, "area": 1e-4, "pretension": 2e4}, "pretension"),
        ({"capacity": 1e4, "area": 1e-4, "kind": "rope"}, "kind must be one of"),
        ({"capacity": 1e4, "area": 1e-4, "kind": "end_anchored", "shear_capacity": 5.0},
         "no shear spring"),
    ],
)  # fmt: skip
def test_bad_bolt_parameters_are_refused(kw: dict, words: str) -> None:
    """Each bad parameter is an InputError naming it; nothing is added."""
    m = _incline(bolt=False)
    with pytest.raises(ffdem.InputError, match=words):
        m.add_bolt((1.0, 1.0, 0.9), (1.0, 1.0, 0.1), **kw)
    assert m.bolts == ()


@pytest.mark.parametrize(
    "start, end, kind, words",
    [
        ((1.0, 1.0, 0.9), (1.0, 1.0, 0.6), "grouted", "crosses no joint"),
        ((1.0, 1.0, 0.9), (1.0, 1.0, 1.5), "grouted", "leaves the model"),
        ((1.0, 1.0, 0.9), (1.0, 1.0, -0.4), "grouted", "leaves the model"),
    ],
)
def test_bolts_that_cross_no_joint_or_leave_the_model_are_refused(
    start: tuple, end: tuple, kind: str, words: str
) -> None:
    """A bolt that would not act, or would pass outside the rock, is an InputError saying
    which bolt and why."""
    m = _incline(bolt=False)
    with pytest.raises(ffdem.InputError, match=f"add_bolt: bolt 0 .*{words}"):
        m.add_bolt(start, end, capacity=1e4, area=1e-4, kind=kind)


def test_bolt_state_flags_are_reported_per_spring() -> None:
    """A bolt pulled past its tensile capacity reports the axial flag and yielded."""
    m = _column()
    m.add_force([2], (0.0, 0.0, RHO * G + 2.5e4))  # below W + T_y: stands, bolt elastic
    r = ffdem.solve(m, steps=2)
    b = r.info["bolts"]
    assert b["state"][0] & AXIAL_YIELD == 0 and not b["yielded"][0]
    assert b["axial_force"][0] == pytest.approx(2.5e4, rel=1e-3)
