"""Linear static solve of a model with deformable (constant-strain) blocks.

Every block of such a model has 12 DOFs (:mod:`ffdem.assembly.deformable`);
rigid blocks keep their strain DOFs at zero. The constraint plan, load checks
and result fields are those of the rigid path (:mod:`ffdem.analyses.common`):
the rigid-body modes, and so mechanism detection and the floating-model pin,
involve only the six rigid DOFs of each block, because a rigid motion strains
nothing. Supported methods: ``"direct"``, ``"amg"`` and ``"auto"`` (direct
up to :data:`AUTO_DIRECT_BLOCKS` blocks, AMG above: a rule of thumb, not a
measured crossover), ``"explicit"`` (:mod:`ffdem.analyses.deformable_explicit`)
and ``"petsc"`` (:mod:`ffdem.analyses.petsc_deformable`: block size 12 over
MPI ranks, on a model every rank holds whole). Nonlinear joints go to
:mod:`ffdem.analyses.newton` on the model's DOF layout, as rigid blocks do.
A model with an in-situ stress (:mod:`ffdem.assembly.insitu`) also solves here,
rigid blocks included, as ``K Δq = F − F₀`` from that state.
"""

from __future__ import annotations

import logging
import time
from dataclasses import replace
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..assembly import deformable as dfm
from ..assembly import face_frame_D
from ..assembly.insitu import check_initial_equilibrium, external_forces, initial_forces
from ..assembly.nullspace import rigid_modes
from ..errors import InputError, SolverError
from ..geometry.faces import FloatArray
from ..laws.continuum import isotropic_C, voigt_to_tensor
from ..model import Model
from ..solvers.amg import AMGSolver
from ..solvers.amg_deformable import DeformableAMGSolver
from ..solvers.base import LinearSolver
from ..solvers.registry import REGISTRY, Chosen, SolverSpec
from .common import Setup, finish
from .result import Result

log = logging.getLogger(__name__)

#: ``method="auto"`` factorises directly up to this many blocks, else AMG.
AUTO_DIRECT_BLOCKS = 8000

NDOF = dfm.NDOF


def check_supported(model: Model, spec: SolverSpec) -> None:
    """Raise :class:`InputError` for solve paths that do not handle this model yet."""
    if not model.is_elastic and model.has_initial_stress:
        raise InputError(
            "nonlinear joint laws (MohrCoulomb, NoTension) with an initial stress are not "
            "supported yet; use Elastic laws or no initial stress"
        )


def block_elasticity(model: Model) -> FloatArray:
    """Elasticity matrices (N, 6, 6), Pa: isotropic C of deformable blocks, 0 for rigid."""
    n = model.system.n_blocks
    C = np.zeros((n, 6, 6))
    for i in np.flatnonzero(model.deformable):
        C[i] = isotropic_C(*model.block_moduli[i])
    return C


def _constrained(setup: Setup) -> np.ndarray:
    """(N, 12) bool: constrained rigid DOFs, plus strain DOFs of rigid blocks and fixed strains."""
    model = setup.model
    cons = np.zeros((model.system.n_blocks, NDOF), dtype=bool)
    cons[:, :6] = setup.plan.constrained
    cons[:, 6:] = model.strain_fixed | ~model.deformable[:, None]
    return cons


def _amg_system(
    setup: Setup, K: sp.bsr_matrix, cons: np.ndarray
) -> tuple[np.ndarray, sp.bsr_matrix, np.ndarray, np.ndarray]:
    """Block rows of the active blocks, constrained DOFs zeroed with a unit-scaled diagonal."""
    active = np.flatnonzero(~cons.all(axis=1))
    rows = (NDOF * active[:, None] + np.arange(NDOF)).ravel()
    Kc = K.tocsr()[rows][:, rows]
    keep = (~cons[active]).ravel()
    w = sp.diags(keep.astype(float))
    diag = np.abs(Kc.diagonal()).reshape(-1, NDOF)
    scale = np.repeat(np.where(diag.max(axis=1) > 0, diag.max(axis=1), 1.0), NDOF)
    A = (w @ Kc @ w + sp.diags(np.where(keep, 0.0, scale))).tocsr()
    A = sp.bsr_matrix(A, blocksize=(NDOF, NDOF))
    modes = np.zeros((len(active), NDOF, 6))
    modes[:, :6, :] = rigid_modes(setup.model.system, active).reshape(-1, 6, 6)
    B = modes.reshape(-1, 6)
    B[~keep] = 0.0
    return rows, A, keep, B


