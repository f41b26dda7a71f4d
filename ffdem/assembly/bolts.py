"""Bolt springs in assembly terms: geometry → springs, point maps → forces and tangents.

A model's bolts (:class:`~ffdem.laws.bolt_law.Bolt`) become springs
(:class:`BoltSprings`): one at every joint a grouted bolt crosses, at the
crossing point, between the contact's two blocks; one between the anchor
blocks of an end-anchored bolt, at its two ends. The kinematics of a spring
are the block kinds' point maps ``B(r)`` at its points (``u(p) = B(p − x) q``),
so that any kind joins any other: the relative displacement is

    Δu = B_b(p_b − x_b) q_b − B_a(p_a − x_a) q_a,

the spring's force ``f = N e + V`` (:func:`ffdem.laws.bolt_law.evaluate`)
gives the generalised internal forces ``B_bᵀ f`` on b and ``−B_aᵀ f`` on a,
and its tangent ``C = ∂f/∂Δu`` the 2nd × 2nd pair matrix
``[−B_a, B_b]ᵀ C [−B_a, B_b]``. The functions here take the point maps as
arrays (the kinds layer builds them), so they serve every kind and driver.

:class:`BoltedPattern` is the stiffness pattern with the block pairs of
end-anchored bolts whose anchor blocks are not in contact added, so that
their tangents have a place in the matrix.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..geometry import BlockSystem
from ..geometry.crossings import BoltPath, bolt_path
from ..geometry.faces import FloatArray, IntArray
from ..laws.bolt_law import Bolt, BoltLaw, BoltResponse
from .joints import JointResponse
from .pattern import StiffnessPattern, stiffness_pattern

#: Paths of bolts per block system (a bolt is a frozen record, a path pure geometry).
_PATHS: weakref.WeakKeyDictionary[BlockSystem, dict[Bolt, BoltPath]] = weakref.WeakKeyDictionary()


def path_of(system: BlockSystem, bolt: Bolt) -> BoltPath:
    """The (cached) :func:`~ffdem.geometry.crossings.bolt_path` of ``bolt`` in ``system``."""
    paths = _PATHS.setdefault(system, {})
    hit = paths.get(bolt)
    if hit is None:
        hit = paths[bolt] = bolt_path(system, np.array(bolt.start), np.array(bolt.end))
    return hit


@dataclass(frozen=True, eq=False)
class BoltSprings:
    """The springs of a model's bolts, arrays of shape (S,) or (S, 3).

    Attributes
    ----------
    bolt : (S,) int
        The bolt (index into ``model.bolts``) of each spring.
    contact : (S,) int
        The contact a grouted spring lies on; −1 for an end-anchored bolt.
    a, b : (S,) int
        The spring's two blocks (for a grouted spring the contact's pair).
    pa, pb : (S, 3) float, m
        Its points on a and on b (the crossing point twice for a grouted
        spring; the two ends for an end-anchored one), global coordinates.
    axis : (S, 3) float
        Unit bolt axis, oriented from a's side to b's side.
    law : BoltLaw
    pretension : (S,) float, N
    """

    bolt: IntArray
    contact: IntArray
    a: IntArray
    b: IntArray
    pa: FloatArray
    pb: FloatArray
    axis: FloatArray
    law: BoltLaw
    pretension: FloatArray

    @property
    def n_springs(self) -> int:
        return len(self.bolt)


def bolt_springs(system: BlockSystem, bolts: tuple[Bolt, ...]) -> BoltSprings:
    """The springs of ``bolts`` in ``system`` (see :class:`BoltSprings`)."""
    rows: list[tuple[Any, ...]] = []
    for i, bolt in enumerate(bolts):
        path = path_of(system, bolt)
        d = path.axis
        if bolt.kind == "grouted":
            for k, c in enumerate(path.contacts):
                n = system.contacts.normals[c]
                e = d if float(n @ d) > 0 else -d
                a, b = path.pairs[k]
                rows.append((i, int(c), int(a), int(b), path.points[k], path.points[k], e))
        else:
            a, b = int(path.blocks[0]), int(path.blocks[-1])
            rows.append((i, -1, a, b, path.start, path.end, d))
    S = len(rows)

    def col(j: int, dtype: Any) -> np.ndarray:
        return np.array([r[j] for r in rows], dtype=dtype).reshape((S, -1) if j >= 4 else (S,))

    per = np.array([bolts[r[0]] for r in rows], dtype=object)

    def prop(name: str) -> FloatArray:
        return np.array([getattr(p, name) for p in per], dtype=float)

    law = BoltLaw(
        ka=prop("axial_stiffness"),
        ks=prop("shear_stiffness"),
        tension=prop("tension"),
        compression=prop("compression"),
        shear=prop("shear"),
    )
    return BoltSprings(
        bolt=col(0, np.int64),
        contact=col(1, np.int64),
        a=col(2, np.int64),
        b=col(3, np.int64),
        pa=col(4, float).reshape(S, 3),
        pb=col(5, float).reshape(S, 3),
        axis=col(6, float).reshape(S, 3),
        law=law,
        pretension=prop("pretension"),
    )


@dataclass(frozen=True)
class BoltedResponse(JointResponse):
    """A :class:`~ffdem.assembly.joints.JointResponse` with the bolts' response beside it.

    Attributes
    ----------
    bolts : BoltResponse
        Forces, tangents, states and the trial history of every spring.
    bolt_force : (N, nd) float
        The springs' generalised internal force on the blocks.
    """

    bolts: BoltResponse | None = None
    bolt_force: FloatArray | None = None


def relative(Ba: FloatArray, Bb: FloatArray, qa: FloatArray, qb: FloatArray) -> FloatArray:
    """Δu (S, 3) from point maps (S, 3, nd) and the DOFs (S, nd) of each spring's blocks."""
    return np.einsum("sij,sj->si", Bb, qb) - np.einsum("sij,sj->si", Ba, qa)


