"""Bolts in the drivers: the springs of a model on its DOF layout, and their state.

:class:`Bolting` holds a model's bolt springs (:mod:`ffdem.assembly.bolts`)
with the point maps of the blocks' kinds at the springs' points, their slots
in the stiffness pattern, and the bookkeeping of their history:

- Newton (:mod:`.step`, :mod:`.newton`): :meth:`Bolting.respond` adds the
  springs' response to the joints' (a :class:`~ffdem.assembly.bolts.BoltedResponse`
  whose history is a :class:`~ffdem.laws.bolt_law.BoltedHistory`, committed
  with the joints' on a converged step), :meth:`internal_force` goes into the
  residual, :meth:`elastic_blocks` into the elastic K, and
  :meth:`tangent_blocks` into every tangent;
- dynamic relaxation (:mod:`.explicit`): the same response at every time step;
- both: :func:`start_history` (the springs' history at the start of a solve:
  carried from the earlier state's bolts, or installed there) and
  :func:`report` (``result.info["bolts"]``).

A spring is known across solves by its key ``(bolt, n, k)``: the bolt record,
which of the model's equal records it is, and its place along the bolt. An
excavation stage keeps every bolt with all its blocks (``Model.excavate``), so
the keys of the stage's springs are those of its parent's.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..assembly.bolts import (
    BoltedPattern,
    BoltedResponse,
    BoltSprings,
    add_pair_blocks,
    bolt_springs,
    gather,
    missing_pairs,
    pair_matrices,
    pair_slots,
    relative,
)
from ..assembly.joints import JointResponse
from ..assembly.pattern import StiffnessPattern, stiffness_pattern
from ..geometry import BlockSystem
from ..geometry.faces import FloatArray
from ..kinds import DofLayout
from ..laws.bolt_law import (
    AXIAL_YIELD,
    SHEAR_YIELD,
    BoltedHistory,
    BoltHistory,
    BoltResponse,
    evaluate,
    initial_history,
    with_bolts,
)
from ..laws.constitutive import History
from ..model import Model

log = logging.getLogger("ffdem.analyses.bolts")


def point_maps(
    layout: DofLayout, system: BlockSystem, blocks: np.ndarray, points: FloatArray
) -> FloatArray:
    """``B(p − x_b)`` (k, 3, nd) of blocks ``blocks`` (k,) at global points ``points`` (k, 3).

    The kinds' own point maps, on model-local lever arms (as the contact kernels).
    """
    loc = system.local
    r = (points - loc.origin) - loc.centroids[blocks]
    B = np.zeros((len(blocks), 3, layout.n_dofs))
    kind_of = layout.kind_index[blocks]
    for i, k in enumerate(layout.kinds):
        sel = np.flatnonzero(kind_of == i)
        if len(sel):
            cols = np.array([layout.names.index(d) for d in k.dof_names])
            B[sel[:, None, None], np.arange(3)[None, :, None], cols[None, None, :]] = k.point_map(
                r[sel]
            )
    return B


def spring_keys(model: Model, springs: BoltSprings) -> tuple[tuple[Any, int, int], ...]:
    """``(bolt record, which equal record, place along the bolt)`` of every spring."""
    seen: dict[Any, int] = {}
    nth = []
    for b in model.bolts:
        nth.append(seen.get(b, 0))
        seen[b] = nth[-1] + 1
    keys = []
    along = 0
    for s in range(springs.n_springs):
        i = int(springs.bolt[s])
        along = along + 1 if s and springs.bolt[s - 1] == i else 0
        keys.append((model.bolts[i], nth[i], along))
    return tuple(keys)


@dataclass(frozen=True, eq=False)
class KeyedHistory(BoltHistory):
    """A :class:`~ffdem.laws.bolt_law.BoltHistory` that knows its springs' keys."""

    keys: tuple[tuple[Any, int, int], ...] = ()


