"""Smoothed-aggregation AMG under CG, with the rigid-body modes as near-nullspace.

The operator is a block lattice: 6 × 6 blocks, one block row per rigid block,
whose near-nullspace is the 6 rigid-body modes (docs/theory.md §12.3). pyamg's smoothed
aggregation is given the matrix in BSR form with blocksize 6 and those modes
as ``B``, so aggregates are whole blocks and the tentative prolongator
reproduces rigid motions exactly. The choices below were measured with
``python -m ffdem.benchmarks.tune_amg`` on the seed scene (35³ blocks) and on the
hard scenes of ``ffdem.benchmarks.bench_solvers`` (layered 10⁶ stiffness
contrast, 10:1 flat blocks, slender column) at 10³ and 10⁴ blocks; the
tables are in docs/performance.md:

- ``strength=('stiffness', {'theta': 0.05})`` (ffdem's own): aggregates are
  built by ffdem on the block graph weighted by contact stiffness
  ``|tr K_ab[:3, :3]|``, a connection being strong when
  ``w_ab ≥ θ √(w_a w_b)``, and passed to pyamg as predefined aggregates; each
  coarser level sums the weights between aggregates. pyamg's ``'symmetric'``
  strength compares Frobenius norms of 6 × 6 blocks that mix translation and
  rotation units: with θ = 0 (all strong) the layered scene did not converge
  in 150 iterations at 10⁴ blocks and the flat-block scene took 35–44; with
  θ = 0.1 the seed scene took 46–75 iterations and the column 79–83 (coarse
  levels dropped good connections), and ``'evolution'`` did not help the
  contrast (92, as θ = 0). The stiffness graph gave 8–11 iterations on all
  four scenes at 10⁴ blocks and on the seed scene at 35³; θ = 0.2 failed
  (150) on the contrast, the column and the seed scene in exploratory runs,
  θ = 0.1 raised the operator complexity (seed 1.87 against 1.61, layered
  1.88 against 1.67) for at most one iteration fewer.
- Prolongation smoothing: Jacobi, ω = 4/3, filtered to the strong graph
  (``filter_entries``) when at least :data:`FILTER_WEAK_FRACTION` of the fine
  connections are weak. On the 10:1 scene (2/3 weak) the unfiltered operator
  complexity was 8.2 (setup 18–25 s at 10⁴ blocks), filtered 2.0 with the
  same 9 iterations; on the others filtering cost 1–3 iterations. ``'local'``
  weighting (no spectral-radius estimate) cut setup 2–8 times, but took 16
  iterations on the column and 14 on the seed scene, so it is not the default.
- Anisotropic lattices (at least :data:`FILTER_WEAK_FRACTION` of the fine
  connections weak, measured at the default θ): the options in
  :data:`ANISOTROPIC` replace the defaults, θ = 0.02 and ``max_coarse=2000``,
  and the lattice is aggregated again with them. On the 10:1 flat-block
  scene this took 16 → 10 iterations at 10⁵ blocks, 9 → 8 at 10⁴ and 6 → 1
  at 10³ (one level: the coarse LU is the whole solve), at the same operator
  complexity (2.01 against 2.04 at 10⁵) with a coarse LU of 0.8 times the
  fine nonzeros; θ = 0.02 alone took 14 at 10⁵ but 10 at 10⁴, ``max_coarse``
  alone 16 at 10⁵, two sweeps on every level 15 (about 1.8 times the
  smoothing), two on the finest level only 16, Chebyshev 19, energy
  prolongation 17, block-diagonal P weighting 16, ω = 1.6 16 (ω = 1: 20),
  θ = 0.1 33. The rule leaves every other benchmark scene's hierarchy as it
  was (docs/performance.md, "Anisotropic lattices"); ``anisotropic={}`` turns
  it off and options a caller sets are not replaced.
- ``improve_candidates=None``: the rigid modes are exact for the lattice, so
  smoothing them did not change the iterations and only added setup.
- ``max_coarse=500`` (pyamg counts block rows: up to 3000 DOFs) with a
  ``'splu'`` coarse solve: ``'pinv'`` made solves 30–300 times slower at 10³
  blocks (and 57 s per solve in docs/theory.md §12.4), dense ``'cholesky'`` 1.3–6 times;
  ``max_coarse`` 200 or 1000 gave the same iterations, 50 added a level and
  1–5 iterations.
- symmetric block Gauss–Seidel, one sweep before and after: forward/backward
  sweeps took 20–33 % more iterations, two sweeps saved 0–2 iterations at
  twice the smoothing cost, point Gauss–Seidel was no better, and (block)
  Jacobi needed about twice the iterations.

The hierarchy is built by :mod:`ffdem.solvers.amg_setup` (``setup="fast"``,
the default): the same aggregates, tentative and smoothed prolongators and
Galerkin products as pyamg's ``smoothed_aggregation_solver``
(``setup="pyamg"``, kept as the reference), computed on 6 × 6 blocks by numba
loops without CSR conversions or a stored ``D⁻¹ A`` or ``A P``; the two give
the same operators to round-off and the same CG iterations on the benchmark
scenes (tests/solvers/test_amg_setup.py, ``python -m ffdem.benchmarks.bench_amg_setup``).
``hierarchy_dtype="float32"`` stores the coarse levels in single precision:
it cut the hierarchy's bytes by 40–45 % with the same iterations on the seed,
flat-block and column scenes at 10³ and 10⁴ blocks, on the seed, layered and
flat-block scenes at 10⁵ and on the seed cube at 10⁶, but took one more on
the layered scene at 10³ (tol 1e-6; docs/performance.md). The default,
``"auto"``, therefore takes float32 only for matrices of at least
:data:`AUTO_FLOAT32_DOFS` rows, where the hierarchy's memory is what limits
the model size (at 10⁶ blocks it lowered the peak from 11.2 to 9.4 GB), and
float64 below, where it saves little.

``tol`` is a relative residual ``‖b − A x‖₂ / ‖b‖₂``; it is checked on the
true residual after CG stops, not only on CG's recurrence.
"""

