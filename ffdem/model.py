"""A model: a block system with joint laws, supports and loads.

The geometry (:class:`~ffdem.geometry.BlockSystem`) is shared and never
changes; a :class:`Model` adds what varies between analyses: the law of each
contact, constrained DOFs and the external load vector. Loads are stored as
block forces and moments about the centroids, plus the Love–Weber dyads
``Σ (p − x_b) ⊗ F`` of the surface loads, which the block stress needs.
"""

from __future__ import annotations

import dataclasses
import html
import json
import os
import tempfile
import warnings
import weakref
import zipfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import npz
from .assembly import water as water_loads
from .assembly.bolts import path_of
from .errors import InputError
from .geometry import BlockSystem
from .geometry.blocksystem import checked_array, system_arrays, system_from_arrays
from .geometry.faces import FloatArray, IntArray, ranges
from .geometry.subset import Subset, severed_loads, subset_system
from .kinds import ConstantStrain, DofLayout, Rigid, check_kind, registered_kinds
from .kinds.constant_strain import STRAIN_NAMES
from .laws import Elastic, JointLaw, MohrCoulomb, NoTension
from .laws.bolt_law import STEEL_E, Bolt
from .laws.continuum import BondingCalibration, bonding_calibration, check_moduli
from .laws.insitu import InitialState, initial_state
from .laws.water import UNIT_WEIGHT, WaterField

DOF_NAMES = ("ux", "uy", "uz", "rx", "ry", "rz")

#: The solvers of each live model (:attr:`Model.solver_cache`), dropped with the model.
_SOLVER_CACHES: weakref.WeakKeyDictionary[Model, dict[Any, Any]] = weakref.WeakKeyDictionary()

#: Largest estimated stiffness entry ``k · A · L²`` a law may produce: the
#: solvers square entries and norms (CG inner products, Gershgorin bounds of
#: the explicit time step), and 1e150² stays well inside float64's range.
MAX_STIFFNESS_ENTRY = 1e150
_DOF_GROUPS = {"all": range(6), "translation": range(3), "rotation": range(3, 6)}


def as_index(sel: Any, n: int, what: str) -> IntArray:
    """Indices from a boolean mask of length ``n`` or an integer index array.

    Raises
    ------
    InputError
        For a mask of the wrong length, non-integer indices or indices out of range.
    """
    try:
        arr = np.asarray(sel)
    except (TypeError, ValueError) as exc:  # ragged nested lists: NumPy's inhomogeneous shape
        raise InputError(
            f"{what} selection must be a boolean mask of length {n} or a flat list of integer "
            f"indices, got the ragged sequence {_short(sel)}"
        ) from exc
    if arr.dtype == bool:
        if arr.shape != (n,):
            raise InputError(
                f"{what} mask has shape {arr.shape}; it must be a boolean array of length {n}"
            )
        return np.flatnonzero(arr)
    arr = np.atleast_1d(arr)
    if arr.size == 0:
        return np.zeros(0, dtype=np.int64)
    if arr.ndim != 1 or not np.issubdtype(arr.dtype, np.integer):
        raise InputError(
            f"{what} must be a boolean mask of length {n} or integer indices, got {_short(sel)}"
        )
    bad = (arr < -n) | (arr >= n)
    if np.any(bad):
        raise InputError(f"{what} index {int(arr[bad][0])} is out of range for {n} {what}s")
    if n > 2 and arr.shape == (n,) and np.isin(arr, (0, 1)).all():
        # n indices drawn from {0, 1} repeat themselves: almost surely an int 0/1 mask.
        raise InputError(
            f"{what} selection is an integer array of 0s and 1s of length {n}; pass a boolean "
            "mask (e.g. mask.astype(bool)) or the indices (np.flatnonzero(mask))"
        )
    # Order is kept: per-row values (k, 3) follow the indices as given.
    return np.where(arr < 0, arr + n, arr).astype(np.int64)


