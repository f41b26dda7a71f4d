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

Distributed models. :func:`drive` is the one loop; a rank's piece of a
distributed model runs it on a subclass of :class:`_Relaxation`
(:mod:`ffdem.analyses.petsc.explicit_distributed`) whose hooks (``_inertia``,
``_omega_max``, ``_exchange``, ``_finite``, ``_advance``, ``_ratios``) do the
halo exchange and the reductions over the ranks; serially they are plain NumPy.
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from ..assembly import gather_point_forces, stiffness_pattern
from ..errors import ConvergenceError, InputError, SolverError
from ..geometry.faces import FloatArray
from ..geometry.inertia import mass_properties
from ..keywords import check_known
from ..kinds import DofLayout
from ..laws.bolt_law import BoltHistory
from ..laws.constitutive import OPEN, SLIP, History, face_rotations
from ..laws.insitu import insitu_history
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
from .bolts import Bolting, bolting_of, report_springs, with_bolt_forces
from .common import Setup, check_common_args, elastic_springs, finish, point_law, prepare
from .dofs import engine_dofs, with_kind_fields
from .options import SOLVE_PARAMETERS
from .result import Result

log = logging.getLogger(__name__)

#: Keyword aliases: ``max_steps`` is the step cap's spelling in docs/explicit.md.
ALIASES = {"max_steps": "maxiter"}
RATIOS = ("local", "mean")
INTERNAL = ("matrix", "points")
#: Steps over which a nonlinear model's load factor rises in each stage, by default.
NONLINEAR_RAMP = 2000