from __future__ import annotations

import logging
import warnings
import weakref
from collections.abc import Mapping
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import ConvergenceError, InputError, SolverError
from . import amg_setup
from .accuracy import accepted, attainable, residual_floor
from .amg_setup import contact_weights, stiffness_aggregates
from .base import LinearSolver
from .space import SolutionSpace
from .vcycle import v_cycle

log = logging.getLogger(__name__)

__all__ = [
    "DEFAULTS",
    "FILTER_WEAK_FRACTION",
    "AMGSolver",
    "contact_weights",
    "stiffness_aggregates",
]

#: Set-up paths: ffdem's lean BSR set-up (:mod:`ffdem.solvers.amg_setup`) or
#: pyamg's ``smoothed_aggregation_solver``, its reference.
SETUPS = ("fast", "pyamg")

#: Fraction of weak fine-level connections from which prolongation smoothing is
#: filtered to the strong graph (``filter_entries``): an anisotropic lattice
#: (10:1 blocks: 2/3 weak) otherwise gets operator complexity 8 instead of 2;
#: on isotropic or layered lattices (0 to a few % weak) filtering only cost
#: iterations (ffdem.benchmarks.tune_amg).
FILTER_WEAK_FRACTION = 1.0 / 3.0

#: Options that replace the defaults on an anisotropic lattice (at least
#: :data:`FILTER_WEAK_FRACTION` of the fine connections weak), where the
#: aggregates are built again with them. ``"anisotropic"`` may name only these.
ANISOTROPIC_KEYS = ("strength", "max_coarse", "presmoother", "postsmoother", "coarse_solver")
ANISOTROPIC: dict[str, Any] = {"strength": ("stiffness", {"theta": 0.02}), "max_coarse": 2000}

DEFAULTS: dict[str, Any] = {
    "strength": ("stiffness", {"theta": 0.05}),
    "aggregate": "standard",
    "smooth": ("jacobi", {"omega": 4.0 / 3.0}),
    "presmoother": ("block_gauss_seidel", {"sweep": "symmetric", "iterations": 1}),
    "postsmoother": ("block_gauss_seidel", {"sweep": "symmetric", "iterations": 1}),
    "improve_candidates": None,
    "max_coarse": 500,
    "max_levels": 12,
    "coarse_solver": "splu",
    # ffdem's own (not pyamg's): with "stiffness" strength, filter prolongation
    # smoothing when at least this fraction of fine connections is weak.
    "filter_weak_fraction": FILTER_WEAK_FRACTION,
    # ffdem's own: overrides applied on those anisotropic lattices (the fine
    # level aggregated again with them); see ANISOTROPIC.
    "anisotropic": ANISOTROPIC,
}


#: AMGSolver's own keywords (not pyamg's) that ``solve(..., amg={...})`` may set.
#: Values of ``hierarchy_dtype``.
HIERARCHY_DTYPES = ("auto", "float64", "float32")
#: ``hierarchy_dtype="auto"`` stores the hierarchy in float32 from this many
#: matrix rows (DOFs) on: about 1.7 × 10⁵ rigid blocks, well above the one
#: scene where float32 cost an iteration (the layered lattice at 10³ blocks),
#: and where the hierarchy's gigabytes start to bound the model size.
AUTO_FLOAT32_DOFS = 1_000_000
SETUP_KEYWORDS = ("reuse_aggregates", "setup", "hierarchy_dtype", "use_numba", "rho_estimate")

