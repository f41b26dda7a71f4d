"""ffdem.factor_of_safety: strength reduction against closed forms, and its bookkeeping.

The closed forms are limit equilibrium with the strengths divided by F: a block
on a plane dipping at α, ``F = (c A + W cos α tan φ) / (W sin α)``, and the
Hoek–Bray wedge sliding on two planes (ffdem.analytic). The scenes are those of
the validation script (ffdem/validation/safety.py).
"""

from __future__ import annotations

import pickle
import warnings

import numpy as np
import pytest

import ffdem
from ffdem.analyses import safety as safety_module
from ffdem.analyses.safety_lp import lp_trial
from ffdem.laws.reduction import reduce_law
from ffdem.validation.safety import incline, jointed_slope, wedge

CLOSED_FORM = 1e-3


@pytest.mark.parametrize("method", ["limit", "incremental"])
@pytest.mark.parametrize(
    ("c", "psi"),
    [(0.0, None), (1e3, None), (0.0, 0.0), (1e3, 0.0)],
    ids=["dry", "c", "dry-psi0", "c-psi0"],
)
def test_block_on_an_incline_matches_the_closed_form(
    method: str, c: float, psi: float | None
) -> None:
    """F = tan φ / tan α dry, (c A + W cos α tan φ)/(W sin α) with cohesion, within 1e-3;
    one plane fixes the normal force, so ψ = 0 gives the same F as ψ = φ."""
    m, ref = incline(c=c, psi=psi)
    r = ffdem.factor_of_safety(m, method)
    assert abs(r.factor / ref - 1.0) < CLOSED_FORM, (r.factor, ref)
    assert r.certified and r.bracket[0] < ref < r.bracket[1] * (1 + 1e-9)
    assert r.bracket[1] - r.bracket[0] <= 1e-3 * r.bracket[1]


@pytest.mark.parametrize("method", ["limit", "incremental"])
@pytest.mark.parametrize("psi", [None, 0.0], ids=["psi=phi", "psi0"])
def test_a_block_that_slides_has_its_factor_below_one(method: str, psi: float | None) -> None:
    """A block on a 35° incline with φ = 25°, c = 0 slides: F = tan 25° / tan 35° = 0.666
    < 1, found by strengthening trials (F < 1) on both routes within 1e-3. With ψ = φ the
    trials keep ψ_F = φ_F (dilation="auto"); with ψ = 0, ψ_F = 0."""
    m, ref = incline(35.0, 25.0, 0.0, psi)
    assert ref == pytest.approx(np.tan(np.radians(25.0)) / np.tan(np.radians(35.0)))
    r = ffdem.factor_of_safety(m, method)
    assert abs(r.factor / ref - 1.0) < CLOSED_FORM, (r.factor, ref)
    assert r.certified and r.factor < 1.0


def test_hoek_bray_wedge_by_the_lp() -> None:
    """The non-dilatant wedge (ψ = 0) on two planes: Hoek–Bray's F within 1e-3, c > 0 and c = 0."""
    for kw in ({}, {"phi": 35.0, "c": 0.0}):
        m, ref = wedge(**kw)
        r = ffdem.factor_of_safety(m, "limit")
        assert abs(r.factor / ref - 1.0) < CLOSED_FORM, (kw, r.factor, ref)
        assert "non-associative" in r.info["flow"]


def test_hoek_bray_wedge_incremental() -> None:
    """The same wedge by the Newton route: started near the answer to keep it short, the
    search still needs a stable and a certified collapsed trial around Hoek–Bray's F."""
    m, ref = wedge()
    r = ffdem.factor_of_safety(m, "incremental", start=1.2)
    assert abs(r.factor / ref - 1.0) < CLOSED_FORM, (r.factor, ref)
    assert r.certified


def test_associative_wedge_lifts_out_and_is_stronger() -> None:
    """With ψ = φ the LP's wedge dilates out of its groove: its F exceeds Hoek–Bray's (the
    associative program bounds the non-associative one from above)."""
    m, ref = wedge(psi=20.0)
    r = ffdem.factor_of_safety(m, "limit")
    assert r.factor > 1.01 * ref
    assert r.info["flow"] == "associative"


def test_lp_search_takes_at_most_30_lp_solves_to_1e_3() -> None:
    """The issue's target for method='limit' (associative joints: one cone program per trial)."""
    for m in (incline()[0], incline(c=1e3)[0], jointed_slope()):
        r = ffdem.factor_of_safety(m, "limit", tol=1e-3)
        assert r.info["lp_solves"] <= 30 and len(r.trials) <= 30, r