def gather(
    Ba: FloatArray, Bb: FloatArray, a: IntArray, b: IntArray, f: FloatArray, n_blocks: int
) -> FloatArray:
    """Generalised forces (N, nd): ``Σ B_bᵀ f`` on the b blocks less ``Σ B_aᵀ f`` on the a's."""
    nd = Ba.shape[2]
    ga = np.einsum("sij,si->sj", Ba, f)
    gb = np.einsum("sij,si->sj", Bb, f)
    out = np.zeros((n_blocks, nd))
    np.add.at(out, b, gb)
    np.subtract.at(out, a, ga)
    return out


def pair_matrices(Ba: FloatArray, Bb: FloatArray, C: FloatArray) -> FloatArray:
    """``[−B_a, B_b]ᵀ C [−B_a, B_b]`` (S, 2nd, 2nd): rows and columns a's DOFs, then b's."""
    B = np.concatenate([-Ba, Bb], axis=2)
    return np.swapaxes(B, 1, 2) @ C @ B


def add_pair_blocks(data: FloatArray, slots: IntArray, K: FloatArray) -> None:
    """Add pair matrices K (S, 2nd, 2nd) into BSR data (nnzb, nd, nd) at ``slots`` (S, 4)."""
    nd = data.shape[1]
    for s, (i, j) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))):
        np.add.at(data, slots[:, s], K[:, nd * i : nd * i + nd, nd * j : nd * j + nd])


