"""The dynamic check of a collapse search that ended undecided (ffdem/analyses/dynamic_check.py).

Why: a ψ = 0 wall with a window ends its search on steps that fail without a
certificate (a fold of the frozen-bound iteration), a solver failure although
it collapses there. Dynamic relaxation from Newton's last converged state, the
load raised 1 % above it, tells the two apart: a runaway is a collapse, a
relaxation that stands says the stop was the solver's. Both directions are
checked here on a scene with a closed form (a column of slabs sliding on a 10°
incline, k_c = cos β tan φ − sin β), with Newton's failures forced where the
closed form says equilibrium exists or does not, so that nothing but the
relaxation decides.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

import ffdem
from ffdem.analyses import dynamic_check, nonassociative
from ffdem.analyses.corrector import _StepFailed
from ffdem.validation import hardset_scenes as hs
from ffdem.validation.scenes import _twin

K_C = np.cos(np.radians(hs.BETA)) * np.tan(np.radians(30.0)) - np.sin(np.radians(hs.BETA))


def _push_over(scale: float) -> tuple[ffdem.Model, ffdem.Result]:
    """The 3-slab column (ψ = 0), its weight solved, and weight + λ scale k_c lateral."""
    fam = hs.sliding_column(0.0, 3)
    sc = fam.scene("staged", 1.0)
    r0 = ffdem.solve(sc.dead, steps=4)
    total = _twin(sc.live)
    total.add_loads_from(sc.live, scale * K_C)
    total.add_loads_from(sc.dead)
    return total, r0


def _failing_above(monkeypatch: pytest.MonkeyPatch, lam_fail: float) -> None:
    """Every load step beyond ``lam_fail`` fails without a certificate (a solver failure)."""
    step = nonassociative.true_first_step

    def failing(problem: Any, state: Any, lam: float, *args: Any) -> Any:
        if lam > lam_fail:
            raise _StepFailed("forced by the test")
        return step(problem, state, lam, *args)

    monkeypatch.setattr(nonassociative, "true_first_step", failing)


def test_an_undecided_stop_beyond_the_collapse_is_a_collapse_by_relaxation(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Steps fail undecided beyond 0.998 k_c: the relaxation at 1 % above the last
    converged λ runs away, and the solve ends in a collapse whose bracket holds k_c."""
    total, r0 = _push_over(1.25)
    _failing_above(monkeypatch, 0.998 / 1.25)
    with pytest.raises(ffdem.ConvergenceError) as info:
        ffdem.solve(total, initial=r0, steps=10, collapse_bound="none")
    err = info.value
    assert err.collapse
    assert err.result.info["certificate"] == "dynamic relaxation"
    check = err.result.info["dynamic_check"]
    assert check["verdict"] == "runs away"
    lo, hi = np.asarray(err.bracket) * 1.25
    assert lo <= 1.0 <= hi and hi - lo < 0.02
    assert "indicated by dynamic relaxation" in str(err)
    assert err.result.info["failed_step_time"] >= check["time"]


