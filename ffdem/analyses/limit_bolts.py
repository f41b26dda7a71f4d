"""Bolts in the lower-bound program of :mod:`.limit`: their forces as further unknowns.

A bolt spring (:class:`~ffdem.assembly.bolts.BoltSprings`) is a force between
its two blocks that the program may choose within the spring's capacities:

- a grouted spring: a force at its crossing point with the components
  ``(n, s, t)`` in the frame ``(e, t₁, t₂)`` of the bolt axis (e oriented from
  block a's side to b's, as a contact normal), acting on b (−that on a), with
  the axial force ``N = −n`` (tension positive) in ``[−C_y, T_y]`` and the
  shear ``‖(s, t)‖ ≤ S_y``. It is a contact vertex of friction 0 and
  "cohesion force" S_y: the disc is imposed as the friction cones are (the
  exact cone with Clarabel; with HiGHS an outer polygon cut down to the disc
  within ``cone_tol``, or the inner polygon, whose forces lie inside the
  disc, where the cuts stall: a lower bound either way);
- an end-anchored spring: one axial force ``n e`` on b at its end and ``−n e``
  on a at its start, ``N = −n`` in ``[−C_y, T_y]``.

The unknowns are ``[contact vertices (3V) | grouted springs (3G) | end-anchored
springs (E) | λ]``; the grouted springs extend the vertex strength arrays, so
the cone code of :mod:`.limit_solvers` treats them as vertices.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..assembly.bolts import BoltSprings, bolt_springs
from ..geometry.faces import FloatArray, IntArray
from ..model import Model
from .limit_solvers import _Strength


@dataclass(frozen=True, eq=False)
class BoltColumns:
    """The bolt unknowns of the program.

    Attributes
    ----------
    springs : BoltSprings
    grouted, anchored : (G,), (E,) int
        The springs of each kind, in the order of their unknowns.
    A : (6N, 3G + E) sparse
        Their resultants on the blocks (rows as :func:`.limit._equilibrium`'s).
    lower, upper : (3G + E,) float, N
        Bounds: ``n ≥ −T_y``, ``n ≤ C_y`` on the axial unknowns, none on the shear.
    """

    springs: BoltSprings
    grouted: IntArray
    anchored: IntArray
    A: sp.csr_matrix
    lower: FloatArray
    upper: FloatArray

    @property
    def n_vars(self) -> int:
        return 3 * len(self.grouted) + len(self.anchored)


def _frame(e: FloatArray) -> FloatArray:
    """(k, 3, 3) rows ``e, t₁, t₂``: a right-handed frame about each unit axis e (k, 3)."""
    helper = np.where(np.abs(e[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    t1 = np.cross(e, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    return np.stack([e, t1, np.cross(e, t1)], axis=1)


def bolt_columns(model: Model) -> BoltColumns | None:
    """The bolt unknowns of ``model`` (None without bolts)."""
    if not model.bolts:
        return None
    s = model.system
    springs = bolt_springs(s, model.bolts)
    grouted = np.flatnonzero(springs.contact >= 0)
    anchored = np.flatnonzero(springs.contact < 0)
    rows: list[np.ndarray] = []
    cols: list[np.ndarray] = []
    vals: list[np.ndarray] = []

    def add(idx: IntArray, dirs: FloatArray, col: IntArray) -> None:
        """Columns ``col`` (k,) of unit forces ``dirs`` (k, 3) of springs ``idx``."""
        for blk, pt, sign in ((springs.b, springs.pb, 1.0), (springs.a, springs.pa, -1.0)):
            bk = blk[idx]
            mom = np.cross(pt[idx] - s.centroids[bk], dirs)
            for d in range(3):
                for off, v in ((d, dirs[:, d]), (3 + d, mom[:, d])):
                    rows.append(6 * bk + off)
                    cols.append(col)
                    vals.append(sign * v)

    fr = _frame(springs.axis[grouted])
    for j in range(3):
        add(grouted, fr[:, j, :], 3 * np.arange(len(grouted)) + j)
    add(anchored, springs.axis[anchored], 3 * len(grouted) + np.arange(len(anchored)))
    nv = 3 * len(grouted) + len(anchored)
    A = sp.coo_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
        shape=(6 * s.n_blocks, nv),
    ).tocsr()
    lower = np.full(nv, -np.inf)
    upper = np.full(nv, np.inf)
    law = springs.law
    ng = len(grouted)
    axial = np.concatenate([3 * np.arange(ng), 3 * ng + np.arange(len(anchored))])
    order = np.concatenate([grouted, anchored])
    lower[axial] = -law.tension[order]
    upper[axial] = law.compression[order]
    return BoltColumns(springs, grouted, anchored, A, lower, upper)


def extended_strength(st: _Strength, cols: BoltColumns, scale: float) -> _Strength:
    """The vertex strengths ``st`` (scaled by 1/``scale``) with the grouted springs appended.

    A grouted spring is a vertex of friction 0, "cohesion force" S_y and tensile
    bound T_y: its shear disc is a cone of the same code.
    """
    g = cols.grouted
    law = cols.springs.law
    z = np.zeros(len(g))
    return _Strength(
        mu=np.concatenate([st.mu, z]),
        mu_full=np.concatenate([st.mu_full, z]),
        coh=np.concatenate([st.coh, law.shear[g] / scale]),
        n_min=np.concatenate([st.n_min, -law.tension[g] / scale]),
        cone=np.concatenate([st.cone, np.ones(len(g), dtype=bool)]),
        mu_dil=np.concatenate([st.mu_dil, z]),
    )


def bolt_forces(cols: BoltColumns, x: FloatArray) -> dict[str, Any]:
    """``info["bolts"]`` of a limit result from the bolt unknowns x (3G + E,), N.

    Per spring (the order of ``cols.springs``): ``axial_force`` (N, tension
    positive), ``shear_force`` (|V|, N), ``at_capacity`` (the axial force
    within 1e-6 of T_y or C_y, or the shear within 1e-6 of S_y, relative),
    ``bolt``, ``contact``, ``blocks``, ``points_a``, ``points_b`` and the capacities.
    """
    sp_ = cols.springs
    S = sp_.n_springs
    ng = len(cols.grouted)
    axial = np.zeros(S)
    shear = np.zeros(S)
    xg = x[: 3 * ng].reshape(-1, 3)
    axial[cols.grouted] = -xg[:, 0]
    shear[cols.grouted] = np.hypot(xg[:, 1], xg[:, 2])
    axial[cols.anchored] = -x[3 * ng :]
    law = sp_.law
    tol = 1e-6
    at = (axial >= law.tension * (1 - tol)) | (
        (law.compression > 0) & (axial <= -law.compression * (1 - tol))
    )
    at |= (law.shear > 0) & (shear >= law.shear * (1 - tol))
    return {
        "bolt": sp_.bolt.copy(),
        "contact": sp_.contact.copy(),
        "blocks": np.stack([sp_.a, sp_.b], axis=1),
        "points_a": sp_.pa.copy(),
        "points_b": sp_.pb.copy(),
        "axis": sp_.axis.copy(),
        "axial_force": axial,
        "shear_force": shear,
        "at_capacity": at,
        "tension": law.tension.copy(),
        "compression": law.compression.copy(),
        "shear": law.shear.copy(),
    }


__all__ = ["BoltColumns", "bolt_columns", "bolt_forces", "extended_strength"]
