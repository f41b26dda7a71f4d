"""``ffdem.solve(model, method="explicit")``: static equilibrium by dynamic relaxation.

The seed's own method (docs/theory.md §11 and §12.5): the blocks are given masses and
integrated in time with central differences and Cundall's local damping until
the unbalanced force ratio drops below ``tol``. It shares everything except
the integrator with the implicit path: :func:`~ffdem.analyses.common.prepare`
(supports, balanced loads of a floating model, prescribed values), the
internal force (``K q`` in the system's block pattern, or the point tractions
gathered by :func:`~ffdem.assembly.gather_point_forces`), the constitutive
function of nonlinear joints (:func:`~ffdem.assembly.joints.joint_response`,
the same as the Newton solve) and :func:`~ffdem.analyses.common.finish`.

Stopping (3DEC style). For block b let ``F_u`` and ``M_u`` be the unbalanced
force and moment on its free DOFs, and ``S_F``, ``S_M`` the sums of the
magnitudes of every force (moment about the centroid) acting on it: its
contact point forces ``w_p |τ_p|`` and its external load. Then

- local ratio: ``max_b max(|F_u| / S_F, |M_u| / S_M)``;
- mean ratio: ``max(Σ_b |F_u| / Σ_b S_F, Σ_b |M_u| / Σ_b S_M)``.

A block that moves rigidly with a neighbour, or whose joints have all opened,
carries no force at all; its unbalanced force is rounding error and its
ratio would be rounding error over rounding error. An unbalanced force is
therefore counted as zero up to ``64 ε (|K| |q|)_b`` (ε the machine epsilon),
the rounding error of its own evaluation; elsewhere that margin is negligible.
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..assembly import (
    elastic_tractions,
    face_frame_D,
    gather_point_forces,
    stiffness_pattern,
)
from ..assembly.joints import joint_response
from ..errors import ConvergenceError, InputError, SolverError
from ..geometry.faces import FloatArray
from ..geometry.inertia import mass_properties
from ..keywords import suggestion
from ..laws.constitutive import OPEN, SLIP, History, face_rotations, point_laws
from ..model import Model
from ..solvers.explicit import (
    Diverged,
    RelaxState,
    density_scaled_mass,
    gershgorin_omega_max,
    inverse_mass,
    physical_mass,
    relax,
    stable_step,
)
from .common import Setup, finish, prepare
from .result import Result

log = logging.getLogger(__name__)

#: Options of the explicit method and their defaults.
DEFAULTS: dict[str, Any] = {
    "density": 2500.0,
    "density_scaling": False,
    "damping": 0.8,
    "safety": 0.9,
    "maxiter": 100_000,
    "check_every": 10,
    "ratio": "local",
    "ramp_steps": None,
    "internal": "matrix",
    "progress": None,
    "callback": None,
    "equilibrium_tol": 1e-6,
}
#: Keyword aliases: ``max_steps`` is the step cap's spelling in docs/explicit.md.
ALIASES = {"max_steps": "maxiter"}
RATIOS = ("local", "mean")
INTERNAL = ("matrix", "points")
#: Steps over which a nonlinear model's load factor rises in each stage, by default.
NONLINEAR_RAMP = 2000


@dataclass(frozen=True)
class Options:
    """Checked options of an explicit solve (see :func:`solve_explicit`)."""

    density: FloatArray
    density_scaling: bool
    damping: float
    safety: float
    maxiter: int
    check_every: int
    ratio: str
    ramp_steps: int
    internal: str
    progress: bool
    callback: Callable[[dict[str, Any]], Any] | None
    equilibrium_tol: float


def _number(name: str, value: Any, lo: float, hi: float, lo_open: bool, hi_open: bool) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputError(f"option {name} must be a number, got {value!r}")
    v = float(value)
    ok = np.isfinite(v) and (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)
    if not ok:
        span = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
        raise InputError(f"option {name} must lie in {span}, got {value!r}")
    return v


def _count(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise InputError(f"option {name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def parse_options(model: Model, options: dict[str, Any]) -> Options:
    """Check the options of an explicit solve; raise :class:`InputError` naming a bad one."""
    options = dict(options)
    for alias, name in ALIASES.items():
        if alias in options:
            if name in options:
                raise InputError(f"give {name} or its alias {alias}, not both")
            options[name] = options.pop(alias)
    valid = set(DEFAULTS) | set(ALIASES)
    unknown = sorted(set(options) - valid)
    if unknown:
        raise InputError(
            f"unknown options {unknown} for method='explicit'{suggestion(unknown[0], valid)}"
            f"; known: {sorted(valid)}"
        )
    o = {**DEFAULTS, **options}
    n = model.system.n_blocks
    rho = np.asarray(o["density"], dtype=np.float64) if _numeric(o["density"]) else None
    if rho is None or rho.shape not in ((), (n,)):
        shape = None if rho is None else rho.shape
        raise InputError(
            f"option density must be a number or an array of shape ({n},) in kg/m³, got "
            f"{'a non-numeric value' if shape is None else f'shape {shape}'}"
        )
    rho = np.broadcast_to(rho, (n,)).astype(np.float64)
    bad = ~(np.isfinite(rho) & (rho > 0))
    if np.any(bad):
        b = int(np.flatnonzero(bad)[0])
        raise InputError(f"option density of block {b} must be positive and finite, got {rho[b]}")
    if o["ratio"] not in RATIOS:
        raise InputError(f"option ratio must be one of {RATIOS}, got {o['ratio']!r}")
    if o["internal"] not in INTERNAL:
        raise InputError(f"option internal must be one of {INTERNAL}, got {o['internal']!r}")
    for name in ("density_scaling",):
        if not isinstance(o[name], (bool, np.bool_)):
            raise InputError(f"option {name} must be True or False, got {o[name]!r}")
    if o["progress"] is not None and not isinstance(o["progress"], (bool, np.bool_)):
        raise InputError(f"option progress must be True, False or None, got {o['progress']!r}")
    if o["callback"] is not None and not callable(o["callback"]):
        raise InputError(f"option callback must be callable, got {o['callback']!r}")
    ramp = o["ramp_steps"]
    if ramp is None:
        ramp = 0 if model.is_elastic else NONLINEAR_RAMP
    progress = o["progress"]
    if progress is None:
        progress = bool(getattr(sys.stderr, "isatty", lambda: False)())
    return Options(
        density=rho,
        density_scaling=bool(o["density_scaling"]),
        damping=_number("damping", o["damping"], 0.0, 1.0, False, True),
        safety=_number("safety", o["safety"], 0.0, 1.0, True, False),
        maxiter=_count("max_steps (maxiter)", o["maxiter"], 1),
        check_every=_count("check_every", o["check_every"], 1),
        ratio=o["ratio"],
        ramp_steps=_count("ramp_steps", ramp, 0),
        internal=o["internal"],
        progress=bool(progress),
        callback=o["callback"],
        equilibrium_tol=_number("equilibrium_tol", o["equilibrium_tol"], 0.0, np.inf, True, True),
    )


def _numeric(value: Any) -> bool:
    try:
        arr = np.asarray(value)
    except Exception:  # noqa: BLE001 - anything that is not array-like is simply not numeric
        return False
    return arr.dtype.kind in "iuf"


class _Forces:
    """Internal force of the model's joints: ``F_int(q)`` and the point tractions.

    Elastic models use ``K q`` (the same K as the direct solve) for the steps
    and the spring tractions ``D δ`` where the stopping ratio needs them;
    nonlinear models evaluate the constitutive function at every point and
    step, committing its history (explicit integration follows the load path).
    """

    def __init__(self, setup: Setup, K: Any, D: FloatArray, internal: str) -> None:
        model = setup.model
        self.system = model.system
        self.elastic = model.is_elastic
        self.D = D
        csr = K.tocsr()
        self.K = csr if internal == "matrix" else None
        self.K_abs = abs(csr)
        self.use_matrix = self.elastic and internal == "matrix"
        if not self.elastic:
            self.law = point_laws(model.laws, model.law_index, self.system)
            self.history = History.initial(self.law.n_points)
            self.R = face_rotations(self.system)
        self.state: np.ndarray | None = None
        self.slipped: np.ndarray | None = None

    def new_stage(self) -> None:
        """Forget which points slipped (contact states are reported per load stage)."""
        if not self.elastic:
            self.slipped = np.zeros(self.law.n_points, dtype=bool)

    def point_state(self) -> np.ndarray | None:
        """(Q,) state at the end of the stage: open now, else slip if it slid in the stage.

        A point that has slid and come to rest lies on its yield surface and reads
        as elastic when re-evaluated; the stage's record keeps its slip visible,
        as a Newton step over the same load increment would report it.
        """
        if self.state is None or self.slipped is None:
            return self.state
        return np.where(self.state == OPEN, OPEN, np.where(self.slipped, SLIP, self.state))

    def internal(self, q: FloatArray, commit: bool) -> FloatArray:
        """F_int(q), (N, 6); for nonlinear laws ``commit`` keeps the new history."""
        if self.use_matrix:
            assert self.K is not None
            return np.asarray(self.K @ q.ravel()).reshape(-1, 6)
        return gather_point_forces(self.system, self.tractions(q, commit))

    def check(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``(F_int (N, 6), τ (Q, 3))`` at q without committing history (one evaluation)."""
        tau = self.tractions(q)
        if self.use_matrix:
            return self.internal(q, commit=False), tau
        return gather_point_forces(self.system, tau), tau

    def elastic_scale(self, q: FloatArray) -> FloatArray:
        """``|K| |q|`` (N, 6): the force and moment scale of each block's motion."""
        return np.asarray(self.K_abs @ np.abs(q).ravel()).reshape(-1, 6)

    def tractions(self, q: FloatArray, commit: bool = False) -> FloatArray:
        """Global point tractions τ (Q, 3) at q (acting on ``pairs[:, 0]``)."""
        if self.elastic:
            return elastic_tractions(self.system, q, self.D)
        jr = joint_response(self.system, self.law, q, self.history, self.R)
        if commit:
            self.history = jr.local.history
            self.state = jr.local.state
            if self.slipped is not None:
                self.slipped |= self.state == SLIP
        return jr.tau


