"""The joint return mapping and its consistent tangent.

Why these must hold: the Newton solve converges quadratically only with the
exact derivative of the return map (checked by central differences), and the
explicit solver shares this function, so its yield surface, dilation and
residual strengths are checked directly here.
"""

from dataclasses import replace

import numpy as np
import pytest

import ffdem
from ffdem.laws.constitutive import OPEN, SLIP, STICK, History, evaluate, point_laws


def _law(n_points, law):
    sysm = ffdem.box_grid((2, 1, 1), 1.0)
    pl = point_laws([law], np.zeros(1, dtype=np.int64), sysm)
    # Repeat the single contact's points to the requested count.
    take = np.resize(np.arange(pl.n_points), n_points)
    return type(pl)(**{k: getattr(pl, k)[take] for k in pl.__dataclass_fields__})


MC = ffdem.MohrCoulomb(
    kn=2e9,
    ks=8e8,
    friction_angle=30.0,
    cohesion=1e5,
    tensile_strength=5e4,
    dilation_angle=10.0,
    residual_cohesion=2e4,
    residual_tensile_strength=0.0,
)


def _fd_tangent(law, delta, hist, h=1e-9):
    q = len(delta)
    C = np.zeros((q, 3, 3))
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        tp = evaluate(law, delta + e, hist).traction
        tm = evaluate(law, delta - e, hist).traction
        C[:, :, j] = (tp - tm) / (2 * h)
    return C


def test_states_and_yield_surface():
    law = _law(4, MC)
    hist = History.initial(4)
    delta = np.array(
        [
            [-1e-5, 1e-6, 0.0],  # compressed, small shear: stick
            [-1e-5, 5e-4, 2e-4],  # compressed, large shear: slip
            [1e-4, 1e-6, 0.0],  # σ_n = 2e5 > T = 5e4: open
            [1e-5, 0.0, 0.0],  # σ_n = 2e4 < T, no shear: stick in tension
        ]
    )
    r = evaluate(law, delta, hist)
    assert list(r.state) == [STICK, SLIP, OPEN, STICK]
    np.testing.assert_allclose(r.traction[0], [2e9 * -1e-5, 8e8 * 1e-6, 0.0])
    # Slip: on the residual surface, in the trial direction.
    sn, ts = r.traction[1, 0], r.traction[1, 1:]
    assert sn < 0
    assert np.linalg.norm(ts) == pytest.approx(2e4 - sn * np.tan(np.radians(30)), rel=1e-12)
    trial = np.array([5e4 * 8e3, 2e4 * 8e3])
    np.testing.assert_allclose(ts / np.linalg.norm(ts), trial / np.linalg.norm(trial))
    # Dilation makes σ_n more compressive than the trial value.
    assert sn < 2e9 * -1e-5
    # Open: on the cut-off of the residual surface (T_r = 0, c_r = 2e4): σ_n = 0 and
    # the trial shear (800 Pa < c_r) is carried by the shear spring.
    np.testing.assert_allclose(r.traction[2], [0.0, 8e8 * 1e-6, 0.0])
    np.testing.assert_allclose(r.tangent[2], np.diag([0.0, 8e8, 8e8]))
    assert list(r.history.failed) == [False, True, True, False]
    assert r.opening[2] == pytest.approx(1e-4)


def test_residual_strength_after_failure():
    law = _law(1, MC)
    fresh = History.initial(1)
    delta = np.array([[-1e-5, 1.3e-4, 0.0]])  # τ_tr = 1.04e5 < c + 2e4·tanφ = 1.115e5
    assert evaluate(law, delta, fresh).state[0] == STICK
    failed = History(failed=np.array([True]), plastic=np.zeros((1, 3)))
    r = evaluate(law, delta, failed)
    assert r.state[0] == SLIP
    assert abs(r.traction[0, 1]) == pytest.approx(2e4 - r.traction[0, 0] * np.tan(np.radians(30)))


def test_dilation_and_slip_history():
    law = _law(1, MC)
    r = evaluate(law, np.array([[-1e-5, 1e-3, 0.0]]), History.initial(1))
    g = r.history.plastic[0]
    assert g[1] > 0 and g[2] == 0
    assert g[0] == pytest.approx(g[1] * np.tan(np.radians(10.0)), rel=1e-12)
    # Reloading by the same δ from the new history is elastic at the same traction.
    again = evaluate(law, np.array([[-1e-5, 1e-3, 0.0]]), r.history)
    assert again.state[0] == STICK
    np.testing.assert_allclose(again.traction, r.traction, rtol=1e-10)


