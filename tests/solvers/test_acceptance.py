"""No silent wrong answer on ill-conditioned models (issue "No silent wrong answer").

A solve was held to max(tol, FLOOR_FACTOR × floor), so an answer whose residual floor
(ε‖|K||u|‖/‖F‖, ffdem.solvers.accuracy) was 3.2 came back at a residual of 1.02 with no
word, reactions balancing 2.9 N of 4 N; AMG's CG aborting on an indefinite
preconditioner (stiffness contrast 1e15) returned a top displacement 53 % off; and a
tol of 1e-10 was quietly replaced by the floor (1000-block cantilever, contrast 1e12).
The rule now (ffdem.solvers.accuracy.judge): tol met, silently; at the floor but short
of tol, with an AccuracyWarning that names the residual, the floor, tol and an error
estimate; past MAX_RESIDUAL / MAX_ERROR, or above the floor, a SolverError.
"""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest

import ffdem
from ffdem import AccuracyWarning, SolverError
from ffdem.solvers import accuracy
from ffdem.solvers.accuracy import MAX_RESIDUAL, accepted, judge


def imbalance(model: ffdem.Model, r: ffdem.Result) -> tuple[float, float]:
    """‖Σ (reactions + applied loads)‖ of the forces and of the moments about the origin."""
    c = model.system.centroids
    tot = r.reactions + r.applied_loads
    force = tot[:, :3].sum(axis=0)
    moment = (np.cross(c, tot[:, :3]) + tot[:, 3:]).sum(axis=0)
    return float(np.linalg.norm(force)), float(np.linalg.norm(moment))


def stated_accuracy(r: ffdem.Result, tol: float) -> float:
    """The relative residual an answer promises: tol, or what its warning said it reached."""
    if r.info["tol_met"]:
        return tol
    return max(r.info["residual"], r.info["residual_floor"])


def assert_balanced(model: ffdem.Model, r: ffdem.Result, tol: float) -> None:
    """The reactions balance the applied loads to the stated accuracy.

    The unbalanced force is the rigid projection of the free rows' residual, at most
    √(blocks) × ‖r‖ (Cauchy–Schwarz), plus the rounding of the spring forces (the floor);
    the moment, about the origin, also carries the model's size.
    """
    acc = stated_accuracy(r, tol)
    scale = float(np.linalg.norm(r.applied_loads)) * np.sqrt(model.system.n_blocks)
    size = float(np.abs(model.system.centroids).max()) + 1.0
    force, moment = imbalance(model, r)
    assert force <= 2 * acc * scale, (force, acc, scale)
    assert moment <= 2 * acc * scale * size, (moment, acc, scale)


def solve_quiet(model: ffdem.Model, method: str, tol: float, **kw):
    """``ffdem.solve``, returning the result and the AccuracyWarnings it issued."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r = ffdem.solve(model, method=method, tol=tol, **kw)
    return r, [w for w in caught if issubclass(w.category, AccuracyWarning)]


def shear_ratio_1e16() -> ffdem.Model:
    """The issue's first case: k_s / k_n = 1e-16, 1 N lateral on each top block."""
    s = ffdem.box_grid((2, 2, 2), 1.0)
    m = ffdem.Model(s, ffdem.Elastic(1e9, 1e-7))
    m.fix(s.cell_sets["boundary-z"])
    m.add_force(s.cell_sets["boundary+z"], (1.0, 0, 0))
    return m


def soft_layer() -> ffdem.Model:
    """A layer of 1e-6 Pa/m joints in a 1e9 Pa/m grid, 9 kN lateral on the top."""
    s = ffdem.box_grid((3, 3, 3), 1.0)
    m = ffdem.Model(s, ffdem.Elastic(1e9, 1e9))
    z = s.centroids[:, 2]
    zc = z[s.contacts.pairs].mean(axis=1)
    m.set_law(np.abs(zc - 1.0) < 0.1, ffdem.Elastic(1e-6, 1e-6))
    m.fix(z < 1)
    m.add_force(z > 2, (1e3, 0, 0))
    return m


def column(kn_upper: float, ks_upper: float = 1e9, load=(0.0, 0.0, -1e3)) -> ffdem.Model:
    """A 2 × 2 × 6 column of 1e9 Pa/m joints whose upper half has k_n = kn_upper."""
    s = ffdem.box_grid((2, 2, 6), 1.0)
    m = ffdem.Model(s, ffdem.Elastic(1e9, 1e9))
    z = s.centroids[:, 2]
    zc = z[s.contacts.pairs].mean(axis=1)
    m.set_law(zc > 3, ffdem.Elastic(kn_upper, ks_upper))
    m.fix(z < 1)
    m.add_force(z > 5, load)
    return m


def cantilever(n: int = 1000) -> ffdem.Model:
    s = ffdem.box_grid((n, 1, 1), 1.0)
    m = ffdem.Model(s, ffdem.Elastic(1e9, 1e9))
    x = s.centroids[:, 0]
    m.fix(x < 1)
    m.add_force(x > n - 1, (0.0, 0.0, -1e3))
    return m