#: Unbalanced forces below this times ``|K| |q|`` are rounding error and count as zero.
ROUNDING = 64 * float(np.finfo(float).eps)


def unbalanced_ratios(
    setup: Setup,
    F_u: FloatArray,
    tau: FloatArray,
    lam: float,
    elastic_scale: FloatArray | None = None,
) -> tuple[float, float]:
    """Local and mean unbalanced-force ratios (see the module docstring).

    Parameters
    ----------
    F_u : (N, 6) float
        Unbalanced force and moment, zero on constrained DOFs.
    tau : (Q, 3) float, Pa
        Point tractions of the same state.
    lam : float
        Load factor of the external loads.
    elastic_scale : (N, 6) float, optional
        ``|K| |q|``; unbalanced forces below :data:`ROUNDING` times it count as zero.
    """
    system = setup.model.system
    c = system.contacts
    n = system.n_blocks
    pair = c.pairs[c.qp_face]
    a, b = pair[:, 0], pair[:, 1]
    f = c.qp_weights[:, None] * tau
    fmag = np.linalg.norm(f, axis=1)
    ma = np.linalg.norm(np.cross(c.qp_points - system.centroids[a], f), axis=1)
    mb = np.linalg.norm(np.cross(c.qp_points - system.centroids[b], f), axis=1)
    ext = lam * setup.loads
    SF = np.bincount(a, fmag, n) + np.bincount(b, fmag, n) + np.linalg.norm(ext[:, :3], axis=1)
    SM = np.bincount(a, ma, n) + np.bincount(b, mb, n) + np.linalg.norm(ext[:, 3:], axis=1)
    uF = np.linalg.norm(F_u[:, :3], axis=1)
    uM = np.linalg.norm(F_u[:, 3:], axis=1)
    if elastic_scale is not None:
        uF = np.maximum(uF - ROUNDING * np.linalg.norm(elastic_scale[:, :3], axis=1), 0.0)
        uM = np.maximum(uM - ROUNDING * np.linalg.norm(elastic_scale[:, 3:], axis=1), 0.0)

    def ratio(u: FloatArray, s: FloatArray) -> FloatArray:
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(s > 0, u / np.where(s > 0, s, 1.0), np.where(u > 0, np.inf, 0.0))

    local = float(max(ratio(uF, SF).max(initial=0.0), ratio(uM, SM).max(initial=0.0)))
    mean = max(
        float(ratio(np.array([uF.sum()]), np.array([SF.sum()]))[0]),
        float(ratio(np.array([uM.sum()]), np.array([SM.sum()]))[0]),
    )
    return local, mean


