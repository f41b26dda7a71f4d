"""Dynamic relaxation: masses, the stable time step and the damped central-difference loop.

The seed paper (docs/theory.md §12.1, its eq. 1) integrates ``M q̈ + C q̇ = F_ext − F_int(q)``
explicitly until the blocks come to rest. This module holds the pieces that
do not depend on the joint law:

- :class:`BlockMass`: per-block 6 × 6 mass matrices ``diag(m, m, m) ⊕ I`` with
  the full rotational inertia tensor I (physical masses), or per-DOF diagonal
  masses chosen so that every DOF has the same critical step (density
  scaling, as in 3DEC and FLAC static runs);
- :func:`stable_step`: ``dt = safety · 2 / (ω_max √(1 + α))`` (docs/theory.md §11), with
  ω_max bounded by the block Gershgorin theorem on ``M^{-1/2} K M^{-1/2}``;
- :func:`relax`: the leapfrog loop with Cundall's local damping
  ``F_damp = −α |F| sign(v)`` applied per DOF component.

Local damping never adds energy: its power ``v · F_damp = −α Σ |F_i| |v_i|``
is non-positive whatever the mass matrix. It scales the force seen by the
integrator by at most (1 + α), which is why the stable step carries the
factor ``1/√(1 + α)``; without it a run can diverge because of the damping
(measured, docs/theory.md §12.5).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..geometry.faces import FloatArray


@dataclass(frozen=True)
class BlockMass:
    """Mass of every block for the explicit solver.

    Attributes
    ----------
    translational : (N, 3) float, kg
        Mass seen by ``ux, uy, uz`` (equal for physical masses).
    rotational : (N, 3, 3) float, kg·m²
        Rotational inertia about the centroid (diagonal under density scaling).
    scaled : bool
        True for density-scaled (fictitious) masses.
    """

    translational: FloatArray
    rotational: FloatArray
    scaled: bool = False

    @property
    def n_blocks(self) -> int:
        return int(self.translational.shape[0])

    def inverse_sqrt(self) -> FloatArray:
        """(N, 6, 6) symmetric ``M_b^{-1/2}`` of every block."""
        n = self.n_blocks
        out = np.zeros((n, 6, 6))
        out[:, [0, 1, 2], [0, 1, 2]] = 1.0 / np.sqrt(self.translational)
        w, V = np.linalg.eigh(self.rotational)
        out[:, 3:, 3:] = (V / np.sqrt(w)[:, None, :]) @ np.swapaxes(V, 1, 2)
        return out


def physical_mass(density: FloatArray, volumes: FloatArray, inertia: FloatArray) -> BlockMass:
    """Masses ``ρ V`` and inertia tensors ``ρ I₁`` from unit-density properties.

    Parameters
    ----------
    density : (N,) float, kg/m³
    volumes : (N,) float, m³
    inertia : (N, 3, 3) float, m⁵
        Unit-density inertia tensors about the centroids
        (:func:`ffdem.geometry.inertia.mass_properties`).
    """
    m = density * volumes
    return BlockMass(
        translational=np.repeat(m[:, None], 3, axis=1),
        rotational=density[:, None, None] * inertia,
    )


def gershgorin_omega_max(
    K: sp.bsr_matrix, mass: BlockMass, blocks: np.ndarray | None = None
) -> float:
    """Upper bound of the highest natural frequency ω_max (rad/s) of ``K x = ω² M x``.

    Block Gershgorin (Feingold & Varga 1962) on ``A = M^{-1/2} K M^{-1/2}``
    with 6 × 6 blocks: every eigenvalue satisfies, for some block row b,
    ``ω² ≤ λ_max(A_bb) + Σ_{c≠b} ‖A_bc‖₂``. The bound holds for any
    constrained subsystem too (its Rayleigh quotients are a subset).

    Parameters
    ----------
    K : scipy.sparse.bsr_matrix, (6N, 6N), blocksize (6, 6)
        Stiffness in the system's block pattern (symmetric).
    mass : BlockMass
    blocks : (N,) bool, optional
        Block rows whose bound counts (default all): a rank of a distributed
        model counts its owned blocks, whose rows are complete, and takes the
        largest bound over the ranks.
    """
    n = mass.n_blocks
    S = mass.inverse_sqrt()
    indptr, indices = K.indptr, K.indices
    rows = np.repeat(np.arange(n), np.diff(indptr))
    A = S[rows] @ K.data @ S[indices]
    diag = rows == indices
    bound = np.zeros(n)
    if np.any(diag):
        lam = np.linalg.eigvalsh(0.5 * (A[diag] + np.swapaxes(A[diag], 1, 2)))[:, -1]
        np.add.at(bound, rows[diag], lam)
    off = ~diag
    if np.any(off):
        norms = np.linalg.norm(A[off], ord=2, axis=(1, 2))
        bound += np.bincount(rows[off], norms, n)
    if blocks is not None:
        bound = bound[blocks]
    return float(np.sqrt(max(bound.max(initial=0.0), 0.0)))


def density_scaled_mass(K: sp.bsr_matrix, damping: float, safety: float) -> BlockMass:
    """Per-DOF masses that make the unit time step stable for every DOF.

    With a diagonal mass m_i, Gershgorin rows of ``M⁻¹ K`` bound
    ``ω² ≤ max_i Σ_j |K_ij| / m_i``. Choosing
    ``m_i = (1 + α) Σ_j |K_ij| / (4 s²)`` gives ``ω_max √(1 + α) ≤ 2 s``, so
    ``dt = 1`` is ``1/s`` times inside the stability limit for every DOF: all
    blocks reach equilibrium at the same pace, as with 3DEC's density scaling.
    The static answer does not depend on the masses.

    Parameters
    ----------
    K : scipy.sparse.bsr_matrix, (6N, 6N)
    damping : float
        Local damping α.
    safety : float
        Fraction s of the stable step used.
    """
    n = K.shape[0] // 6
    R = np.asarray(abs(K).sum(axis=1)).ravel().reshape(n, 6)
    # A DOF without stiffness belongs to a constrained or isolated block, which
    # the supports check has already dealt with; any positive mass will do.
    R = np.where(R > 0, R, 1.0)
    m = (1.0 + damping) * R / (4.0 * safety**2)
    rot = np.zeros((n, 3, 3))
    rot[:, [0, 1, 2], [0, 1, 2]] = m[:, 3:]
    return BlockMass(translational=m[:, :3].copy(), rotational=rot, scaled=True)


def stable_step(omega_max: float, damping: float, safety: float) -> float:
    """``safety · 2 / (ω_max √(1 + α))`` in s (docs/theory.md §11)."""
    return safety * 2.0 / (omega_max * np.sqrt(1.0 + damping))


@dataclass
class RelaxState:
    """State of a relaxation run (mutated in place by :func:`relax`).

    Attributes
    ----------
    dofs : (N, 6) float
        Block DOFs at step ``step``.
    velocity : (N, 6) float
        DOF rates at step ``step − 1/2``.
    step : int
        Steps taken so far.
    """

    dofs: FloatArray
    velocity: FloatArray
    step: int = 0


class Diverged(Exception):
    """The state became non-finite."""


def inverse_mass(mass: BlockMass, constrained: np.ndarray) -> tuple[FloatArray, FloatArray]:
    """Inverse masses restricted to the free DOFs.

    Returns ``(inv_t (N, 3), inv_r (N, 3, 3))``. A constrained rotation is
    decoupled from the free ones before inverting, so that the free block of
    the inverse is ``(I_ff)^{-1}`` (a prescribed rotation exerts no inertial
    force on the free ones in the quasi-static limit); constrained entries are 0.
    """
    inv_t = np.where(constrained[:, :3], 0.0, 1.0 / mass.translational)
    cr = constrained[:, 3:]
    keep = ~cr[:, :, None] & ~cr[:, None, :]
    rot = np.where(keep, mass.rotational, 0.0)
    rot[:, [0, 1, 2], [0, 1, 2]] = np.where(cr, 1.0, rot[:, [0, 1, 2], [0, 1, 2]])
    inv_r = np.linalg.inv(rot)
    inv_r[np.broadcast_to(~keep, inv_r.shape)] = 0.0
    return inv_t, inv_r


def relax(
    state: RelaxState,
    unbalanced: Callable[[FloatArray, int], FloatArray],
    inv_t: FloatArray,
    inv_r: FloatArray,
    constrained: np.ndarray,
    dt: float,
    damping: float,
    n_steps: int,
    set_constrained: Callable[[FloatArray, int], None] | None = None,
) -> FloatArray:
    """Advance ``n_steps`` damped central-difference steps; return the last force.

    One step from ``q_k`` and ``v_{k−1/2}``:

        F      = F_ext(λ_k) − F_int(q_k)           (zero on constrained DOFs)
        F_d    = F − α |F| sign(v_{k−1/2})
        v_{k+1/2} = v_{k−1/2} + dt M⁻¹ F_d
        q_{k+1}   = q_k + dt v_{k+1/2}

    Parameters
    ----------
    state : RelaxState
        Updated in place.
    unbalanced : callable ``(dofs (N, 6), step) -> (N, 6)``
        ``F_ext − F_int`` at the given state, N and N·m.
    inv_t, inv_r : from :func:`inverse_mass`
    constrained : (N, 6) bool
    dt : float, s
    damping : float
        α, local damping coefficient in [0, 1).
    n_steps : int
    set_constrained : callable ``(dofs, step)``, optional
        Writes the constrained DOF values of a step into ``dofs`` (prescribed
        displacements that follow λ).

    Returns
    -------
    (N, 6) float
        The unbalanced force of the last step taken, at the state before its update.

    Raises
    ------
    Diverged
        When the state becomes non-finite.
    """
    q, v = state.dofs, state.velocity
    diagonal_rot = not np.any(inv_r[:, [0, 0, 1, 1, 2, 2], [1, 2, 0, 2, 0, 1]])
    inv_r_diag = np.ascontiguousarray(inv_r[:, [0, 1, 2], [0, 1, 2]])
    F = np.zeros_like(q)
    # A diverging run overflows on its way to inf/nan; that is reported below, not warned.
    with np.errstate(over="ignore", invalid="ignore"):
        for _ in range(n_steps):
            if set_constrained is not None:
                set_constrained(q, state.step)
            F = unbalanced(q, state.step)
            F[constrained] = 0.0
            Fd = F - damping * np.abs(F) * np.sign(v)
            v[:, :3] += dt * inv_t * Fd[:, :3]
            if diagonal_rot:
                v[:, 3:] += dt * inv_r_diag * Fd[:, 3:]
            else:
                v[:, 3:] += dt * np.einsum("nij,nj->ni", inv_r, Fd[:, 3:])
            q += dt * v
            state.step += 1
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(F))):
        raise Diverged
    return F