def names_what_was_reached(message: str, r: ffdem.Result, tol: float) -> None:
    """The warning names the achieved residual, the floor and tol, as info holds them."""
    assert f"{r.info['residual']:.2e}" in message
    assert f"{r.info['residual_floor']:.2e}" in message
    assert f"tol {tol:g}" in message
    assert "estimated relative error" in message


# -- the rule ----------------------------------------------------------------------------------


def test_judge_silent_warn_and_refuse() -> None:
    """The three outcomes, on numbers: met; at the floor (warned); above the floor, or at a
    floor past MAX_RESIDUAL, or with an error estimate past MAX_ERROR (refused)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert judge(1e-9, 1e-14, 1e-8, "s")
    with pytest.warns(
        AccuracyWarning,
        match=r"relative residual of 3\.00e-07.*tol 1e-10.*"
        r"floor 1\.00e-07.*estimated relative error of the displacements 2\.0e-06",
    ):
        assert not judge(3e-7, 1e-7, 1e-10, "s", estimate=2e-6)
    with pytest.warns(AccuracyWarning, match="floor 2.00e-08"):  # tol met, floor above it
        assert not judge(5e-9, 2e-8, 1e-8, "s")
    with pytest.raises(SolverError, match="exceeds tol 1e-10 and the attainable floor"):
        judge(1e-6, 1e-8, 1e-10, "s")
    with pytest.raises(SolverError, match="cannot resolve this model in double precision"):
        judge(2 * MAX_RESIDUAL, MAX_RESIDUAL, 1e-8, "s")
    with pytest.raises(SolverError, match="estimated relative error of the displacements 3"):
        judge(1e-4, 1e-4, 1e-8, "s", estimate=0.3)
    with pytest.raises(SolverError, match="non-finite"):
        judge(float("nan"), 0.0, 1e-8, "s")
    # a user tol above the bound is the user's: met is met
    assert judge(0.05, 0.01, 0.1, "s")
    assert accepted(1e-8, 1.0) == MAX_RESIDUAL and accepted(1e-10, 1e-9) == 4e-9
    assert accepted(0.1, 1.0) == 0.1


def test_well_conditioned_solve_is_silent_and_says_tol_met(rng) -> None:
    """No false alarm: a 4 × 3 × 3 grid at the default tol, direct and AMG."""
    from conftest import loaded_model

    m = loaded_model()
    for method in ("direct", "amg"):
        with warnings.catch_warnings():
            warnings.simplefilter("error", AccuracyWarning)
            r = ffdem.solve(m, method)
        assert r.info["tol_met"] is True and "error_estimate" not in r.info
        assert_balanced(m, r, 1e-8)


# -- the cases ---------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["direct", "amg", "auto"])
def test_floor_above_one_is_refused_not_returned(method) -> None:
    """k_s / k_n = 1e-16 under a lateral load: residual 1.02 at a floor of 3.2 was returned
    (reactions 2.9 N of 4 N, displacements 28 % off). Now a SolverError."""
    with pytest.raises(SolverError):
        ffdem.solve(shear_ratio_1e16(), method=method, tol=1e-8)


def test_floor_above_one_error_says_what_happened() -> None:
    with pytest.raises(SolverError, match=r"double precision.*relative residual.*floor") as exc:
        ffdem.solve(shear_ratio_1e16(), method="direct", tol=1e-8)
    assert "stiffest to the softest" in str(exc.value)


@pytest.mark.parametrize("method", ["direct", "amg"])
def test_soft_layer_is_refused(method) -> None:
    """1e-6 Pa/m joints in a 1e9 Pa/m grid: residual 0.73 was returned, reactions off by
    3.9 kN of 9 kN."""
    with pytest.raises(SolverError):
        ffdem.solve(soft_layer(), method=method, tol=1e-8)


@pytest.mark.parametrize("ks_upper", [1e9, 1e24])
@pytest.mark.parametrize("load", [(0.0, 0.0, -1e3), (1e3, 0.0, 0.0)])
def test_amg_indefinite_preconditioner_is_an_error_naming_direct(ks_upper, load) -> None:
    """Contrast 1e15 (upper joints at k_n = 1e24): pyamg's CG aborted ('Indefinite ...
    detected') and the 53 %-wrong iterate came back. Now a SolverError that suggests
    method='direct'; the direct solve of the same model is refused too (its K is singular
    to double precision)."""
    m = column(1e24, ks_upper, load)
    with pytest.raises(SolverError, match="method='direct'"):
        ffdem.solve(m, method="amg", tol=1e-10)
    with pytest.raises(SolverError):
        ffdem.solve(m, method="direct", tol=1e-10)


@pytest.mark.parametrize("method", ["direct", "amg"])
def test_contrast_1e12_at_tol_1e10_warns_with_what_was_reached(method) -> None:
    """Contrast 1e12 (k_n 1e21 in the upper half), tol 1e-10: the answer was returned at a
    residual of ~1e-3 as if 1e-10 had been met. It is the best double precision gives:
    returned, with an AccuracyWarning naming residual, floor and tol; the reactions balance
    the loads to that accuracy and direct and AMG agree within their error estimates."""
    m = column(1e21)
    r, caught = solve_quiet(m, method, 1e-10)
    assert len(caught) == 1
    names_what_was_reached(str(caught[0].message), r, 1e-10)
    assert r.info["tol_met"] is False
    assert 1e-10 < r.info["residual"] <= MAX_RESIDUAL
    assert 0 < r.info["error_estimate"] < 0.1
    assert_balanced(m, r, 1e-10)
    other, _ = solve_quiet(m, "amg" if method == "direct" else "direct", 1e-10)
    scale = np.abs(other.dofs).max()
    budget = 10 * (r.info["error_estimate"] + other.info["error_estimate"])
    assert np.abs(r.dofs - other.dofs).max() <= budget * scale


def test_cantilever_at_tol_1e10_warns_with_what_was_reached() -> None:
    """1000 blocks in a row under a tip shear, tol 1e-10: residual ~1e-5 against a floor of
    ~6e-5 (displacement error 5.7e-6) was returned as converged. Now with a warning; the
    answer is still the usable one, and refinement does not make it worse."""
    m = cantilever()
    r, caught = solve_quiet(m, "direct", 1e-10)
    assert len(caught) == 1
    names_what_was_reached(str(caught[0].message), r, 1e-10)
    assert r.info["tol_met"] is False and r.info["error_estimate"] < 1e-3
    assert 1e-10 < r.info["residual"] <= 4 * r.info["residual_floor"]
    assert_balanced(m, r, 1e-10)
    rough, caught = solve_quiet(m, "direct", 1e-3)  # tol above the floor: met, silent
    assert not caught and rough.info["tol_met"]
    scale = np.abs(r.dofs).max()
    assert np.abs(r.dofs - rough.dofs).max() <= 1e-3 * scale


def test_warning_points_at_the_callers_line() -> None:
    """The AccuracyWarning is attributed to the line calling ffdem.solve, not to ffdem."""
    with pytest.warns(AccuracyWarning) as record:
        ffdem.solve(column(1e21), method="direct", tol=1e-10)
    assert record[0].filename == __file__


def test_chain_below_its_floor_now_warns() -> None:
    """tests/solvers/test_solve_accuracy.py's 200-block chain at tol 1e-14: accepted within
    FLOOR_FACTOR × its floor (~1e-12) as before, now with the warning that says so."""
    n = 200
    m = ffdem.Model(ffdem.box_grid((1, 1, n), 1.0), ffdem.Elastic(1e9, 1e9))
    m.fix([0])
    m.add_force([n - 1], (0.0, 0.0, -1e4))
    for method in ("direct", "amg"):
        r, caught = solve_quiet(m, method, 1e-14)
        assert len(caught) == 1 and not r.info["tol_met"]
        assert np.allclose(r.displacement[:, 2], -1e4 * np.arange(n) / 1e9, rtol=1e-9, atol=0)


def test_petsc_follows_the_rule() -> None:
    """PETSc (replicated): the chain below its floor warns; the floor-above-one model is
    refused (a SolverError either way, never a returned answer)."""
    pytest.importorskip("petsc4py")
    n = 200
    m = ffdem.Model(ffdem.box_grid((1, 1, n), 1.0), ffdem.Elastic(1e9, 1e9))
    m.fix([0])
    m.add_force([n - 1], (0.0, 0.0, -1e4))
    r, caught = solve_quiet(m, "petsc", 1e-14)
    assert len(caught) == 1
    assert f"{r.info['residual']:.2e}" in str(caught[0].message)
    with pytest.raises(SolverError):
        ffdem.solve(shear_ratio_1e16(), method="petsc", tol=1e-8)


def test_accepted_petsc_tol_is_capped() -> None:
    from ffdem.analyses.petsc.replicated import accepted_tol

    assert accepted_tol(1e-8, 3.2) == MAX_RESIDUAL
    assert accepted_tol(1e-14, 1e-12) == 4e-12


def test_info_keys_do_not_leak_between_solves_of_one_cached_solver() -> None:
    """A cached direct solver keeps its info: tol_met and error_estimate are set anew."""
    m = column(1e21)
    r1, _ = solve_quiet(m, "direct", 1e-10)
    m.set_law(np.arange(m.system.contacts.n_contacts), ffdem.Elastic(1e9, 1e9))
    r2, caught = solve_quiet(m, "direct", 1e-10)
    assert not r1.info["tol_met"] and r2.info["tol_met"] and not caught
    assert "error_estimate" not in r2.info


def test_message_numbers_parse() -> None:
    """accuracy_message keeps the numbers machine-readable (three significant digits)."""
    msg = accuracy.accuracy_message(1.234e-5, 5.6e-5, 1e-10, "the x solve", 5.7e-6)
    assert re.search(r"residual of 1\.23e-05", msg) and "floor 5.60e-05" in msg
    assert "5.7e-06" in msg and msg.startswith("the x solve")
