"""Stiffness contrasts up to 1e16: an answer meets its stated accuracy, or is refused.

Property (issue "No silent wrong answer on ill-conditioned models"): on a small random
grid where a random subset of the contacts has k_n and k_s scaled by 10^U(0, 16), each
of the direct and AMG solves either

- raises a SolverError, or
- returns an answer that meets what it states: ``tol`` when ``info["tol_met"]`` (no
  AccuracyWarning), else the residual and floor its one AccuracyWarning names. Stated
  means: the residual recomputed here from the model's own K is the reported one; the
  reactions balance the applied loads to that accuracy; and direct and AMG, where both
  answered, agree to within their stated accuracies (in equilibrium, and in the
  displacements to within their error estimates where both give one).

Never a silent miss.
"""

from __future__ import annotations

import warnings

import numpy as np
from hypothesis import HealthCheck, given, note, settings
from hypothesis import strategies as st
from test_acceptance import assert_balanced, names_what_was_reached, stated_accuracy

import ffdem
from ffdem import AccuracyWarning, SolverError
from ffdem.analyses.common import elastic_springs
from ffdem.assembly import stiffness_pattern
from ffdem.solvers.accuracy import residual_floor


def _condensed(model: ffdem.Model):
    """K on the free DOFs (no prescribed DOFs here), the loads on them, the free mask."""
    pattern = stiffness_pattern(model.system)
    K = pattern.to_csr(pattern.assemble_elastic(model.system, elastic_springs(model))).tocsr()
    free = ~np.asarray(model.constrained).ravel()
    return K[free][:, free].tocsr(), model.loads.ravel()[free], free


def _model(shape, exponent, fraction, seed) -> ffdem.Model:
    s = ffdem.box_grid(shape, 1.0)
    m = ffdem.Model(s, ffdem.Elastic(1e9, 4e8))
    rng = np.random.default_rng(seed)
    stiff = rng.random(s.contacts.n_contacts) < fraction
    if stiff.any():
        c = 10.0**exponent
        m.set_law(stiff, ffdem.Elastic(1e9 * c, 4e8 * c))
    z = s.centroids[:, 2]
    m.fix(z < 1)
    m.add_force(np.flatnonzero(z > 1), rng.normal(size=(int((z > 1).sum()), 3)) * 1e3)
    return m


@settings(
    max_examples=25,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(
    shape=st.tuples(st.integers(1, 4), st.integers(1, 4), st.integers(2, 4)),
    exponent=st.integers(0, 160).map(lambda k: k / 10),  # 10^U(0, 16), in steps of 10^0.1
    fraction=st.floats(0.05, 1.0),
    seed=st.integers(0, 2**16),
    tol=st.sampled_from([1e-6, 1e-8, 1e-10, 1e-12]),
)
def test_contrast_answer_meets_its_stated_accuracy_or_is_refused(
    shape, exponent, fraction, seed, tol
) -> None:
    """Random contrasts up to 1e16 on grids up to 4 × 4 × 4 (25 derandomised examples,
    no deadline: an example takes a direct and an AMG solve, up to ~1 s): every answer
    meets its stated accuracy, or the solve is a SolverError."""
    m = _model(shape, exponent, fraction, seed)
    K, b, free = _condensed(m)
    nb = float(np.linalg.norm(b))
    answers: dict[str, tuple[ffdem.Result, float]] = {}
    for method in ("direct", "amg"):
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                r = ffdem.solve(m, method=method, tol=tol)
        except SolverError as exc:
            note(f"{method}: SolverError {exc}")
            continue
        warned = [w for w in caught if issubclass(w.category, AccuracyWarning)]
        if r.info["tol_met"]:
            assert not warned, "tol_met with an AccuracyWarning"
            assert r.info["residual"] <= tol and r.info["residual_floor"] <= tol
        else:
            assert len(warned) == 1, "tol missed without an AccuracyWarning: a silent miss"
            names_what_was_reached(str(warned[0].message), r, tol)
        acc = stated_accuracy(r, tol)
        note(f"{method}: residual {r.info['residual']:.2e} floor {r.info['residual_floor']:.2e}"
             f" tol_met {r.info['tol_met']} estimate {r.info.get('error_estimate')}")  # fmt: skip
        # The residual is the one of the answer returned, from the model's own K.
        x = r.dofs.ravel()[free]
        rho = float(np.linalg.norm(b - K @ x)) / nb
        phi = residual_floor(K, x, b)
        assert rho <= acc + 2 * phi, (rho, acc, phi)
        assert_balanced(m, r, tol)
        answers[method] = (r, acc)
    if len(answers) == 2:
        (rd, acc_d), (ra, acc_a) = answers["direct"], answers["amg"]
        xd, xa = rd.dofs.ravel()[free], ra.dofs.ravel()[free]
        phi = max(residual_floor(K, xd, b), residual_floor(K, xa, b))
        # equilibrium: K (x_d − x_a) within the two stated residuals
        assert float(np.linalg.norm(K @ (xd - xa))) <= (acc_d + acc_a + 4 * phi) * nb
        ed, ea = rd.info.get("error_estimate"), ra.info.get("error_estimate")
        if ed is not None and ea is not None:
            scale = float(np.abs(xd).max())
            assert float(np.abs(xd - xa).max()) <= 10 * (ed + ea) * scale
