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
  ran away from the equilibrium of every joint.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from . import potential

#: Iterations between tests of a step's own motion for a mechanism (associative
#: problems): a step beyond a collapse otherwise runs its whole ``maxiter``
#: before the certificate is tried. On the hard set's 92-block jointed slope
#: (ψ = 0) the failed frozen-bound solves ran 30 iterations each with the force
#: ratio at 0.9–1.0 from about the fifth (docs/nonlinear.md, "Bounded effort").
UNBOUNDED_EVERY = 10
#: Force ratio below which an iterate is taken to be converging and not tested.
UNBOUNDED_FROM_RATIO = 1e-3
#: Longest cycle of force ratios that ends a step: Newton's iterates on a
#: nonsmooth residual can revisit the same sequence of contact states (measured:
#: period 3 below the 92-block slope's collapse, ψ = φ, for 25 of the step's 30
#: iterations; period 6 on the same slope with ψ = 0). A deterministic iteration
#: that has repeated its last ``p`` ratios to :data:`CYCLE_RTOL` repeats them for ever.
MAX_CYCLE = 6
#: Relative agreement of two force ratios that counts as a repeat: the period-3
#: cycle above repeated to 3e-8 (its linear solves are exact only to round-off).
#: A period of one (the same ratio again) must repeat to :data:`STILL_RTOL`, and a
#: longer one must spread its ratios over a factor :data:`CYCLE_SPREAD` or more: a
#: slowly converging step can hold a ratio to a few digits for several iterations
#: (3.5e-5 for four iterations before it converged, on that ψ = 0 slope).
CYCLE_RTOL = 1e-6
STILL_RTOL = 1e-12
CYCLE_SPREAD = 2.0
#: A non-associative step (residual merit) whose force ratio stays at least this
#: for :data:`RUNAWAY_ITERATIONS` iterations, and at least 100 times the plain
#: start's, has lost the equilibrium of every joint it started from; measured on
#: the hard set's ψ = 0 slope, such iterates stayed there (0.9–1.0) to ``maxiter``.
RUNAWAY_RATIO = 0.5
RUNAWAY_ITERATIONS = 4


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
    plain start's, for :data:`RUNAWAY_ITERATIONS` iterations.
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
    k = RUNAWAY_ITERATIONS
    if not use_pot and len(r) >= k and np.all(r[-k:] >= max(RUNAWAY_RATIO, 100.0 * r_plain)):
        return f"the iterates ran away (force ratio {r[-1]:.2e} for {k} iterations)"
    return None


__all__ = ["hopeless", "unbounded_so_far"]
