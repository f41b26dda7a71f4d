"""A model: a block system with joint laws, supports and loads.

The geometry (:class:`~ffdem.geometry.BlockSystem`) is shared and never
changes; a :class:`Model` adds what varies between analyses: the law of each
contact, constrained DOFs and the external load vector. Loads are stored as
block forces and moments about the centroids, plus the Love–Weber dyads
``Σ (p − x_b) ⊗ F`` of the surface loads, which the block stress needs.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .errors import InputError
from .geometry import BlockSystem
from .geometry.faces import FloatArray, IntArray, ranges
from .kinds import ConstantStrain, DofLayout, Rigid, check_kind, registered_kinds
from .kinds.constant_strain import STRAIN_NAMES
from .laws import Elastic, JointLaw, MohrCoulomb, NoTension
from .laws.continuum import bonding_calibration, check_moduli
from .laws.insitu import InitialState, initial_state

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
    arr = np.asarray(sel)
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
        raise InputError(f"{what} must be a boolean mask of length {n} or integer indices")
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
        """True when every contact in use has an elastic law (one linear solve suffices)."""
        used = np.unique(self.law_index)
        return all(self.laws[i].is_elastic for i in used)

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

    def add_gravity(self, density: Any, g: Sequence[float] = (0.0, 0.0, -9.81)) -> None:
        """Add the weight of the blocks: ``ρ V g`` at every centroid.

        Parameters
        ----------
        density : float or (N,) array, kg/m³
        g : (3,) float, m/s²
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

    def clear_loads(self) -> None:
        """Remove every load."""
        for name in LOAD_FIELDS:
            getattr(self, name)[:] = 0.0

    def add_loads_from(self, other: Model, factor: float = 1.0) -> None:
        """Add ``factor`` times another model's loads to this model's.

        Every load array (:data:`LOAD_FIELDS`: forces and moments, their
        dyads, the traction couples) goes together, so that a combined model,
        e.g. dead plus scaled live loads on a twin of the same blocks, keeps
        the stress read-outs (``Result.stress``, ``Result.recovered_stress``)
        consistent with its loads.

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
            ``other`` has a different number of blocks, or ``factor`` is not
            a finite number.
        """
        if other.system.n_blocks != self.system.n_blocks:
            raise InputError(
                f"add_loads_from: the other model has {other.system.n_blocks} blocks, "
                f"this one has {self.system.n_blocks}"
            )
        f = float(factor)
        if not np.isfinite(f):
            raise InputError(f"add_loads_from: factor must be finite, got {factor!r}")
        for name in LOAD_FIELDS:
            getattr(self, name)[:] += f * getattr(other, name)


#: The load arrays of a :class:`Model`, (N, 6) forces and moments, (N, 3, 3)
#: dyads and (N, 3, 3) traction couples; whatever copies or resets loads goes
#: through this list (``Model.clear_loads``, ``Model.add_loads_from``), so a
#: new load field cannot be forgotten by one of them.
LOAD_FIELDS = ("loads", "load_dyads", "load_couples")


def _add_dyads(target: FloatArray, idx: IntArray, r: FloatArray, F: FloatArray) -> None:
    """``target[b] += Σ r ⊗ F`` over the rows of block b in ``idx``; target (N, 3, 3), N·m."""
    n = target.shape[0]
    dyad = (r[:, :, None] * F[:, None, :]).reshape(-1, 9)
    flat = target.reshape(n, 9)  # a view: the sums land in target
    for k in range(9):
        flat[:, k] += np.bincount(idx, dyad[:, k], n)