def _progress_bar(enabled: bool, total: int) -> Any:
    if not enabled:
        return None
    try:
        from tqdm.auto import tqdm
    except ImportError:  # tqdm is optional; logging still reports progress
        return None
    return tqdm(total=total, desc="explicit", unit="step", leave=False)


def solve_explicit(model: Model, steps: int = 1, tol: float = 1e-8, **options: Any) -> Result:
    """Static equilibrium of ``model`` by dynamic relaxation (see :mod:`ffdem.analyses.explicit`).

    Called by ``ffdem.solve(model, method="explicit", steps=..., tol=..., **options)``.

    Parameters
    ----------
    model : Model
    steps : int
        Load stages: the load factor goes to ``k / steps`` in stage k (ramped
        over ``ramp_steps`` time steps) and the blocks are relaxed to ``tol``
        before the next stage. One dict per stage goes to ``result.history``.
    tol : float
        Stop when the chosen unbalanced-force ratio is ≤ tol.
    **options
        ``density`` (kg/m³, number or (N,), default 2500); ``density_scaling``
        (bool, default False: per-DOF fictitious masses for the same critical
        step everywhere, dt = 1); ``damping`` (α in [0, 1), default 0.8);
        ``safety`` (fraction of the stable step, (0, 1], default 0.9);
        ``maxiter`` (alias ``max_steps``; default 100000, over all stages); ``check_every``
        (steps between ratio checks, default 10); ``ratio`` (``"local"`` or
        ``"mean"``, default ``"local"``); ``ramp_steps`` (default 0 for
        elastic models, 2000 for nonlinear ones); ``internal``
        (``"matrix"``: ``K q`` for elastic models, or ``"points"``: gathered
        point tractions); ``progress`` (tqdm bar; default: when stderr is a
        terminal); ``callback`` (called at every check with a dict: ``step``,
        ``time`` (s since the call began, callbacks excluded), ``dofs``,
        ``load_factor``, ``ratio_local``, ``ratio_mean``); ``equilibrium_tol``
        (floating models).

    Returns
    -------
    Result
        ``iterations`` is the number of time steps; ``info`` holds ``dt``,
        ``omega_max``, ``damping``, the final ratios and the total mass.

    Raises
    ------
    InputError
        Unknown or invalid options (the message names them).
    ConvergenceError
        ``max_steps`` reached first; ``.result`` holds the last state
        (``converged=False``, its load factor).
    SolverError
        The run diverged (non-finite state); ``.result`` holds the last finite checked state.
    """
    if model.has_deformable or model.has_initial_stress:  # no strain masses yet
        raise InputError(
            "dynamic relaxation does not support deformable blocks or an initial stress yet; "
            "use method='direct', 'amg' or 'auto'"
        )
    opts = parse_options(model, options)
    t0 = time.perf_counter()
    setup = prepare(model, opts.equilibrium_tol)
    system = model.system
    timings: dict[str, float] = {}
    kn, ks = model.spring_stiffness()
    D = face_frame_D(system.contacts.normals, kn, ks)
    # The same K as the direct solve (assembled straight into the block pattern).
    K = stiffness_pattern(system).assemble_elastic(system, D)
    if opts.density_scaling:
        mass = density_scaled_mass(K, opts.damping, opts.safety)
        dt, omega = 1.0, float("nan")
    else:
        props = mass_properties(system)
        mass = physical_mass(opts.density, system.volumes, props.inertia)
        omega = gershgorin_omega_max(K, mass)
        dt = stable_step(omega, opts.damping, opts.safety)
    constrained = setup.plan.constrained
    inv_t, inv_r = inverse_mass(mass, constrained)
    forces = _Forces(setup, K, D, opts.internal)
    timings["build"] = time.perf_counter() - t0
    log.info(
        "explicit: %d blocks, dt = %.3e s (omega_max <= %.3e rad/s), alpha = %g, %s masses",
        system.n_blocks,
        dt,
        omega,
        opts.damping,
        "density-scaled" if opts.density_scaling else "physical",
    )

    t_solve = time.perf_counter()
    t_callbacks = 0.0
    state = RelaxState(dofs=np.zeros((system.n_blocks, 6)), velocity=np.zeros((system.n_blocks, 6)))
    lam_prev, lam, lam_target = 0.0, 0.0, 1.0 / steps
    stage_start = 0
    history: list[dict[str, Any]] = []
    ratios = (np.inf, np.inf)
    last_good = state.dofs.copy()
    bar = _progress_bar(opts.progress, opts.maxiter)

    def ramped(step: int) -> bool:
        return step - stage_start + 1 >= opts.ramp_steps

    def load_factor(step: int) -> float:
        # λ of the time step ``step``: a half-cosine over the stage's first ramp_steps
        # steps. Its rate is zero at both ends: a linear ramp starts with a jerk whose
        # transient lets points of a frictional joint slip that a quasi-static path would
        # not (measured: 1 % error in a sliding reaction after 1000 steps, 1e-4 with this).
        if ramped(step):
            return lam_target
        frac = (step - stage_start + 1) / opts.ramp_steps
        frac = 0.5 * (1.0 - np.cos(np.pi * frac))
        return lam_prev + (lam_target - lam_prev) * frac

    def set_constrained(q: FloatArray, step: int) -> None:
        q[constrained] = load_factor(step) * setup.prescribed[constrained]

    def unbalanced(q: FloatArray, step: int) -> FloatArray:
        return load_factor(step) * setup.loads - forces.internal(q, commit=True)

    def build_result(converged: bool, dofs: FloatArray, lam_now: float) -> Result:
        timings["solve"] = time.perf_counter() - t_solve - t_callbacks
        tau = forces.tractions(dofs)
        info = {
            "method": "explicit",
            "dt": dt,
            "omega_max": omega,
            "damping": opts.damping,
            "density_scaling": opts.density_scaling,
            "ratio": opts.ratio,
            "ratio_local": ratios[0],
            "ratio_mean": ratios[1],
            "total_mass": float(mass.translational[:, 0].sum()),
            "steps": state.step,
        }
        cstate = None
        pstate = forces.point_state()
        if pstate is not None and system.contacts.n_contacts:
            cstate = np.maximum.reduceat(pstate, system.contacts.qp_offsets[:-1])
        return finish(
            setup,
            dofs.copy(),
            tau,
            load_factor=lam_now,
            contact_state=cstate,
            converged=converged,
            iterations=state.step,
            history=history,
            timings=timings,
            info=info,
            t_start=t0,
        )

    try:
        for stage in range(1, steps + 1):
            lam_target = stage / steps
            stage_start = state.step
            forces.new_stage()
            while True:
                if not np.all(np.isfinite(state.dofs)):
                    raise Diverged
                at_target = ramped(state.step)
                lam = load_factor(state.step)
                set_constrained(state.dofs, state.step)
                F_int, tau = forces.check(state.dofs)
                F = lam * setup.loads - F_int
                F[constrained] = 0.0
                if not np.all(np.isfinite(F)):
                    raise Diverged
                with np.errstate(over="ignore", invalid="ignore"):
                    ratios = unbalanced_ratios(
                        setup,
                        F,
                        tau,
                        lam,
                        forces.elastic_scale(state.dofs),
                    )
                if np.isnan(ratios[0]) or np.isnan(ratios[1]):
                    raise Diverged
                last_good = state.dofs.copy()
                done = at_target and ratios[RATIOS.index(opts.ratio)] <= tol
                if opts.callback is not None:
                    tc = time.perf_counter()
                    opts.callback(
                        {
                            "step": state.step,
                            "time": tc - t0 - t_callbacks,
                            "dofs": state.dofs,
                            "load_factor": lam,
                            "ratio_local": ratios[0],
                            "ratio_mean": ratios[1],
                        }
                    )
                    t_callbacks += time.perf_counter() - tc
                if bar is not None:
                    bar.n = state.step
                    bar.set_postfix(ratio=f"{ratios[RATIOS.index(opts.ratio)]:.2e}", lam=lam)
                if done:
                    break
                if state.step >= opts.maxiter:
                    result = build_result(False, state.dofs, lam)
                    raise ConvergenceError(
                        f"explicit solve reached max_steps={opts.maxiter} (maxiter) at load factor "
                        f"{lam:.4g} with {opts.ratio} unbalanced-force ratio "
                        f"{ratios[RATIOS.index(opts.ratio)]:.3e} > tol {tol:g} "
                        f"(local {ratios[0]:.3e}, mean {ratios[1]:.3e}); raise maxiter, "
                        "loosen tol or try density_scaling=True",
                        result=result,
                    )
                n = min(opts.check_every, opts.maxiter - state.step)
                relax(
                    state,
                    unbalanced,
                    inv_t,
                    inv_r,
                    constrained,
                    dt,
                    opts.damping,
                    n,
                    set_constrained,
                )
                log.debug(
                    "step %d: lambda %.4g, ratio local %.3e mean %.3e",
                    state.step,
                    lam,
                    *ratios,
                )
            history.append(
                {
                    "step": stage,
                    "load_factor": lam_target,
                    "iterations": state.step - stage_start,
                    "ratio_local": ratios[0],
                    "ratio_mean": ratios[1],
                }
            )
            lam_prev = lam_target
            log.info(
                "explicit stage %d/%d: lambda %.4g after %d steps, ratio local %.3e mean %.3e",
                stage,
                steps,
                lam_target,
                state.step - stage_start,
                *ratios,
            )
    except Diverged:
        result = build_result(False, last_good, lam)
        raise SolverError(
            f"the explicit solve diverged at step {state.step} (non-finite state); "
            f"dt = {dt:.3e} s; .result holds the last finite checked state",
            result=result,
        ) from None
    finally:
        if bar is not None:
            bar.close()
    return build_result(True, state.dofs, lam)
