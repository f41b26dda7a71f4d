"""The limit analysis as an upper bound on the collapse load of a Newton solve.

Any equilibrium that Newton can reach is a set of contact tractions that
balance the loads and satisfy every joint's strength, so its resultants are a
feasible point of the lower-bound program of :func:`ffdem.limit_analysis`.
The LP's maximum λ_A is therefore an upper bound on the load factor of every
equilibrium state, whatever the dilation (ψ ≤ φ or not), the joint
stiffnesses, the block kind (a deformable block's own equilibrium contains the
six rigid equations) or the path: above λ_A no equilibrium exists, which
certifies a collapse at or below it. For associative joints (ψ = φ) on rigid
blocks λ_A is the collapse load itself.

The incremental driver (:mod:`.newton`) asks for it once: before the first
step for small models (:data:`START_MAX_BLOCKS`), else when its first load
step fails (a collapse search begins). Steps are then never tried beyond λ_A,
each at most halves the gap to it, and the search ends once the last
converged λ is within ``min_step`` of it, instead of bisecting on failed
steps above the collapse (measured on the 43-block running-bond wall with
ψ = 0: 130 s of failed steps, docs/nonlinear.md, "How a collapse search
ends").
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..model import Model
from .limit import limit_analysis
from .limit_solvers import LimitInfeasibleError

log = logging.getLogger("ffdem.analyses.newton")  # reported with the Newton solve

#: Largest model (blocks) for which ``collapse_bound="auto"`` solves the LP: about
#: a second of LP on the machines of docs/performance.md, small beside a collapse
#: search there; past it the search runs on the Newton certificate alone.
AUTO_MAX_BLOCKS = 5000
#: Largest model (blocks) for which ``"auto"`` solves the LP before the first step
#: (0.07 s for the 43-block wall): the steps then approach λ_A from the start, and
#: the step that would have overshot the collapse is never tried. Larger models
#: solve it at their first failed step only.
START_MAX_BLOCKS = 1000
#: The LP's λ_A is taken as ``λ_A (1 + SLACK)``: the cone is met to a relative 1e-9,
#: so a converged Newton state may sit a rounding above the LP's optimum.
SLACK = 1e-7


@dataclass(frozen=True)
class Bound:
    """The LP's answer for one staged solve, in the solve's own load factor.

    Attributes
    ----------
    load_factor : float
        λ_A on the scale of the solve (``F0 + λ (F − F0)``); ``inf`` when the
        LP finds the live loads unbounded.
    mechanism : (N, 6) float
        The LP's collapse mechanism (block velocities), zero when unbounded.
    time : float, s
        What the LP took.
    """

    load_factor: float
    mechanism: np.ndarray
    time: float

    def moving_blocks(self, rel: float = 1e-6) -> np.ndarray:
        """Blocks whose centroid speed in the mechanism exceeds ``rel`` of the largest."""
        v = np.linalg.norm(np.asarray(self.mechanism)[:, :3], axis=1)
        if not v.size or not np.isfinite(v).all() or v.max(initial=0.0) <= 0.0:
            return np.zeros(0, dtype=np.int64)
        return np.flatnonzero(v > rel * v.max())


def applicable(model: Model, F: np.ndarray, F0: np.ndarray, moved: bool,
               mode: str) -> str | None:  # fmt: skip
    """Why the bound does not apply to this solve (None: it does).

    ``moved``: prescribed DOFs move over the solve (kinematic loading: λ
    scales displacements, which the LP has no notion of). That, an in-situ
    stress (its tractions are not in the LP) and a live load without a
    rigid-body part have no LP bound.
    """
    if mode == "none":
        return "collapse_bound='none'"
    if mode == "auto" and model.system.n_blocks > AUTO_MAX_BLOCKS:
        return f"more than {AUTO_MAX_BLOCKS} blocks (collapse_bound='limit' forces it)"
    if moved:
        return "prescribed displacements are part of the load"
    if model.initial_stress is not None:
        return "an in-situ stress"
    if not np.any(F != F0):
        return "no live load"
    return None


def upper_bound(model: Model, constrained: np.ndarray, live: np.ndarray,
                dead: np.ndarray) -> Bound | None:  # fmt: skip
    """λ_A of ``dead + λ live`` with ``model``'s laws and the supports ``constrained``.

    Parameters
    ----------
    model : Model
        Its system and laws (the strengths); its own loads are not used.
    constrained : (N, 6) bool
        Supported rigid DOFs of the solve (fixed or prescribed at zero).
    live, dead : (N, 6) float, N and N·m
        The rigid part of ``F − F0`` and of ``F0``.

    Returns
    -------
    Bound or None
        None where the LP gives no answer (logged at DEBUG).
    """
    t = time.perf_counter()
    lv = _twin(model, constrained, live)
    dd = _twin(model, constrained, dead)
    try:
        res = limit_analysis(lv, dd)
    except LimitInfeasibleError:
        # The dead loads alone exceed the strength: the solve's own λ = 0 state
        # contradicts that to within the LP's tolerance; no usable bound.
        log.debug("collapse bound: the LP finds the dead loads infeasible; not used")
        return None
    except (InputError, RuntimeError, ValueError) as exc:  # a law or scene the LP refuses
        log.debug("collapse bound: no LP (%s)", exc)
        return None
    lam = float(res.load_factor) * (1.0 + SLACK) if not res.unbounded else np.inf
    return Bound(lam, np.asarray(res.mechanism), time.perf_counter() - t)


def _twin(model: Model, constrained: np.ndarray, loads: np.ndarray) -> Model:
    """The model's blocks, laws and bolts with ``loads`` (N, 6) and supports ``constrained``.

    The bolts must come along: their capacities are strength that the LP
    counts, and a twin without them would put λ_A below the collapse of the
    bolted model and "certify" collapses that are not there.
    """
    m = Model(model.system, model.laws[0])
    m.laws = list(model.laws)
    m.law_index = model.law_index.copy()
    m.bolts = model.bolts
    m.fixed = np.array(constrained, dtype=bool)
    m.loads = np.array(loads, dtype=float)
    return m


__all__ = ["AUTO_MAX_BLOCKS", "START_MAX_BLOCKS", "Bound", "applicable", "upper_bound"]