def test_a_solver_failure_below_the_collapse_is_told_by_the_relaxation_standing(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Steps fail undecided beyond 0.6 k_c, where the column stands: the relaxation
    comes to rest, but the Newton step from that state fails too (forced), so the stop
    stays a solver failure with the search's own bracket, and the message says that
    the stop is most likely the solver's and that the step from the state at rest
    failed."""
    total, r0 = _push_over(0.9)
    _failing_above(monkeypatch, 0.6 / 0.9)
    with pytest.raises(ffdem.ConvergenceError) as info:
        ffdem.solve(total, initial=r0, steps=10, collapse_bound="none")
    err = info.value
    assert not err.collapse
    check = err.result.info["dynamic_check"]
    assert check["verdict"] == "stands"
    assert err.result.info.get("certificate") is None
    assert "this stop is most likely the solver's" in str(err)
    assert "from where dynamic relaxation came to rest failed too" in str(err)
    assert err.bracket[1] * 0.9 < 0.6 + 1e-3  # the search's failure, not λ_t
    assert "dynamic_resumes" not in err.result.info
    assert check["moved"] < 1e-3 * dynamic_check.RUNAWAY * total.system.length_scale


def test_dynamic_check_none_leaves_the_solver_failure(monkeypatch: pytest.MonkeyPatch) -> None:
    """``dynamic_check="none"``: the undecided stop is reported as it was, unchecked."""
    total, r0 = _push_over(1.25)
    _failing_above(monkeypatch, 0.998 / 1.25)
    with pytest.raises(ffdem.ConvergenceError) as info:
        ffdem.solve(total, initial=r0, steps=10, collapse_bound="none", dynamic_check="none")
    assert not info.value.collapse
    assert "dynamic_check" not in info.value.result.info


def test_a_bad_dynamic_check_is_an_input_error() -> None:
    total, r0 = _push_over(0.5)
    with pytest.raises(ffdem.InputError, match="dynamic_check"):
        ffdem.solve(total, initial=r0, dynamic_check="always")


def _problem(model: ffdem.Model) -> Any:
    from ffdem.analyses.common import prepare
    from ffdem.analyses.step import _Problem

    return _Problem(prepare(model))


def test_models_the_check_cannot_follow_are_named(monkeypatch: pytest.MonkeyPatch) -> None:
    """Bolts, an in-situ stress, an excavation stage and the size limit are reasons
    given, not silently run; ``"explicit"`` lifts the size limit."""
    total, _ = _push_over(0.5)
    assert dynamic_check.why_not(_problem(total), "auto", False) is None
    assert dynamic_check.why_not(_problem(total), "none", False) == "dynamic_check='none'"
    assert dynamic_check.why_not(_problem(total), "auto", True) == "an excavation stage"
    bolted = _twin(total)
    bolted.add_loads_from(total)
    x = total.system.centroids
    bolted.add_bolt(x[1] + (0.0, 0.0, 0.04), x[0], stiffness=1e7, capacity=1e5)
    assert dynamic_check.why_not(_problem(bolted), "auto", False) == "bolts"
    stressed = _twin(total)
    stressed.set_initial_stress(np.zeros((3, 3)))  # balanced: no loads recorded
    assert dynamic_check.why_not(_problem(stressed), "auto", False) == "an in-situ stress"
    monkeypatch.setattr(dynamic_check, "AUTO_MAX_BLOCKS", 2)
    assert "more than 2 blocks" in str(dynamic_check.why_not(_problem(total), "auto", False))
    assert dynamic_check.why_not(_problem(total), "explicit", False) is None


def test_the_relaxation_starts_from_newtons_state_and_leaves_it() -> None:
    """The trial's first measurement is Newton's converged state itself (no motion, an
    unbalanced ratio at Newton's tolerance), and the check changes neither that state
    nor its history: a relaxation from zero DOFs or a fresh history would not start in
    balance."""
    from ffdem.analyses.step import _State

    # The hard set's jointed slope (ψ = 0), its weight, then 0.3 g laterally: joints
    # have slipped, so a fresh history would not balance either.
    fam = hs.jointed_slope(0.0)
    sc = fam.scene("staged", 1.0)
    r0 = ffdem.solve(sc.dead, steps=4)
    total = _twin(sc.live)
    total.add_loads_from(sc.live, 0.3)
    total.add_loads_from(sc.dead)
    r = ffdem.solve(total, initial=r0, steps=4)
    problem = _problem(total)
    dofs, hist = r.dofs.ravel().copy(), r.point_history
    assert np.abs(hist.plastic).max() > 0
    state = _State(1.0, dofs.copy(), hist)
    trial = dynamic_check._Trial(problem, state, 1.0)
    moved, step, ratio = trial.measure()
    assert moved == 0.0 and step == 0.0 and ratio < 1e-6
    v = dynamic_check.check(problem, state, 1.0)
    assert v.verdict == "stands" and v.moved < 1e-9 * total.system.length_scale
    assert np.array_equal(state.dofs, dofs)
    assert np.array_equal(state.history.plastic, hist.plastic)
    assert np.array_equal(state.history.failed, hist.failed)


def test_a_check_out_of_time_steps_is_undecided(monkeypatch: pytest.MonkeyPatch) -> None:
    """With a budget shorter than the ramp the relaxation can neither stand nor (1 %
    above the collapse, still creeping) run away: the stop stays a solver failure and
    says what the relaxation did."""
    total, r0 = _push_over(1.25)
    _failing_above(monkeypatch, 0.998 / 1.25)
    monkeypatch.setattr(dynamic_check, "MAX_BLOCK_STEPS", 500 * total.system.n_blocks)
    with pytest.raises(ffdem.ConvergenceError) as info:
        ffdem.solve(total, initial=r0, steps=10, collapse_bound="none")
    err = info.value
    assert not err.collapse and err.result.info["dynamic_check"]["verdict"] == "undecided"
    assert "neither came to rest nor ran away in 500 time steps" in str(err)
    assert "last failure: forced by the test" in str(err)


def test_a_relaxation_at_rest_is_where_the_solve_goes_on(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every step from the solve's starting state fails (as Newton's first step from the
    apex of every joint's cone can): the relaxation comes to rest at the failed λ, that
    state brought to tolerance by a Newton step is a converged step, and the solve
    carries its load (0.5 k_c) to λ = 1, saying where it went on."""
    total, r0 = _push_over(0.5)
    step = nonassociative.true_first_step

    def failing_from_the_start(problem: Any, state: Any, lam: float, *args: Any) -> Any:
        if state.lam == 0.0 and lam > 0.0:
            raise _StepFailed("forced by the test")
        return step(problem, state, lam, *args)

    monkeypatch.setattr(nonassociative, "true_first_step", failing_from_the_start)
    r = ffdem.solve(total, initial=r0, steps=10, collapse_bound="none")
    assert r.load_factor == pytest.approx(1.0, abs=1e-12) and r.converged
    (resume,) = r.info["dynamic_resumes"]
    assert resume["verdict"] == "stands" and 0.0 < resume["load_factor"] <= 0.1
    first = r.history[0]
    assert first["load_factor"] == resume["load_factor"] and "dynamic_relaxation" in first
    assert first["residuals"][-1] <= 1e-8


def test_the_psi_zero_slope_from_zero_near_its_collapse_is_carried() -> None:
    """The hard set's jointed slope (ψ = 0) loaded from zero, weight and 0.443 g
    laterally together (0.9 of its non-associative LP, 0.492; below the 0.475 g at which
    dynamic relaxation saw it stand when staged): it stands, and the solve must carry
    it to λ = 1. Newton alone failed its first step from the unstressed state here
    (docs/nonlinear.md, "Dynamic check of an undecided stop"); where it does, the solve
    goes on from the relaxation's state at rest."""
    fam = hs.jointed_slope(0.0)
    sc = fam.scene("zero", 0.9 * 0.49203643611642384)
    r = ffdem.solve(sc.live, steps=10)
    assert r.load_factor == pytest.approx(1.0, abs=1e-12) and r.converged
    for resume in r.info.get("dynamic_resumes", []):
        assert resume["verdict"] == "stands"