#: Method names accepted per option (pyamg's, plus ffdem's ``"stiffness"``
#: strength); ``None`` is pyamg's "none" for each. An option may also be a
#: ``(name, {parameters})`` pair or a list of those, one per level.
NAMES: dict[str, tuple[Any, ...]] = {
    "strength": ("stiffness", "symmetric", "classical", "distance", "ode", "evolution",
                 "energy_based", "algebraic_distance", "affinity", "predefined", None),
    "aggregate": ("standard", "naive", "lloyd", "balanced lloyd", "metis", "pairwise",
                  "predefined"),
    "smooth": ("jacobi", "richardson", "energy", None),
    "presmoother": ("gauss_seidel", "block_gauss_seidel", "jacobi", "block_jacobi",
                    "richardson", "sor", "chebyshev", "jacobi_ne", "gauss_seidel_nr",
                    "gauss_seidel_ne", "schwarz", "strength_based_schwarz", "cg", "gmres",
                    "cgnr", "cgne", None),
    "coarse_solver": ("splu", "lu", "cholesky", "pinv", "pinv2", "pinvh", "lstsq", "cg",
                      "gmres", "bicgstab", "minres", "gauss_seidel", "jacobi",
                      "block_gauss_seidel", "schwarz", "strength_based_schwarz", "sor"),
}  # fmt: skip
NAMES["postsmoother"] = NAMES["presmoother"]


def _check_named(key: str, value: Any) -> None:
    """One method option: a name, a (name, dict) pair, or a per-level list of those."""
    if isinstance(value, list):
        if not value:
            raise InputError(f"AMG option {key!r} is an empty list")
        for v in value:
            _check_named(key, v)
        return
    name, params = value if isinstance(value, tuple) and len(value) == 2 else (value, {})
    valid = NAMES[key]
    if not isinstance(params, dict):
        raise InputError(f"AMG option {key!r}: the parameters of {name!r} must be a dict")
    if callable(name) and key == "coarse_solver":
        return
    if not (name is None or isinstance(name, str)) or name not in valid:
        shown = ", ".join(repr(v) for v in valid)
        raise InputError(f"AMG option {key!r} = {value!r} is not one of {shown}")


def check_options(options: Mapping[str, Any]) -> None:
    """Raise :class:`InputError` for a bad name, type or range among AMG options.

    ``options`` are overrides of :data:`DEFAULTS` and :data:`SETUP_KEYWORDS`
    as ``solve(..., amg={...})`` takes them; names were checked before.
    """
    for key, value in options.items():
        if key in NAMES:
            _check_named(key, value)
        elif key in ("max_coarse", "max_levels"):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise InputError(f"AMG option {key!r} must be a positive integer, got {value!r}")
        elif key == "filter_weak_fraction":
            ok = isinstance(value, (int, float, np.floating)) and not isinstance(value, bool)
            if not (ok and 0.0 <= value <= 1.0):
                raise InputError(f"AMG option {key!r} must lie in [0, 1], got {value!r}")
        elif key == "anisotropic":
            _check_anisotropic(value)
        elif key == "reuse_aggregates" and not isinstance(value, (bool, np.bool_)):
            raise InputError(f"AMG option 'reuse_aggregates' must be True or False, got {value!r}")
        elif key == "use_numba" and not (value is None or isinstance(value, (bool, np.bool_))):
            raise InputError(f"AMG option 'use_numba' must be None, True or False, got {value!r}")
        elif key == "setup" and (not isinstance(value, str) or value not in SETUPS):
            raise InputError(f"AMG option 'setup' must be one of {SETUPS}, got {value!r}")
        elif key == "rho_estimate" and (
            not isinstance(value, str) or value not in amg_setup.RHO_ESTIMATES
        ):
            raise InputError(
                f"AMG option 'rho_estimate' must be one of {amg_setup.RHO_ESTIMATES}, got {value!r}"
            )
        elif key == "hierarchy_dtype" and (
            not isinstance(value, str) or value not in HIERARCHY_DTYPES
        ):
            raise InputError(
                f"AMG option 'hierarchy_dtype' must be one of {HIERARCHY_DTYPES}, got {value!r}"
            )


def _check_anisotropic(value: Any) -> None:
    """The ``"anisotropic"`` overrides: a dict of :data:`ANISOTROPIC_KEYS`, stiffness strength."""
    if not isinstance(value, Mapping):
        raise InputError(f"AMG option 'anisotropic' must be a dict of options, got {value!r}")
    bad = sorted(set(value) - set(ANISOTROPIC_KEYS))
    if bad:
        raise InputError(
            f"AMG option 'anisotropic' cannot set {bad}; it may set {list(ANISOTROPIC_KEYS)}"
        )
    strength = value.get("strength", ("stiffness", {}))
    if not (isinstance(strength, tuple) and len(strength) == 2 and strength[0] == "stiffness"):
        raise InputError(
            f"AMG option 'anisotropic': strength must be ('stiffness', {{...}}), got {strength!r}"
        )
    check_options(value)


