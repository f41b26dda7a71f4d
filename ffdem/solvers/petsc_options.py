"""PETSc's options and set-up for ffdem: loading petsc4py, ffdem's defaults, option parsing.

Split from :mod:`ffdem.solvers.petsc` (the matrices and the Krylov solves),
which re-exports every name here. Nothing imports petsc4py until
:func:`import_petsc` is called, so a machine without PETSc runs every other
method.

PETSc options pass through: anything on the command line (``-ksp_monitor``,
``-pc_gamg_threshold 0.02``, ...) or in ``PETSC_OPTIONS`` overrides ffdem's
defaults, and so does the ``petsc_options`` argument (a dict or an option
string), which is active only during the solve that gets it
(:func:`options_scope`). docs/petsc.md lists the defaults and why.
"""

from __future__ import annotations

import contextlib
import shlex
import sys
from collections.abc import Iterator, Mapping
from typing import Any

from ..errors import InputError, SolverError

#: Solver types of ``solve(method="petsc", petsc_solver=...)`` and :class:`PetscSolver`.
PETSC_SOLVERS = ("auto", "gamg", "mumps", "sa")

#: ffdem's defaults per solver type, as PETSc options; any of them can be
#: overridden from the command line or ``petsc_options``.
DEFAULT_OPTIONS: dict[str, dict[str, str]] = {
    "gamg": {
        "ksp_type": "cg",
        "pc_type": "gamg",
        "pc_gamg_type": "agg",
        "pc_gamg_agg_nsmooths": "1",
        # Drop weak graph edges when aggregating.
        "pc_gamg_threshold": "0.01",
        # Square the graph on every level (aggressive coarsening), not only the
        # finest: with 6 near-null vectors per aggregate the Galerkin products
        # dominate the setup, and larger aggregates make them cheaper. Measured
        # at 29³ blocks: setup 5.2 s instead of 13.7 s, 14 CG iterations
        # instead of 13 (docs/performance.md).
        "pc_gamg_square_graph": "10",
        # Chebyshev/Jacobi smoothing, PETSc's own default: GAMG then reuses its
        # smoothed-aggregation eigenvalue estimate for Chebyshev
        # (-pc_gamg_use_sa_esteig, valid for Jacobi only). 6 × 6 point-block
        # Jacobi took the same iterations on block lattices and a longer setup.
        "mg_levels_ksp_type": "chebyshev",
        "mg_levels_pc_type": "jacobi",
    },
    # ffdem's own distributed smoothed aggregation (solvers/petsc_mg.py) in
    # PCMG: the smoothers GAMG uses (Chebyshev/Jacobi) and a redundant LU on
    # the coarsest level (at most MAX_COARSE block rows). Chebyshev's bounds
    # come from 10 steps of CG per level (PETSc's default estimator is GMRES:
    # on the layered scene at 512 blocks, stiffness contrast 10⁶, it
    # underestimated the largest eigenvalue and CG stopped with
    # DIVERGED_INDEFINITE_PC; with CG, 10 iterations: bench_petsc_sa --blocks 600).
    "sa": {
        "ksp_type": "cg",
        "mg_levels_ksp_type": "chebyshev",
        "mg_levels_pc_type": "jacobi",
        "mg_levels_ksp_chebyshev_esteig": "0,0.1,0,1.1",
        "mg_levels_esteig_ksp_type": "cg",
        "mg_coarse_ksp_type": "preonly",
        "mg_coarse_pc_type": "redundant",
        "mg_coarse_redundant_pc_type": "lu",
    },
    "mumps": {
        "ksp_type": "preonly",
        "pc_type": "cholesky",
        "pc_factor_mat_solver_type": "mumps",
    },
}

_PETSC: Any = None


def petsc_available() -> bool:
    """True when petsc4py can be imported (the ``petsc`` extra is installed)."""
    try:
        import petsc4py  # noqa: F401
    except ImportError:
        return False
    return True