def test_lp_load_factor_falls_as_F_grows() -> None:
    """Weaker joints never carry more: λ_LP(F) of the jointed slope decreases with F, and
    every stable trial of a search lies below every collapsed one."""
    m = jointed_slope()
    lam = []
    for F in (0.9, 1.2, 1.5, 1.6, 1.8, 2.4):
        trial = m.__class__(m.system, reduce_law(m.laws[0], F))
        trial.fix(m.fixed.any(axis=1))
        trial.add_loads_from(m)
        lam.append(lp_trial(trial).load_factor)
    assert all(a >= b for a, b in zip(lam[:-1], lam[1:], strict=True)), lam  # inf: unbounded
    finite = np.array([x for x in lam if np.isfinite(x)])
    assert len(finite) >= 3 and np.all(np.diff(finite) < 0), lam
    r = ffdem.factor_of_safety(m, "limit")
    stable = [t.factor for t in r.trials if t.outcome == "stable"]
    collapsed = [t.factor for t in r.trials if t.outcome == "collapse"]
    assert max(stable) < min(collapsed)


def test_jointed_slope_lp_and_incremental_agree() -> None:
    """On a cut_blocks slope with associative joints the incremental route brackets the LP's
    F within ±0.5 % (two Newton trials at F_LP (1 ∓ 0.005))."""
    m = jointed_slope()
    r = ffdem.factor_of_safety(m, "both")
    assert r.info["agree"] is True and r.certified
    below, above = r.trials[-2:]
    assert (below.route, below.outcome, above.route, above.outcome) == (
        "incremental",
        "stable",
        "incremental",
        "collapse",
    )
    assert r.bracket == (below.factor, above.factor)
    assert r.factor == r.info["limit_factor"]


def test_reducing_one_joint_set_never_lowers_F() -> None:
    """Per joint set: the other set keeps its strength, so F is at least that of both sets
    reduced; joint_sets=[k] is the contact mask of set k. The slope slides on its bedding
    (set 0, dipping 30° out of the face): the cross joints (set 1) alone never let it go."""
    m = jointed_slope()
    tags = m.system.contact_data["joint_set"]
    everything = ffdem.factor_of_safety(m, "limit").factor
    for k in (0, 1):
        by_set = ffdem.factor_of_safety(m, "limit", joint_sets=[k])
        by_mask = ffdem.factor_of_safety(m, "limit", contacts=tags == k)
        assert by_set.factor == by_mask.factor
        assert by_set.info["contacts_reduced"] == int(np.sum(tags == k))
        assert by_set.factor >= everything * (1 - 1e-3)
        if k == 1:
            assert by_set.factor == np.inf and not by_set.certified


def test_the_users_model_is_not_changed() -> None:
    """Every trial solves a reduced copy."""
    m, _ = incline(c=1e3)
    laws, index, loads = list(m.laws), m.law_index.copy(), m.loads.copy()
    ffdem.factor_of_safety(m, "both")
    assert m.laws == laws
    np.testing.assert_array_equal(m.law_index, index)
    np.testing.assert_array_equal(m.loads, loads)


def test_mechanism_of_the_incline_slides_down_and_dilates_at_phi_F() -> None:
    """At the collapsed end the LP's associative mechanism moves the block down the plane
    and away from it at the reduced friction angle (normality): v_z / v_x = tan φ_F = tan α."""
    m, ref = incline()
    r = ffdem.factor_of_safety(m, "limit")
    v = r.mechanism[1, :3]
    assert v[0] > 0 and r.mechanism[0].tolist() == [0.0] * 6
    assert v[2] / v[0] == pytest.approx(np.tan(np.radians(20.0)), rel=5e-3)


def test_a_solver_failure_is_never_a_collapse(monkeypatch: pytest.MonkeyPatch) -> None:
    """Newton failing without a certificate is its own outcome: a search whose every trial
    fails raises (nothing certified), and failures near the answer leave a wider bracket
    whose collapsed end is still a certified collapse."""

    def failing(model, **kw):
        raise ffdem.ConvergenceError("stalled", collapse=False, bracket=(0.3, 0.31))

    m, ref = incline(c=1e3)
    monkeypatch.setattr(safety_module, "solve", failing)
    with pytest.raises(ffdem.ConvergenceError, match="no stable trial") as info:
        ffdem.factor_of_safety(m, "incremental")
    assert info.value.collapse is False

    real = ffdem.solve

    def near(model, **kw):
        F = np.tan(np.radians(30.0)) / np.tan(np.radians(model.laws[-1].friction_angle))
        if abs(F / ref - 1.0) < 0.02:
            raise ffdem.MechanismError("a blocked solve near the answer")
        return real(model, **kw)

    monkeypatch.setattr(safety_module, "solve", near)
    with pytest.warns(ffdem.AccuracyWarning, match="solver failures"):
        r = ffdem.factor_of_safety(m, "incremental")
    failed = [t for t in r.trials if t.outcome == "failed"]
    assert len(failed) >= 3 and all("MechanismError" in t.note for t in failed)
    assert r.bracket[0] < ref < r.bracket[1] and r.certified
    assert not r.info["tol_met"]