#: Stands for the hierarchy of a 0 × 0 matrix (a model with no free DOF).
_EMPTY: Any = object()


class AMGSolver(LinearSolver):
    """pyamg smoothed aggregation (BSR, rigid-mode ``B``) as a CG preconditioner.

    Parameters
    ----------
    tol : float
        Relative residual ``‖b − A x‖ / ‖b‖`` to reach.
    maxiter : int
        CG iteration cap.
    reuse_aggregates : bool
        Keep the aggregates of the first hierarchy and reuse them when a
        matrix of the same shape and pattern arrives (new values only, as in a
        Newton loop): only the Galerkin products are recomputed.
    setup : {'fast', 'pyamg'}
        ``'fast'``: ffdem's lean set-up on BSR blocks
        (:func:`ffdem.solvers.amg_setup.build_hierarchy`); ``'pyamg'``:
        ``pyamg.smoothed_aggregation_solver``, the reference path. Options the
        lean set-up does not implement (another strength, aggregation or
        prolongation smoother, ``improve_candidates``, a matrix that is not a
        6 × 6 block lattice) use the pyamg path.
    hierarchy_dtype : {'auto', 'float64', 'float32'}
        Precision of the coarse operators and of P (fast path only; R is
        not stored there, Pᵀ is applied from P's blocks); the fine operator
        and CG stay float64. ``"auto"``: float32 for matrices of at least
        :data:`AUTO_FLOAT32_DOFS` rows, float64 below (decided at each
        :meth:`factorize`; ``self.hierarchy_dtype`` then holds the choice).
    use_numba : bool or None
        numba kernels in the fast path (None: when available; scipy's BSR
        kernels otherwise).
    rho_estimate : {'lanczos', 'arnoldi'}
        Spectral-radius estimate of the Jacobi prolongation smoother in the
        fast path: ffdem's Lanczos (the default, about half the products of
        pyamg's and no stored basis) or pyamg's restarted Arnoldi (with a
        seeded generator the fast path then equals the pyamg path to
        round-off).
    **amg_options
        Overrides of :data:`DEFAULTS`, passed to
        ``pyamg.smoothed_aggregation_solver``.
    """

    name = "amg"
    block_rows = True

    def __init__(
        self,
        tol: float = 1e-8,
        maxiter: int = 500,
        reuse_aggregates: bool = True,
        setup: str = "fast",
        hierarchy_dtype: str = "auto",
        use_numba: bool | None = None,
        rho_estimate: str = "lanczos",
        **amg_options: Any,
    ) -> None:
        super().__init__()
        unknown = set(amg_options) - set(DEFAULTS)
        if unknown:
            raise InputError(f"unknown AMG options {sorted(unknown)}; use {sorted(DEFAULTS)}")
        if not (tol > 0 and np.isfinite(tol)):
            raise InputError(f"AMG tol must be positive, got {tol!r}")
        self.tol = float(tol)
        self.maxiter = int(maxiter)
        self.reuse_aggregates = reuse_aggregates
        if setup not in SETUPS:
            raise InputError(f"unknown AMG setup {setup!r}; use one of {SETUPS}")
        if hierarchy_dtype not in HIERARCHY_DTYPES:
            raise InputError(
                f"AMG hierarchy_dtype must be one of {HIERARCHY_DTYPES}, got {hierarchy_dtype!r}"
            )
        self.setup = setup
        self._dtype_option = hierarchy_dtype
        self.hierarchy_dtype = np.dtype("float64" if hierarchy_dtype == "auto" else hierarchy_dtype)
        self.use_numba = use_numba
        if rho_estimate not in amg_setup.RHO_ESTIMATES:
            raise InputError(
                f"AMG rho_estimate must be one of {amg_setup.RHO_ESTIMATES}, got {rho_estimate!r}"
            )
        self.rho_estimate = rho_estimate
        self.options = {**DEFAULTS, **amg_options}
        # Options the caller set win over the anisotropic overrides.
        self._explicit = set(amg_options)
        self._ml: Any = None
        self._M: tuple[Any, spla.LinearOperator] | None = None  # (hierarchy, its V-cycle)
        # (weakref to the x of the last solve, its true residual, its floor): known_residual()
        self._last: tuple[Any, float, float] | None = None
        self._A: sp.spmatrix | None = None
        self._aggs: list[Any] | None = None
        self._strong: list[sp.csr_matrix] | None = None
        self._anisotropic = False
        self._weak = 0.0  # fine weak fraction at the default strength
        self._pattern: tuple[tuple[int, int], np.ndarray, np.ndarray] | None = None
        #: Earlier solutions for the Galerkin initial guess (enable_recycling; off by default).
        self.space: SolutionSpace | None = None
        self._recycle = 0

    def enable_recycling(self, size: int) -> None:
        """Start each solve from the Galerkin guess on the ``size`` latest solutions.

        For a sequence of solves with one matrix and nearly parallel right-hand
        sides (the load steps of a Newton solve); the space is emptied when a
        new matrix is factorised (:class:`~ffdem.solvers.space.SolutionSpace`).
        """
        self._recycle = int(size)
        if self._A is not None and self._ml is not _EMPTY and size > 0:
            self.space = SolutionSpace(self._A, size)

    def _same_pattern(self, A: sp.spmatrix) -> bool:
        if self._pattern is None:
            return False
        shape, indptr, indices = self._pattern
        return bool(
            A.shape == shape
            and np.array_equal(A.indptr, indptr)
            and np.array_equal(A.indices, indices)
        )

    def _weak_fraction(self, A: sp.bsr_matrix) -> float:
        """Fraction of the fine level's block connections that are not strong."""
        if not self._strong:
            return 0.0
        nb = A.shape[0] // 6
        n_off = max(A.nnz // 36 - nb, 1)
        return 1.0 - (self._strong[0].nnz - nb) / n_off

    def _fast_applicable(self, A: sp.spmatrix, B: np.ndarray, opts: dict[str, Any]) -> bool:
        """Whether the lean set-up implements these options for this matrix."""
        smooth = opts["smooth"]
        return bool(
            self.setup == "fast"
            and sp.isspmatrix_bsr(A)
            and A.blocksize == (6, 6)
            and B.shape[1] == 6
            and isinstance(opts["strength"], tuple)
            and opts["strength"][0] == "stiffness"
            and opts["aggregate"] == "standard"
            and opts["improve_candidates"] is None
            and isinstance(smooth, tuple)
            and smooth[0] == "jacobi"
            and set(smooth[1]) <= {"omega", "weighting"}
            and smooth[1].get("weighting", "diagonal") in ("diagonal", "block")
        )

    def factorize(self, A: sp.spmatrix, near_nullspace: np.ndarray | None = None) -> None:
        """Build (or rebuild with reused aggregates) the hierarchy for A.

        Parameters
        ----------
        A : (n, n) sparse, symmetric positive definite
            BSR with 6 × 6 blocks is used as is; other formats are converted
            with blocksize 6 when n is a multiple of 6.
        near_nullspace : (n, k) float or DisposableModes, optional
            Near-nullspace candidates (the rigid-body modes of the rows);
            handed over as :class:`~ffdem.solvers.amg_setup.DisposableModes`,
            the lean set-up drops them after the fine level instead of
            keeping them in the hierarchy.
        """
        if A.shape[0] == 0:  # nothing free (every DOF fixed or prescribed): x = []
            self._ml, self._A, self.space = _EMPTY, A, None
            self.info = {"setup": "none", "levels": 0, "coarse_size": 0}
            return
        if sp.isspmatrix_bsr(A) and A.blocksize != (6, 6):  # blocks of other kinds
            self._factorize_blocks(A, near_nullspace)
            return
        if not sp.isspmatrix_bsr(A):
            A = A.tobsr(blocksize=(6, 6)) if A.shape[0] % 6 == 0 else A.tocsr()
        if sp.isspmatrix_bsr(A) and not A.has_sorted_indices:
            A = A.sorted_indices()
        modes = near_nullspace if isinstance(near_nullspace, amg_setup.DisposableModes) else None
        B = modes.take() if modes is not None else near_nullspace
        if B is None:
            B = np.ones((A.shape[0], 1))
        opts = dict(self.options)
        if isinstance(opts["strength"], tuple) and opts["strength"][0] == "stiffness":
            if A.shape[0] % 6:
                opts["strength"] = ("symmetric", {"theta": 0.0})  # not a block lattice
        fast = self._fast_applicable(A, B, opts)
        kernels = self.use_numba if fast else False  # the reference path stays numpy
        reused = self.reuse_aggregates and self._aggs is not None and self._same_pattern(A)
        aggs = self._aggs if reused else None
        strength = opts["strength"]
        filtered = False
        if isinstance(strength, tuple) and strength[0] == "stiffness":
            if aggs is None or self._strong is None:
                aggs, self._strong = self._aggregate(A, opts, kernels)
                self._weak = self._weak_fraction(A)
                self._anisotropic = self._weak >= float(opts["filter_weak_fraction"])
                overrides = self._overrides(opts) if self._anisotropic else {}
                opts.update(overrides)
                if {"strength", "max_coarse"} & set(overrides):  # aggregate again with them
                    aggs, self._strong = self._aggregate(A, opts, kernels)
            elif self._anisotropic:  # reused aggregates were built with the overrides
                opts.update(self._overrides(opts))
            smooth = opts["smooth"]
            filtered = self._anisotropic and isinstance(smooth, tuple) and smooth[0] == "jacobi"
        if self._dtype_option == "auto":
            big = A.shape[0] >= AUTO_FLOAT32_DOFS
            self.hierarchy_dtype = np.dtype("float32" if big else "float64")
        if fast:
            assert aggs is not None and self._strong is not None
            handed: Any = amg_setup.DisposableModes(B) if modes is not None else B
            del B  # the hierarchy holds the only reference (dropped after level 0 if handed)
            ml = amg_setup.build_hierarchy(
                A,
                handed,
                aggs,
                self._strong,
                opts,
                filtered,
                self.use_numba,
                self.hierarchy_dtype,
                self.rho_estimate,
            )
        else:
            ml = self._pyamg_hierarchy(A, B, opts, aggs, filtered)
            if aggs is None:
                aggs = [lvl.AggOp for lvl in ml.levels[:-1]]
        if self.reuse_aggregates and not reused:
            self._aggs = aggs
            self._pattern = (A.shape, A.indptr.copy(), A.indices.copy())
        self._ml = ml
        self._A = A
        self.space = SolutionSpace(A, self._recycle) if self._recycle > 0 else None
        self.info = {
            "setup": "fast" if fast else "pyamg",
            "levels": len(ml.levels),
            "operator_complexity": float(ml.operator_complexity()),
            "grid_complexity": float(ml.grid_complexity()),
            "coarse_size": int(ml.levels[-1].A.shape[0]),
            "aggregates_reused": bool(reused),
            "filtered_smoothing": bool(filtered),
            "anisotropic": bool(self._anisotropic),
            "weak_fraction": float(self._weak),
            "hierarchy_dtype": str(ml.levels[-1].A.dtype),
            "hierarchy_bytes": amg_setup.hierarchy_bytes(ml),
        }

    def _factorize_blocks(self, A: sp.bsr_matrix, near_nullspace: Any) -> None:
        """The hierarchy for b × b block rows (b ≠ 6: blocks with further DOFs, :mod:`ffdem.kinds`).

        Aggregates are built exactly as for rigid blocks (:func:`stiffness_aggregates`
        on the block graph weighted by the translational trace ``|tr A_ab[:3, :3]|``),
        so whole blocks are aggregated, and the near-nullspace is the six rigid-body
        modes with zero further components: a rigid motion strains nothing. The
        operators are pyamg's (the fast set-up takes 6 × 6 blocks).
        """
        import pyamg

        opts: dict[str, Any] = dict(self.options)
        strength = opts.pop("strength")
        opts.pop("filter_weak_fraction")
        opts.pop("anisotropic")
        theta = float(strength[1].get("theta", 0.05)) if isinstance(strength, tuple) else 0.05
        aggs, strong = stiffness_aggregates(
            amg_setup.trace_weights(A), theta, int(opts["max_coarse"]), int(opts["max_levels"])
        )
        if aggs:
            opts["strength"] = [("predefined", {"C": C}) for C in strong]
            opts["aggregate"] = [("predefined", {"AggOp": agg}) for agg in aggs]
            opts["max_levels"] = len(aggs) + 1
            opts["max_coarse"] = 1
        else:
            opts["max_levels"] = 1
        if isinstance(near_nullspace, amg_setup.DisposableModes):
            near_nullspace = near_nullspace.take()
        B = np.ones((A.shape[0], 1)) if near_nullspace is None else near_nullspace
        # pyamg starts its spectral-radius estimate from numpy's legacy global
        # generator: seeded here (and the caller's state put back) so that a
        # model's hierarchy, and so its answer, is the same from run to run.
        state = np.random.get_state()  # noqa: NPY002 - pyamg reads the legacy global state
        np.random.seed(0)  # noqa: NPY002
        try:
            with warnings.catch_warnings():
                # 6 candidates for b-DOF blocks is deliberate: the rigid modes are the
                # near-nullspace, further DOFs cost energy (pyamg warns about fewer B
                # than blocksize).
                warnings.filterwarnings("ignore", message="Having less target vectors")
                ml = pyamg.smoothed_aggregation_solver(A, B=B, **opts)
        finally:
            np.random.set_state(state)  # noqa: NPY002
        self._ml, self._A, self.space = ml, A, None
        self.info = {
            "levels": len(ml.levels),
            "operator_complexity": float(ml.operator_complexity()),
            "grid_complexity": float(ml.grid_complexity()),
            "coarse_size": int(ml.levels[-1].A.shape[0]),
            "aggregates_reused": False,
            "filtered_smoothing": False,
        }

    def release(self) -> None:
        """Drop the hierarchy, the matrix and the solve's cached vectors; keep the aggregates.

        A later :meth:`factorize` of the same pattern reuses the aggregates
        (``reuse_aggregates``) and builds the operators again, as it does
        anyway; ``self.info`` keeps the description of the hierarchy that was.
        """
        self._ml, self._A, self._M = None, None, None
        self._last = None
        self.space = None

    def _overrides(self, opts: dict[str, Any]) -> dict[str, Any]:
        """The ``"anisotropic"`` options that the caller did not set explicitly."""
        return {k: v for k, v in opts["anisotropic"].items() if k not in self._explicit}

    def _aggregate(
        self, A: sp.bsr_matrix, opts: dict[str, Any], kernels: bool | None
    ) -> tuple[list[sp.csr_matrix], list[sp.csr_matrix]]:
        """Stiffness-graph aggregates and strong graphs of every level for these options."""
        theta = float(opts["strength"][1].get("theta", 0.05))
        W = contact_weights(A, use_numba=kernels)
        return stiffness_aggregates(
            W, theta, int(opts["max_coarse"]), int(opts["max_levels"]), use_numba=kernels
        )

    def _pyamg_hierarchy(
        self,
        A: sp.spmatrix,
        B: np.ndarray,
        opts: dict[str, Any],
        aggs: list[Any] | None,
        filtered: bool,
    ) -> Any:
        """The reference path: ``pyamg.smoothed_aggregation_solver`` with these options."""
        import pyamg

        if isinstance(opts["strength"], tuple) and opts["strength"][0] == "stiffness":
            # The strong graphs are what prolongation smoothing may filter by.
            opts["strength"] = [("predefined", {"C": C}) for C in self._strong or []] or "symmetric"
            if filtered:
                opts["smooth"] = ("jacobi", {**opts["smooth"][1], "filter_entries": True})
        if aggs is not None and not aggs:  # small enough for the coarse solver alone
            opts["max_levels"] = 1
        elif aggs is not None:
            opts["aggregate"] = [("predefined", {"AggOp": agg}) for agg in aggs]
            opts["max_levels"] = len(aggs) + 1
            opts["max_coarse"] = 1
        opts.pop("filter_weak_fraction")
        opts.pop("anisotropic")
        ml = pyamg.smoothed_aggregation_solver(A, B=B, keep=aggs is None, **opts)
        for lvl in ml.levels:  # keep only what reuse needs (AggOp)
            for attr in ("C", "T", "Cnodes"):
                if hasattr(lvl, attr):
                    delattr(lvl, attr)
        return ml

    def preconditioner(self, n: int) -> spla.LinearOperator:
        """One V-cycle of the hierarchy (the preconditioner of the CG in :meth:`solve`)."""
        if self._ml is None:
            raise SolverError("factorize() must be called before preconditioner()")
        if self._ml is _EMPTY:
            return spla.aslinearoperator(sp.csr_matrix((0, 0)))
        return v_cycle(self._ml, self.use_numba)

    def solve_to(self, b: np.ndarray, rtol: float) -> np.ndarray:
        """:meth:`solve` to relative residual ``rtol`` instead of ``tol``."""
        return self.solve(b, tol=rtol)

    def solve(
        self, b: np.ndarray, x0: np.ndarray | None = None, tol: float | None = None
    ) -> np.ndarray:
        """CG preconditioned by one V-cycle, to ``tol``; records iterations and history.

        ``tol`` overrides the solver's own for this solve; without ``x0`` the
        start is the recycled guess when :meth:`enable_recycling` is on, else 0.
        """
        if self._ml is None or self._A is None:
            raise SolverError("factorize() must be called before solve()")
        if b.ndim == 2:
            return np.column_stack([self.solve(b[:, j], tol=tol) for j in range(b.shape[1])])
        if x0 is None and self.space is not None:
            x0 = self.space.guess(b)
        x = self._cg(b, x0, self.tol if tol is None else float(tol))
        if self.space is not None:
            self.space.add(x)
        return x

    def known_residual(self, x: np.ndarray) -> tuple[float, float] | None:
        """The true residual and floor that :meth:`solve`'s CG computed for ``x``."""
        last = getattr(self, "_last", None)
        if last is None or last[0]() is not x:
            return None
        return float(last[1]), float(last[2])

    def _cg(self, b: np.ndarray, x0: np.ndarray | None, tol: float) -> np.ndarray:
        """The CG loop of :meth:`solve` (true-residual restarts, best iterate kept)."""
        assert self._A is not None
        normb = float(np.linalg.norm(b))
        if normb == 0 or self._ml is _EMPTY:
            self.info.update(iterations=0, residuals=[0.0], residual=0.0)
            return np.zeros_like(b)
        residuals: list[float] = []
        x = np.zeros_like(b) if x0 is None else x0
        iterations = 0
        # CG's recurrence residual can drift below the true one; restart from
        # the iterate until the true residual meets what is attainable: tol, or
        # FLOOR_FACTOR × the residual floor ε‖|A||x|‖/‖b‖ when tol lies below it
        # (ffdem.solvers.accuracy). The best iterate is kept: a restart below
        # the floor may only add rounding, or overflow. Whether an answer above
        # tol is returned (with an AccuracyWarning) is the caller's decision
        # (accuracy.judge, in ffdem.analyses.linear_checks.checked_solve).
        from pyamg.krylov import cg as pyamg_cg

        if self._M is None or self._M[0] is not self._ml:  # subclasses set _ml themselves
            self._M = (self._ml, v_cycle(self._ml, self.use_numba))
        M = self._M[1]
        best, best_res, floor = x, np.inf, 0.0
        indefinite = 0  # CG runs that pyamg aborted on a negative curvature
        for _ in range(4):
            res_k: list[float] = []
            # pyamg warns and returns info −1 when p·Ap < 0 or r·Mr < 0: in double
            # precision the matrix or the V-cycle is not positive definite (a
            # stiffness contrast near 1/ε). Its warning is replaced by the error below.
            with np.errstate(all="ignore"), warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                try:
                    x, cg_info = pyamg_cg(
                        self._A,
                        b,
                        x0=best if np.isfinite(best_res) else x,
                        tol=tol,
                        maxiter=self.maxiter - iterations,
                        M=M,
                        residuals=res_k,
                    )
                except RuntimeError as exc:  # e.g. the coarse LU, factored at its first use
                    if isinstance(exc, SolverError):
                        raise
                    raise ConvergenceError(
                        f"AMG-CG: applying the AMG preconditioner failed ({exc}); at stiffness "
                        "contrasts near 1e15 its coarse operator is singular in double "
                        "precision ('Factor is exactly singular'); use method='direct'"
                    ) from exc
            for w in caught:
                if "Indefinite" not in str(w.message):
                    warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
            indefinite += int(cg_info < 0)
            residuals.extend(res_k if not residuals else res_k[1:])
            iterations += max(len(res_k) - 1, 0)
            finite = bool(np.all(np.isfinite(x)))
            true_res = float(np.linalg.norm(b - self._A @ x)) / normb if finite else np.inf
            if not true_res < best_res:
                break  # no progress (or not finite): keep the best iterate
            best, best_res = x, true_res
            floor = residual_floor(self._A, best, b)
            if best_res <= attainable(tol, floor) or iterations >= self.maxiter:
                break
        x, true_res = best, best_res
        history = [r / normb for r in residuals]
        self.info.update(
            iterations=iterations, residuals=history, residual=true_res, residual_floor=floor,
            cg_indefinite=indefinite,
        )  # fmt: skip
        # For known_residual(): the checked solve of the caller reuses these two.
        self._last = (weakref.ref(x), true_res, floor) if np.all(np.isfinite(x)) else None
        log.debug("AMG-CG: %d iterations, residual %.2e", iterations, true_res)
        if indefinite and not true_res <= accepted(tol, floor):
            # Not an abort at the floor, where rounding may give any sign: an
            # iterate blown up along a direction of negative curvature also
            # lifts its own floor, so the cap of accepted() decides.
            raise ConvergenceError(
                f"AMG-CG stopped at relative residual {true_res:.2e} (tol {tol:g}, floor "
                f"{floor:.2e}) after {iterations} iterations: in double precision the "
                "matrix or its AMG preconditioner is not positive definite (pyamg: "
                "'Indefinite ... detected in CG'), as at stiffness contrasts near 1e15; "
                "use method='direct'"
            )
        if indefinite:
            log.warning(
                "AMG-CG met a negative curvature (matrix or preconditioner indefinite in "
                "double precision); its best iterate has the true residual %.2e (tol %g)",
                true_res, tol,
            )  # fmt: skip
        if not np.all(np.isfinite(x)) or not true_res <= attainable(tol, floor):
            raise ConvergenceError(
                f"AMG-CG did not reach tol {tol:g} in {iterations} iterations "
                f"(relative residual {true_res:.2e}, attainable floor {floor:.2e}); the "
                "matrix may be singular or indefinite"
            )
        return np.asarray(x)