def import_petsc() -> Any:
    """The ``petsc4py.PETSc`` module, initialised with this process's command line.

    PETSc reads its options (``-ksp_*``, ``-pc_*``, ...) from ``sys.argv`` when
    it is initialised here first; a script that imported ``petsc4py.PETSc``
    itself has already chosen its arguments.

    Raises
    ------
    SolverError
        petsc4py is not installed.
    """
    global _PETSC
    if _PETSC is not None:
        return _PETSC
    try:
        import petsc4py
    except ImportError as exc:
        raise SolverError(
            "method='petsc' needs petsc4py, which is not installed: run `make petsc` "
            "(apt-get install petsc-dev libopenmpi-dev; pip install 'ffdem[petsc]'), "
            "see docs/petsc.md"
        ) from exc
    if "petsc4py.PETSc" not in sys.modules:
        petsc4py.init(sys.argv)
    from petsc4py import PETSc

    _PETSC = PETSc
    return PETSc


def parse_options(options: Mapping[str, Any] | str | None) -> dict[str, str]:
    """PETSc options from a dict (``{"ksp_rtol": 1e-10}``) or a string (``"-ksp_rtol 1e-10"``).

    Keys may carry the leading ``-``; ``None`` or ``True`` values are flags.

    Raises
    ------
    InputError
        Not a dict or a string, or a string that does not start with an option.
    """
    if options is None:
        return {}
    out: dict[str, str] = {}
    if isinstance(options, str):
        words = shlex.split(options)
        key: str | None = None
        for w in words:
            if w.startswith("-") and not _is_number(w):
                key = w.lstrip("-")
                out[key] = ""
            elif key is None:
                raise InputError(f"petsc_options: {w!r} is not preceded by an option name")
            else:
                out[key] = w
                key = None
        return out
    if not isinstance(options, Mapping):
        raise InputError(
            f"petsc_options must be a dict or an option string, got {type(options).__name__}"
        )
    for k, v in options.items():
        if not isinstance(k, str) or not k.strip("-"):
            raise InputError(f"petsc_options: bad option name {k!r}")
        if v is None or v is True:
            value = ""
        elif v is False:
            value = "false"
        else:
            value = str(v)
        out[k.lstrip("-")] = value
    return out


def _is_number(word: str) -> bool:
    try:
        float(word)
    except ValueError:
        return False
    return True


@contextlib.contextmanager
def options_scope(
    PETSc: Any, defaults: Mapping[str, str], given: Mapping[str, str]
) -> Iterator[None]:
    """Put options into PETSc's global database for the duration of one setup.

    Priority: what is already in the database (command line, ``PETSC_OPTIONS``)
    over ``given`` (the solve's ``petsc_options``) over ``defaults`` (ffdem's).
    Everything added here is removed again afterwards, so one solve's options
    never leak into the next.
    """
    db = PETSc.Options()
    added: list[str] = []
    for source in (given, defaults):
        for key, value in source.items():
            if not db.hasName(key):
                db.setValue(key, value)
                added.append(key)
    try:
        yield
    finally:
        for key in added:
            db.delValue(key)


def reason_name(PETSc: Any, reason: int) -> str:
    """The name of a ``KSPConvergedReason`` code, e.g. ``DIVERGED_INDEFINITE_PC``."""
    table = PETSc.KSP.ConvergedReason
    for name in dir(table):
        if not name.startswith("_") and getattr(table, name) == reason:
            return str(name)
    return str(reason)


def resolve_solver(kind: str, rigid_elastic: bool) -> str:
    """The PETSc solver that ``kind`` names for a solve.

    ``"auto"`` (the default) is ``"sa"``, ffdem's own distributed smoothed
    aggregation (:mod:`ffdem.solvers.petsc_mg`), for the elastic solve of a
    model of rigid blocks, where it took fewer CG iterations and less time
    than GAMG on every benchmark scene, and less memory per rank on two ranks
    (docs/petsc.md, "ffdem's own distributed hierarchy"); ``"gamg"``
    otherwise (deformable blocks, the tangents of a replicated model's Newton
    loop; Newton on a distributed model resolves "auto" itself, to "sa":
    :func:`ffdem.analyses.petsc.newton_distributed.newton_solver`). Other
    names are returned as they are.
    """
    if kind != "auto":
        return kind
    return "sa" if rigid_elastic else "gamg"


def check_solver_type(kind: str) -> None:
    """Raise :class:`InputError` unless ``kind`` is one of :data:`PETSC_SOLVERS`."""
    if not isinstance(kind, str) or kind not in PETSC_SOLVERS:
        raise InputError(f"unknown PETSc solver type {kind!r}; use one of {PETSC_SOLVERS}")
