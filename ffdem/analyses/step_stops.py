"""What ends a Newton load step before ``maxiter``: evidence that it cannot converge.

Near a collapse the failed steps of a search cost more than its converged
ones (docs/nonlinear.md, "Bounded effort in failed steps"); each rule here
ends a step only on evidence that no further iteration can converge, and says
which in the step's failure:

- :func:`unbounded_so_far` (problems with a potential): Π unbounded below
  along the step's motion so far, the same test as a failed step's
  certificate (:func:`.potential.unbounded_along`). Π is convex, so it then
  has no minimum: no equilibrium exists at that λ;
- :func:`hopeless`: the force ratios cycle, or (a residual merit) the iterates
  diverged or ran away from the equilibrium of every joint.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from . import potential

#: Iterations between tests of a step's own motion for a mechanism (associative
#: problems): a step beyond a collapse otherwise runs its whole ``maxiter``
#: before the certificate is tried. On the hard set's 92-block jointed slope
#: (ψ = 0) the failing frozen-bound solves sit at force ratios 0.9–1.0 from their
#: fourth to seventh iteration on (``python -m experiments.trace_collapse_search
#: "jointed slope, push-over, ψ = 0"``); each ran to ``maxiter`` = 30 before.
UNBOUNDED_EVERY = 10
#: Force ratio below which an iterate is taken to be converging and not tested.
UNBOUNDED_FROM_RATIO = 1e-3
#: Longest cycle of force ratios that ends a step: Newton's iterates on a
#: nonsmooth residual can revisit the same sequence of contact states (the last
#: failed step below the 92-block slope's collapse, ψ = φ, cycles with period 3
#: from its fourth iteration: ``experiments/trace_collapse_search.py``). A
#: deterministic iteration that has repeated its last ``p`` ratios to
#: :data:`CYCLE_RTOL` repeats them for ever.
MAX_CYCLE = 6
#: Relative agreement of two force ratios that counts as a repeat: the period-3
#: cycle above repeats to 8e-7 by its tenth iteration, where it ends, and kept
#: repeating ever closer to its thirtieth before this rule (its linear solves are
#: exact only to round-off; on another CPU it may take a period more). A period of
#: one (the same ratio again) must repeat to :data:`STILL_RTOL`, and a longer one
#: must spread its ratios over a factor :data:`CYCLE_SPREAD` or more: a slowly
#: converging step can hold a ratio to four digits (1.511e-2 twice at λ = 0.7 of
#: that ψ = 0 slope's push-over, converged 8 iterations later).
CYCLE_RTOL = 1e-6
STILL_RTOL = 1e-12
CYCLE_SPREAD = 2.0
#: A non-associative step (residual merit) whose force ratio stays at least this
#: for :data:`RUNAWAY_ITERATIONS` iterations, and at least 100 times the plain
#: start's, has lost the equilibrium of every joint it started from; on the hard
#: set's ψ = 0 slope such true-law iterates reach 0.98–1.0 and stay there (the
#: step to 0.7625 of the push-over, ``experiments/trace_collapse_search.py``).
RUNAWAY_RATIO = 0.5
RUNAWAY_ITERATIONS = 4
#: A non-associative step whose force ratio exceeds this multiple of its start's
#: (the predicted and the plain start's, whichever is larger) after at least
#: :data:`DIVERGED_AFTER` iterations has diverged (the residual merit's old cap).
DIVERGED = 1e3
DIVERGED_AFTER = 4


def unbounded_so_far(
    problem: Any, history: Any, lam: float, start: np.ndarray, cur: np.ndarray, it: int,
    ratio: float,
) -> str | None:  # fmt: skip
    """Why the step ends (Π unbounded along its motion from ``start`` to ``cur``), or None.

    Tested every :data:`UNBOUNDED_EVERY` iterations ``it`` while the force ratio
    ``ratio`` is above :data:`UNBOUNDED_FROM_RATIO`; ``problem`` is the step's
    (:class:`~.step._Problem`), ``history`` the committed one, ``start`` and
    ``cur`` the plain start's and the current iterate's DOFs (6N,).
    """
    if it % UNBOUNDED_EVERY or not ratio > UNBOUNDED_FROM_RATIO:
        return None
    d = np.where(problem.keep, cur[problem.rows] - start[problem.rows], 0.0)
    length = problem.system.length_scale
    if not potential.unbounded_along(problem, history, lam, start, d, length, True):
        return None
    return (
        f"the potential is unbounded below along the step's motion (tested after {it} iterations)"
    )


def hopeless(residuals: list[float], r_plain: float, use_pot: bool) -> str | None:
    """Why the step's iterates can no longer converge (a cycle, a runaway), or None.

    ``residuals``: the force ratios so far (the start's first); ``r_plain``: the
    plain start's. A cycle is the last ``p ≤`` :data:`MAX_CYCLE` ratios equal to
    the ``p`` before them (to :data:`STILL_RTOL` for ``p = 1``, else to
    :data:`CYCLE_RTOL` and spread over :data:`CYCLE_SPREAD`); a runaway
    (non-associative only: an associative step's runaway is told by its
    potential) is the ratio at :data:`RUNAWAY_RATIO` or more, and 100 times the
    plain start's, for :data:`RUNAWAY_ITERATIONS` iterations, and a divergence
    the ratio above :data:`DIVERGED` times the start's.
    """
    r = np.asarray(residuals[1:])
    for p in range(1, MAX_CYCLE + 1):
        if len(r) < 2 * p:
            break
        last, before = r[-p:], r[-2 * p : -p]
        rtol = STILL_RTOL if p == 1 else CYCLE_RTOL
        if (p == 1 or last.max() >= CYCLE_SPREAD * last.min()) and np.allclose(
            last, before, rtol=rtol, atol=0.0
        ):
            return f"the iterates cycle with period {p} (force ratio {r[-1]:.2e})"
    if use_pot:
        return None
    if len(r) >= DIVERGED_AFTER and r[-1] > DIVERGED * max(residuals[0], r_plain):
        return f"the iterates diverged (force ratio {r[-1]:.2e}, {DIVERGED:g} times the start's)"
    k = RUNAWAY_ITERATIONS
    if len(r) >= k and np.all(r[-k:] >= max(RUNAWAY_RATIO, 100.0 * r_plain)):
        return f"the iterates ran away (force ratio {r[-1]:.2e} for {k} iterations)"
    return None


__all__ = ["hopeless", "unbounded_so_far"]