class BoltedPattern(StiffnessPattern):
    """The stiffness pattern of a system with further block pairs (end-anchored bolts).

    Its contact slots, incidence and contact count are those of the system, so
    every assembly routine of :class:`~ffdem.assembly.pattern.StiffnessPattern`
    fills it; the ``extra`` pairs get blocks of their own (``extra_slots``),
    and :meth:`lift` moves a matrix of the plain pattern into this one.

    Parameters
    ----------
    system : BlockSystem
    extra : (E, 2) int
        Block pairs not in contact.
    """

    def __init__(self, system: BlockSystem, extra: IntArray) -> None:
        base = stiffness_pattern(system)
        m = system.contacts.n_contacts
        pairs = np.concatenate([system.contacts.pairs, np.asarray(extra, dtype=np.int64)])
        standin = SimpleNamespace(
            n_blocks=system.n_blocks, contacts=SimpleNamespace(pairs=pairs, n_contacts=len(pairs))
        )
        super().__init__(standin)  # type: ignore[arg-type]
        slots = self.slots
        self.slots = np.ascontiguousarray(slots[:m])
        self.slots.setflags(write=False)
        self.extra_slots = np.ascontiguousarray(slots[m:])
        self.n_contacts = m
        self.incidence = base.incidence
        self.offdiag_unique = False  # the extra pairs share no slot, but be safe: add
        n = system.n_blocks
        rows = np.repeat(np.arange(n), np.diff(base.indptr)).astype(np.int64)
        key_base = rows * n + base.indices
        rows_me = np.repeat(np.arange(n), np.diff(self.indptr)).astype(np.int64)
        key_me = rows_me * n + self.indices
        self._lift = np.searchsorted(key_me, key_base)
        self._base = base

    def lift(self, K: sp.bsr_matrix) -> sp.bsr_matrix:
        """A matrix of the system's plain pattern as a matrix of this one (values copied)."""
        nd = K.blocksize[0]
        data = np.zeros((self.nnzb, nd, nd))
        data[self._lift] = K.data
        M = sp.bsr_matrix((nd * self.n_blocks, nd * self.n_blocks), blocksize=(nd, nd))
        M.data, M.indices, M.indptr = data, self.indices, self.indptr
        return M


def pair_slots(pattern: StiffnessPattern, springs: BoltSprings) -> IntArray:
    """Slots (S, 4) of the (aa, ab, ba, bb) blocks of every spring in ``pattern``.

    A grouted spring takes its contact's slots; an end-anchored one those of a
    contact between its blocks (either order) or, in a :class:`BoltedPattern`,
    its own extra pair.
    """
    n = pattern.n_blocks
    rows = np.repeat(np.arange(n), np.diff(pattern.indptr)).astype(np.int64)
    key = rows * n + pattern.indices

    def at(r: IntArray, c: IntArray) -> IntArray:
        k = r * n + c
        pos = np.searchsorted(key, k)
        ok = (pos < len(key)) & (key[np.minimum(pos, len(key) - 1)] == k)
        if not ok.all():
            bad = int(np.flatnonzero(~ok)[0])
            raise ValueError(f"the pattern has no block ({int(r[bad])}, {int(c[bad])})")
        return pos

    a, b = springs.a, springs.b
    return np.stack([at(a, a), at(a, b), at(b, a), at(b, b)], axis=1)


def missing_pairs(system: BlockSystem, springs: BoltSprings) -> IntArray:
    """Block pairs (E, 2) of springs whose two blocks share no contact (unique, sorted)."""
    if not springs.n_springs:
        return np.zeros((0, 2), dtype=np.int64)
    n = system.n_blocks
    p = system.contacts.pairs
    have = set((np.minimum(p[:, 0], p[:, 1]) * n + np.maximum(p[:, 0], p[:, 1])).tolist())
    lo, hi = np.minimum(springs.a, springs.b), np.maximum(springs.a, springs.b)
    keys = sorted({int(k) for k in (lo * n + hi).tolist() if int(k) not in have})
    keys = [k for k in keys if k // n != k % n]  # a block with itself: its diagonal block
    return np.array([(k // n, k % n) for k in keys], dtype=np.int64).reshape(-1, 2)


def spring_energy(resp: Any) -> float:
    """Σ φ of the bolt springs of a response (0 without bolts), J."""
    bolts = getattr(resp, "bolts", None)
    return 0.0 if bolts is None else float(np.sum(bolts.energy))


__all__ = [
    "BoltSprings",
    "BoltedPattern",
    "BoltedResponse",
    "add_pair_blocks",
    "bolt_springs",
    "gather",
    "missing_pairs",
    "pair_matrices",
    "pair_slots",
    "path_of",
    "relative",
    "spring_energy",
]