@dataclass(frozen=True)
class Options:
    """Options of an explicit solve, with their defaults (see :func:`solve_explicit`).

    :meth:`from_keywords` checks the keywords of ``ffdem.solve`` and fills the
    model-dependent ones (``density`` per block, ``ramp_steps``, ``progress``).
    """

    density: Any = 2500.0
    density_scaling: bool = False
    damping: float = 0.8
    safety: float = 0.9
    maxiter: int = 100_000
    check_every: int = 10
    ratio: str = "local"
    ramp_steps: Any = None
    internal: str = "matrix"
    progress: Any = None
    callback: Callable[[dict[str, Any]], Any] | None = None
    equilibrium_tol: float = 1e-6

    @classmethod
    def keywords(cls) -> set[str]:
        """The keyword names of ``method="explicit"`` (aliases included)."""
        return {f.name for f in fields(cls)} | set(ALIASES)

    @classmethod
    def from_keywords(cls, model: Model, options: dict[str, Any]) -> Options:
        """Checked options from keywords; raises :class:`InputError` naming a bad one."""
        return parse_options(model, options)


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
    valid = Options.keywords()
    # method, steps and tol are the solve's own: suggested for a misspelling, not options.
    check_known(options, valid, "options for method='explicit'", also=SOLVE_PARAMETERS)
    o = {f.name: f.default for f in fields(Options)} | options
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
    if not isinstance(o["ratio"], str) or o["ratio"] not in RATIOS:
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
    ``elastic`` overrides ``model.is_elastic``: a rank's piece with only
    elastic joints of a nonlinear distributed model evaluates them as the
    serial run of the whole model does.
    """

    def __init__(
        self,
        setup: Setup,
        layout: DofLayout,
        K: Any,
        D: FloatArray,
        internal: str,
        bolts: Bolting | None = None,
        elastic: bool | None = None,
    ) -> None:
        model = setup.model
        self.system = model.system
        self.layout = layout
        self.nd = layout.n_dofs
        self.elastic = model.is_elastic if elastic is None else elastic
        self.D = D
        #: Tractions of an in-situ state (τ₀ at the contact points), added to D δ.
        self.tau0 = None if model.initial_stress is None else model.initial_stress.tractions
        csr = K.tocsr()
        self.K = csr if internal == "matrix" else None
        self.K_abs = abs(csr)
        self.use_matrix = self.elastic and internal == "matrix"
        if not self.elastic:
            self.law = point_law(model)
            self.history = History.initial(self.law.n_points)
            self.R = face_rotations(self.system)
            if self.tau0 is not None:  # in-situ tractions as the joints' eigen-displacement
                self.history = insitu_history(self.system, self.law, self.tau0, self.R)
        self.state: np.ndarray | None = None
        self.slipped: np.ndarray | None = None
        #: Rock bolts (:mod:`.bolts`): installed at the start, their history committed
        #: with the joints' at every time step.
        self.bolts = bolts
        if bolts is not None:
            self.bolt_history: BoltHistory = bolts.installed(
                np.zeros((self.system.n_blocks, self.nd))
            )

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
        """F_int(q), (N, nd); for nonlinear laws ``commit`` keeps the new history."""
        if self.use_matrix:
            assert self.K is not None
            return np.asarray(self.K @ q.ravel()).reshape(-1, self.nd)
        return self._gathered(q, self.tractions(q, commit)) + self._bolt_force(q, commit)

    def _bolt_force(self, q: FloatArray, commit: bool) -> FloatArray | float:
        """The bolts' force (N, nd) at q (0 without bolts); ``commit`` keeps their history."""
        if self.bolts is None:
            return 0.0
        br, force = self.bolts.forces(q, self.bolt_history)
        if commit:
            self.bolt_history = br.history
        return force

    def with_bolt_forces(self, res: Result, q: FloatArray, constrained: np.ndarray) -> Result:
        """``res`` with the bolts' forces in its reactions and stresses (:mod:`.bolts`)."""
        if self.bolts is None:
            return res
        br, _ = self.bolts.forces(q, self.bolt_history)
        return with_bolt_forces(res, self.bolts, br, constrained)

    def bolt_info(self, q: FloatArray) -> dict[str, Any]:
        """``result.info`` entries of the bolts at q (:func:`.bolts.report_springs`)."""
        if self.bolts is None:
            return {}
        br, _ = self.bolts.forces(q, self.bolt_history)
        return report_springs(self.bolts, br, self.bolt_history)

    def check(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``(F_int (N, nd), τ (Q, 3))`` at q without committing history (one evaluation)."""
        tau = self.tractions(q)
        if self.use_matrix:
            return self.internal(q, commit=False), tau
        return self._gathered(q, tau) + self._bolt_force(q, False), tau

    def _gathered(self, q: FloatArray, tau: FloatArray) -> FloatArray:
        """``Σ_p w Bᵀ τ`` plus the blocks' own force ``K_b q``, (N, nd)."""
        if self.layout.rigid:
            return gather_point_forces(self.system, tau)
        tau_springs = tau if self.tau0 is None else tau - self.tau0  # F₀ is in the loads
        f = self.layout.gather_point_forces(self.system, tau_springs)
        return f + self.layout.block_force(self.system, q)

    def elastic_scale(self, q: FloatArray) -> FloatArray:
        """``|K| |q|`` (N, nd): the force and moment scale of each block's motion."""
        return np.asarray(self.K_abs @ np.abs(q).ravel()).reshape(-1, self.nd)

    def tractions(self, q: FloatArray, commit: bool = False) -> FloatArray:
        """Global point tractions τ (Q, 3) at q (acting on ``pairs[:, 0]``)."""
        if self.elastic:
            tau = self.layout.elastic_tractions(self.system, q, self.D)
            return tau if self.tau0 is None else tau + self.tau0
        jr = self.layout.joint_response(self.system, self.law, q, self.history, self.R)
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
    uF, SF, uM, SM = ratio_terms(setup, F_u, tau, lam, elastic_scale)
    local = max(block_ratio(uF, SF).max(initial=0.0), block_ratio(uM, SM).max(initial=0.0))
    mean = max(
        float(block_ratio(np.array([uF.sum()]), np.array([SF.sum()]))[0]),
        float(block_ratio(np.array([uM.sum()]), np.array([SM.sum()]))[0]),
    )
    return float(local), mean


def ratio_terms(
    setup: Setup,
    F_u: FloatArray,
    tau: FloatArray,
    lam: float,
    elastic_scale: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Per-block terms ``(|F_u|, S_F, |M_u|, S_M)``, each (N,), of :func:`unbalanced_ratios`.

    A distributed solve reduces them over the ranks' owned blocks
    (:mod:`ffdem.analyses.petsc.explicit_distributed`): the local ratio is
    their largest quotient, the mean ratio the quotient of their sums.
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
    return uF, SF, uM, SM


def block_ratio(u: FloatArray, s: FloatArray) -> FloatArray:
    """``u / s`` where ``s > 0``; where ``s = 0``, ∞ for ``u > 0`` and 0 for ``u = 0``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(s > 0, u / np.where(s > 0, s, 1.0), np.where(u > 0, np.inf, 0.0))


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
    check_common_args(steps, tol)
    if not model.layout().rigid and ("density" in options or "density_scaling" in options):
        raise InputError(
            "density and density_scaling do not apply to a model with deformable blocks: "
            "its DOFs get density-scaled masses (the static answer does not depend on them)"
        )
    opts = Options.from_keywords(model, options)
    t0 = time.perf_counter()
    setup = prepare(model, opts.equilibrium_tol)
    return drive(_Relaxation(setup, opts, tol, steps, t0), steps)


def drive(run: _Relaxation, steps: int) -> Result:
    """Relax ``run`` through its ``steps`` load stages; the :class:`Result` at λ = 1.

    The one loop of every back end (a distributed run is a subclass of the state).
    """
    try:
        for stage in range(1, steps + 1):
            run.run_stage(stage, steps)
    except Diverged:
        result = run.result(False, run.last_good, run.lam)
        raise SolverError(
            f"the explicit solve diverged at step {run.state.step} (non-finite state); "
            f"dt = {run.dt:.3e} s; .result holds the last finite checked state",
            result=result,
        ) from None
    finally:
        if run.bar is not None:
            run.bar.close()
    return run.result(True, run.state.dofs, run.lam)


@dataclass
class _Schedule:
    """The load factor of every time step: stages reached over a half-cosine ramp."""

    ramp_steps: int
    lam_prev: float = 0.0
    lam_target: float = 0.0
    stage_start: int = 0

    def ramped(self, step: int) -> bool:
        return step - self.stage_start + 1 >= self.ramp_steps

    def load_factor(self, step: int) -> float:
        # λ of the time step ``step``: a half-cosine over the stage's first ramp_steps
        # steps. Its rate is zero at both ends: a linear ramp starts with a jerk whose
        # transient lets points of a frictional joint slip that a quasi-static path would
        # not (measured: 1 % error in a sliding reaction after 1000 steps, 1e-4 with this).
        if self.ramped(step):
            return self.lam_target
        frac = (step - self.stage_start + 1) / self.ramp_steps
        frac = 0.5 * (1.0 - np.cos(np.pi * frac))
        return self.lam_prev + (self.lam_target - self.lam_prev) * frac


class _Relaxation:
    """The state of one dynamic-relaxation run (what used to be the loop's closures).

    Holds the set-up (stiffness, masses, stable step, internal forces), the load
    schedule, the time-stepping state and the records (ratios, history, timings).
    """

    def __init__(self, setup: Setup, opts: Options, tol: float, steps: int, t0: float) -> None:
        model = setup.model
        system = model.system
        self.setup, self.opts, self.tol, self.t0 = setup, opts, tol, t0
        self.timings: dict[str, float] = {}
        dofs = engine_dofs(setup)  # the model's layout: 6 DOFs a block, or more
        self.layout, self.nd = dofs.layout, dofs.nd
        if self.nd % 6:
            raise InputError(
                f"method='explicit' steps blocks in rows of 6 DOFs; this model's layout has "
                f"{self.nd} DOFs a block ({', '.join(self.layout.names)})"
            )
        self.loads, self.prescribed = dofs.loads, dofs.prescribed
        D = elastic_springs(model)
        # The same K as the direct solve (assembled straight into the block pattern).
        if self.layout.rigid:
            K = stiffness_pattern(system).assemble_elastic(system, D)
        else:
            K = self.layout.assemble(system, D)
        bolts = bolting_of(model, self.layout)  # their springs set the stable step too
        if bolts is not None:
            K = bolts.add(K, bolts.K_elastic)
        # Further DOFs (strains) have no physical mass here: their masses are
        # density-scaled, as 3DEC's, so the unit step is stable for them too.
        self.scaled = opts.density_scaling or not self.layout.rigid
        if self.scaled:
            self.mass = density_scaled_mass(K, opts.damping, opts.safety)
            self.dt, self.omega = 1.0, float("nan")
        else:
            self.mass = physical_mass(opts.density, system.volumes, self._inertia())
            self.omega = self._omega_max(K, self.mass)
            self.dt = stable_step(self.omega, opts.damping, opts.safety)
        #: Constrained DOFs (N, nd), and as the integrator's rows of 6 (N nd / 6, 6).
        self.constrained = dofs.constrained
        self.rows_constrained = self.constrained.reshape(-1, 6)
        self.inv_t, self.inv_r = inverse_mass(self.mass, self.rows_constrained)
        self.forces = _Forces(setup, self.layout, K, D, opts.internal, bolts,
                              self._joints_elastic())  # fmt: skip
        self.timings["build"] = time.perf_counter() - t0
        log.info(
            "explicit: %d blocks, dt = %.3e s (omega_max <= %.3e rad/s), alpha = %g, %s masses",
            system.n_blocks,
            self.dt,
            self.omega,
            opts.damping,
            "density-scaled" if self.scaled else "physical",
        )
        self.t_solve = time.perf_counter()
        self.t_callbacks = 0.0
        n = system.n_blocks * (self.nd // 6)  # the integrator's rows
        self.state = RelaxState(dofs=np.zeros((n, 6)), velocity=np.zeros((n, 6)))
        self.schedule = _Schedule(opts.ramp_steps, lam_target=1.0 / steps)
        self.lam = 0.0
        self.history: list[dict[str, Any]] = []
        self.ratios: tuple[float, float] = (np.inf, np.inf)
        self.last_good = self.state.dofs.copy()
        self.bar = _progress_bar(opts.progress, opts.maxiter)

    # -- what a distributed run does over the ranks (a subclass; docs/petsc.md) --------
    def _joints_elastic(self) -> bool:
        """True when every joint of the model is elastic (``K q`` may stand for them)."""
        return self.setup.model.is_elastic

    def _inertia(self) -> FloatArray:
        """Unit-density inertia tensors (N, 3, 3), m⁵, of the blocks about their centroids."""
        return mass_properties(self.setup.model.system).inertia

    def _omega_max(self, K: Any, mass: Any) -> float:
        """The Gershgorin bound of ω_max (rad/s) of the model."""
        return gershgorin_omega_max(K, mass)

    def _exchange(self, rows: FloatArray) -> None:
        """Make ``rows`` (the integrator's state) one state of the whole model (in place)."""

    def _finite(self, *arrays: FloatArray) -> bool:
        """True when every array is finite (on every rank)."""
        return all(bool(np.all(np.isfinite(a))) for a in arrays)

    def _advance(self, n: int) -> None:
        """``n`` time steps of :func:`~ffdem.solvers.explicit.relax`."""
        opts = self.opts
        relax(self.state, self.unbalanced, self.inv_t, self.inv_r, self.rows_constrained,
              self.dt, opts.damping, n, self.set_constrained)  # fmt: skip

    def blocks(self, rows: FloatArray) -> FloatArray:
        """The integrator's rows (N nd / 6, 6) as block DOFs (N, nd) (a view)."""
        return rows.reshape(-1, self.nd)

    def set_constrained(self, q: FloatArray, step: int) -> None:
        c = self.constrained
        self.blocks(q)[c] = self.schedule.load_factor(step) * self.prescribed[c]

    def unbalanced(self, q: FloatArray, step: int) -> FloatArray:
        self._exchange(q)
        lam = self.schedule.load_factor(step)
        F = lam * self.loads - self.forces.internal(self.blocks(q), commit=True)
        return F.reshape(-1, 6)

    def result(self, converged: bool, dofs: FloatArray, lam_now: float) -> Result:
        """The :class:`Result` of the state ``dofs`` at load factor ``lam_now``."""
        opts = self.opts
        self.timings["solve"] = time.perf_counter() - self.t_solve - self.t_callbacks
        q = self.blocks(dofs)
        tau = self.forces.tractions(q)
        info = {
            "method": "explicit",
            "dt": self.dt,
            "omega_max": self.omega,
            "damping": opts.damping,
            "density_scaling": self.scaled,
            "ratio": opts.ratio,
            "ratio_local": self.ratios[0],
            "ratio_mean": self.ratios[1],
            "total_mass": float(self.mass.translational[:, 0].sum()),
            "steps": self.state.step,
        }
        if not self.layout.rigid:
            info["n_dofs"] = self.nd * self.setup.model.system.n_blocks
        info.update(self.forces.bolt_info(q))
        rigid, _ = self.layout.split(q)
        res = finish(
            self.setup,
            rigid.copy(),
            tau,
            load_factor=lam_now,
            point_state=self.forces.point_state(),
            converged=converged,
            iterations=self.state.step,
            history=self.history,
            timings=self.timings,
            info=info,
            t_start=self.t0,
        )
        res = self.forces.with_bolt_forces(res, q, self.setup.plan.constrained)
        return with_kind_fields(self.setup.model, res, q)

    def check(self) -> bool:
        """Ratios of the current state (and the callback); True when the stage is done."""
        opts, state = self.opts, self.state
        if not self._finite(state.dofs):
            raise Diverged
        at_target = self.schedule.ramped(state.step)
        lam = self.lam = self.schedule.load_factor(state.step)
        self.set_constrained(state.dofs, state.step)
        self._exchange(state.dofs)
        q = self.blocks(state.dofs)
        F_int, tau = self.forces.check(q)
        F = lam * self.loads - F_int
        F[self.constrained] = 0.0
        if not self._finite(F):
            raise Diverged
        with np.errstate(over="ignore", invalid="ignore"):
            scale = self.forces.elastic_scale(q)
            self.ratios = self._ratios(F, tau, lam, scale)
        if np.isnan(self.ratios[0]) or np.isnan(self.ratios[1]):
            raise Diverged
        self.last_good = state.dofs.copy()
        ratio = self.ratios[RATIOS.index(opts.ratio)]
        if opts.callback is not None:
            tc = time.perf_counter()
            opts.callback(
                {
                    "step": state.step,
                    "time": tc - self.t0 - self.t_callbacks,
                    "dofs": state.dofs,
                    "load_factor": lam,
                    "ratio_local": self.ratios[0],
                    "ratio_mean": self.ratios[1],
                }
            )
            self.t_callbacks += time.perf_counter() - tc
        if self.bar is not None:
            self.bar.n = state.step
            self.bar.set_postfix(ratio=f"{ratio:.2e}", lam=lam)
        return at_target and ratio <= self.tol

    def _ratios(
        self, F: FloatArray, tau: FloatArray, lam: float, scale: FloatArray
    ) -> tuple[float, float]:
        """Local and mean ratios of the rigid DOFs (module notes); on a layout with
        further DOFs, both are at least ``‖F_u‖ / max(‖λ F‖, ‖ |K| |q| ‖)`` over those DOFs.

        Strain-conjugate forces have no per-block scale of their own (a block
        with a free surface carries none), so their ratio is taken over the model.
        """
        split = self.layout.split
        (F_r, F_x), (s_r, s_x) = split(F), split(scale)
        local, mean = unbalanced_ratios(self.setup, F_r, tau, lam, s_r)
        if self.layout.rigid:
            return local, mean
        _, ext = split(lam * self.loads)
        u = float(np.linalg.norm(np.maximum(np.abs(F_x) - ROUNDING * s_x, 0.0)))
        ref = max(float(np.linalg.norm(ext)), float(np.linalg.norm(s_x)))
        r = u / ref if ref > 0 else (np.inf if u > 0 else 0.0)
        return max(local, r), max(mean, r)

    def run_stage(self, stage: int, steps: int) -> None:
        """Relax to ``tol`` at λ = stage / steps; ConvergenceError at the step cap."""
        opts, state, sched = self.opts, self.state, self.schedule
        sched.lam_target = stage / steps
        sched.stage_start = state.step
        self.forces.new_stage()
        while not self.check():
            if state.step >= opts.maxiter:
                ratios, lam = self.ratios, self.lam
                raise ConvergenceError(
                    f"explicit solve reached max_steps={opts.maxiter} (maxiter) at load factor "
                    f"{lam:.4g} with {opts.ratio} unbalanced-force ratio "
                    f"{ratios[RATIOS.index(opts.ratio)]:.3e} > tol {self.tol:g} "
                    f"(local {ratios[0]:.3e}, mean {ratios[1]:.3e}); raise maxiter, "
                    "loosen tol or try density_scaling=True",
                    result=self.result(False, state.dofs, lam),
                )
            self._advance(min(opts.check_every, opts.maxiter - state.step))
            log.debug("step %d: lambda %.4g, ratio local %.3e mean %.3e",
                      state.step, self.lam, *self.ratios)  # fmt: skip
        self.history.append(
            {
                "step": stage,
                "load_factor": sched.lam_target,
                "iterations": state.step - sched.stage_start,
                "ratio_local": self.ratios[0],
                "ratio_mean": self.ratios[1],
            }
        )
        sched.lam_prev = sched.lam_target
        log.info(
            "explicit stage %d/%d: lambda %.4g after %d steps, ratio local %.3e mean %.3e",
            stage,
            steps,
            sched.lam_target,
            state.step - sched.stage_start,
            *self.ratios,
        )