class Bolting:
    """A model's bolt springs on its DOF layout (see the module notes).

    Parameters
    ----------
    model : Model
        A model with bolts.
    layout : DofLayout
        The model's layout (the drivers' block size nd).
    """

    def __init__(self, model: Model, layout: DofLayout) -> None:
        system = model.system
        self.system = system
        self.nd = layout.n_dofs
        self.springs = sp_ = bolt_springs(system, model.bolts)
        self.keys = spring_keys(model, sp_)
        self.Ba = point_maps(layout, system, sp_.a, sp_.pa)
        self.Bb = point_maps(layout, system, sp_.b, sp_.pb)
        extra = missing_pairs(system, sp_)
        #: The stiffness pattern the drivers assemble into: the system's, or with the
        #: block pairs of end-anchored bolts whose anchor blocks are not in contact.
        self.pattern: StiffnessPattern = (
            BoltedPattern(system, extra) if len(extra) else stiffness_pattern(system)
        )
        self.slots = pair_slots(self.pattern, sp_)
        e = sp_.axis
        ee = e[:, :, None] * e[:, None, :]
        law = sp_.law
        C = law.ka[:, None, None] * ee + law.ks[:, None, None] * (np.eye(3) - ee)
        self.K_elastic = pair_matrices(self.Ba, self.Bb, C)
        self._fresh: KeyedHistory | None = None

    # -- state -------------------------------------------------------------------------
    def relative(self, q: FloatArray) -> FloatArray:
        """Δu (S, 3) of every spring for block DOFs q (N, nd)."""
        sp_ = self.springs
        return relative(self.Ba, self.Bb, q[sp_.a], q[sp_.b])

    def installed(self, q: FloatArray) -> KeyedHistory:
        """The history of springs installed at the state q (N, nd): pretension only."""
        sp_ = self.springs
        du = self.relative(q)
        da = np.einsum("sd,sd->s", du, sp_.axis)
        h = initial_history(sp_.law, sp_.pretension, da, du - da[:, None] * sp_.axis)
        return KeyedHistory(h.axial, h.shear, h.yielded, self.keys)

    def history_of(self, history: History) -> BoltHistory:
        """The bolts' part of a solve's history (installed at zero if it has none)."""
        b = getattr(history, "bolts", None)
        if b is not None:
            return b
        if self._fresh is None:
            self._fresh = self.installed(np.zeros((self.system.n_blocks, self.nd)))
        return self._fresh

    def forces(self, q: FloatArray, hist: BoltHistory) -> tuple[BoltResponse, FloatArray]:
        """The springs' response at DOFs q (N, nd) from ``hist``, and their force (N, nd)."""
        sp_ = self.springs
        br = evaluate(sp_.law, sp_.axis, self.relative(q), hist)  # keeps the keys
        f = br.axial[:, None] * sp_.axis + br.shear
        return br, gather(self.Ba, self.Bb, sp_.a, sp_.b, f, self.system.n_blocks)

    def respond(self, resp: JointResponse, q: FloatArray, history: History) -> BoltedResponse:
        """The joints' response ``resp`` at DOFs q (N, nd) with the springs' added."""
        br, force = self.forces(q, self.history_of(history))
        local = replace(resp.local, history=with_bolts(resp.local.history, br.history))
        return BoltedResponse(resp.tau, local, resp.block_force, br, force)

    @staticmethod
    def internal_force(resp: Any) -> FloatArray:
        """The springs' generalised force (N, nd) of a :meth:`respond` answer."""
        return np.asarray(resp.bolt_force)

    # -- stiffness ---------------------------------------------------------------------
    def tangent_blocks(self, resp: Any) -> FloatArray:
        """Pair matrices (S, 2nd, 2nd) of the springs' consistent tangent at ``resp``."""
        return pair_matrices(self.Ba, self.Bb, resp.bolts.tangent)

    def add(self, K: sp.bsr_matrix, blocks: FloatArray) -> sp.bsr_matrix:
        """K with the pair matrices ``blocks`` added, on :attr:`pattern`.

        K is a matrix of the system's pattern (moved into :attr:`pattern` first
        where that has anchor pairs) or of :attr:`pattern` itself; its values
        are changed in place unless it is moved.
        """
        if isinstance(self.pattern, BoltedPattern) and K.indices is not self.pattern.indices:
            K = self.pattern.lift(K)
        add_pair_blocks(K.data, self.slots, blocks)
        return K

    def change(self, resp: Any) -> FloatArray:
        """Tangent less elastic pair matrices (S, 2nd, 2nd): what a tangent adds to K_e."""
        return self.tangent_blocks(resp) - self.K_elastic


def start_history(bolting: Bolting, history: History, q: FloatArray, initial: Any) -> History:
    """The history a solve starts from, with the springs' part set.

    Springs whose key the earlier state's history (``initial.point_history``,
    a Result) holds continue from it; the others are installed at the start
    state q (N, nd): a bolt added to a stage measures its elongation from there.
    """
    earlier = getattr(getattr(initial, "point_history", None), "bolts", None)
    fresh = bolting.installed(q)
    if isinstance(earlier, KeyedHistory) and earlier.keys:
        where = {k: i for i, k in enumerate(earlier.keys)}
        take = np.array([where.get(k, -1) for k in bolting.keys], dtype=np.int64)
        old = take >= 0
        ax, sh, yd = fresh.axial.copy(), fresh.shear.copy(), fresh.yielded.copy()
        ax[old] = earlier.axial[take[old]]
        sh[old] = earlier.shear[take[old]]
        yd[old] = earlier.yielded[take[old]]
        fresh = KeyedHistory(ax, sh, yd, bolting.keys)
        log.debug("bolts: %d springs carried from the earlier state, %d installed now",
                  int(old.sum()), int((~old).sum()))  # fmt: skip
    return with_bolts(history, fresh)


