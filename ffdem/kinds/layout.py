"""The DOF layout of a model: one block size for all its blocks, and the kernels for it.

A model whose blocks are all rigid has 6 DOFs a block; one with any other
kind has the block size ``nd`` of its largest kind, and a block of a smaller
kind gets the DOFs it lacks constrained to zero (a rigid block in a model of
constant-strain blocks has its six strains held at 0). Every driver works on
``(N, nd)`` arrays through this object, so it never asks which kinds it has
(docs/architecture.md, "Block kinds").

The kernels behind it, by what the model holds:

- ``"rigid"`` (block size 6): the rigid kernels of :mod:`ffdem.assembly`
  (model-local lever arms, the numba contact loops); every rigid-only model
  runs exactly as before the layout existed.
- ``"constant_strain"`` (block size 12, rigid and constant-strain blocks, or
  an in-situ stress): :mod:`ffdem.assembly.deformable`.
- ``"generic"``: any other mix of registered kinds, from each kind's point map
  ``B(r)`` (:func:`contact_B`), the contact stiffness ``Σ_p w Bᵀ D B`` and
  the kinds' own stiffness and load maps.

A model with an in-situ stress takes block size 12 even when all its blocks
are rigid: its initial internal force includes the strain-conjugate part, and
that path is the one the in-situ checks were validated on.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..assembly import (
    contact_stiffness,
    elastic_tractions,
    gather_point_forces,
    relative_displacement,
)
from ..assembly import deformable as dfm
from ..assembly.joints import JointResponse, joint_response
from ..assembly.nullspace import near_nullspace as rigid_near_nullspace
from ..assembly.nullspace import rigid_modes
from ..assembly.pattern import stiffness_pattern
from ..geometry import BlockSystem
from ..geometry.faces import FloatArray, IntArray
from ..laws.constitutive import History, PointLaw, evaluate, to_global, to_local
from ..laws.pool import ArrayPool
from .base import RIGID_DOFS, BlockKind
from .constant_strain import ConstantStrain
from .rigid import Rigid

_CHUNK = 4096  # contacts per chunk of the generic contact matrices


@dataclass(frozen=True, eq=False)
class DofLayout:
    """Block size, DOF names and the DOFs each block has.

    Attributes
    ----------
    kinds : tuple of BlockKind
        The model's kinds (index ``kind_index``).
    kind_index : (N,) int
        The kind of every block.
    names : tuple of str
        Names of the ``nd`` DOF columns (the rigid six first).
    has : (N, nd) bool
        True where the block's kind has that DOF.
    path : {"rigid", "constant_strain", "generic"}
        The kernels in use (see the module notes).
    """

    kinds: tuple[Any, ...]
    kind_index: IntArray
    names: tuple[str, ...]
    has: np.ndarray
    path: str
    #: Per-system arrays computed once (the blocks' stiffness): the Newton residual asks
    #: for them at every evaluation. Keyed by name, holding (system, read-only array).
    _memo: dict[str, tuple[Any, np.ndarray]] = field(
        default_factory=dict, init=False, repr=False, compare=False
    )

    @property
    def n_dofs(self) -> int:
        """DOFs per block row, ``nd``."""
        return len(self.names)

    @property
    def rigid(self) -> bool:
        """True for the 6-DOF rigid layout."""
        return self.path == "rigid"

    @classmethod
    def build(cls, kinds: tuple[Any, ...], kind_index: IntArray, wide: bool = False) -> DofLayout:
        """The layout of blocks of ``kinds[kind_index]``; ``wide``: at least 12 DOFs."""
        # One kind listed (every model starts with Rigid only): no pass over the blocks.
        used = list(kinds) if len(kinds) == 1 else [kinds[i] for i in np.unique(kind_index)]
        names: list[str] = list(RIGID_DOFS)
        for k in used:
            names += [d for d in k.dof_names if d not in names]
        if wide:  # an in-situ stress: strain-conjugate DOFs for every block
            names += [d for d in ConstantStrain.dof_names if d not in names]
        types = {type(k) for k in used}
        if len(names) == 6:
            path = "rigid"
        elif types <= {Rigid, ConstantStrain} and tuple(names) == ConstantStrain.dof_names:
            path = "constant_strain"
        else:
            path = "generic"
        if len(kinds) == 1 and len(names) == kinds[0].n_dofs:  # every block has every DOF
            has = np.ones((len(kind_index), len(names)), dtype=bool)
            return cls(tuple(kinds), np.asarray(kind_index), tuple(names), has, path)
        has = np.zeros((len(kind_index), len(names)), dtype=bool)
        for i, k in enumerate(kinds):
            sel = np.asarray(kind_index) == i
            if sel.any():  # a kind the model lists but no block has adds no columns
                cols = np.array([names.index(d) for d in k.dof_names], dtype=np.int64)
                has[np.ix_(sel, cols)] = True
        return cls(tuple(kinds), np.asarray(kind_index), tuple(names), has, path)

    # -- per-block data --------------------------------------------------------------
    def _blocks_of(self) -> list[tuple[BlockKind, IntArray, IntArray]]:
        """(kind, its blocks, its columns) for every kind in use."""
        out = []
        for i, k in enumerate(self.kinds):
            idx = np.flatnonzero(self.kind_index == i)
            if len(idx):
                cols = np.array([self.names.index(d) for d in k.dof_names], dtype=np.int64)
                out.append((k, idx, cols))
        return out

    def _kept(self, name: str, system: BlockSystem, make: Any) -> np.ndarray:
        """``make()`` for ``system``, computed once per layout and system (read-only)."""
        hit = self._memo.get(name)
        if hit is not None and hit[0] is system:
            return hit[1]
        arr = make()
        arr.setflags(write=False)
        self._memo[name] = (system, arr)
        return arr

    def block_stiffness(self, system: BlockSystem) -> FloatArray:
        """Internal stiffness of every block (N, nd, nd) (zero for rigid blocks; read-only)."""
        return self._kept("K_b", system, lambda: self._block_stiffness(system))

    def _block_stiffness(self, system: BlockSystem) -> FloatArray:
        nd = self.n_dofs
        out = np.zeros((system.n_blocks, nd, nd))
        if self.rigid:
            return out
        for k, idx, cols in self._blocks_of():
            out[np.ix_(idx, cols, cols)] = k.stiffness(system.volumes[idx])
        return out

    def strain_C(self, system: BlockSystem) -> FloatArray:
        """Elasticity (N, 6, 6), Pa, of the constant-strain blocks (0 for the others; read-only)."""
        return self._kept("C", system, lambda: self._strain_C(system))

    def _strain_C(self, system: BlockSystem) -> FloatArray:
        C = np.zeros((system.n_blocks, 6, 6))
        for k, idx, _ in self._blocks_of():
            if isinstance(k, ConstantStrain):
                C[idx] = k.C
        return C

    def load_vector(self, forces: FloatArray, dyads: FloatArray) -> FloatArray:
        """Generalised loads (N, nd) from forces and moments (N, 6) and dyads (N, 3, 3)."""
        if self.rigid:
            return np.asarray(forces, dtype=float)
        if self.path == "constant_strain":
            return np.hstack([forces, dfm.strain_loads(dyads)])
        out = np.zeros((len(forces), self.n_dofs))
        for k, idx, cols in self._blocks_of():
            out[np.ix_(idx, cols)] = k.load_vector(forces[idx], dyads[idx])
        return out

    def embed(self, values6: FloatArray) -> FloatArray:
        """(N, 6) rigid-DOF values as (N, nd), zero on the further DOFs."""
        if self.rigid:
            return values6
        out = np.zeros((len(values6), self.n_dofs))
        out[:, :6] = values6
        return out

    # -- kinematics ------------------------------------------------------------------
    def relative_displacement(self, system: BlockSystem, q: FloatArray) -> FloatArray:
        """δ at every contact point (Q, 3), m, for block DOFs q (N, nd)."""
        if self.rigid:
            return relative_displacement(system, q)
        if self.path == "constant_strain":
            return dfm.relative_displacement(system, q)
        Ba, Bb = contact_B(self, system)
        pair = system.contacts.pairs[system.contacts.qp_face]
        return np.einsum("qij,qj->qi", Bb, q[pair[:, 1]]) - np.einsum(
            "qij,qj->qi", Ba, q[pair[:, 0]]
        )

    def gather_point_forces(self, system: BlockSystem, tau: FloatArray) -> FloatArray:
        """``Σ_p w_p Bᵀ τ`` per block, (N, nd), for point tractions τ (Q, 3)."""
        if self.rigid:
            return gather_point_forces(system, tau)
        if self.path == "constant_strain":
            return dfm.gather_point_forces(system, tau)
        c = system.contacts
        n = system.n_blocks
        Ba, Bb = contact_B(self, system)
        pair = c.pairs[c.qp_face]
        f = c.qp_weights[:, None] * tau
        ga = np.einsum("qij,qi->qj", Ba, f)
        gb = np.einsum("qij,qi->qj", Bb, f)
        out = np.empty((n, self.n_dofs))
        for d in range(self.n_dofs):
            out[:, d] = np.bincount(pair[:, 1], gb[:, d], n) - np.bincount(pair[:, 0], ga[:, d], n)
        return out

    def elastic_tractions(self, system: BlockSystem, q: FloatArray, D: FloatArray) -> FloatArray:
        """τ = D δ at every contact point (Q, 3), Pa, for springs D (M, 3, 3) and DOFs q (N, nd)."""
        if self.rigid:
            return elastic_tractions(system, q, D)
        if self.path == "constant_strain":
            return dfm.elastic_tractions(system, q, D)
        delta = self.relative_displacement(system, q)
        return np.einsum("qij,qj->qi", D[system.contacts.qp_face], delta)

    def joint_response(
        self,
        system: BlockSystem,
        law: PointLaw,
        q: FloatArray,
        history: History,
        R: FloatArray,
        pool: ArrayPool | None = None,
    ) -> JointResponse:
        """The joints' response to block DOFs q (N, nd) from a committed ``history``.

        The rigid layout is :func:`ffdem.assembly.joints.joint_response` (its
        point-sized arrays from ``pool``, :mod:`ffdem.laws.pool`); other layouts
        take δ from their kinematics and add the blocks' own force.
        """
        if self.rigid:
            return joint_response(system, law, q, history, R, pool)
        delta = to_local(system, self.relative_displacement(system, q), R)
        local = evaluate(law, delta, history)
        return JointResponse(
            to_global(system, local.traction, R), local, self.block_force(system, q)
        )

    def internal_force(self, system: BlockSystem, resp: JointResponse) -> FloatArray:
        """``F_int`` (N, nd): the gathered point tractions plus the blocks' own force."""
        if self.rigid:
            return gather_point_forces(system, resp.tau)
        f = self.gather_point_forces(system, resp.tau)
        return f if resp.block_force is None else f + resp.block_force

    def split(self, dofs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(rigid DOFs (N, 6), further DOFs (N, nd − 6)) of block DOFs (N, nd), as views."""
        return dofs[:, :6], dofs[:, 6:]

    # -- stiffness -------------------------------------------------------------------
    def assemble(
        self, system: BlockSystem, D: FloatArray, per_point: bool = False
    ) -> sp.bsr_matrix:
        """K (nd N × nd N, BSR with nd × nd blocks) for springs D and the blocks' own stiffness.

        ``D`` is (M, 3, 3) per contact, or with ``per_point`` (Q, 3, 3) per
        contact point (a Newton tangent; need not be symmetric). Not for the
        rigid layout, whose drivers use :class:`~ffdem.assembly.pattern.StiffnessPattern`.
        """
        if self.path == "constant_strain":
            return dfm.assemble(system, D, self.strain_C(system), per_point=per_point)
        nd = self.n_dofs
        pat = stiffness_pattern(system)
        c = system.contacts
        data = np.zeros((pat.nnzb, nd, nd))
        Ba, Bb = contact_B(self, system)
        B = np.concatenate([-Ba, Bb], axis=2)  # (Q, 3, 2 nd)
        Dp = D if per_point else D[c.qp_face]
        wDB = c.qp_weights[:, None, None] * (Dp @ B)
        Kp = np.swapaxes(B, 1, 2) @ wDB
        Kc = np.add.reduceat(Kp, c.qp_offsets[:-1], axis=0) if c.n_contacts else Kp[:0]
        for s, (i, j) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))):
            np.add.at(data, pat.slots[:, s], Kc[:, nd * i : nd * i + nd, nd * j : nd * j + nd])
        rows = np.repeat(np.arange(system.n_blocks), np.diff(pat.indptr))
        diag = np.flatnonzero(rows == pat.indices)
        data[diag] += self.block_stiffness(system)
        n = nd * system.n_blocks
        K = sp.bsr_matrix((n, n), blocksize=(nd, nd))
        K.data, K.indices, K.indptr = data, pat.indices, pat.indptr
        return K

    def contact_matrices(
        self, system: BlockSystem, D: FloatArray, contacts: IntArray
    ) -> FloatArray:
        """Contact stiffness ``Σ_p w Bᵀ D B`` of ``contacts`` (ascending), (k, 2 nd, 2 nd).

        Rows and columns: the nd DOFs of ``pairs[:, 0]``, then those of
        ``pairs[:, 1]``; ``D`` (M, 3, 3) the springs of all contacts.
        """
        if self.path == "constant_strain":
            return dfm.contact_matrices(system, D, contacts)
        if self.rigid:
            return contact_stiffness(system, D)[contacts]
        c = system.contacts
        Ba, Bb = contact_B(self, system)
        B = np.concatenate([-Ba, Bb], axis=2)
        Kp = np.swapaxes(B, 1, 2) @ (c.qp_weights[:, None, None] * (D[c.qp_face] @ B))
        return np.add.reduceat(Kp, c.qp_offsets[:-1], axis=0)[contacts]

    def block_force(self, system: BlockSystem, q: FloatArray) -> FloatArray:
        """The blocks' own internal force ``K_b q`` (N, nd) (zero for rigid blocks)."""
        if self.rigid:
            return np.zeros_like(q)
        if self.path == "constant_strain":
            out = np.zeros_like(q)
            Cv = self._kept(
                "VC", system, lambda: system.volumes[:, None, None] * self.strain_C(system)
            )
            out[:, 6:] = np.einsum("nij,nj->ni", Cv, q[:, 6:])
            return out
        return np.einsum("nij,nj->ni", self.block_stiffness(system), q)

    def near_nullspace(self, system: BlockSystem, blocks: IntArray, keep: np.ndarray) -> FloatArray:
        """Rigid-body modes (nd k, 6) of ``blocks``, zero on the further DOFs and where not kept."""
        if self.rigid:
            return rigid_near_nullspace(system, blocks, keep)
        nd = self.n_dofs
        modes = np.zeros((len(blocks), nd, 6))
        if len(blocks):
            modes[:, :6, :] = rigid_modes(system, blocks).reshape(-1, 6, 6)
        B = modes.reshape(-1, 6)
        B[~np.asarray(keep).ravel()] = 0.0
        return B


def contact_B(layout: DofLayout, system: BlockSystem) -> tuple[FloatArray, FloatArray]:
    """Point maps of both sides at every contact point, (Q, 3, nd) each.

    Side a is ``pairs[:, 0]``, side b ``pairs[:, 1]``; each block's kind gives
    its columns, the DOFs it lacks stay zero.
    """
    c = system.contacts
    pair = c.pairs[c.qp_face]
    loc = system.local  # model-local lever arms, as the rigid kernels
    out = []
    for side in (0, 1):
        blk = pair[:, side]
        r = loc.contact_qp - loc.centroids[blk]
        B = np.zeros((len(blk), 3, layout.n_dofs))
        kind_of = layout.kind_index[blk]
        for i, k in enumerate(layout.kinds):
            sel = np.flatnonzero(kind_of == i)
            if len(sel):
                cols = np.array([layout.names.index(d) for d in k.dof_names])
                rows3 = np.arange(3)[None, :, None]
                B[sel[:, None, None], rows3, cols[None, None, :]] = k.point_map(r[sel])
        out.append(B)
    return out[0], out[1]


__all__ = ["DofLayout", "contact_B"]
