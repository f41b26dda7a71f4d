"""Rigid-body modes, mechanism detection and floating models (docs/theory.md §7 and §12.3).

Every contact face of positive area joins two blocks in all six relative
DOFs, so an elastic model can only move rigidly part by part: a connected
component of the contact graph is supported exactly when its six rigid-body
modes, restricted to its constrained DOFs, have rank 6. A model with no
constraint at all and one component is *floating*: it is solved when its loads
are self-equilibrated, by pinning one block and removing the mean rigid
motion afterwards.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..assembly.nullspace import rigid_modes
from ..errors import InputError, MechanismError
from ..geometry import BlockSystem
from ..geometry.faces import FloatArray
from ..model import Model


def _name_span(vectors: FloatArray, what: str) -> str:
    """Name the span of 3-vectors (3, k): by axis letters when it is spanned by axes."""
    u, sv, _ = np.linalg.svd(vectors, full_matrices=False)
    basis = u[:, : int(np.sum(sv > 1e-8))]
    named = ["xyz"[j] for j in range(3) if np.linalg.norm(basis[j]) > 1 - 1e-8]
    if len(named) == basis.shape[1]:
        return f"{what} " + ", ".join(named)
    dirs = "; ".join(np.array2string(v, precision=3) for v in basis.T)
    return f"{what} the axis direction(s) {dirs}"


def _describe(null: FloatArray) -> str:
    """Name the free rigid motions spanned by the null vectors (6, k) of the mode matrix."""
    rot = null[3:]
    _, sv, vt = np.linalg.svd(rot)
    r = int(np.sum(sv > 1e-8))
    parts = []
    # Pure translations: combinations of null vectors with no rotational part.
    if null.shape[1] > r:
        parts.append(_name_span((null @ vt[r:].T)[:3], "translation along"))
    if r:
        parts.append(_name_span(rot, "rotation about"))
    return " and ".join(parts)


@dataclass(frozen=True)
class SupportPlan:
    """How the constraints of a model are applied in a solve.

    Attributes
    ----------
    constrained : (N, 6) bool
        DOFs removed from the system (fixed, prescribed, and the pinned block
        of a floating model).
    floating : bool
        The model has no constraint; its rigid motion is removed afterwards.
    pinned_block : int
        Block whose DOFs are held for a floating model, else -1.
    """

    constrained: np.ndarray
    floating: bool
    pinned_block: int


def plan_supports(model: Model, equilibrium_tol: float = 1e-6) -> SupportPlan:
    """Check supports and loads; decide how rigid-body modes are removed.

    Raises
    ------
    MechanismError
        For a block or group of blocks that can move rigidly: it names them
        and the free modes.
    InputError
        For a floating model whose loads are not self-equilibrated; it names
        the net force and moment.
    """
    system = model.system
    cons = model.constrained
    n_comp, labels = system.components
    if not cons.any() and n_comp == 1 and system.n_blocks > 1:
        check_equilibrium(system, model.loads, equilibrium_tol)
        x = system.centroids
        pin = int(np.argmin(np.linalg.norm(x - x.mean(axis=0), axis=1)))
        c = cons.copy()
        c[pin] = True
        return SupportPlan(constrained=c, floating=True, pinned_block=pin)

    order = np.argsort(labels, kind="stable")
    bounds = np.searchsorted(labels[order], np.arange(n_comp + 1))
    for comp in range(n_comp):
        idx = order[bounds[comp] : bounds[comp + 1]]
        rows = cons[idx].ravel()
        if rows.all():
            continue
        B = rigid_modes(system, idx).reshape(-1, 6, 6)
        B[:, 3:, :] *= system.length_scale  # rotation rows as dimensionless as translations
        B = B.reshape(-1, 6)[rows]
        s, null = _rank_and_null(B)
        if s < 6:
            if len(idx) == 1:
                what = f"block {idx[0]} has no contacts and"
            else:
                shown = ", ".join(str(i) for i in idx[:10]) + (" ..." if len(idx) > 10 else "")
                what = f"the group of {len(idx)} connected blocks [{shown}] has"
            raise MechanismError(
                f"{what} too few supports: it is free in {_describe(null)}; "
                "fix or prescribe more DOFs",
                blocks=idx,
            )
    return SupportPlan(constrained=cons, floating=False, pinned_block=-1)


def _rank_and_null(B: FloatArray) -> tuple[int, FloatArray]:
    if B.shape[0] == 0:
        return 0, np.eye(6)
    # Only the 6 × 6 right factor is needed; full_matrices=True on a rows × 6
    # matrix would also build a rows × rows left factor.
    _, s, vt = np.linalg.svd(B, full_matrices=B.shape[0] < 6)
    tol = 1e-9 * max(1.0, float(np.sqrt(B.shape[0])))
    rank = int(np.sum(s > tol))
    return rank, vt[rank:].T


def check_equilibrium(system: BlockSystem, loads: FloatArray, tol: float) -> None:
    """Raise :class:`InputError` unless the loads (N, 6) are self-equilibrated.

    The net force and the net moment about the centroid of the blocks must be
    below ``tol`` times the total load magnitude.
    """
    x = system.centroids
    xbar = x.mean(axis=0)
    F, M = loads[:, :3], loads[:, 3:]
    net_f = F.sum(axis=0)
    net_m = (M + np.cross(x - xbar, F)).sum(axis=0)
    L = system.length_scale
    scale = np.linalg.norm(F, axis=1).sum() + np.linalg.norm(M, axis=1).sum() / L
    if scale == 0:
        return
    err = max(np.linalg.norm(net_f), np.linalg.norm(net_m) / L) / scale
    if err > tol:
        raise InputError(
            "the model has no supports (floating) but its loads are not self-equilibrated: "
            f"net force {np.array2string(net_f, precision=4)} N, net moment about "
            f"{np.array2string(xbar, precision=4)} = {np.array2string(net_m, precision=4)} N·m "
            f"(relative {err:.2e} > {tol:g}); add supports or balance the loads"
        )


def project_out_rigid(system: BlockSystem, loads: FloatArray) -> FloatArray:
    """Loads minus their rigid-mode component, so that they are exactly balanced."""
    B = rigid_modes(system)
    f = loads.ravel()
    coef = np.linalg.solve(B.T @ B, B.T @ f)
    return (f - B @ coef).reshape(loads.shape)


def remove_mean_rigid_motion(system: BlockSystem, q: FloatArray) -> FloatArray:
    """Subtract the rigid motion that makes the volume-weighted mean rotation and
    mean translation zero; q is (N, 6)."""
    w = system.volumes / system.volumes.sum()
    x = system.centroids
    xbar = w @ x
    rot = w @ q[:, 3:]
    u = q[:, :3] - np.cross(rot, x - xbar)
    u -= w @ u
    return np.hstack([u, q[:, 3:] - rot])