@pytest.mark.parametrize("psi", [0.0, 10.0, 30.0])
def test_consistent_tangent_matches_finite_differences(psi):
    law = _law(
        3,
        ffdem.MohrCoulomb(
            kn=2e9,
            ks=8e8,
            friction_angle=30.0,
            cohesion=1e5,
            dilation_angle=psi,
            residual_cohesion=3e4,
            tensile_strength=1e5,
        ),
    )
    rng = np.random.default_rng(1)
    delta = np.column_stack(
        [
            -np.abs(rng.uniform(1e-5, 3e-5, 3)),
            rng.uniform(2e-4, 6e-4, 3),
            rng.uniform(-4e-4, 4e-4, 3),
        ]
    )
    hist = History(failed=np.array([False, True, True]), plastic=rng.uniform(-1e-5, 1e-5, (3, 3)))
    r = evaluate(law, delta, hist)
    assert np.all(r.state == SLIP)
    C_fd = _fd_tangent(law, delta, hist)
    scale = np.abs(C_fd).max()
    np.testing.assert_allclose(r.tangent, C_fd, atol=1e-6 * scale)
    asym = np.abs(r.tangent - np.swapaxes(r.tangent, 1, 2)).max()
    if psi == 30.0:
        assert asym < 1e-9 * scale  # associated flow: symmetric
    else:
        assert asym > 1e-3 * scale


def test_no_tension_and_elastic_points():
    law = _law(3, ffdem.NoTension(kn=1e9, ks=5e8))
    delta = np.array([[1e-6, 1e-2, 0.0], [-1e-6, 1e-2, 0.0], [0.0, 0.0, 0.0]])
    r = evaluate(law, delta, History.initial(3))
    assert list(r.state) == [OPEN, STICK, STICK]  # no shear limit while closed
    np.testing.assert_allclose(r.traction[1], [-1e3, 5e6, 0.0])
    el = _law(1, ffdem.Elastic(kn=1e9, ks=5e8))
    r = evaluate(el, np.array([[1.0, 2.0, 3.0]]), History.initial(1))
    np.testing.assert_allclose(r.traction[0], [1e9, 1e9, 1.5e9])
    assert r.state[0] == STICK


def test_dilating_point_under_load_slides_rather_than_opens():
    """Uplift from dilation makes the trial σ_n tensile; the returned σ_n is not."""
    law = _law(1, MC)
    # Committed g_n lags the step's dilation: trial σ_n = +2e4 (tension, < T only
    # by luck of the numbers), returned σ_n must come out compressive and slide.
    failed = History(failed=np.array([True]), plastic=np.zeros((1, 3)))
    r = evaluate(law, np.array([[1e-5, 5e-3, 0.0]]), failed)
    assert r.state[0] == SLIP
    assert r.traction[0, 0] < 0
    # Pulled straight off: opens.
    r = evaluate(law, np.array([[1e-3, 0.0, 0.0]]), History.initial(1))
    assert r.state[0] == OPEN


@pytest.mark.parametrize("tensile", [0.0, 1e4, 1e9])
def test_open_points_return_onto_the_cut_off_of_the_residual_surface(tensile):
    """An open Mohr–Coulomb point is the closest point of the (convex) residual yield set
    ``σ_n ≤ T_r, ‖τ‖ ≤ c_r − σ_n tan φ`` to its trial traction: σ_n = T* = min(T_r,
    c_r/tan φ), and the shear is the trial one up to c_r − T* tan φ (the corner beyond).
    This is what makes the step's potential convex with cohesion and a tension cut-off,
    the model the limit analysis uses (docs/nonlinear.md, "Cohesion at the tension
    cut-off"). Checked against a brute-force minimisation of the distance to the set,
    and the tangent against central differences, on both the face and the corner."""
    from scipy.optimize import minimize

    kn, ks = 2e9, 8e8
    mc = ffdem.MohrCoulomb(
        kn=kn, ks=ks, friction_angle=30.0, cohesion=1e5, tensile_strength=max(tensile, 5e4),
        dilation_angle=30.0, residual_cohesion=2e4, residual_tensile_strength=tensile,
    )  # fmt: skip
    law = _law(4, mc)
    hist = History(failed=np.ones(4, dtype=bool), plastic=np.zeros((4, 3)))
    delta = np.array(
        [
            [1e-4, 1e-6, 0.0],  # on the cut-off face, shear below the cap
            [1e-4, 4e-5, 3e-5],  # beyond the corner: shear at the cap
            [1e-3, 0.0, 0.0],  # pulled straight off
            [3e-5, 6e-5, 0.0],  # grazing: the cone's return would lie beyond the cut-off
        ]
    )
    r = evaluate(law, delta, hist)
    # (with T_r beyond the apex, the grazing point lands on the cone itself: it slides)
    assert list(r.state) == [OPEN, OPEN, OPEN, SLIP if tensile > 1e5 else OPEN]
    mu = np.tan(np.radians(30.0))
    t_star = min(tensile, 2e4 / mu)
    cap = 2e4 - t_star * mu
    one = _law(1, mc)
    for p in range(4):
        h1 = History(failed=np.ones(1, dtype=bool), plastic=np.zeros((1, 3)))
        tr = np.array([kn, ks, ks]) * delta[p]
        w = 1.0 / np.array([kn, ks, ks])

        # SLSQP in the variables y = x √w (unit curvature in every direction): on x
        # itself, with weights ~1e-9 and the normal term dominating the distance,
        # its result depended on the floating-point path (the shear came out 9 %
        # off at the cut-off face with some BLAS set-ups).
        sw = np.sqrt(w)

        def dist(y, tr=tr, sw=sw):
            return float(((y - tr * sw) ** 2).sum())

        cons = [
            {"type": "ineq", "fun": lambda y, sw=sw: t_star - y[0] / sw[0]},
            {
                "type": "ineq",
                "fun": lambda y, sw=sw: 2e4 - y[0] / sw[0] * mu - np.hypot(*(y[1:] / sw[1:])),
            },
        ]
        x0 = np.array([min(t_star, 0.0) - 1.0, 0.0, 0.0]) * sw
        opt = minimize(dist, x0, constraints=cons, method="SLSQP", options={"ftol": 1e-16})
        np.testing.assert_allclose(r.traction[p], opt.x / sw, atol=1e-3 * 2e4)
        assert evaluate(one, delta[p : p + 1], h1).state[0] == r.state[p]
    o = r.state == OPEN
    np.testing.assert_allclose(r.traction[o, 0], t_star)
    assert np.all(np.linalg.norm(r.traction[o, 1:], axis=1) <= cap * (1 + 1e-12))
    C_fd = _fd_tangent(law, delta, hist, h=1e-10)
    np.testing.assert_allclose(r.tangent, C_fd, atol=1e-6 * ks)
    # The slip of a point at the corner is plastic: reloading by the same δ from the new
    # history gives the same traction (it stays on the cut-off face).
    again = evaluate(law, delta, r.history)
    np.testing.assert_allclose(again.traction, r.traction, atol=1e-9 * 2e4)


