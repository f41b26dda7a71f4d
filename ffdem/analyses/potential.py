"""The incremental potential of a load step, its line search and the collapse certificate.

For associative joints (ψ = φ, no-tension, elastic) the return mapping of
one step is the projection of the trial traction onto the yield set in the
metric of the spring compliance, and the traction is the gradient of the
convex function (docs/theory.md, "Incremental potential")

    φ(ε) = ½ εᵀ k ε − ½ (k ε − t)ᵀ k⁻¹ (k ε − t),     ε = δ − g,

with t the returned traction and g the committed plastic displacement. The
step's potential is Π(u) = Σ_p w_p φ(ε_p(u)) − F(λ)ᵀ u, whose gradient is
minus the Newton residual. Newton's correction is a descent direction of Π,
and an Armijo line search on Π makes the iteration globally convergent while
Π is bounded below (λ below the collapse load). Above collapse Π is unbounded
below along the mechanism: :func:`unbounded_along` tests that and so
certifies a collapse.

Non-associative joints (ψ < φ) have no such potential; their merit is
½ ‖r‖², and the Newton driver takes the full step when no backtracked step
lowers it (see :func:`ffdem.analyses.corrector._line_search`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..assembly.bolts import spring_energy
from ..assembly.joints import JointResponse
from ..geometry import BlockSystem
from ..laws.constitutive import History, PointLaw, to_local

#: Armijo constant: the accepted decrease is at least this share of the predicted one.
ARMIJO = 1e-4
#: Halvings of η tried before the line search gives up on a direction.
MAX_HALVINGS = 12


class StepProblem(Protocol):
    """What the line search needs from the Newton problem (see :mod:`.newton`)."""

    system: BlockSystem
    law: PointLaw
    rows: np.ndarray
    R: np.ndarray

    def respond(self, dofs: np.ndarray, history: History) -> JointResponse: ...
    def relative(self, dofs: np.ndarray) -> np.ndarray: ...
    def block_energy(self, dofs: np.ndarray) -> float: ...
    def residual(self, lam: float, resp: JointResponse) -> tuple[np.ndarray, float]: ...
    def loads(self, lam: float) -> np.ndarray: ...
    def norm(self, x: np.ndarray) -> float: ...
    def dot(self, a: np.ndarray, b: np.ndarray) -> float: ...
    def sum(self, value: float) -> float: ...
    def max(self, x: np.ndarray) -> float: ...
    @property
    def point_weights(self) -> np.ndarray: ...


@dataclass
class Trial:
    """One evaluated state of a step: DOFs, joint response, residual and merit."""

    eta: float
    dofs: np.ndarray
    resp: JointResponse
    r: np.ndarray
    ref: float
    merit: float
    scale: float  # magnitude of the merit's terms, for the roundoff allowance


def is_associative(law: PointLaw) -> bool:
    """True when every point's flow is associative, so the potential exists."""
    shear = law.shear_limited
    return bool(np.all(np.isclose(law.tan_phi[shear], law.tan_psi[shear], rtol=1e-12)))


def softening_points(law: PointLaw, history: History) -> np.ndarray:
    """(Q,) bool: the points that can still soften, intact in ``history`` with a
    residual cohesion or tensile strength below the peak.

    A point that first fails within a step drops to its residual strengths, so
    with such points Π is not convex (docs/theory.md, "Incremental potential"):
    a potential unbounded below along a step's motion then proves that no
    equilibrium exists in which those points have failed, not that none exists.
    """
    drop = (law.shear_limited & (law.res_cohesion < law.cohesion)) | (
        law.tension_limited & (law.res_tensile < law.tensile)
    )
    return np.asarray(drop & ~np.asarray(history.failed, dtype=bool))