def _short(value: Any, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters, for messages."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def dof_names(dofs: Any) -> list[str]:
    """``dofs`` (a name or a sequence of names) as a list, or an InputError."""
    if isinstance(dofs, str):
        return [dofs]
    if not isinstance(dofs, (Sequence, np.ndarray)):
        raise InputError(
            f"dofs must be 'all', 'translation', 'rotation' or a sequence of DOF names "
            f"{DOF_NAMES}, got {dofs!r}"
        )
    names = list(dofs)
    bad = [d for d in names if not isinstance(d, str)]
    if bad:
        raise InputError(f"dofs must be DOF names (strings) such as {DOF_NAMES}, got {bad[0]!r}")
    return names


def dof_columns(dofs: str | Sequence[str]) -> list[int]:
    """DOF columns for ``"all"``, ``"translation"``, ``"rotation"`` or a list of names."""
    names = dof_names(dofs)
    if len(names) == 1 and isinstance(names[0], str) and names[0] in _DOF_GROUPS:
        return list(_DOF_GROUPS[names[0]])
    cols = []
    for d in names:
        if not isinstance(d, str) or d not in DOF_NAMES:
            raise InputError(
                f"unknown DOF name {d!r}; use 'all', 'translation', 'rotation' or {DOF_NAMES}"
            )
        cols.append(DOF_NAMES.index(d))
    return sorted(set(cols))


def real_array(values: Any, what: str) -> FloatArray:
    """``values`` as a float64 array, or an :class:`InputError` naming ``what``.

    Strings, ``None``, complex numbers and ragged nested sequences are refused
    here, with the argument's name, instead of surfacing as NumPy's
    ``ValueError`` or ``TypeError`` deep inside a solve.
    """
    if isinstance(values, (str, bytes)) or values is None:
        raise InputError(f"{what} must be numbers, got {values!r}")
    try:
        arr = np.asarray(values)
    except (TypeError, ValueError) as exc:  # ragged nested sequences
        raise InputError(f"{what} must be a regular array of numbers: {exc}") from exc
    if arr.dtype.kind == "c":
        raise InputError(f"{what} must be real, got complex values")
    if arr.dtype.kind not in "biuf":
        raise InputError(f"{what} must be numbers, got an array of {arr.dtype}")
    return np.asarray(arr, dtype=np.float64)


def _rows(values: Any, k: int, what: str, points: FloatArray | None = None) -> FloatArray:
    """A (3,) or (k, 3) array, or a callable of points (k, 3), as finite (k, 3)."""
    if callable(values):
        if points is None:
            raise InputError(f"{what} cannot be a callable here")
        values = values(points)
    arr = real_array(values, what)
    if arr.shape == (3,):
        arr = np.broadcast_to(arr, (k, 3))
    if arr.shape != (k, 3):
        raise InputError(f"{what} must have shape (3,) or ({k}, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{what} has non-finite values")
    return np.array(arr)


class Model:
    """A block system with joint laws, supports and loads.

    Parameters
    ----------
    blocks : BlockSystem
    law : Elastic, NoTension or MohrCoulomb
        The law of every contact; change it for joint sets with :meth:`set_law`.
    """

    def __init__(self, blocks: BlockSystem, law: JointLaw) -> None:
        if not isinstance(blocks, BlockSystem):
            raise InputError(f"blocks must be a BlockSystem, got {type(blocks).__name__}")
        self.system = blocks
        self.laws: list[JointLaw] = []
        self.law_index = np.zeros(blocks.contacts.n_contacts, dtype=np.int64)
        self.laws.append(self._check_law(law))
        n = blocks.n_blocks
        self.fixed = np.zeros((n, 6), dtype=bool)
        self.prescribed = np.zeros((n, 6), dtype=bool)
        self.prescribed_values = np.zeros((n, 6))
        self.loads = np.zeros((n, 6))
        self.load_dyads = np.zeros((n, 3, 3))
        #: Part of ``load_dyads`` from distributed tractions about their own face
        #: centroids, ``Σ (p − x_f) ⊗ t w`` (N, 3, 3), N·m; the face-traction stress
        #: read-out (``Result.recovered_stress``) removes it.
        self.load_couples = np.zeros((n, 3, 3))
        #: Block kinds in use (:mod:`ffdem.kinds`) and the kind of every block
        #: (an index into ``kinds``); see :meth:`set_kind`.
        self.kinds: list[Any] = [Rigid()]
        self.kind_index = np.zeros(n, dtype=np.int64)
        #: Fixed DOFs beyond the rigid six, by DOF name (``"exx"`` …): (N,) bool each.
        self.extra_fixed: dict[str, np.ndarray] = {}
        #: In-situ state from :meth:`set_initial_stress` (``ffdem.laws.insitu.InitialState``).
        self.initial_stress: Any = None
        #: Joint water from :meth:`set_water` (``ffdem.assembly.water.Water``), or None.
        self.water: water_loads.Water | None = None
        #: Rock bolts and cables from :meth:`add_bolt` (``ffdem.laws.bolt_law.Bolt``).
        self.bolts: tuple[Bolt, ...] = ()

    # -- display ------------------------------------------------------------
    def summary(self) -> list[tuple[str, str]]:
        """What the model holds, as (label, text) rows: the body of its repr and HTML table."""
        system, c = self.system, self.system.contacts
        fixed, pres = int(self.fixed.sum()), int(self.prescribed.sum())
        extra = sum(int(v.sum()) for v in self.extra_fixed.values())
        held = self.constrained.any(axis=1)
        for v in self.extra_fixed.values():
            held = held | v
        if fixed + pres + extra:
            supports = f"{int(held.sum())} blocks: {fixed} fixed and {pres} prescribed rigid DOFs"
            if extra:
                names = " ".join(k for k, v in self.extra_fixed.items() if v.any())
                supports += f", {extra} further DOFs fixed ({names})"
        else:
            supports = "none (a floating model)"
        loaded = np.any(self.loads != 0, axis=1) | np.any(self.load_dyads != 0, axis=(1, 2))
        if loaded.any():
            total = ", ".join(f"{v:.4g}" for v in self.loads[:, :3].sum(axis=0))
            loads = f"on {int(loaded.sum())} blocks, total force ({total}) N"
        else:
            loads = "none"
        st = self.initial_stress
        rows = [
            ("blocks", f"{system.n_blocks}"),
            ("contacts", f"{c.n_contacts}"),
            ("contact points", f"{len(c.qp_weights)}"),
            ("boundary faces", f"{system.boundary.n_faces}"),
            ("kinds", _counted(self.kinds, self.kind_index, repr)),
            ("laws", _counted(self.laws, self.law_index, law_text) or "none (no contacts)"),
            ("supports", supports),
            ("loads", loads),
            ("in-situ stress", "no" if st is None else f"yes (tol {st.tol:g})"),
        ]
        if self.water is not None:  # set_water: what set it, its uplift and net force
            rows.append(("water", water_loads.summary(self.water, system)))
        if self.bolts:
            rows.append(("bolts", self._bolt_summary()))
        return rows

    def __repr__(self) -> str:
        # A few lines instead of the object's address: what a session or a
        # notebook shows for ``model`` (the arrays themselves: model.fixed, .loads ...).
        rows = dict(self.summary())
        head = (
            f"{rows.pop('blocks')} blocks, {rows.pop('contacts')} contacts, "
            f"{rows.pop('contact points')} contact points, {rows.pop('boundary faces')} "
            "boundary faces"
        )
        return "<Model: " + head + "".join(f"\n  {k}: {v}" for k, v in rows.items()) + ">"

    def _repr_html_(self) -> str:
        """The :meth:`summary` as a small HTML table, for notebooks."""
        return html_table("ffdem.Model", self.summary())

    @property
    def solver_cache(self) -> dict[Any, Any]:
        """Linear solvers built by :func:`ffdem.solve` for this model (derived state).

        Kept so that a later solve reuses the symbolic factor or the AMG
        aggregates; keyed by (method, options, tol)
        (:meth:`ffdem.solvers.registry.Chosen.make`). It lives beside the model,
        not in it: a model is the problem's definition, and it pickles and saves
        without its solvers.
        """
        return _SOLVER_CACHES.setdefault(self, {})

    @property
    def blocks(self) -> BlockSystem:
        """The block system (alias of ``system``)."""
        return self.system

    def _check_law(self, law: Any) -> JointLaw:
        if not isinstance(law, (Elastic, NoTension, MohrCoulomb)):
            raise InputError(
                f"law must be Elastic, NoTension or MohrCoulomb, got {type(law).__name__}"
            )
        # A stiffness entry is at most k · A · L² (area A, model size L). Past
        # MAX_STIFFNESS_ENTRY the squared norms that CG, AMG and the explicit
        # time step form overflow, so such a law is refused here, by name.
        c = self.system.contacts
        area = float(c.areas.max()) if c.n_contacts else 1.0
        entry = max(law.kn, law.ks) * area * self.system.length_scale**2
        if not entry < MAX_STIFFNESS_ENTRY:
            raise InputError(
                f"law {law!r}: kn/ks of {max(law.kn, law.ks):.3g} Pa/m give stiffness entries of "
                f"about {entry:.3g} on this model (limit {MAX_STIFFNESS_ENTRY:.0e}); "
                "use a smaller penalty stiffness"
            )
        return law

    # -- laws ---------------------------------------------------------------
    def set_law(self, contacts: Any, law: JointLaw) -> None:
        """Give the selected contacts (mask or index over contacts) the law ``law``."""
        idx = as_index(contacts, self.system.contacts.n_contacts, "contact")
        self.laws.append(self._check_law(law))
        self.law_index[idx] = len(self.laws) - 1

    @property
    def is_elastic(self) -> bool:
        """True when every contact in use has an elastic law and there are no bolts
        (one linear solve suffices)."""
        used = np.unique(self.law_index)
        return not self.bolts and all(self.laws[i].is_elastic for i in used)  # bolts yield

    def spring_stiffness(self) -> tuple[FloatArray, FloatArray]:
        """Per-contact ``(kn, ks)`` arrays (M,), Pa/m, of the elastic (initial) springs."""
        kn = np.array([law.kn for law in self.laws])[self.law_index]
        ks = np.array([law.ks for law in self.laws])[self.law_index]
        return kn, ks

    # -- block kinds ----------------------------------------------------------------
    def set_kind(self, blocks: Any, kind: Any) -> None:
        """Give the selected blocks the block kind ``kind`` (:mod:`ffdem.kinds`).

        Parameters
        ----------
        blocks : mask (N,) or int indices, or None for every block
        kind : BlockKind
            An instance of a registered kind, e.g. ``ffdem.kinds.Rigid()`` or
            ``ffdem.kinds.ConstantStrain(E, nu)``.

        Raises
        ------
        InputError
            An unregistered kind, a bad selection, or an in-situ stress already set
            (its state depends on the kinds).
        """
        n = self.system.n_blocks
        idx = np.arange(n) if blocks is None else as_index(blocks, n, "block")
        kind = check_kind(kind)
        if self.has_initial_stress:
            raise InputError("call set_kind (or set_deformable) before set_initial_stress")
        if kind in self.kinds:
            k = self.kinds.index(kind)
        else:
            self.kinds.append(kind)
            k = len(self.kinds) - 1
        self.kind_index[idx] = k

    def kind_of(self, block: int) -> Any:
        """The block kind of block ``block``."""
        return self.kinds[int(self.kind_index[block])]

    def layout(self) -> DofLayout:
        """The DOF layout of the model as it is now (derived, not stored)."""
        return DofLayout.build(tuple(self.kinds), self.kind_index, wide=self.has_initial_stress)

    @property
    def deformable(self) -> np.ndarray:
        """(N,) bool: blocks whose kind has DOFs beyond the rigid six (read-only copy)."""
        more = np.array([k.n_dofs > 6 for k in self.kinds])
        return more[self.kind_index]

    @property
    def block_moduli(self) -> np.ndarray:
        """(N, 2): (E, ν) of the constant-strain blocks, 0 for the others (read-only copy)."""
        mod = np.array(
            [(k.E, k.nu) if isinstance(k, ConstantStrain) else (0.0, 0.0) for k in self.kinds]
        )
        return mod[self.kind_index]

    @property
    def strain_fixed(self) -> np.ndarray:
        """(N, 6) bool: strain DOFs held at zero, Voigt order of ``STRAIN_NAMES`` (a copy)."""
        n = self.system.n_blocks
        return np.stack(
            [self.extra_fixed.get(d, np.zeros(n, dtype=bool)) for d in STRAIN_NAMES], axis=1
        )

    @property
    def has_deformable(self) -> bool:
        """True when at least one block has DOFs beyond the rigid six."""
        return bool(self.deformable.any())

    def set_deformable(
        self, blocks: Any = None, E: Any = None, nu: Any = None, *, alpha: Any = None
    ) -> None:
        """Make the selected blocks constant-strain blocks (6 more DOFs each).

        Parameters
        ----------
        blocks : mask (N,) or int indices, optional
            Default: every block.
        E, nu : float, optional
            Young's modulus (Pa) and Poisson's ratio of the blocks. Omitted
            (both), the law of every contact must come from
            :meth:`Elastic.from_continuum(E, ν, h) <ffdem.Elastic.from_continuum>`
            with one (E, ν, h): the blocks then take ``E_b = E α/(α − 1)``,
            ``ν_b = ν E_b/E`` and the contacts between two deformable blocks
            become bonding springs ``k_n = α E/h`` with ``k_s`` matched to G,
            so that the model represents that continuum (docs/theory.md).
        alpha : float, optional
            Bonding factor α (> 1) of the continuum calibration; default
            :func:`ffdem.laws.continuum.default_alpha` (5 % above the smallest
            α that keeps ν_b < 0.5). Only without E, nu.

        Raises
        ------
        InputError
            Only one of E and nu, invalid moduli, or no continuum law to calibrate from.
        """
        n = self.system.n_blocks
        idx = np.arange(n) if blocks is None else as_index(blocks, n, "block")
        if self.has_initial_stress:
            raise InputError("call set_deformable before set_initial_stress")
        if (E is None) != (nu is None):
            raise InputError("set_deformable needs both E and nu, or neither (continuum law)")
        if E is not None:
            if alpha is not None:
                raise InputError("alpha applies only to the continuum calibration (E, nu omitted)")
            self.set_kind(idx, ConstantStrain(*check_moduli(E, nu)))
            return
        used = np.unique(self.law_index)
        cont = {getattr(self.laws[i], "continuum", None) for i in used}
        if len(cont) != 1 or None in cont:
            raise InputError(
                "set_deformable without E and nu needs every contact law to come from "
                "Elastic.from_continuum(E, nu, h) with one (E, nu, h); give E and nu instead"
            )
        E_c, nu_c, h = next(iter(cont))  # type: ignore[misc]
        cal = bonding_calibration(E_c, nu_c, h, alpha)
        self.set_kind(idx, ConstantStrain(cal.E_b, cal.nu_b))
        pairs = self.system.contacts.pairs
        both = self.deformable[pairs[:, 0]] & self.deformable[pairs[:, 1]]
        if both.any():
            self.set_law(both, Elastic(cal.kn, cal.ks))
        self.calibration = cal

    def set_initial_stress(self, sigma: Any, tol: float = 1e-6) -> None:
        """Give the model an in-situ stress state, checked for equilibrium.

        Call it after ``set_deformable`` and the loads that the in-situ state
        carries (gravity, boundary tractions): those loads are recorded with
        the state, and loads added later (a push) are what a solve applies on
        top of it. The solve checks that the state balances the recorded loads
        on every DOF that its supports leave free.

        Parameters
        ----------
        sigma : (3, 3) array or callable ``f(points (q, 3)) -> (q, 3, 3)``, Pa
            Tension positive, symmetric; e.g. ``σ_zz = ρ g (z − z_top)`` and
            ``σ_xx = σ_yy = K0 σ_zz``.
        tol : float
            Accepted imbalance on the free DOFs, relative to the largest
            block load or initial force.

        Raises
        ------
        InputError
            A bad tensor here; a state not balanced by its loads and supports
            at the solve (the message gives the net unbalanced force and the
            worst block).
        """
        tau0, sig0 = initial_state(self.system, sigma)
        self.initial_stress = InitialState(
            tractions=tau0,
            block_stress=sig0,
            loads=self.loads.copy(),
            load_dyads=self.load_dyads.copy(),
            tol=float(tol),
        )

    @property
    def has_initial_stress(self) -> bool:
        """True after :meth:`set_initial_stress`."""
        return self.initial_stress is not None

    # -- supports -----------------------------------------------------------
    def fix(self, blocks: Any, dofs: str | Sequence[str] = "all") -> None:
        """Fix DOFs of the selected blocks at zero.

        Parameters
        ----------
        blocks : mask (N,) or int indices
        dofs : ``"all"``, ``"translation"``, ``"rotation"`` or names from
            ``"ux" "uy" "uz" "rx" "ry" "rz"``; for deformable blocks also
            ``"strain"`` or names from ``"exx" "eyy" "ezz" "gyz" "gxz" "gxy"``
            (strain components held at zero, e.g. lateral confinement).
        """
        idx = as_index(blocks, self.system.n_blocks, "block")
        names = dof_names(dofs)
        extra = self._extra_names(names)
        if extra:
            self._fix_extra(idx, extra)
            dofs = [d for d in names if d not in extra and d not in self._groups()]
            if not dofs:
                return
        cols = np.array(dof_columns(dofs), dtype=np.int64)
        clash = self.prescribed[np.ix_(idx, cols)]
        if np.any(clash):
            i, j = np.argwhere(clash)[0]
            raise InputError(
                f"block {idx[i]} DOF {DOF_NAMES[cols[j]]} is already prescribed; "
                "it cannot also be fixed"
            )
        self.fixed[np.ix_(idx, cols)] = True

    def _groups(self) -> dict[str, tuple[str, ...]]:
        """Named DOF groups of the registered kinds (``"strain"`` …)."""
        out: dict[str, tuple[str, ...]] = {}
        for cls in registered_kinds().values():
            out.update(getattr(cls, "dof_groups", {}))
        return out

    def _extra_names(self, names: list[str]) -> list[str]:
        """The names in ``names`` (groups expanded) that are not rigid DOFs or rigid groups."""
        known = {d for cls in registered_kinds().values() for d in getattr(cls, "dof_names", ())}
        groups = self._groups()
        out: list[str] = []
        for d in names:
            if d in groups:
                out += [g for g in groups[d] if g not in out]
            elif d in known and d not in DOF_NAMES and d not in out:
                out.append(d)
        return out

    def _fix_extra(self, idx: IntArray, names: list[str]) -> None:
        """Fix DOFs beyond the rigid six; each must belong to a selected block's kind."""
        n = self.system.n_blocks
        kinds = [self.kinds[k] for k in np.unique(self.kind_index[idx])]
        for d in names:
            if len(idx) and not any(d in k.dof_names for k in kinds):
                raise InputError(
                    f"DOF {d!r}: none of the selected blocks has it (their kinds: "
                    f"{', '.join(sorted({repr(k) for k in kinds}))}); give them a kind that does "
                    "with set_kind or set_deformable first"
                )
            mask = self.extra_fixed.setdefault(d, np.zeros(n, dtype=bool))
            mask[idx] = True

    def prescribe(
        self,
        blocks: Any,
        displacement: Any,
        rotation: Any = None,
        dofs: str | Sequence[str] | None = None,
    ) -> None:
        """Prescribe translations (and, if given, rotations) of the selected blocks.

        Parameters
        ----------
        blocks : mask (N,) or int indices
        displacement : (3,) or (k, 3) array, or callable ``f(centroids (k, 3)) -> (k, 3)``, m
        rotation : same forms, rad, optional
            Rotations stay free unless given.
        dofs : DOF names, optional
            Prescribe only these components (e.g. ``["ux"]`` for a shear box
            whose normal displacement stays free); default: all translations,
            plus all rotations when ``rotation`` is given.
        """
        idx = as_index(blocks, self.system.n_blocks, "block")
        only = None if dofs is None else set(dof_columns(dofs))
        if only is not None and rotation is None and any(c >= 3 for c in only):
            raise InputError("rotation DOFs named in dofs need a rotation value")
        x = self.system.centroids[idx]
        parts = [(slice(0, 3), _rows(displacement, len(idx), "displacement", x))]
        if rotation is not None:
            parts.append((slice(3, 6), _rows(rotation, len(idx), "rotation", x)))
        for cols_all, val_all in parts:
            keep = [j for j in range(3) if only is None or cols_all.start + j in only]
            if not keep:
                continue
            cols = np.array([cols_all.start + j for j in keep])
            val = val_all[:, keep]
            clash = self.fixed[np.ix_(idx, cols)]
            if np.any(clash):
                i, j = np.argwhere(clash)[0]
                raise InputError(
                    f"block {idx[i]} DOF {DOF_NAMES[cols[j]]} is fixed; "
                    "it cannot also be prescribed"
                )
            self.prescribed[np.ix_(idx, cols)] = True
            self.prescribed_values[np.ix_(idx, cols)] = val

    @property
    def constrained(self) -> np.ndarray:
        """(N, 6) bool: fixed or prescribed DOFs."""
        return self.fixed | self.prescribed

    # -- loads ----------------------------------------------------------------
    def add_force(self, blocks: Any, force: Any, point: Any = None) -> None:
        """Add forces (N) to the selected blocks, applied at ``point`` (default: centroid).

        Parameters
        ----------
        blocks : mask (N,) or int indices
        force : (3,) or (k, 3), N
        point : (3,) or (k, 3), m, optional
            A point away from the centroid adds the moment ``(point − x_b) × F``.

        Warns
        -----
        UserWarning
            The selection is empty (nothing is added), or every selected block
            has all its DOFs fixed or prescribed at the time of this call (the
            force then only loads the supports: a solve moves nothing for it).
            Supports added later are not checked.
        """
        idx = as_index(blocks, self.system.n_blocks, "block")
        F = _rows(force, len(idx), "force")
        # Lever arms from model-local positions: exact wherever the model sits.
        loc = self.system.local
        if point is None:
            r = np.zeros((len(idx), 3))
        else:
            r = (_rows(point, len(idx), "point") - loc.origin) - loc.centroids[idx]
        self._accumulate(idx, F, r)
        self._warn_idle_load("add_force", idx)

    def fully_constrained(self) -> np.ndarray:
        """(N,) bool: blocks whose every DOF, rigid and of their kind, is fixed or prescribed.

        A load on such a block moves nothing; it goes straight to the supports.
        """
        held: np.ndarray = np.asarray(self.constrained.all(axis=1))
        for k, kind in enumerate(self.kinds):
            mine = self.kind_index == k
            for d in kind.dof_names[6:]:
                fixed = self.extra_fixed.get(d)
                held[mine] &= False if fixed is None else fixed[mine]
        return held

    def _warn_idle_load(self, what: str, blocks: IntArray) -> None:
        """Warn at the caller's line when a load just added can move nothing.

        An empty selection, or loads on blocks that are all fully constrained
        (:meth:`fully_constrained`), give a converged answer of zero
        displacement without any sign that the load missed; this says so.
        """
        if len(blocks) == 0:
            warnings.warn(
                f"{what}: the selection is empty; no load was added", UserWarning, stacklevel=3
            )
            return
        on = np.unique(blocks)
        if self.fully_constrained()[on].all():
            warnings.warn(
                f"{what}: every loaded block ({len(on)} block(s), e.g. block {int(on[0])}) has "
                "all its DOFs fixed or prescribed; the load goes to the supports and moves nothing",
                UserWarning,
                stacklevel=3,
            )

    def _accumulate(self, idx: IntArray, F: FloatArray, r: FloatArray) -> None:
        """Add forces F (k, 3), N, with lever arms r (k, 3), m, to blocks ``idx``."""
        n = self.system.n_blocks
        M = np.cross(r, F)
        for d in range(3):
            self.loads[:, d] += np.bincount(idx, F[:, d], n)
            self.loads[:, 3 + d] += np.bincount(idx, M[:, d], n)
        _add_dyads(self.load_dyads, idx, r, F)

    def add_traction(
        self, faces: Any, traction: FloatArray | Callable[[FloatArray], FloatArray]
    ) -> None:
        """Add a surface traction (Pa) on selected boundary faces.

        Parameters
        ----------
        faces : mask (F,) or int indices over ``system.boundary``
        traction : (3,) array or callable ``f(points (q, 3)) -> (q, 3)``, Pa
            Integrated with the face quadrature (exact for tractions linear
            in position), giving forces and moments about the block centroids.

        Warns
        -----
        UserWarning
            No face is selected, or every block that owns a selected face has
            all its DOFs fixed or prescribed at the time of this call (see
            :meth:`add_force`).
        """
        bnd = self.system.boundary
        idx = as_index(faces, bnd.n_faces, "boundary face")
        q = ranges(bnd.qp_offsets, idx)
        pts = bnd.qp_points[q]
        t = _rows(traction, len(q), "traction", pts)
        blk = bnd.blocks[bnd.qp_face[q]]
        loc = self.system.local  # model-local lever arms
        arm = loc.boundary_qp[q] - loc.centroids[blk]
        F = t * bnd.qp_weights[q, None]
        self._accumulate(blk, F, arm)
        # p − x_f, with the face centroids from model-local points (lever-arm precision)
        wp = bnd.qp_weights[:, None] * loc.boundary_qp
        nf = bnd.n_faces
        xf = np.stack([np.bincount(bnd.qp_face, wp[:, d], nf) for d in range(3)], axis=1)
        off = loc.boundary_qp[q] - xf[bnd.qp_face[q]] / bnd.areas[bnd.qp_face[q], None]
        _add_dyads(self.load_couples, blk, off, F)
        self._warn_idle_load("add_traction", bnd.blocks[idx])

    def add_gravity(self, density: Any, g: Sequence[float] = (0.0, 0.0, -9.81)) -> None:
        """Add the weight of the blocks: ``ρ V g`` at every centroid.

        Parameters
        ----------
        density : float or (N,) array, kg/m³
        g : (3,) float, m/s²

        Warns
        -----
        UserWarning
            Every block has all its DOFs fixed or prescribed at the time of
            this call (the weight then only loads the supports).
        """
        n = self.system.n_blocks
        rho = real_array(density, "density")
        if rho.shape not in ((), (n,)):
            raise InputError(f"density must be a scalar or have shape ({n},), got {rho.shape}")
        rho = np.broadcast_to(rho, (n,))
        if not np.all(np.isfinite(rho)) or np.any(rho < 0):
            bad = int(np.flatnonzero(~np.isfinite(rho) | (rho < 0))[0])
            raise InputError(f"density of block {bad} must be finite and >= 0, got {rho[bad]}")
        gv = real_array(g, "g")
        if gv.shape != (3,) or not np.all(np.isfinite(gv)):
            raise InputError(f"g must be 3 finite numbers, got {g!r}")
        self.loads[:, :3] += (rho * self.system.volumes)[:, None] * gv
        self._warn_idle_load("add_gravity", np.arange(n))

    # -- water ---------------------------------------------------------------
    def set_water(
        self,
        level: Any = None,
        pressure: Any = None,
        unit_weight: Any = UNIT_WEIGHT,
        *,
        contacts: Any = None,
        boundary: Any = None,
    ) -> None:
        """Set the pore water pressure on contacts and boundary faces (docs/water.md).

        The water is a dead load: at every contact point it pushes the two
        blocks apart with ``p n dA``, so the joint springs carry (and the laws
        see) the effective normal traction ``σ'_n = σ_n + p`` (tension
        positive); on a boundary face it is the traction ``−p n``. A
        submerged block feels its buoyancy ``γ_w V`` exactly. The water's
        block loads are added to :attr:`loads` (and its dyads and couples)
        and kept apart in :attr:`water`, so that limit analysis keeps them
        fixed while λ scales the other loads.

        Parameters
        ----------
        level : float or callable ``z_w(x (q,), y (q,)) -> (q,)``, m, optional
            A water table: ``p = unit_weight · max(0, z_w − z)`` (gravity along
            −z). A face that a planar table crosses is integrated exactly.
        pressure : callable ``f(points (q, 3)) -> (q,)`` or float, Pa, optional
            A pore pressure field (≥ 0), e.g. an uplift that drops linearly
            across a dam's base; ``pressure=0`` removes the water.
        unit_weight : float
            γ_w, N/m³ (default 9810).
        contacts : mask (M,) or int indices, optional
            The contacts this call sets.
        boundary : mask (F,) or int indices over ``system.boundary``, optional
            The boundary faces this call sets.

        With neither ``contacts`` nor ``boundary`` the call sets every contact
        and boundary face; with one of them, only that selection (the other
        part is left as it was). Faces not selected keep the water of earlier
        calls, as :meth:`set_law` keeps the laws of contacts it does not
        select; a call on every face replaces the water (a stage raising the
        table: ``set_water(level=z2)``, then ``ffdem.solve(model,
        initial=earlier)`` ramps the loads from the earlier state's).

        Raises
        ------
        InputError
            Both or neither of ``level`` and ``pressure``; a unit weight that
            is not positive and finite; a level that is not finite (or a
            callable whose result is not finite or of the wrong shape); a
            pressure callable that returns the wrong shape or negative or
            non-finite values; a bad selection. Nothing changes then.
        """
        field = WaterField.make(level, pressure, unit_weight)
        c, b = self.system.contacts.n_contacts, self.system.boundary.n_faces
        every = contacts is None and boundary is None
        ci = np.arange(c) if every else _selection(contacts, c, "contact")
        bi = np.arange(b) if every else _selection(boundary, b, "boundary face")
        new = water_loads.updated(self.system, self.water, field, ci, bi)
        water_loads.swap(self.loads, self.load_dyads, self.load_couples, self.water, new)
        self.water = new

    def clear_loads(self) -> None:
        """Remove every load, the water's too (:attr:`water` becomes None)."""
        for name in LOAD_FIELDS:
            getattr(self, name)[:] = 0.0
        self.water = None

    def add_loads_from(self, other: Model, factor: float = 1.0) -> None:
        """Add ``factor`` times another model's loads to this model's.

        Every load array (:data:`LOAD_FIELDS`: forces and moments, their
        dyads, the traction couples) goes together, so that a combined model,
        e.g. dead plus scaled live loads on a twin of the same blocks, keeps
        the stress read-outs (``Result.stress``, ``Result.recovered_stress``)
        consistent with its loads.

        The other model's water (``other.water``) comes too, its pressures
        scaled by ``factor``: it becomes part of this model's :attr:`water`
        (a dead load to limit analysis, shown in the output).

        Parameters
        ----------
        other : Model
            A model on a block system with as many blocks as this one
            (normally the same system).
        factor : float
            Scale of ``other``'s loads (dimensionless).

        Raises
        ------
        InputError
            ``other`` has a different number of blocks, ``factor`` is not
            a finite number, or ``other`` has water and ``factor`` is
            negative or its block system is another one.
        """
        if other.system.n_blocks != self.system.n_blocks:
            raise InputError(
                f"add_loads_from: the other model has {other.system.n_blocks} blocks, "
                f"this one has {self.system.n_blocks}"
            )
        f = float(factor)
        if not np.isfinite(f):
            raise InputError(f"add_loads_from: factor must be finite, got {factor!r}")
        water = water_loads.merged(self.system, self.water, other.water, f, other.system)
        for name in LOAD_FIELDS:
            getattr(self, name)[:] += f * getattr(other, name)
        self.water = water  # the other's water, scaled, is this model's water too

    # -- stages ----------------------------------------------------------------
    #: The model this stage was excavated from (:meth:`excavate`); None for a model
    #: built from its blocks. With :attr:`stage_subset` it lets ``ffdem.solve(stage,
    #: initial=earlier)`` carry a state of that model over (ffdem/analyses/stages.py).
    stage_parent: Model | None = None
    #: The block, contact and point maps from :attr:`stage_parent`'s system to this one's.
    stage_subset: Subset | None = None

    def excavate(self, blocks: Any) -> Model:
        """The next construction stage: this model without the selected blocks.

        Solve it with ``ffdem.solve(stage, initial=earlier)``, ``earlier`` a
        Result of this model (or of another model on the same blocks): the
        solve starts from that state on the remaining blocks, releases the
        tractions the removed blocks exerted on them over its load steps, and
        reaches the stage's loads (docs/stages.md).

        The stage keeps everything of this model on the remaining blocks:
        laws of the remaining contacts, kinds, supports, loads (those on the
        removed blocks go with them), the in-situ state, the continuum
        calibration. Change any of it on the stage before solving. Its
        block system (:func:`ffdem.geometry.subset.subset_system`) renumbers
        the blocks and contacts; the faces the excavation exposes become
        boundary faces, listed last: ``stage.stage_subset.exposed``.

        Parameters
        ----------
        blocks : mask (N,), int indices, or callable ``f(centroids (N, 3)) -> (N,) bool``
            The blocks to remove (a region: the blocks whose centroids it selects).

        Returns
        -------
        Model
            A new model; this one is left as it is.

        Raises
        ------
        InputError
            A bad selection (out of range, wrong mask length), a selection of
            no block or of every block.
        """
        n = self.system.n_blocks
        if callable(blocks):
            sel = np.asarray(blocks(self.system.centroids))
            if sel.dtype != bool or sel.shape != (n,):
                raise InputError(
                    f"excavate: a region callable must return a boolean mask of length {n} "
                    f"for the block centroids, got {sel.dtype} of shape {sel.shape}"
                )
            blocks = sel
        idx = as_index(blocks, n, "block")
        if len(idx) == 0:
            raise InputError("excavate: the selection holds no block")
        keep = np.ones(n, dtype=bool)
        keep[idx] = False
        if not keep.any():
            raise InputError(f"excavate: the selection removes every block ({n}); keep some")
        system, sub = subset_system(self.system, keep)
        kb = sub.blocks
        stage = Model(system, self.laws[0])
        stage.laws = list(self.laws)
        stage.law_index = self.law_index[sub.contacts].copy()
        stage.kinds = list(self.kinds)
        stage.kind_index = self.kind_index[kb].copy()
        for name in ("fixed", "prescribed", "prescribed_values", *LOAD_FIELDS):
            setattr(stage, name, getattr(self, name)[kb].copy())
        stage.extra_fixed = {d: v[kb].copy() for d, v in self.extra_fixed.items()}
        stage.bolts = self._bolts_kept(keep, system)
        if getattr(self, "calibration", None) is not None:
            stage.calibration = self.calibration
        st = self.initial_stress
        if st is not None:
            # The state on the remaining blocks is balanced by the loads it was set
            # against plus what the removed blocks' in-situ tractions did on them.
            cut = severed_loads(self.system, sub, st.tractions)
            stage.initial_stress = InitialState(
                tractions=st.tractions[sub.points].copy(),
                block_stress=st.block_stress[kb].copy(),
                loads=st.loads[kb] + cut.loads,
                load_dyads=st.load_dyads[kb] + cut.dyads,
                tol=st.tol,
            )
        stage.stage_parent = self
        stage.stage_subset = sub
        return stage

    # -- reinforcement -----------------------------------------------------------
    #: The model's bolts (:meth:`add_bolt`); also the default of a model pickled before
    #: bolts existed.
    bolts: tuple[Bolt, ...] = ()

    def add_bolt(
        self,
        start: Any,
        end: Any,
        *,
        capacity: Any,
        kind: str = "grouted",
        shear_capacity: Any = None,
        compression_capacity: Any = None,
        stiffness: Any = None,
        shear_stiffness: Any = None,
        area: Any = None,
        E: Any = STEEL_E,
        pretension: Any = 0.0,
    ) -> int:
        """Add a straight rock bolt or cable from ``start`` to ``end`` (docs/reinforcement.md).

        A ``"grouted"`` bolt (3DEC's local reinforcement) acts at every joint
        it crosses: a spring at the crossing point between the contact's two
        blocks, axial (force N along the bolt, tension positive, within
        ``[−compression_capacity, capacity]``) and in shear (|V| ≤
        ``shear_capacity``), each elastic–perfectly-plastic. An
        ``"end_anchored"`` bolt is one axial spring between the block that
        holds ``start`` and the block that holds ``end``, acting at those
        points. ``ffdem.solve`` (Newton and explicit) carries the springs'
        forces and history and reports them (``result.info["bolts"]``);
        :func:`ffdem.limit_analysis` bounds each spring's forces by its
        capacities. A bolt added to a stage (a model from :meth:`excavate`)
        measures its elongation from the state that stage starts from.

        Parameters
        ----------
        start, end : (3,) float, m
            The bolt's ends. Each must lie inside a block or on the model's
            boundary (a bolt head on a tunnel wall), and the bolt must stay
            in the rock between them.
        capacity : float, N
            T_y, the tensile yield force of the steel (> 0).
        kind : {"grouted", "end_anchored"}
        shear_capacity : float, N, optional
            S_y at each crossing; default ``capacity / √3`` (grouted), 0 (end-anchored).
        compression_capacity : float, N, optional
            Default ``capacity`` (grouted: the grout holds the bar), 0 (end-anchored).
        stiffness : float, N/m, optional
            k_a of each spring; default ``E · area / L`` with L the length of
            an end-anchored bolt, 10 bar diameters for a grouted one.
        shear_stiffness : float, N/m, optional
            k_s of each grouted spring; default k_a.
        area : float, m², optional
            The bar's section (needed when ``stiffness`` is not given).
        E : float, Pa
            Young's modulus of the bar (default 200 GPa).
        pretension : float, N
            Axial force at installation, 0 ≤ P < capacity: a self-balanced pair
            on the anchor blocks of an end-anchored bolt, an initial N at every
            crossing of a grouted one.

        Returns
        -------
        int
            The bolt's index in :attr:`bolts`.

        Raises
        ------
        InputError
            A bad number; a bolt that crosses no joint, has an end on a joint,
            leaves the model (passes through a boundary face between its
            ends) or passes through the edge between two joints; an
            end-anchored bolt whose ends lie in one block; a stiffness too
            large for the solvers. Nothing is added then.
        """
        bolt = Bolt.make(
            start,
            end,
            capacity=capacity,
            kind=kind,
            shear_capacity=shear_capacity,
            compression_capacity=compression_capacity,
            stiffness=stiffness,
            shear_stiffness=shear_stiffness,
            area=area,
            E=E,
            pretension=pretension,
        )
        self._append_bolt(bolt, "add_bolt")
        return len(self.bolts) - 1

    def _append_bolt(self, bolt: Bolt, where: str) -> None:
        """Check ``bolt`` against this model's blocks and append it to :attr:`bolts`."""
        i = len(self.bolts)
        name = f"{where}: bolt {i} from {bolt.start} to {bolt.end}"
        try:
            path = path_of(self.system, bolt)
        except InputError as exc:
            raise InputError(f"{name}: {exc}") from None
        if bolt.kind == "end_anchored" and path.blocks[0] == path.blocks[-1]:
            raise InputError(f"{name}: both ends lie in block {int(path.blocks[0])}")
        entry = max(bolt.axial_stiffness, bolt.shear_stiffness) * self.system.length_scale**2
        if not entry < MAX_STIFFNESS_ENTRY:
            raise InputError(
                f"{name}: a stiffness of {bolt.axial_stiffness:.3g} N/m gives stiffness "
                f"entries of about {entry:.3g} (limit {MAX_STIFFNESS_ENTRY:.0e})"
            )
        self.bolts = (*self.bolts, bolt)

    def _bolts_kept(self, keep: np.ndarray, system: BlockSystem) -> tuple[Bolt, ...]:
        """The bolts of an excavation stage: all of them, each in the rock that stays.

        A bolt through a removed block is refused (InputError), not dropped:
        an excavation that cuts a bolt changes the reinforcement, which the
        model should say rather than the solve find out.
        """
        for i, bolt in enumerate(self.bolts):
            gone = [int(b) for b in path_of(self.system, bolt).blocks if not keep[b]]
            if gone:
                raise InputError(
                    f"excavate: bolt {i} (from {bolt.start} to {bolt.end}) passes through "
                    f"block {gone[0]}, which the excavation removes; install bolts on the "
                    "stage they are built in (after the excavation that exposes them)"
                )
        stage_bolts = self.bolts
        for bolt in stage_bolts:
            path_of(system, bolt)  # the same path in the stage's numbering
        return stage_bolts

    def _bolt_summary(self) -> str:
        """``"2 (grouted T_y=… …), 5 springs"``: the bolts for :meth:`summary`."""
        kinds = _counted(self.bolts, np.arange(len(self.bolts)), Bolt.describe)
        n = sum(
            len(path_of(self.system, b).contacts) if b.kind == "grouted" else 1 for b in self.bolts
        )
        return f"{len(self.bolts)}: {kinds}; {n} springs"

    # -- files ------------------------------------------------------------------
    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the model to ``path``, for :meth:`Model.load`: an exact copy.

        The file is a NumPy ``.npz`` archive (whatever the name's suffix) of
        plain arrays and a JSON header, read back without pickle, so loading
        a file from elsewhere runs no code from it (docs/models.md, "Saving a
        model"). It holds every array of the block system as it is (no geometry
        is computed again on load), the laws, the block kinds, supports
        (``fixed``, ``prescribed`` and their values, ``extra_fixed``), loads
        (:data:`LOAD_FIELDS`), the in-situ state, the continuum calibration
        and the water (:attr:`water`: its face resultants and point pressures).
        The solver cache is not state and is not saved. The file is written
        to a temporary name beside ``path`` and renamed over it, so a failed
        write leaves no torn file.

        Raises
        ------
        InputError
            ``path`` is not a path, is a folder or lies in a missing folder; a
            block kind that is not a dataclass of numbers and strings; a
            ``cell_data`` array of Python objects.

        Warns
        -----
        UserWarning
            Attributes set on the model by hand (not part of a model's
            definition) are named and left out.
        """
        if not isinstance(path, (str, os.PathLike)):
            raise InputError(f"Model.save: path must be a file path, got {path!r}")
        p = Path(path)
        if p.is_dir():
            raise InputError(f"Model.save: {p} is a folder")
        if not p.parent.is_dir():
            raise InputError(f"Model.save: the folder {p.parent} does not exist")
        other = sorted(set(vars(self)) - set(_SAVED))
        if other:
            warnings.warn(
                f"Model.save: the attributes {other} are not part of a model and are not saved",
                UserWarning,
                stacklevel=2,
            )
        header, arrays = self._to_arrays()
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(f, header=np.str_(json.dumps(header)), **arrays)
            os.replace(tmp, p)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise

    def _to_arrays(self) -> tuple[dict[str, Any], dict[str, Any]]:
        """The JSON header and the arrays :meth:`save` writes (see :meth:`load`)."""
        sys_header, sys_arrays = system_arrays(self.system)
        arrays: dict[str, Any] = {f"system.{k}": v for k, v in sys_arrays.items()}
        arrays.update({f"model.{k}": getattr(self, k) for k in _STATE})
        names = list(self.extra_fixed)
        arrays.update({f"extra_fixed.{i}": self.extra_fixed[d] for i, d in enumerate(names)})
        st = self.initial_stress
        if st is not None:
            arrays.update({f"initial_stress.{k}": getattr(st, k) for k in _INSITU})
        cal = getattr(self, "calibration", None)
        water_header, water_arrays = water_loads.to_arrays(self.water)
        arrays.update(water_arrays)
        bolts = [b.record() for b in self.bolts]
        header = {
            "format": SAVE_FORMAT,
            "version": SAVE_VERSION,
            "n_blocks": self.system.n_blocks,
            "n_contacts": self.system.contacts.n_contacts,
            "laws": [_law_record(law) for law in self.laws],
            "kinds": [_kind_record(kind) for kind in self.kinds],
            "extra_fixed": names,
            "initial_stress": None if st is None else {"tol": st.tol},
            "calibration": None if cal is None else dataclasses.asdict(cal),
            "water": water_header,
            "bolts": bolts,
            "system": sys_header,
        }
        return header, arrays

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Model:
        """The model that :meth:`save` wrote to ``path``, checked as it is read.

        Every array comes back identical (values, dtype and shape), so a
        solve of the loaded model gives the bits of a solve of the saved one.
        Block kinds other than ``Rigid`` and ``ConstantStrain`` must be
        registered (their module imported) before loading.

        Raises
        ------
        InputError
            ``path`` is missing or not a file, or is not a saved model (not an
            ``.npz`` archive, no ffdem header, another format version), or
            what it holds is inconsistent: the message names the file and the
            array, law or kind that is wrong.
        """
        if not isinstance(path, (str, os.PathLike)):
            raise InputError(f"Model.load: path must be a file path, got {path!r}")
        p = Path(path)
        where = f"Model.load: {p}"
        if not p.is_file():
            raise InputError(f"{where} does not exist or is not a file")
        try:
            # Header sizes first: a crafted header would make numpy allocate 10¹² entries.
            if zipfile.is_zipfile(p):
                npz.check_claimed_sizes(p, npz.headers(p), "Model.load")
            data = np.load(p, allow_pickle=False)
            if not isinstance(data, np.lib.npyio.NpzFile):  # a bare .npy array
                raise InputError(f"{where} is not a saved ffdem model (a single array)")
            with data:
                arrays = {k: data[k] for k in data.files}
        except InputError:
            raise
        except (OSError, EOFError, ValueError, KeyError, zipfile.BadZipFile) as exc:
            raise InputError(
                f"{where} is not a saved ffdem model (empty, truncated or another kind of "
                f"file: {type(exc).__name__}: {exc})"
            ) from exc
        header = _read_header(arrays.pop("header", None), where)
        return cls._from_arrays(header, arrays, where)

    @classmethod
    def _from_arrays(
        cls, header: dict[str, Any], arrays: dict[str, np.ndarray], where: str
    ) -> Model:
        """The model of a checked header and its arrays (:meth:`load`)."""
        sys_arrays = {k[7:]: v for k, v in arrays.items() if k.startswith("system.")}
        system = system_from_arrays(header["system"], sys_arrays, f"{where}: block system")
        n, m = system.n_blocks, system.contacts.n_contacts
        if (header.get("n_blocks"), header.get("n_contacts")) != (n, m):
            raise InputError(f"{where}: the header's block and contact counts do not match")
        laws = [
            _law_from(rec, f"{where}: law {i}")
            for i, rec in enumerate(_list(header, "laws", where))
        ]
        kinds = [
            _kind_from(rec, f"{where}: kind {i}")
            for i, rec in enumerate(_list(header, "kinds", where))
        ]
        if not laws or not kinds:
            raise InputError(f"{where}: a model has at least one law and one kind")
        model = cls(system, laws[0])
        model.laws = [model._check_law(law) for law in laws]
        model.kinds = kinds
        shapes = _state_shapes(n, m)
        for k in _STATE:
            kind = {"law_index": "iu", "kind_index": "iu", "fixed": "b", "prescribed": "b"}.get(
                k, "f"
            )
            a = checked_array(arrays, f"model.{k}", where, kind, shapes[k])
            setattr(model, k, np.require(a, requirements=["W"]))
        for k, count in (("law_index", len(laws)), ("kind_index", len(kinds))):
            a = getattr(model, k)
            if a.size and (a.min() < 0 or a.max() >= count):
                raise InputError(f"{where}: model.{k} refers past the {count} stored entries")
        both = model.fixed & model.prescribed
        if both.any():
            b, d = np.argwhere(both)[0]
            raise InputError(f"{where}: block {b} DOF {DOF_NAMES[d]} is both fixed and prescribed")
        names = _list(header, "extra_fixed", where)
        model.extra_fixed = {
            str(d): np.require(
                checked_array(arrays, f"extra_fixed.{i}", where, "b", (n,)), requirements=["W"]
            )
            for i, d in enumerate(names)
        }
        st = header.get("initial_stress")
        if st is not None:
            q = len(system.contacts.qp_weights)
            ins = {
                "tractions": (q, 3),
                "block_stress": (n, 3, 3),
                "loads": (n, 6),
                "load_dyads": (n, 3, 3),
            }
            try:
                tol = float(st["tol"])
            except (KeyError, TypeError, ValueError) as exc:
                raise InputError(f"{where}: malformed in-situ stress header ({exc!r})") from exc
            model.initial_stress = InitialState(
                **{
                    k: checked_array(arrays, f"initial_stress.{k}", where, "f", ins[k])
                    for k in _INSITU
                },
                tol=tol,
            )
        cal = header.get("calibration")
        if cal is not None:
            try:
                model.calibration = BondingCalibration(**{k: float(v) for k, v in cal.items()})
            except (AttributeError, TypeError, ValueError) as exc:
                raise InputError(f"{where}: malformed calibration ({exc!r})") from exc
        model.water = water_loads.from_arrays(
            system, header.get("water"), arrays, where, checked_array
        )
        recs = header.get("bolts", [])  # files written before bolts existed have none
        if not isinstance(recs, list):
            raise InputError(f"{where}: the header's 'bolts' must be a list, got {recs!r}")
        for i, rec in enumerate(recs):
            model._append_bolt(Bolt.from_record(rec, f"{where}: bolt {i}"), where)
        return model


#: The load arrays of a :class:`Model`, (N, 6) forces and moments, (N, 3, 3)
#: dyads and (N, 3, 3) traction couples; whatever copies or resets loads goes
#: through this list (``Model.clear_loads``, ``Model.add_loads_from``), so a
#: new load field cannot be forgotten by one of them.
LOAD_FIELDS = ("loads", "load_dyads", "load_couples")


#: Name and version of the file layout :meth:`Model.save` writes; another is refused.
SAVE_FORMAT = "ffdem.Model"
SAVE_VERSION = 1
#: The array attributes of a :class:`Model` that :meth:`Model.save` stores as they are.
_STATE = ("law_index", "fixed", "prescribed", "prescribed_values", *LOAD_FIELDS, "kind_index")
#: The arrays of an :class:`~ffdem.laws.insitu.InitialState` (its ``tol`` goes to the header).
_INSITU = ("tractions", "block_stress", "loads", "load_dyads")
#: Every attribute a model's definition has; :meth:`Model.save` warns about others.
_SAVED = (
    "system",
    "laws",
    "kinds",
    "extra_fixed",
    "initial_stress",
    "calibration",
    "water",
    "bolts",
    *_STATE,
)
_LAWS: dict[str, type] = {"Elastic": Elastic, "NoTension": NoTension, "MohrCoulomb": MohrCoulomb}


def _state_shapes(n: int, m: int) -> dict[str, tuple[int, ...]]:
    """Shapes of the :data:`_STATE` arrays of a model of n blocks and m contacts."""
    return {
        "law_index": (m,),
        "fixed": (n, 6),
        "prescribed": (n, 6),
        "prescribed_values": (n, 6),
        "loads": (n, 6),
        "load_dyads": (n, 3, 3),
        "load_couples": (n, 3, 3),
        "kind_index": (n,),
    }


def _read_header(raw: np.ndarray | None, where: str) -> dict[str, Any]:
    """The JSON header of a saved model, with its format and version checked."""
    if raw is None or raw.shape != () or raw.dtype.kind != "U":
        raise InputError(f"{where} is not a saved ffdem model (no ffdem header)")
    try:
        header = json.loads(str(raw))
    except ValueError as exc:
        raise InputError(f"{where}: the header is not valid JSON ({exc})") from exc
    if not isinstance(header, dict) or header.get("format") != SAVE_FORMAT:
        raise InputError(f"{where} is not a saved ffdem model (its header is not ffdem's)")
    if header.get("version") != SAVE_VERSION:
        raise InputError(
            f"{where} has format version {header.get('version')!r}; this ffdem reads "
            f"version {SAVE_VERSION}"
        )
    if not isinstance(header.get("system"), dict):
        raise InputError(f"{where}: the header has no block system entry")
    return header


def _list(header: dict[str, Any], key: str, where: str) -> list[Any]:
    """``header[key]`` if it is a list, else an InputError naming it."""
    value = header.get(key)
    if not isinstance(value, list):
        raise InputError(f"{where}: the header's {key!r} must be a list, got {value!r}")
    return value


def _law_record(law: JointLaw) -> dict[str, Any]:
    """A joint law as JSON: its class name and every field (floats round-trip exactly)."""
    rec: dict[str, Any] = {"type": type(law).__name__}
    for f in dataclasses.fields(law):
        v = getattr(law, f.name)
        rec[f.name] = list(v) if isinstance(v, tuple) else v
    return rec


def _law_from(rec: Any, where: str) -> JointLaw:
    """The joint law of a :func:`_law_record`; its own checks run again."""
    cls = _LAWS.get(str(rec.get("type"))) if isinstance(rec, dict) else None
    if cls is None:
        raise InputError(f"{where}: not a joint law record ({_short(rec)})")
    kw = {k: v for k, v in rec.items() if k != "type"}
    if kw.get("continuum") is not None:
        kw["continuum"] = tuple(kw["continuum"])
    try:
        with warnings.catch_warnings():
            # Its warnings (an angle that looks like radians) were given when the law
            # was made; the saved values are accepted as they were then.
            warnings.simplefilter("ignore", UserWarning)
            return cls(**kw)
    except (TypeError, ValueError) as exc:  # InputError is a ValueError
        raise InputError(f"{where}: {exc}") from exc


def _kind_record(kind: Any) -> dict[str, Any]:
    """A block kind as JSON: its registry name and constructor fields, checked to round-trip."""
    if dataclasses.is_dataclass(kind):
        params = {f.name: getattr(kind, f.name) for f in dataclasses.fields(kind) if f.init}
    elif not getattr(kind, "__dict__", None):
        params = {}
    else:
        raise InputError(
            f"Model.save: block kind {kind!r} is not a dataclass; only kinds whose state is "
            "their dataclass fields can be saved"
        )
    for k, v in params.items():
        if isinstance(v, np.generic):
            params[k] = v = v.item()
        if not (v is None or isinstance(v, (bool, int, float, str))):
            raise InputError(
                f"Model.save: block kind {kind!r}: field {k!r} = {_short(v)} is not a number "
                "or a string"
            )
    rec = {"name": type(kind).name, "params": params}
    if _kind_from(rec, "Model.save") != kind:
        raise InputError(f"Model.save: block kind {kind!r} does not rebuild from its fields")
    return rec


def _kind_from(rec: Any, where: str) -> Any:
    """The block kind of a :func:`_kind_record`, from the registry."""
    if not isinstance(rec, dict) or not isinstance(rec.get("params"), dict):
        raise InputError(f"{where}: not a block kind record ({_short(rec)})")
    cls = registered_kinds().get(str(rec.get("name")))
    if cls is None:
        raise InputError(
            f"{where}: block kind {rec.get('name')!r} is not registered (registered: "
            f"{', '.join(sorted(registered_kinds()))}); import the module that registers it first"
        )
    try:
        return check_kind(cls(**rec["params"]))
    except (TypeError, ValueError) as exc:
        raise InputError(f"{where}: {exc}") from exc


def _add_dyads(target: FloatArray, idx: IntArray, r: FloatArray, F: FloatArray) -> None:
    """``target[b] += Σ r ⊗ F`` over the rows of block b in ``idx``; target (N, 3, 3), N·m."""
    n = target.shape[0]
    dyad = (r[:, :, None] * F[:, None, :]).reshape(-1, 9)
    flat = target.reshape(n, 9)  # a view: the sums land in target
    for k in range(9):
        flat[:, k] += np.bincount(idx, dyad[:, k], n)


def _selection(sel: Any, n: int, what: str) -> IntArray:
    """``as_index`` of ``sel``, with None for no item (set_water's other part)."""
    return np.zeros(0, dtype=np.int64) if sel is None else as_index(sel, n, what)


def _counted(items: Sequence[Any], index: np.ndarray, text: Callable[[Any], str]) -> str:
    """``"12 × Rigid(), 4 × ConstantStrain(...)"``: the items in use, equal ones together."""
    counts: dict[str, int] = {}
    for i, n in enumerate(np.bincount(index, minlength=len(items))):
        if n:
            key = text(items[i])
            counts[key] = counts.get(key, 0) + int(n)
    return ", ".join(f"{n} × {k}" for k, n in counts.items())


def law_text(law: Any) -> str:
    """A short repr of a joint law: its stiffnesses and the parameters off their defaults."""
    parts = []
    for f in dataclasses.fields(law):
        v = getattr(law, f.name)
        if f.repr and (f.default is dataclasses.MISSING or v != f.default):
            parts.append(f"{f.name}={v:g}" if isinstance(v, float) else f"{f.name}={v!r}")
    return f"{type(law).__name__}({', '.join(parts)})"


def html_table(title: str, rows: Sequence[tuple[str, str]]) -> str:
    """A two-column HTML table of (label, text) rows under a caption, escaped."""
    body = "".join(
        f"<tr><th style='text-align:left'>{html.escape(k)}</th>"
        f"<td style='text-align:left'>{html.escape(v)}</td></tr>"
        for k, v in rows
    )
    return f"<table><caption>{html.escape(title)}</caption>{body}</table>"