def _solver(model: Model, spec: SolverSpec, method: str, tol: float) -> LinearSolver:
    """The linear solver: the one passed, or a cached direct / 12 × 12-block AMG solver."""
    inst = spec.instance
    if method == "amg":
        if isinstance(inst, DeformableAMGSolver):
            return inst
        if isinstance(inst, AMGSolver):  # a rigid-block AMG: same options, 12-DOF blocks
            return DeformableAMGSolver(tol=inst.tol, maxiter=inst.maxiter, **inst.options)
        opts = spec.options.get("amg")
        maxiter = 500 if opts is None else opts.maxiter
        amg = {} if opts is None else dict(opts.amg)
        key = ("deformable-amg", repr(opts), tol)
        if key not in model.solver_cache:
            model.solver_cache[key] = DeformableAMGSolver(tol=tol, maxiter=maxiter, **amg)
        return model.solver_cache[key]
    if inst is not None:
        return inst
    chosen = Chosen(REGISTRY["direct"], spec.options["direct"])
    return chosen.make(tol, model.system, cache=model.solver_cache)


def insitu_forces(setup: Setup, cons: np.ndarray) -> FloatArray:
    """Internal force F₀ (N, 12) of the model's in-situ state, checked for equilibrium.

    The state must balance the loads the model had when ``set_initial_stress``
    was called on every DOF that is not constrained (``cons``, (N, 12)).

    Raises
    ------
    InputError
        An unbalanced state, naming the net force and the worst block.
    """
    model = setup.model
    st = model.initial_stress
    assert st is not None
    F0 = initial_forces(model.system, st.tractions, st.block_stress, model.deformable)
    F = external_forces(st.loads, st.load_dyads)
    scale = max(float(np.abs(F).max(initial=0.0)), float(np.abs(F0).max(initial=0.0)))
    check_initial_equilibrium(F - F0, ~cons, scale, st.tol)
    return F0


def _auto_method(spec: SolverSpec, n: int) -> tuple[str, dict[str, Any]]:
    """The method to run and ``info["auto"]`` (empty when the method was named)."""
    if spec.name != "auto":
        return spec.name, {}
    given = spec.instance
    if isinstance(given, AMGSolver):
        method, why = "amg", "an AMGSolver was passed"
    elif given is not None:
        method, why = "direct", "a direct LinearSolver was passed"
    elif n <= AUTO_DIRECT_BLOCKS:
        method, why = "direct", f"deformable model of {n} <= {AUTO_DIRECT_BLOCKS} blocks"
    else:
        method, why = "amg", f"deformable model of {n} > {AUTO_DIRECT_BLOCKS} blocks"
    return method, {"auto": {"method": method, "reason": why}}


def _load_vector(setup: Setup, cons: np.ndarray) -> tuple[FloatArray, FloatArray]:
    """Prescribed DOF values q (12N,) and the loads (12N,), less F₀ of an in-situ state."""
    model = setup.model
    n = model.system.n_blocks
    q = np.zeros((n, NDOF))
    q[:, :6] = setup.prescribed
    loads = np.zeros((n, NDOF))
    loads[:, :6] = setup.loads
    loads[:, 6:] = dfm.strain_loads(model.load_dyads)
    if model.initial_stress is not None:  # start from the in-situ state: K Δq = F − F₀
        loads -= insitu_forces(setup, cons)
    return q.ravel(), loads.ravel()