def potential(
    problem: StepProblem, dofs: np.ndarray, resp: JointResponse, history: History, lam: float
) -> tuple[float, float]:
    """Π(u) (J) and the magnitude of its terms (J) for DOFs ``dofs`` (6N,)."""
    law = problem.law
    sysm = problem.system
    delta = to_local(sysm, problem.relative(dofs), problem.R)
    eps = delta - history.plastic
    k = np.stack([law.kn, law.ks, law.ks], axis=1)
    t = resp.local.traction
    # φ = ½ εᵀkε − ½ (kε − t)ᵀk⁻¹(kε − t) = εᵀt − ½ tᵀk⁻¹t: the same function, without
    # the cancellation of two ½ εᵀkε-sized terms. Far along a mechanism (the collapse
    # certificate evaluates Π at 10³ model lengths) those terms are ~10¹⁷ J per point
    # where φ itself is ~10⁹: their rounding alone faked a falling Π (a certified
    # "collapse" of a stable jointed slope; docs/nonlinear.md).
    with np.errstate(divide="ignore", invalid="ignore"):
        comp = np.where(k > 0, t**2 / k, 0.0)
    phi = np.sum(eps * t, axis=1) - 0.5 * np.sum(comp, axis=1)
    w = problem.point_weights  # a distributed problem: its own points' (each point once)
    bolts = spring_energy(resp)  # the bolt springs' φ (0 without bolts)
    # + ½ qᵀ K_b q of the blocks
    energy = problem.sum(float(w @ phi)) + problem.block_energy(dofs) + bolts
    work = problem.dot(problem.loads(lam), dofs)
    scale = problem.sum(float(w @ np.abs(phi))) + abs(bolts) + abs(work)
    return energy - work, scale


def evaluate(
    problem: StepProblem,
    dofs: np.ndarray,
    history: History,
    lam: float,
    eta: float,
    use_potential: bool,
) -> Trial:
    """The residual and merit of the state ``dofs``."""
    with np.errstate(all="ignore"):  # a singular tangent's step may overflow
        resp = problem.respond(dofs, history)
        r, ref = problem.residual(lam, resp)
        if use_potential:
            merit, scale = potential(problem, dofs, resp, history, lam)
        else:
            merit = 0.5 * problem.dot(r, r)
            scale = merit
    return Trial(eta, dofs, resp, r, ref, merit, scale)


def line_search(
    problem: StepProblem,
    history: History,
    lam: float,
    start: Trial,
    du: np.ndarray,
    use_potential: bool,
) -> Trial | None:
    """Armijo backtracking along ``du`` (free rows) from ``start``.

    Returns the first trial whose merit fell by at least ``ARMIJO`` of the
    predicted decrease (a rise within roundoff of the merit's terms counts as
    no change when the residual fell), or None when no η in 1, ½, … ,
    2^-MAX_HALVINGS does: a trial whose merit rose is never accepted.
    """
    with np.errstate(all="ignore"):
        # Predicted change of the merit per unit η: ∇Π·du = −r·du, or −‖r‖² for ½‖r‖².
        slope = -problem.dot(start.r, du) if use_potential else -2.0 * start.merit
    if not np.isfinite(slope) or slope >= 0:
        return None  # not a descent direction
    eta = 1.0
    for _ in range(MAX_HALVINGS + 1):
        dofs = start.dofs.copy()
        dofs[problem.rows] += eta * du
        t = evaluate(problem, dofs, history, lam, eta, use_potential)
        if np.isfinite(t.merit):
            noise = 1e-12 * max(start.scale, t.scale)
            if t.merit <= start.merit + ARMIJO * eta * slope:
                return t
            small = problem.norm(t.r) < problem.norm(start.r)
            if small and t.merit <= start.merit + noise:
                return t
        eta /= 2
    return None


def unbounded_along(
    problem: StepProblem,
    history: History,
    lam: float,
    dofs: np.ndarray,
    d: np.ndarray,
    length: float,
    use_potential: bool,
) -> bool:
    """True when Π decreases without bound along the ray ``dofs + s d`` (free rows).

    Π is convex, so its slope along a ray grows with s; a slope that is still
    negative at s where the motion is 10³ model lengths (far beyond any
    elastic displacement, so every point is in its asymptotic state) means Π → −∞ along d:
    a mechanism on which the loads do more work than the joints can dissipate.
    The slope is measured between s₁ and 2 s₁ against the work rate of the
    loads, with a margin far above roundoff.
    """
    if not use_potential:
        return False
    size = max(problem.max(np.abs(d)), 0.0)
    if not np.isfinite(size) or size == 0.0:
        return False
    s1 = 1e3 * length / size
    vals = []
    for s in (s1, 2 * s1):
        u = dofs.copy()
        u[problem.rows] += s * d
        t = evaluate(problem, u, history, lam, s, True)
        if not np.isfinite(t.merit):
            return False
        vals.append(t.merit)
    slope = (vals[1] - vals[0]) / s1
    full = np.zeros_like(dofs)
    full[problem.rows] = d
    rate = abs(problem.dot(problem.loads(lam), full))
    return bool(rate > 0 and slope < -1e-7 * rate)


__all__ = [
    "Trial",
    "evaluate",
    "is_associative",
    "line_search",
    "potential",
    "softening_points",
    "unbounded_along",
]
