"""The one place where ``method`` is read: a registry of linear solvers.

:func:`ffdem.solve` takes ``method`` as a name (``"auto"``, ``"direct"``,
``"amg"``, ``"petsc"``, ``"explicit"``), a ``(name, options)`` pair, or a
:class:`~ffdem.solvers.base.LinearSolver` instance. :func:`parse_method`
turns it, once, into a :class:`SolverSpec` (the registry entry and its typed,
frozen options); the analyses then ask the spec for a solver object
(:meth:`SolverSpec.choose` for ``"auto"``, :meth:`Chosen.make`) and never
compare method strings themselves. ``"auto"`` runs the same factor-cost
estimate (:mod:`ffdem.solvers.choice`) for elastic and nonlinear models.

Adding a solver is one module with a :class:`LinearSolver` subclass and an
options dataclass, plus one :func:`register` call here (docs/architecture.md).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from ..errors import InputError
from ..geometry import BlockSystem
from ..geometry.faces import IntArray
from ..keywords import check_known, suggestion
from . import choice as choice_module
from .amg import DEFAULTS as AMG_DEFAULTS
from .amg import SETUP_KEYWORDS as AMG_SETUP_KEYWORDS
from .amg import AMGSolver
from .amg import check_options as check_amg_options
from .base import LinearSolver
from .choice import Choice, choose_method
from .direct import BACKENDS, HAVE_CHOLMOD, ORDERINGS, direct_solver

log = logging.getLogger(__name__)

#: The method that is an analysis of its own (dynamic relaxation), not a linear solver.
EXPLICIT = "explicit"
#: The method that picks ``"direct"`` or ``"amg"`` from the estimated factor cost.
AUTO = "auto"


def _positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise InputError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class DirectOptions:
    """Options of the direct (sparse Cholesky / LU) solver.

    Attributes
    ----------
    backend : {"auto", "cholmod", "superlu"}
        ``"auto"``: CHOLMOD when installed, SciPy's SuperLU otherwise.
    ordering : str
        CHOLMOD fill-reducing ordering (``"nesdis"`` by default).
    """

    backend: str = "auto"
    ordering: str = "nesdis"

    def __post_init__(self) -> None:
        if not isinstance(self.backend, str) or self.backend not in BACKENDS:
            raise InputError(f"unknown backend {self.backend!r}; use one of {BACKENDS}")
        if not isinstance(self.ordering, str) or self.ordering not in ORDERINGS:
            raise InputError(f"unknown ordering {self.ordering!r}; use one of {ORDERINGS}")


@dataclass(frozen=True)
class AMGOptions:
    """Options of the AMG-preconditioned CG solver (:class:`~ffdem.solvers.amg.AMGSolver`).

    Attributes
    ----------
    maxiter : int
        CG iteration cap.
    amg : mapping
        Overrides of :data:`ffdem.solvers.amg.DEFAULTS` (pyamg options).
    """

    maxiter: int = 500
    amg: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _positive_int("maxiter", self.maxiter)
        if not isinstance(self.amg, Mapping):
            raise InputError(f"amg must be a dict of AMG options, got {type(self.amg).__name__}")
        # pyamg's options plus AMGSolver's own hierarchy keywords.
        check_known(self.amg, {*AMG_DEFAULTS, *AMG_SETUP_KEYWORDS}, "AMG options")
        check_amg_options(self.amg)  # values too: a bogus strength would pass silently


@dataclass(frozen=True)
class PetscOptions:
    """Options of the PETSc solvers (docs/petsc.md).

    Attributes
    ----------
    solver : {"auto", "gamg", "mumps", "sa"}
        ``"auto"`` (default): ffdem's distributed smoothed aggregation
        (``"sa"``) for an elastic model of rigid blocks, CG + GAMG otherwise;
        ``"gamg"``, the MUMPS direct solver, or ``"sa"`` by name
        (:func:`ffdem.solvers.petsc_options.resolve_solver`).
    petsc_options : dict or str, optional
        Extra PETSc options (:func:`ffdem.solvers.petsc.parse_options`).
    partitioner : {"auto", "ptscotch", "rcb"}
    maxiter : int
        Krylov iteration cap of the elastic solve (alias ``max_it``).
    """

    solver: str = "auto"
    petsc_options: Mapping[str, Any] | str | None = None
    partitioner: str = "auto"
    maxiter: int = 1000

    def __post_init__(self) -> None:
        from ..parallel.partition import PARTITIONERS
        from .petsc import check_solver_type, parse_options

        check_solver_type(self.solver)
        parse_options(self.petsc_options)  # bad options fail before any work
        if not isinstance(self.partitioner, str) or self.partitioner not in PARTITIONERS:
            raise InputError(f"unknown partitioner {self.partitioner!r}; use one of {PARTITIONERS}")
        try:
            _positive_int("maxiter", self.maxiter)
        except InputError:
            raise InputError(
                f"maxiter (alias max_it) must be a positive integer, got {self.maxiter!r}"
            ) from None


#: ``factory(options, tol, system, rows) -> LinearSolver``.
Factory = Callable[[Any, float, BlockSystem | None, IntArray | None], LinearSolver]
#: ``tangent_factory(options, tol, system, rows, elastic) -> LinearSolver or None``;
#: ``elastic`` is the factorised elastic solver of the same Newton solve.
TangentFactory = Callable[
    [Any, float, BlockSystem | None, IntArray | None, LinearSolver | None], LinearSolver | None
]


@dataclass(frozen=True)
class SolverEntry:
    """One registered linear solver.

    Attributes
    ----------
    name : str
    options : type
        Frozen dataclass of its options.
    keywords : mapping of str to str
        Keyword of :func:`ffdem.solve` → field of ``options`` (old spellings
        appear here as aliases of the same field).
    factory : callable
        ``factory(options, tol, system, rows)``; ``rows`` are the global DOF
        numbers of the matrix rows (for solvers that need the block layout).
    block_rows : bool
        The solver takes the block-reduced matrix (6 × 6 blocks kept, identity
        rows on constrained DOFs) and the rigid-body near-null space; otherwise
        the scalar matrix of the free DOFs.
    distributed : bool
        An elastic solve assembles its matrix across MPI ranks itself
        (:mod:`ffdem.analyses.petsc.replicated`) instead of taking a SciPy matrix.
    uses_tol : bool
        The solver's result depends on ``tol`` (an iterative solver); a direct
        factor is cached and reused whatever ``tol``.
    tangent_factory : callable, optional
        ``factory``'s arguments plus the factorised elastic solver: a solver
        for the nonsymmetric Newton tangent, for back ends that solve it
        themselves (else SciPy's GMRES, preconditioned by the elastic solver).
    """

    name: str
    options: type
    keywords: Mapping[str, str]
    factory: Factory
    block_rows: bool = False
    distributed: bool = False
    uses_tol: bool = True
    tangent_factory: TangentFactory | None = None


REGISTRY: dict[str, SolverEntry] = {}


def register(entry: SolverEntry) -> None:
    """Add a solver to the registry (its name becomes a valid ``method``)."""
    if entry.name in (AUTO, EXPLICIT):
        raise InputError(f"{entry.name!r} is reserved")
    REGISTRY[entry.name] = entry


def methods() -> tuple[str, ...]:
    """Every valid ``method`` name."""
    return (AUTO, *REGISTRY, EXPLICIT)


def _direct(opts: DirectOptions, tol: float, system: Any, rows: Any) -> LinearSolver:
    # SuperLU has no ordering option; CHOLMOD's default is the same "nesdis".
    return direct_solver(opts.backend, ordering=opts.ordering)


def _amg(opts: AMGOptions, tol: float, system: Any, rows: Any) -> LinearSolver:
    return AMGSolver(tol=tol, maxiter=opts.maxiter, **dict(opts.amg))


def _amg_tangent(
    opts: AMGOptions, tol: float, system: Any, rows: Any, elastic: LinearSolver | None
) -> LinearSolver | None:
    # GMRES preconditioned by the elastic hierarchy (kept, rebuilt when the
    # iterations grow), each solve started from the recycled solutions.
    from .krylov import AMGTangent

    if not isinstance(elastic, AMGSolver):
        return None  # a user's solver instance: SciPy's GMRES preconditioned by it
    elastic.enable_recycling(RECYCLED_SOLUTIONS)
    return AMGTangent(elastic, tol, maxiter=opts.maxiter)


#: Earlier solutions kept for the initial guesses of Newton's AMG solves.
RECYCLED_SOLUTIONS = 8


def _petsc_tangent(
    opts: PetscOptions, tol: float, system: Any, rows: Any, elastic: LinearSolver | None = None
) -> LinearSolver:
    from .petsc import PetscSolver

    # GMRES + GAMG for the nonsymmetric tangent (always GAMG: MUMPS would refactor).
    return PetscSolver(
        system,
        free=rows,
        tol=tol,
        symmetric=False,
        petsc_options=opts.petsc_options,
        partitioner=opts.partitioner,
    )


def _petsc(opts: PetscOptions, tol: float, system: Any, rows: Any) -> LinearSolver:
    from .petsc import PetscSolver

    if system is None:
        raise InputError("the PETSc solver needs the block system")
    return PetscSolver(
        system,
        free=rows,
        solver=opts.solver,
        tol=tol,
        petsc_options=opts.petsc_options,
        partitioner=opts.partitioner,
    )


register(
    SolverEntry(
        "direct",
        DirectOptions,
        {"backend": "backend", "ordering": "ordering"},
        _direct,
        uses_tol=False,
    )
)
register(
    SolverEntry(
        "amg",
        AMGOptions,
        {"amg": "amg", "maxiter": "maxiter"},
        _amg,
        block_rows=True,
        tangent_factory=_amg_tangent,
    )
)
register(
    SolverEntry(
        "petsc",
        PetscOptions,
        {
            "petsc_solver": "solver",
            "petsc_options": "petsc_options",
            "partitioner": "partitioner",
            "maxiter": "maxiter",
            "max_it": "maxiter",  # alias: the spelling docs/petsc.md promised first
        },
        _petsc,
        block_rows=True,
        distributed=True,
        tangent_factory=_petsc_tangent,
    )
)


def _options_of(entry: SolverEntry, values: Any) -> Any:
    """The entry's options dataclass from field values (checked by name)."""
    if isinstance(values, entry.options):
        return values
    if not isinstance(values, Mapping):
        raise InputError(
            f"the options of method {entry.name!r} must be a dict or a "
            f"{entry.options.__name__}, got {type(values).__name__}"
        )
    names = {f.name for f in fields(entry.options)}
    aliases = {k: v for k, v in entry.keywords.items() if k not in names}
    check_known(values, names | set(aliases), f"{entry.name} options")
    kw = {str(aliases.get(k, k)): v for k, v in values.items()}
    return entry.options(**kw)


@dataclass(frozen=True)
class Chosen:
    """A concrete solver choice: the registry entry, its options, and why.

    Attributes
    ----------
    entry : SolverEntry
    options : options dataclass of ``entry``
    instance : LinearSolver or None
        The solver object the caller passed (used instead of a new one).
    choice : Choice or None
        What ``"auto"`` decided and why (None when the method was named).
    """

    entry: SolverEntry
    options: Any
    instance: LinearSolver | None = None
    choice: Choice | None = None

    @property
    def name(self) -> str:
        return self.entry.name

    @property
    def block_rows(self) -> bool:
        return self.entry.block_rows

    def make(
        self,
        tol: float,
        system: BlockSystem | None = None,
        rows: IntArray | None = None,
        cache: dict[Any, LinearSolver] | None = None,
    ) -> LinearSolver:
        """The solver object: the instance passed, a cached one, or a new one.

        ``cache`` (a model's :attr:`~ffdem.model.Model.solver_cache`) keeps
        solvers by name, options and ``tol`` so that a later solve of the same
        model reuses the symbolic factor or the AMG aggregates.
        """
        if self.instance is not None:
            return self.instance
        if cache is None:
            return self.entry.factory(self.options, tol, system, rows)
        key = (self.name, repr(self.options), tol if self.entry.uses_tol else None)
        if key not in cache:
            cache[key] = self.entry.factory(self.options, tol, system, rows)
        return cache[key]

    def make_tangent(
        self,
        tol: float,
        system: BlockSystem | None = None,
        rows: IntArray | None = None,
        elastic: LinearSolver | None = None,
    ) -> LinearSolver | None:
        """A solver for the nonsymmetric Newton tangent, or None (SciPy solves it).

        ``elastic`` is the factorised elastic solver of the same solve; the AMG
        tangent keeps its hierarchy (:class:`~ffdem.solvers.krylov.AMGTangent`).
        """
        f = self.entry.tangent_factory
        return None if f is None else f(self.options, tol, system, rows, elastic)

    def describe(self) -> dict[str, Any]:
        """``result.info["auto"]``: the method picked, the reason and the estimate."""
        if self.choice is None:
            return {}
        out: dict[str, Any] = {"method": self.choice.method, "reason": self.choice.reason}
        est = self.choice.estimate
        if est is not None:
            out.update(nnz_L=est.nnz_L, flops=est.flops, memory=est.memory)
        return out


@dataclass(frozen=True)
class SolverSpec:
    """``method`` of :func:`ffdem.solve`, read once.

    Attributes
    ----------
    name : str
        ``"auto"``, a registered solver, or ``"explicit"``.
    options : mapping of str to options dataclass
        The options of every solver ``name`` may become (both ``"direct"``
        and ``"amg"`` for ``"auto"``).
    instance : LinearSolver or None
        A solver object passed as ``method`` or as ``solver=``.
    keywords : frozenset of str
        The keywords of :func:`ffdem.solve` that went into ``options``.
    """

    name: str
    options: Mapping[str, Any]
    instance: LinearSolver | None = None
    keywords: frozenset[str] = frozenset()

    @property
    def relaxation(self) -> bool:
        """True for dynamic relaxation (``method="explicit"``), which has its own options."""
        return self.name == EXPLICIT

    @property
    def distributed(self) -> bool:
        """True when an elastic solve runs distributed (:mod:`ffdem.analyses.petsc.replicated`)."""
        return self.name in REGISTRY and REGISTRY[self.name].distributed

    def entry_options(self, name: str) -> Any:
        return self.options[name]

    def choose(self, reduced: Any) -> Chosen:
        """The solver for a system whose block-reduced pattern is ``reduced``.

        ``reduced`` is a :class:`~ffdem.assembly.pattern.BlockReducedPattern`;
        it is only used by ``"auto"``, whose estimate needs its block graph.
        """
        if self.name != AUTO:
            return Chosen(REGISTRY[self.name], self.options[self.name], self.instance)
        if isinstance(self.instance, AMGSolver):
            choice = Choice("amg", "an AMGSolver was passed")
        elif isinstance(self.instance, LinearSolver):
            choice = Choice("direct", "a direct LinearSolver was passed")
        else:
            k = len(reduced.blocks)
            graph = reduced.graph() if k <= choice_module.MAX_ESTIMATE_BLOCKS else None
            b = int(getattr(reduced, "block_size", 6))  # DOFs per block of the layout
            choice = choose_method(graph, k, block_size=b)
            log.info("method='auto' chose %s: %s", choice.method, choice.reason)
        return Chosen(REGISTRY[choice.method], self.options[choice.method], self.instance, choice)


def new_solver(method: str, tol: float = 1e-8) -> LinearSolver | None:
    """A fresh solver with default options for a named serial method, else None.

    For callers that keep one solver across several solves (its symbolic
    factor or AMG aggregates reused); ``"auto"``, ``"explicit"`` and
    distributed methods give None (let :func:`ffdem.solve` choose).
    """
    entry = REGISTRY.get(method)
    if entry is None or entry.distributed:
        return None
    if entry.name == "direct" and not HAVE_CHOLMOD:
        return None  # ffdem.solve warns once and uses SuperLU
    return entry.factory(entry.options(), tol, None, None)


def parse_method(method: Any, keywords: dict[str, Any]) -> tuple[SolverSpec, dict[str, Any]]:
    """Read ``method`` and the solver keywords of :func:`ffdem.solve`.

    Parameters
    ----------
    method : str, (str, dict or options dataclass), or LinearSolver
    keywords : dict
        All keywords of the solve; those of the solver(s) ``method`` names are
        taken out (``solver=`` too, a :class:`LinearSolver` instance).

    Returns
    -------
    spec : SolverSpec
    rest : dict
        The keywords left for the analysis (Newton options, ``equilibrium_tol``).

    Raises
    ------
    InputError
        An unknown method (with the closest name), a bad ``(name, options)``
        pair, or a bad solver option.
    """
    rest = dict(keywords)
    instance: LinearSolver | None = None
    pair: Any = None
    if isinstance(method, LinearSolver):
        instance, name = method, ("amg" if method.block_rows else "direct")
    elif isinstance(method, tuple):
        if len(method) != 2 or not isinstance(method[0], str):
            raise InputError("method as a pair must be (name, options)")
        name, pair = method
    elif isinstance(method, str):
        name = method
    else:
        raise InputError(
            f"method must be a name, a (name, options) pair or a LinearSolver, got {method!r}"
        )
    if name not in methods():
        raise InputError(f"unknown method {name!r}{suggestion(name, methods())}; use one of "
                         f"{methods()}")  # fmt: skip
    if name == EXPLICIT:
        if pair is not None:
            rest = {**dict(pair), **rest}
        return SolverSpec(EXPLICIT, {}), rest
    names = ("direct", "amg") if name == AUTO else (name,)
    taken: set[str] = set()
    opts: dict[str, Any] = {}
    for n in names:
        entry = REGISTRY[n]
        mine = {entry.keywords[k]: rest[k] for k in entry.keywords if k in rest}
        taken |= {k for k in entry.keywords if k in rest}
        if pair is not None and name != AUTO:
            given = _options_of(entry, pair)
            opts[n] = replace(given, **mine) if mine else given
        else:
            opts[n] = entry.options(**mine)
    if pair is not None and name == AUTO:
        raise InputError("method 'auto' takes no options pair; name the solver instead")
    for k in taken:
        rest.pop(k)
    if not REGISTRY[names[0]].distributed and "solver" in rest:
        solver = rest.pop("solver")
        if solver is not None:
            if not isinstance(solver, LinearSolver):
                raise InputError(f"solver must be a LinearSolver, got {type(solver).__name__}")
            instance = solver
        taken.add("solver")
    valid = {k for n in names for k in REGISTRY[n].keywords}
    if not REGISTRY[names[0]].distributed:
        valid.add("solver")
    return SolverSpec(name, opts, instance, frozenset(valid)), rest


__all__ = [
    "AMGOptions",
    "Chosen",
    "DirectOptions",
    "PetscOptions",
    "REGISTRY",
    "SolverEntry",
    "SolverSpec",
    "methods",
    "new_solver",
    "parse_method",
    "register",
]