def _linear_solve(
    setup: Setup, K: sp.bsr_matrix, cons: np.ndarray, f: FloatArray, solver: LinearSolver,
    iterative: bool, tol: float, timings: dict[str, float],
) -> tuple[np.ndarray, FloatArray, float]:  # fmt: skip
    """Free DOF numbers, their solution and the relative residual of ``K_ff x = f_f``."""
    t = time.perf_counter()
    if iterative:
        rows, A, keep, B = _amg_system(setup, K, cons)
        rhs = np.where(keep, f[rows], 0.0)
        solver.factorize(A, near_nullspace=B)
    else:
        rows = np.flatnonzero(~cons.ravel())
        A = K.tocsr()[rows][:, rows].tocsr()
        rhs = f[rows]
        solver.factorize(A)
    timings["factor"] = time.perf_counter() - t
    t = time.perf_counter()
    x = solver.solve(rhs)
    timings["solve"] = time.perf_counter() - t
    if not np.all(np.isfinite(x)):
        raise SolverError(f"the linear solve ({solver.name}) returned non-finite values")
    norm = float(np.linalg.norm(rhs))
    rel_res = float(np.linalg.norm(A @ x - rhs)) / max(norm, 1e-300)
    if rel_res > tol and norm > 0:
        raise SolverError(
            f"linear solve residual {rel_res:.2e} exceeds tol {tol:g} ({solver.name}); "
            "the stiffness is ill-conditioned"
        )
    if iterative:  # constrained rows of active blocks solve to 0; keep only free ones
        free = ~cons.ravel()[rows]
        rows, x = rows[free], x[free]
    return rows, x, rel_res


def solve_deformable(setup: Setup, spec: SolverSpec, tol: float, t0: float) -> Result:
    """One linear solve of an elastic model with deformable blocks (direct, AMG or PETSc).

    Returns
    -------
    Result
        With ``strain`` (N, 3, 3) filled (zero for rigid blocks) and
        ``stress = C : ε`` for deformable blocks (Love–Weber for rigid ones).
    """
    if spec.distributed:  # method="petsc": the same system, assembled and solved over MPI ranks
        from .petsc_deformable import solve_petsc_deformable

        return solve_petsc_deformable(setup, spec, tol, t0)
    model = setup.model
    system = model.system
    n = system.n_blocks
    timings: dict[str, float] = {}
    method, info = _auto_method(spec, n)
    t = time.perf_counter()
    kn, ks = model.spring_stiffness()
    D = face_frame_D(system.contacts.normals, kn, ks)
    K = dfm.assemble(system, D, block_elasticity(model))
    timings["assemble"] = time.perf_counter() - t
    cons = _constrained(setup)
    q, loads = _load_vector(setup, cons)
    solver = _solver(model, spec, method, tol)
    rows, x, rel_res = _linear_solve(
        setup, K, cons, loads - K @ q, solver, method == "amg", tol, timings
    )
    q[rows] = x
    dofs = q.reshape(n, NDOF)
    tau = dfm.elastic_tractions(system, dofs, D)
    if model.initial_stress is not None:
        tau = tau + model.initial_stress.tractions
    info.update(solver.info)
    info.update(method=method, backend=solver.name, residual=rel_res, n_dofs=NDOF * n)
    info["n_free"] = int((~cons).sum())
    iterations = int(solver.info.get("iterations", 1))
    step: dict[str, Any] = {"step": 1, "load_factor": 1.0, "iterations": iterations}
    step["residual"] = rel_res
    if method == "amg":
        step["residuals"] = list(solver.info.get("residuals", []))
    res = finish(
        setup,
        dofs[:, :6],
        tau,
        iterations=iterations,
        history=[step],
        timings=timings,
        info=info,
        t_start=t0,
    )
    return with_strain(model, res, dofs[:, 6:])


def with_strain(model: Model, res: Result, e: FloatArray) -> Result:
    """The result with its strain field, and ``σ₀ + C : ε`` as stress of deformable blocks."""
    sig_v = np.einsum("nij,nj->ni", block_elasticity(model), e)
    d = model.deformable
    stress = res.stress.copy()
    stress[d] = voigt_to_tensor(sig_v[d], engineering=False)
    if model.initial_stress is not None:
        stress[d] += model.initial_stress.block_stress[d]
    strain = voigt_to_tensor(e, engineering=True)
    strain[~d] = 0.0
    return replace(res, stress=stress, strain=strain)