def test_result_reads_and_pickles() -> None:
    """A readable repr (F, bracket, certificate, trials) and a pickle round trip."""
    m, _ = incline()
    r = ffdem.factor_of_safety(m, "limit")
    text = repr(r)
    assert text.startswith("<SafetyResult: F = 1.586") and "certified" in text
    assert "trials" in text and "friction, cohesion, tension" in text
    back = pickle.loads(pickle.dumps(r))
    assert back.factor == r.factor and back.trials == r.trials and back.bracket == r.bracket
    np.testing.assert_array_equal(back.mechanism, r.mechanism)
    assert r.mechanism.shape == (m.system.n_blocks, 6)
    assert set(r.timings) == {"limit", "incremental", "total"}


def test_figure_of_the_trials_and_the_mechanism(tmp_path) -> None:
    """ffdem.plot.safety draws both panels (rendered with Agg)."""
    matplotlib = pytest.importorskip("matplotlib")
    matplotlib.use("Agg")
    m, _ = incline(c=1e3)
    r = ffdem.factor_of_safety(m, "both")
    axes = ffdem.plot.safety(r, m)
    assert len(axes) == 2
    labels = {t.get_text() for t in axes[0].get_legend().get_texts()}
    assert {"limit: stable", "limit: collapse", "incremental: stable"} <= labels
    axes[0].figure.savefig(tmp_path / "safety.png")
    assert (tmp_path / "safety.png").stat().st_size > 1000
    with pytest.raises(ffdem.InputError, match="SafetyResult"):
        ffdem.plot.safety(m)


def _model(law, loads: bool = True) -> ffdem.Model:
    s = ffdem.box_grid((1, 1, 2), 1.0)
    m = ffdem.Model(s, law)
    m.fix([0])
    if loads:
        m.add_gravity(2500.0)
    return m


@pytest.mark.parametrize(
    ("make", "kw", "match"),
    [
        (lambda: _model(ffdem.Elastic(1e9, 1e9)), {}, "nothing to reduce.*Elastic"),
        (lambda: _model(ffdem.NoTension(1e9, 1e9)), {}, "nothing to reduce.*NoTension"),
        (
            lambda: _model(ffdem.MohrCoulomb(kn=1e9, ks=1e9, friction_angle=30.0)),
            {"reduce": "cohesion"},
            "no cohesion strength",
        ),
        (lambda: incline()[0], {"method": "bisection"}, "unknown method 'bisection'"),
        (lambda: incline()[0], {"tol": float("nan")}, "tol"),
        (lambda: incline()[0], {"tol": 0.0}, "tol"),
        (lambda: incline()[0], {"tol": 0.5}, "tol"),
        (lambda: incline()[0], {"start": float("nan")}, "start"),
        (lambda: incline()[0], {"start": -1.0}, "start"),
        (lambda: incline()[0], {"contacts": []}, "empty"),
        (lambda: incline()[0], {"contacts": [0], "joint_sets": [0]}, "not both"),
        (lambda: incline()[0], {"joint_sets": [0]}, "joint_set"),
        (lambda: jointed_slope(), {"joint_sets": [7]}, "joint set 7 has no contacts"),
        (lambda: incline()[0], {"reduce": ["friction", "dilation"]}, "'dilation'"),
        (lambda: incline()[0], {"toll": 1e-3}, "did you mean 'tol'"),
        (lambda: incline()[0], {"steps": 0}, "steps"),
        (lambda: incline()[0], {"flow": "nonassociative"}, "flow"),
        (lambda: incline()[0], {"solve_options": {"maxiterr": 3}, "method": "both"}, "maxiter"),
        (lambda: incline()[0], {"solve_options": {"steps": 3}, "method": "incremental"}, "steps="),
        (
            lambda: incline()[0],
            {"solve_options": {"initial": None}, "method": "incremental"},
            "from zero",
        ),
        (
            lambda: _model(ffdem.MohrCoulomb(kn=1e9, ks=1e9, friction_angle=30.0), loads=False),
            {},
            "no loads",
        ),
    ],
)
def test_bad_input_is_refused_by_name(make, kw: dict, match: str) -> None:
    """Bad input is an InputError naming the item, raised before any trial."""
    model = make()
    method = kw.pop("method", "limit")
    with pytest.raises(ffdem.InputError, match=match):
        ffdem.factor_of_safety(model, method, **kw)


def test_limit_route_refuses_deformable_blocks() -> None:
    """The LP treats blocks as rigid; a model with deformable blocks is sent to 'incremental'."""
    m, _ = incline()
    m.set_deformable(E=1e9, nu=0.2)
    with pytest.raises(ffdem.InputError, match="incremental"):
        ffdem.factor_of_safety(m, "limit")
    with pytest.raises(ffdem.InputError, match="model must be a Model"):
        ffdem.factor_of_safety("model")


def test_no_collapse_within_the_range_gives_an_infinite_factor() -> None:
    """A block on level ground needs no friction: it stands for every F searched."""
    m = _model(ffdem.MohrCoulomb(kn=1e9, ks=1e9, friction_angle=30.0))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = ffdem.factor_of_safety(m, "limit")
    assert r.factor == np.inf and r.bracket == (100.0, np.inf) and not r.certified
    assert "no collapse" in r.info["reason"]["limit"]
