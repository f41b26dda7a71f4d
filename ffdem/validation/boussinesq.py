"""The seed paper's case: a point load on an elastic cube of rigid blocks.

Physics
-------
Guo & Li (2002): a 70 m × 70 m × 70 m cube of 2 m blocks (35³ = 42,875)
with a vertical point load P = 100 kN at the centre of its free top face,
G = 3·10⁷ Pa. Two boundary conditions on the other five faces
(x = 0, x = 70, y = 0, y = 70, z = 0):

- ``traction`` (the paper's): the tractions ``σ·n`` of the Boussinesq
  half-space solution, integrated with the face quadrature. The model has no
  supports: it floats, its loads are self-equilibrated (to quadrature
  accuracy) and its displacement is defined up to a rigid motion.
- ``displacement``: the Boussinesq displacement at the centroid of every
  block touching those faces is prescribed (translations only; the block
  rotations stay free).

Either way the exact continuum answer inside the cube is the Boussinesq field.
Springs come from ``Elastic.from_continuum(E, ν, h)``: the lattice has the
continuum's E and G but an effective Poisson ratio of 0 (docs/theory.md §4). With
ν = 0 the lattice and the continuum agree and the error is discretisation
only; with ν = 0.3 (the paper's case) the lateral displacement is wrong, the
paper's finding.

Errors (:func:`measure`) are taken on the block centroids against the
analytic field at the same points, over the interior R ≥ 5h from the load
(blocks with prescribed displacement excluded). The displacement is compared
twice: relative to the z = 0 plane as the paper does (each vertical column
minus the motion of its point on z = 0, numerical and analytic alike), and
after a least-squares rigid-motion fit.

``ffdem validate boussinesq`` (or ``make validate``) runs the full report,
:mod:`validation.report`; this module holds the case and its measurement.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

import ffdem
from ffdem.analytic import boussinesq
from ffdem.solvers.base import LinearSolver

log = logging.getLogger("ffdem.validation.boussinesq")

#: Boundary conditions on the five non-loaded faces.
BCS = ("traction", "displacement")


@dataclass(frozen=True)
class Case:
    """Parameters of one run of the seed case.

    Attributes
    ----------
    n : int
        Blocks per side (odd, so that the load sits on a block-face centre).
    nu : float
        Poisson's ratio of the continuum (the springs ignore it but for E).
    bc : {"traction", "displacement"}
        Boundary condition on the five non-loaded faces.
    size : float
        Cube side, m.
    P : float
        Point load, N (pushing down).
    G : float
        Shear modulus, Pa.
    deformable : bool
        Constant-strain blocks calibrated to the continuum
        (``model.set_deformable()``: blocks and bonding springs that represent
        (E, ν) on the regular grid); default rigid blocks.
    alpha : float, optional
        Bonding factor α of that calibration (default: the library's).
    """

    n: int = 35
    nu: float = 0.3
    bc: str = "traction"
    size: float = 70.0
    P: float = 1.0e5
    G: float = 3.0e7
    deformable: bool = False
    alpha: float | None = None

    @property
    def h(self) -> float:
        """Block side, m."""
        return self.size / self.n

    @property
    def E(self) -> float:
        """Young's modulus, Pa."""
        return 2.0 * self.G * (1.0 + self.nu)

    @property
    def load_point(self) -> np.ndarray:
        """(3,) point of application of the load, m: the centre of the top face."""
        return np.array([self.size / 2, self.size / 2, self.size])

    @property
    def label(self) -> str:
        kind = " deformable" if self.deformable else ""
        return f"{self.n}³ ν={self.nu:g} {self.bc}{kind}"


def analytic(case: Case, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Boussinesq displacement (k, 3), m, and stress (k, 3, 3), Pa, at points (k, 3)."""
    return boussinesq(points, case.load_point, case.P, case.G, case.nu)


def build_model(case: Case) -> ffdem.Model:
    """The cube with its five-face boundary condition and the point load.

    Raises
    ------
    ffdem.InputError
        For an even ``n`` or an unknown ``bc``.
    """
    if case.n % 2 == 0:
        raise ffdem.InputError(f"n must be odd so that the load acts on a block face, got {case.n}")
    if case.bc not in BCS:
        raise ffdem.InputError(f"unknown bc {case.bc!r}; use one of {BCS}")
    system = ffdem.box_grid((case.n,) * 3, case.h)
    model = ffdem.Model(system, ffdem.Elastic.from_continuum(case.E, case.nu, case.h))
    bnd = system.boundary
    sides = bnd.normals[:, 2] < 0.5  # every face but the free top

    if case.bc == "traction":

        def traction(points: np.ndarray) -> np.ndarray:
            _, sig = analytic(case, points)
            # Each quadrature point lies on one face plane; its outward normal is known.
            n = np.zeros_like(points)
            n[np.isclose(points, 0.0, atol=1e-9 * case.size)] = -1.0
            n[np.isclose(points, case.size, atol=1e-9 * case.size)] = 1.0
            return np.einsum("qij,qj->qi", sig, n)

        model.add_traction(sides, traction)
    else:
        shell = np.unique(bnd.blocks[sides])
        model.prescribe(shell, lambda x: analytic(case, x)[0])

    top = np.flatnonzero(
        np.all(np.abs(system.centroids[:, :2] - case.load_point[:2]) < case.h / 2, axis=1)
        & (system.centroids[:, 2] > case.size - case.h)
    )
    model.add_force(top, (0.0, 0.0, -case.P), point=case.load_point)
    if case.deformable:
        model.set_deformable(alpha=case.alpha)
    return model


def _rigid_basis(x: np.ndarray, center: np.ndarray) -> np.ndarray:
    """(3k, 6) translations and small rotations about ``center`` evaluated at x (k, 3)."""
    xb = x - center
    A = np.zeros((3 * len(x), 6))
    A[:, :3] = np.tile(np.eye(3), (len(x), 1))
    for j in range(3):
        e = np.zeros(3)
        e[j] = 1.0
        A[:, 3 + j] = np.cross(e, xb).ravel()
    return A


def rigid_fit(
    x: np.ndarray,
    u: np.ndarray,
    target: np.ndarray,
    x_out: np.ndarray | None = None,
    u_out: np.ndarray | None = None,
) -> np.ndarray:
    """u (k, 3) plus the rigid motion T + R × (x − x̄) that best matches target (least squares).

    With ``x_out, u_out`` the fitted motion is applied to those points instead.
    """
    center = x.mean(axis=0)
    coef, *_ = np.linalg.lstsq(_rigid_basis(x, center), (target - u).ravel(), rcond=None)
    if x_out is None or u_out is None:
        x_out, u_out = x, u
    return u_out + (_rigid_basis(x_out, center) @ coef).reshape(-1, 3)


def column_base(case: Case) -> np.ndarray:
    """(N,) index of the bottom-layer block of each block's vertical column (box_grid order)."""
    n = case.n
    return np.tile(np.arange(n * n), n)


def z0_datum(case: Case, u: np.ndarray) -> np.ndarray:
    """Displacement (N, 3) relative to the z = 0 plane, as the paper reports it, m.

    Each block's displacement minus that of the bottom-layer block of its column,
    the lattice's representative of the column's point on z = 0. Applied alike to
    the ffdem field and to the analytic field on the centroids, so that both are
    compared at the same points.
    """
    return u - u[column_base(case)]


def _err(num: np.ndarray, ana: np.ndarray) -> dict[str, float]:
    """Relative L2 error, and max pointwise error (absolute, SI, and relative to max |ana|)."""
    d = (num - ana).reshape(len(num), -1)
    a = ana.reshape(len(ana), -1)
    max_abs = float(np.linalg.norm(d, axis=1).max())
    return {
        "l2": float(np.linalg.norm(d) / np.linalg.norm(a)),
        "max": max_abs / float(np.linalg.norm(a, axis=1).max()),
        "max_abs": max_abs,
    }


#: Radius (m, for the 70 m cube; scaled with its size) of the fixed region used beside
#: R ≥ 5h for convergence rates: 5h at n ≈ 17, mid-ladder, and the same points for every n.
FIXED_RADIUS = 20.0


def interior_mask(case: Case, model: ffdem.Model, radius: float | None = None) -> NDArray[np.bool_]:
    """(N,) bool: blocks at R ≥ radius (default 5h) from the load, not prescribed."""
    held = np.asarray(model.constrained.any(axis=1), dtype=bool)
    return _interior(case, model.system.centroids, held, radius)


def _interior(
    case: Case, x: np.ndarray, held: NDArray[np.bool_], radius: float | None = None
) -> NDArray[np.bool_]:
    """(N,) bool: points x (N, 3) at R ≥ radius (default 5h) from the load, not ``held``."""
    R = np.linalg.norm(x - case.load_point, axis=1)
    r0 = 5 * case.h if radius is None else radius
    return (R >= r0) & ~held


def _region_errors(
    case: Case, x: np.ndarray, disp: np.ndarray, stress: np.ndarray, inner: NDArray[np.bool_]
) -> tuple[dict[str, dict[str, float]], np.ndarray]:
    """Errors over the points ``inner``, and the displacement (N, 3) after their rigid fit."""
    xi = x[inner]
    u_a, s_a = analytic(case, xi)
    u_all = rigid_fit(xi, disp[inner], u_a, x, disp)
    u = u_all[inner]
    s = stress[inner]
    u0 = z0_datum(case, disp)[inner]
    u0_a = z0_datum(case, analytic(case, x)[0])[inner]
    errors = {
        "displacement": _err(u, u_a),
        "w": _err(u[:, 2], u_a[:, 2]),
        "displacement_z0": _err(u0, u0_a),
        "w_z0": _err(u0[:, 2], u0_a[:, 2]),
        "lateral": _err(u[:, :2], u_a[:, :2]),
        "sigma_z": _err(s[:, 2, 2], s_a[:, 2, 2]),
        "stress": _err(s, s_a),
    }
    return errors, u_all


def measure(case: Case, model: ffdem.Model, result: ffdem.Result) -> dict[str, Any]:
    """Errors of a solved case against Boussinesq on the block centroids.

    Returns
    -------
    dict
        ``errors``, over the interior R ≥ 5h: for ``displacement`` (vector) and
        ``w`` after the rigid fit, ``displacement_z0`` and ``w_z0`` relative to
        the z = 0 plane, ``lateral`` (u_x, u_y after the fit), ``sigma_z`` and
        ``stress`` (the tensor), each ``{"l2", "max", "max_abs"}``: relative L2
        error, max pointwise error over max |analytic|, and that max in m or Pa.
        ``errors_fixed``: the same over R ≥ :data:`FIXED_RADIUS` (scaled), a
        region that does not move with h. ``outward``: mean outward
        displacement (m) in the compressed zone under the load (depth 12–25 m,
        radius 4–20 m of the 70 m cube) after the fit, ``ffdem`` and
        ``analytic`` (None when no free block lies there); the continuum
        moves outwards there through Poisson's effect. ``n_interior``: blocks
        measured. For a model with deformable blocks also ``errors_recovered``
        and ``errors_fixed_recovered``: ``sigma_z`` and ``stress`` of the
        face-traction read-out ``result.recovered_stress`` over the same regions.
    """
    held = np.asarray(model.constrained.any(axis=1), dtype=bool)
    x = model.system.centroids
    out = measure_fields(case, x, result.displacement, result.stress, held)
    if model.has_deformable and result.recovered_stress is not None:
        # The face-traction stress read-out beside the raw C : ε (docs/theory.md §13).
        rec = measure_fields(case, x, result.displacement, result.recovered_stress, held)
        for region in ("errors", "errors_fixed"):
            out[f"{region}_recovered"] = {k: rec[region][k] for k in ("sigma_z", "stress")}
    return out


def measure_fields(
    case: Case,
    x: np.ndarray,
    disp: np.ndarray,
    stress: np.ndarray,
    held: NDArray[np.bool_] | None = None,
) -> dict[str, Any]:
    """:func:`measure` on fields given at points: the metric shared by every model family.

    Parameters
    ----------
    case : Case
        Its n sets the z = 0 datum (``x`` must be the n³ block centroids in
        ``box_grid`` order) and h the region R ≥ 5h.
    x : (N, 3) float
        Evaluation points, m.
    disp : (N, 3) float
        Displacement there, m, with the model's own rigid-motion convention
        (the *z0* errors see it; the *fit* errors do not).
    stress : (N, 3, 3) float
        Stress there, Pa.
    held : (N,) bool, optional
        Points left out (prescribed blocks); default none.

    Returns
    -------
    dict
        As :func:`measure`.
    """
    if held is None:
        held = np.zeros(len(x), dtype=bool)
    inner = _interior(case, x, held)
    errors, u_all = _region_errors(case, x, disp, stress, inner)
    k = case.size / 70.0
    fixed, _ = _region_errors(case, x, disp, stress, _interior(case, x, held, FIXED_RADIUS * k))
    d = x - case.load_point
    r = np.hypot(d[:, 0], d[:, 1])
    free = ~held
    zone = (-d[:, 2] > 12 * k) & (-d[:, 2] < 25 * k) & (r > 4 * k) & (r < 20 * k) & free
    rhat = d[zone, :2] / r[zone, None]
    uz_a, _ = analytic(case, x[zone])
    outward = {
        "ffdem": float(np.mean(np.sum(u_all[zone, :2] * rhat, axis=1))) if zone.any() else None,
        "analytic": float(np.mean(np.sum(uz_a[:, :2] * rhat, axis=1))) if zone.any() else None,
    }
    return {
        "errors": errors,
        "errors_fixed": fixed,
        "outward": outward,
        "n_interior": int(inner.sum()),
    }


@dataclass
class Run:
    """One solved case: its model, result, metrics, wall time and CPU time (s).

    ``cpu`` is the process CPU time over the same span (all threads): on a shared
    machine it is steadier than the wall time.
    """

    case: Case
    solver: str
    model: ffdem.Model
    result: ffdem.Result
    metrics: dict[str, Any]
    wall: float
    timings: dict[str, float] = field(default_factory=dict)
    cpu: float = float("nan")

    def record(self) -> dict[str, Any]:
        """The JSON-ready metrics of this run (the ``metrics.json`` entry)."""
        info = self.result.info
        extra = {"deformable": True, "alpha": self.case.alpha} if self.case.deformable else {}
        return {
            **extra,
            "n": self.case.n,
            "nu": self.case.nu,
            "bc": self.case.bc,
            "solver": self.solver,
            "method": info.get("method"),
            "backend": info.get("backend"),
            "h": self.case.h,
            "n_blocks": self.model.system.n_blocks,
            "n_free_dofs": info.get("n_free"),
            "iterations": self.result.iterations,
            **self.metrics,
            "wall_time": self.wall,
            "cpu_time": self.cpu,
            "timings": dict(self.timings),
        }


def run(
    case: Case,
    solver: str = "auto",
    linear_solver: LinearSolver | None = None,
) -> Run:
    """Build, solve and measure one case.

    Parameters
    ----------
    case : Case
    solver : str
        ``method`` of :func:`ffdem.solve` (``"auto"``, ``"direct"``, ``"amg"``, ...).
    linear_solver : LinearSolver, optional
        Passed as ``solver=`` so that a CHOLMOD analysis is shared between
        cases of the same pattern (the ν variants of one n and bc).

    Returns
    -------
    Run
        ``wall`` counts the model build, the solve and the measurement.
    """
    t = time.perf_counter()
    c0 = time.process_time()
    model = build_model(case)
    t_build = time.perf_counter() - t
    opts: dict[str, Any] = {} if linear_solver is None else {"solver": linear_solver}
    result = ffdem.solve(model, method=solver, **opts)
    t_m = time.perf_counter()
    metrics = measure(case, model, result)
    wall = time.perf_counter() - t
    cpu = time.process_time() - c0
    timings = {"scene": t_build, **result.timings, "measure": time.perf_counter() - t_m}
    e = metrics["errors"]
    log.info(
        "%s (%s): displacement %.3g %%, w %.3g %%, sigma_z %.3g %% in %.1f s",
        case.label,
        solver,
        100 * e["displacement"]["l2"],
        100 * e["w"]["l2"],
        100 * e["sigma_z"]["l2"],
        wall,
    )
    return Run(case, solver, model, result, metrics, wall, timings, cpu)


def progress(items: list[Any], desc: str) -> Any:
    """Iterate with a tqdm bar when tqdm is installed, else log each item."""
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover - tqdm is in the [report] extra
        return _logged(items, desc)
    return tqdm(items, desc=desc, unit="case")


def _logged(items: list[Any], desc: str) -> Any:
    for i, item in enumerate(items):
        log.info("%s: %d/%d %s", desc, i + 1, len(items), item)
        yield item


def fitted_rate(h: np.ndarray, err: np.ndarray) -> float:
    """Least-squares slope p of log(err) = a + p log(h): the observed order."""
    return float(np.polyfit(np.log(h), np.log(err), 1)[0])