def resumed(bolting: Bolting | None, history: History, saved: BoltHistory | None) -> History:
    """A checkpoint's joint history with its springs' history (and this solve's keys)."""
    if bolting is None or saved is None:
        return history
    keyed = KeyedHistory(saved.axial, saved.shear, saved.yielded, bolting.keys)
    return with_bolts(history, keyed)


def report(bolting: Bolting | None, resp: Any, history: History | None) -> dict[str, Any]:
    """``result.info`` entries of the bolts at a Newton state (empty without bolts).

    ``resp`` the state's response, ``history`` its committed history; see
    :func:`report_springs` for the entries.
    """
    if bolting is None or not isinstance(resp, BoltedResponse) or resp.bolts is None:
        return {}
    return report_springs(bolting, resp.bolts, getattr(history, "bolts", None))


def report_springs(bolting: Bolting, br: BoltResponse, hist: BoltHistory | None) -> dict[str, Any]:
    """``result.info`` entries of the springs' response ``br`` (committed history ``hist``).

    ``info["bolts"]`` is a dict of per-spring arrays: ``bolt``, ``contact``
    (−1: end-anchored), ``blocks`` (S, 2), ``points_a``, ``points_b`` (S, 3),
    ``axial_force`` (N, tension positive), ``shear_force`` (|V|, N),
    ``state`` (bit flags: 1 shear at capacity, 2 axial at capacity),
    ``yielded`` (reached a capacity at a committed state), ``tension``,
    ``shear``, ``compression`` (the capacities); ``info["bolt_forces"]`` and
    ``info["bolt_state"]`` repeat the axial forces and states.
    """
    sp_ = bolting.springs
    yielded = (br.state != 0) if hist is None else (hist.yielded | (br.state != 0))
    out = {
        "bolt": sp_.bolt.copy(),
        "contact": sp_.contact.copy(),
        "blocks": np.stack([sp_.a, sp_.b], axis=1),
        "points_a": sp_.pa.copy(),
        "points_b": sp_.pb.copy(),
        "axis": sp_.axis.copy(),
        "axial_force": br.axial.copy(),
        "shear_force": np.linalg.norm(br.shear, axis=1),
        "state": br.state.copy(),
        "yielded": yielded,
        "tension": sp_.law.tension.copy(),
        "compression": sp_.law.compression.copy(),
        "shear": sp_.law.shear.copy(),
    }
    at = br.state != 0
    if at.any():
        bolts = sorted({int(b) for b in sp_.bolt[at]})
        ax = int(np.sum((br.state & AXIAL_YIELD) != 0))
        sh = int(np.sum((br.state & SHEAR_YIELD) != 0))
        log.info("bolts %s at capacity: %d springs axially, %d in shear", bolts, ax, sh)
    return {"bolts": out, "bolt_forces": out["axial_force"], "bolt_state": out["state"]}


def with_bolt_forces(result: Any, bolting: Bolting | None, br: BoltResponse | None,
                     constrained: np.ndarray) -> Any:  # fmt: skip
    """A Result whose reactions and block stresses include the bolts' forces on the blocks.

    :func:`~.common.finish` reads both off the joints' tractions. A bolt also
    pulls on blocks: the supports balance what it pulls on a supported block
    (``reactions += `` its generalised force there), and its force ``−f`` on b
    at p_b and ``f`` on a at p_a (f = N e + V) enter the Love–Weber stress
    ``sym Σ (p − x) ⊗ F / V`` of those blocks. ``constrained`` (N, 6): the
    supported rigid DOFs.
    """
    if bolting is None or br is None:
        return result
    sp_ = bolting.springs
    f = br.axial[:, None] * sp_.axis + br.shear
    force = gather(bolting.Ba, bolting.Bb, sp_.a, sp_.b, f, bolting.system.n_blocks)[:, :6]
    reactions = np.array(result.reactions, dtype=float)
    reactions[constrained] += force[constrained]
    system = bolting.system
    dyads = np.zeros((system.n_blocks, 3, 3))
    for blk, pt, sign in ((sp_.b, sp_.pb, -1.0), (sp_.a, sp_.pa, 1.0)):
        arm = pt - system.centroids[blk]
        np.add.at(dyads, blk, sign * arm[:, :, None] * f[:, None, :])
    sym = 0.5 * (dyads + np.swapaxes(dyads, 1, 2)) / system.volumes[:, None, None]
    info = dict(result.info)
    info["reactions"] = reactions
    return replace(result, reactions=reactions, stress=result.stress + sym, info=info)


def bolting_of(model: Model, layout: DofLayout) -> Bolting | None:
    """The :class:`Bolting` of a model with bolts, else None."""
    return Bolting(model, layout) if model.bolts else None


__all__ = [
    "BoltedHistory",
    "Bolting",
    "KeyedHistory",
    "bolting_of",
    "point_maps",
    "report",
    "report_springs",
    "resumed",
    "spring_keys",
    "start_history",
    "with_bolt_forces",
]