def _mixed_law(n_each):
    """Points of every law kind: dilatant MC with softening, MC with residual cohesion
    and tension (the cut-off face and corner), ψ = 0 MC, NoTension and Elastic."""
    laws = [
        MC,
        ffdem.MohrCoulomb(
            kn=2e9,
            ks=8e8,
            friction_angle=30.0,
            cohesion=1e5,
            tensile_strength=5e4,
            dilation_angle=30.0,
            residual_cohesion=2e4,
            residual_tensile_strength=1e4,
        ),  # fmt: skip
        ffdem.MohrCoulomb(
            kn=1e9, ks=1e9, friction_angle=35.0, cohesion=0.0, tensile_strength=0.0
        ),  # fmt: skip
        ffdem.NoTension(kn=2e9, ks=8e8),
        ffdem.Elastic(kn=2e9, ks=8e8),
    ]
    parts = [_law(n_each, law) for law in laws]
    return type(parts[0])(
        **{k: np.concatenate([getattr(p, k) for p in parts]) for k in parts[0].__dataclass_fields__}
    )


@pytest.mark.skipif(
    __import__("importlib").util.find_spec("numba") is None, reason="numba not installed"
)
def test_numba_return_mapping_matches_the_numpy_reference():
    """The numba law (ffdem/laws/_numba_law.py) is a fast path of evaluate(): it must give
    the numpy reference's tractions, tangents, history, states and openings to the last
    bits, at random points of every state (stick, slip with dilation, softening from
    peak to residual, open with the shear spring reset, the cut-off face and corner),
    from fresh and from random committed histories."""
    rng = np.random.default_rng(7)
    n_each = 4000
    law = _mixed_law(n_each)
    q = law.n_points
    scale = np.array([1e-4, 3e-4, 3e-4])
    for fresh in (True, False):
        delta = rng.uniform(-1, 1, (q, 3)) * scale
        delta[::7, 1:] = 0.0  # pulled straight off / pure compression
        if fresh:
            hist = History.initial(q)
        else:
            hist = History(failed=rng.random(q) < 0.5, plastic=rng.uniform(-1, 1, (q, 3)) * scale)
        ref = evaluate(law, delta, hist, use_numba=False)
        fast = evaluate(law, delta, hist, use_numba=True)
        counts = np.bincount(ref.state, minlength=3)
        assert np.all(counts > q // 20), counts  # every state is well represented
        np.testing.assert_array_equal(fast.state, ref.state)
        np.testing.assert_array_equal(fast.history.failed, ref.history.failed)
        for a, b in (
            (fast.traction, ref.traction),
            (fast.tangent, ref.tangent),
            (fast.history.plastic, ref.history.plastic),
            (fast.opening, ref.opening),
        ):
            np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-300)
        # The numba response keeps only the inelastic points' tangents: any subset of
        # points, and a dataclasses.replace of it, reads the same values.
        pts = np.sort(rng.choice(q, q // 3, replace=False))
        np.testing.assert_array_equal(fast.tangent_at(pts), ref.tangent[pts])
        half = replace(fast, tangent=0.5 * fast.tangent)
        np.testing.assert_array_equal(half.tangent_at(pts), 0.5 * ref.tangent[pts])
    # The cut-off corner and face are both hit (the MC law with residual strengths).
    two = slice(n_each, 2 * n_each)
    o = ref.state[two] == OPEN
    tang = ref.tangent[two][o]
    assert np.any(tang[:, 1, 1] == law.ks[two][o]) and np.any(np.abs(tang[:, 1, 2]) > 0)
