"""Bounded effort in failed steps: what ends a step early, and what ends a collapse search.

Why: near a collapse the failed steps cost more than the whole converged path
(issue "robust Newton": no search may spend most of its time on failed steps).
A step ends before ``maxiter`` only on evidence that no further iteration can
converge (a potential unbounded along the step's motion, a cycle, a runaway of a
residual merit), and a non-associative search ends at the first undecided step
below a certified collapse. Each rule is checked here against what it must not
do (stop a converging step) as well as what it must.
"""

from __future__ import annotations

import numpy as np
import pytest

from ffdem.analyses import step_stops
from ffdem.analyses.corrector import _StepFailed
from ffdem.analyses.step_control import _StepControl
from ffdem.validation import hardset as hs


def test_a_cycle_of_force_ratios_ends_the_step() -> None:
    """The period-3 cycle measured below the jointed slope's collapse (ψ = φ), repeated
    to 3e-8 as an inexact solve repeats it, is a cycle; the same ratios moving on are not."""
    cycle = [3.49598225e-03, 3.06946803e-05, 2.73581359e-04]
    wobble = [1 + 3e-8, 1 - 2e-8, 1 + 1e-8]
    res = [1.1e-2, 7.4e-4] + cycle + [c * w for c, w in zip(cycle, wobble, strict=True)]
    why = step_stops.hopeless(res, 1.1e-2, use_pot=True)
    assert why is not None and "period 3" in why
    moving = [1.1e-2, 7.4e-4] + cycle + [c * 0.9 for c in cycle]
    assert step_stops.hopeless(moving, 1.1e-2, use_pot=True) is None


def test_a_slowly_converging_step_is_not_taken_for_a_cycle() -> None:
    """A ratio held to a few digits for several iterations (3.5e-5 for four, before the
    step converged, on the ψ = 0 slope) is neither a period-1 cycle (that needs the same
    ratio to 1e-12: the same iterate) nor a longer one (no spread)."""
    res = [3.7e-5, 3.6e-5, 3.52e-5, 3.51e-5, 3.505e-5, 3.504e-5, 3.5035e-5, 3.5034e-5]
    assert step_stops.hopeless(res, 3.7e-5, use_pot=False) is None
    still = res + [3.5034e-5]
    assert "period 1" in str(step_stops.hopeless(still, 3.7e-5, use_pot=True))


def test_a_runaway_or_divergence_ends_only_a_residual_merit_step() -> None:
    """Force ratios at 0.9–1.0 for four iterations, 100 times the plain start's, end a
    non-associative step (measured: such iterates stayed there to maxiter); an
    associative step is left to its potential's test; a start that is itself that far
    out of balance (a first step from zero) is not a runaway."""
    res = [2.3e-3, 2.2e-3, 0.22, 0.95, 0.99, 0.97, 0.999]
    assert "ran away" in str(step_stops.hopeless(res, 2.3e-3, use_pot=False))
    assert step_stops.hopeless(res, 2.3e-3, use_pot=True) is None
    assert step_stops.hopeless(res, 0.92, use_pot=False) is None
    # A ratio 1000 times the start's after four iterations: diverged (a residual merit
    # only), wherever it started.
    far = [1e-4, 2e-3, 3e-2, 5e-2, 0.2]
    assert "diverged" in str(step_stops.hopeless(far, 1e-4, use_pot=False))
    assert step_stops.hopeless(far, 1e-4, use_pot=True) is None
    assert step_stops.hopeless(far[:4], 1e-4, use_pot=False) is None  # three iterations


def test_an_undecided_step_ends_the_search_only_below_a_narrow_certified_collapse() -> None:
    """Below a step-certified collapse an undecided failure ends the search once the
    certified bracket is within 1 %, and the error is the certified collapse, saying
    where it ended; with no certificate (or only the LP's bound), above it, or in a
    wider bracket it does not, and the search bisects on."""
    c = _StepControl(0.05, 0.1, 1e-4)
    c.failed(0.75, 0.775, _StepFailed("no convergence"), certified=False)
    assert not c.undecided_at(0.75, 0.7625)  # nothing certified yet
    c.bound_at(0.8)
    assert not c.undecided_at(0.75, 0.7625)  # the LP's bound is no step's certificate
    c.failed(0.75, 0.76, _StepFailed("Π unbounded"), certified=True)
    assert not c.undecided_at(0.75, 0.77)  # above the certified collapse
    assert not c.undecided_at(0.74, 0.755)  # [0.74, 0.76] is 2.6 % wide
    assert c.undecided_at(0.753, 0.755)
    err = c.error(0.753, result=None)  # type: ignore[arg-type]
    assert err.collapse and err.bracket == (0.753, 0.76)
    assert "0.755" in str(err) and "without deciding" in str(err)


def test_a_probe_goes_beyond_an_undecided_stop_once_and_only_below_a_bound() -> None:
    """A search stalled on an undecided failure just above the converged λ probes once
    halfway to the LP's bound, the failure forgotten (it lies below the converged
    states once the probe converges); a failed probe ends it, and the error's bracket
    keeps the first failed λ as its upper end and names the probe. No bound, a bound
    within 0.1 %, or a step-certified collapse: no probe."""
    c = _StepControl(0.05, 0.1, 1e-4)
    c.failed(0.79834, 0.798438, _StepFailed("no convergence"), certified=False)
    assert not c.probe_beyond(0.79834)  # no bound: no idea how far to go
    c.bound_at(0.8)
    assert c.probe_beyond(0.79834)
    assert c.next(0.79834) == pytest.approx(0.00083)  # halfway to the bound
    assert not np.isfinite(c.lowest_failed)
    assert not c.probe_beyond(0.79834)  # once per search
    c.failed(0.79834, 0.79917, _StepFailed("stagnated"), certified=False)
    assert c.probe_failed(0.79917, certified=False)
    assert not c.probe_failed(0.7992, certified=False)  # only the step right after it
    err = c.error(0.79834, result=None)  # type: ignore[arg-type]
    assert not err.collapse and err.bracket == (0.79834, 0.798438)
    assert "probe beyond it, to λ = 0.79917" in str(err)
    near = _StepControl(0.05, 0.1, 1e-4)
    near.bound_at(0.8)
    near.failed(0.7995, 0.79965, _StepFailed("no convergence"), certified=False)
    assert not near.probe_beyond(0.7995)  # the LP's bound is within 0.1 %: LP_RTOL's case


@pytest.fixture(scope="module")
def slope_psi0() -> dict:
    case = next(c for c in hs.cases() if c.name == "jointed slope, push-over, ψ = 0")
    return hs.run_case(case)


def test_psi0_slope_search_is_certified_and_ends_its_failed_steps_early(slope_psi0) -> None:
    """The hard set's 92-block jointed slope with ψ = 0: the search is certified with a
    bracket overlapping the one measured by dynamic relaxation (the row passes), and
    some frozen-bound failure ends on the potential's test, not at maxiter. Where the
    search ended at an undecided step (it does on this machine; which steps certify
    depends on iterates near their thresholds, so that is not required), that step is
    the last failure and the certified bracket it ended is within 1 %."""
    row = slope_psi0
    inc = row["incremental"]
    assert row["ok"], inc["message"]
    assert inc["collapse"] is True
    fails = inc["failed_log"]
    assert any("unbounded below along the step's motion" in f["why"] for f in fails)
    if "without deciding" in inc["message"]:
        lo, hi = inc["bracket"]
        assert not fails[-1]["certified"] and fails[-1]["load_factor"] < hi
        assert hi - lo <= 0.01 * hi
