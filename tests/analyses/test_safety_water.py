"""factor_of_safety with joint water held (a dead load) against closed forms.

Why: with the water held, the limit analysis scales only the other loads, and
more weight can be what holds a block down against its uplift; λ_max ≥ 1 alone
then says nothing (a block on an incline with uplift has λ_max = ∞ once
tan φ_F ≥ tan α, whatever the uplift, which gave F = tan φ / tan α). The trial
also checks λ = 1 from below (ffdem/analyses/safety_lp.py). References: the
classical sliding factors (Hoek and Bray; the gravity dam), computed here from
the closed forms, not by ffdem.
"""

from __future__ import annotations

import pytest

import ffdem
from ffdem.validation import water as w

CASES = w.safety_cases(quick=False)


@pytest.mark.parametrize("method", ["limit", "incremental"])
@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_factor_of_safety_with_uplift_matches_the_closed_form(case, method) -> None:
    name, make, exact = case
    r = ffdem.factor_of_safety(make(), method=method)
    assert r.certified
    assert abs(r.factor / exact - 1.0) < 1e-3, (name, r.factor, exact)
    assert r.bracket[0] <= exact * (1 + 1e-3) and exact * (1 - 1e-3) <= r.bracket[1]
    assert len(r.trials) <= 30


def test_uplift_lowers_the_factor() -> None:
    """The same incline dry and with U = 0.3 W: the water costs (U tan φ)/(W sin α)."""
    wet = ffdem.factor_of_safety(w.incline(alpha=25.0, phi=35.0, uplift=0.3).dead())
    dry = ffdem.factor_of_safety(w.incline(alpha=25.0, phi=35.0, uplift=0.0).dead())
    assert wet.factor < dry.factor
